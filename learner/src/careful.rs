//! Weight files on the built-in synthetic families, judged by `scenarios::careful`, with the
//! planner settings learning uses ([`crate::planner_config`]): the check of the rules NGSIM
//! cannot exercise (pedestrians, signals, stop lines, limit drops). `tests/careful.rs` asserts
//! the rules for every committed file; `--example careful` prints every shortfall.

use std::path::{Path, PathBuf};

use planner::config::CostClass;
use planner::{Planner, Weights};
use scenarios::careful::{self, Kind};
use scenarios::synthetic;

/// The seeds every family is planned with.
pub const SEEDS: [u64; 3] = [0, 1, 2];

/// One expectation a plan missed.
#[derive(Debug, Clone)]
pub struct Finding {
    /// The episode (`family/seed`).
    pub episode: String,
    /// `"τ*"` (the behaviour stage's choice) or `"refined"` (the trajectory stage's answer).
    pub stage: &'static str,
    pub kind: Kind,
    /// What was missed, where and by how much; a plan that is not `Ok` is a rule missed.
    pub what: String,
}

/// The `.json` weight files of `dir`, in name order.
pub fn weight_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    Ok(files)
}

/// Every family at every seed planned with `w` through both stages, and what each stage's plan
/// misses.
pub fn check(w: &Weights) -> Result<Vec<Finding>, String> {
    let cfg = crate::planner_config();
    let safety = cfg.costs.safety(CostClass::Vehicle);
    let planner = Planner::new(cfg).map_err(|e| e.to_string())?;
    let refine = planner::RefineConfig::default();
    let mut out = Vec::new();
    for family in synthetic::FAMILIES {
        for seed in SEEDS {
            let ep = synthetic::family(family, seed).ok_or(format!("no family {family}"))?;
            let j = planner.plan_joint(&ep.snapshot, w, &refine).map_err(|e| format!("{}: {e}", ep.name))?;
            for (stage, plan, status) in
                [("τ*", &j.behaviour.trajectory, j.behaviour.status), ("refined", &j.trajectory.trajectory, j.status())]
            {
                let mut found = |kind, what| out.push(Finding { episode: ep.name.clone(), stage, kind, what });
                if status != ipc_types::PlanStatus::Ok {
                    found(Kind::Rule, format!("{status:?}"));
                }
                for m in careful::shortfalls(&ep, plan, safety) {
                    found(m.kind, m.to_string());
                }
            }
        }
    }
    Ok(out)
}
