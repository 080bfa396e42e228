//! How a weight file drives the synthetic families (`learner::careful`), with the planner
//! settings the weights were learned with: per stage, the expectations each plan misses, by
//! kind (rule, margin, progress; progress only counted unless `--progress`). With no file, the
//! hand-set weights and every file of `learner/weights/`:
//! `cargo run --release -p learner --example careful -- [--progress] [WEIGHTS.json...]`
use std::collections::BTreeMap;

use planner::Weights;
use scenarios::careful::Kind;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let progress = args.iter().any(|a| a == "--progress");
    let mut files: Vec<std::path::PathBuf> = args.iter().filter(|a| *a != "--progress").map(Into::into).collect();
    let mut ws: Vec<(String, Weights)> = Vec::new();
    if files.is_empty() {
        ws.push(("hand-set".into(), Weights::hand_set()));
        files = learner::careful::weight_files(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights"))?;
    }
    for f in files {
        let text = std::fs::read_to_string(&f).map_err(|e| format!("{}: {e}", f.display()))?;
        let w = Weights::from_json(&text).map_err(|e| format!("{}: {e}", f.display()))?;
        ws.push((f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().into()), w));
    }
    for (name, w) in &ws {
        println!("{name}");
        let findings = learner::careful::check(w)?;
        for stage in ["τ*", "refined"] {
            let mut by_kind: BTreeMap<Kind, Vec<String>> = BTreeMap::new();
            for x in findings.iter().filter(|x| x.stage == stage) {
                by_kind.entry(x.kind).or_default().push(format!("{}: {}", x.episode, x.what));
            }
            let counts: Vec<String> = by_kind.iter().map(|(k, v)| format!("{k:?} {}", v.len())).collect();
            println!(
                "  {stage}: {}",
                if counts.is_empty() { "every expectation met".into() } else { counts.join(", ") }
            );
            for (k, v) in by_kind.iter().filter(|(k, _)| progress || **k != Kind::Progress) {
                for line in v {
                    println!("    {k:?}  {line}");
                }
            }
        }
    }
    Ok(())
}
