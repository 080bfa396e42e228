//! How a weight file drives the synthetic families (`scenarios::careful`), with the planner
//! settings the weights were learned with: per stage, the expectations each plan misses, by
//! kind (rule, margin, progress). With no argument, the hand-set weights and every file of
//! `learner/weights/`:
//! `cargo run --release -p learner --example careful -- [WEIGHTS.json...]`
use std::collections::BTreeMap;

use planner::config::CostClass;
use planner::{Planner, Weights};
use scenarios::careful::{self, Kind};
use scenarios::synthetic;

fn main() -> Result<(), String> {
    let mut files: Vec<std::path::PathBuf> = std::env::args().skip(1).map(Into::into).collect();
    let mut ws: Vec<(String, Weights)> = Vec::new();
    if files.is_empty() {
        ws.push(("hand-set".into(), Weights::hand_set()));
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights");
        files = std::fs::read_dir(&dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
    }
    for f in files {
        let text = std::fs::read_to_string(&f).map_err(|e| format!("{}: {e}", f.display()))?;
        let w = Weights::from_json(&text).map_err(|e| format!("{}: {e}", f.display()))?;
        ws.push((f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().into()), w));
    }
    let cfg = learner::planner_config();
    let safety = cfg.costs.safety(CostClass::Vehicle);
    let planner = Planner::new(cfg).map_err(|e| e.to_string())?;
    let refine = planner::RefineConfig::default();
    for (name, w) in &ws {
        println!("{name}");
        for (stage, joint) in [("τ*", false), ("refined", true)] {
            let mut by_kind: BTreeMap<Kind, Vec<String>> = BTreeMap::new();
            for family in synthetic::FAMILIES {
                for seed in 0..3 {
                    let ep = synthetic::family(family, seed).ok_or(format!("no family {family}"))?;
                    let j = planner.plan_joint(&ep.snapshot, w, &refine).map_err(|e| format!("{}: {e}", ep.name))?;
                    let (plan, status) = if joint {
                        (&j.trajectory.trajectory, j.status())
                    } else {
                        (&j.behaviour.trajectory, j.behaviour.status)
                    };
                    if status != ipc_types::PlanStatus::Ok {
                        by_kind.entry(Kind::Rule).or_default().push(format!("{}: {status:?}", ep.name));
                    }
                    for m in careful::shortfalls(&ep, plan, safety) {
                        by_kind.entry(m.kind).or_default().push(format!("{}: {m}", ep.name));
                    }
                }
            }
            let counts: Vec<String> = by_kind.iter().map(|(k, v)| format!("{k:?} {}", v.len())).collect();
            println!(
                "  {stage}: {}",
                if counts.is_empty() { "every expectation met".into() } else { counts.join(", ") }
            );
            for (k, v) in &by_kind {
                if *k != Kind::Progress {
                    for line in v {
                        println!("    {k:?}  {line}");
                    }
                }
            }
        }
    }
    Ok(())
}
