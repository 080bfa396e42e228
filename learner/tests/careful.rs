//! The committed weight files on the built-in synthetic families, with the planner settings
//! they were learned with (`learner/planner.toml`): NGSIM has no pedestrians, signals, stop
//! lines or limit drops, so these are the only check that the learned files keep the rules
//! there. Before the regulariser was kept to the parameters the data move (2026-12-21), `w`
//! B+M's and B+M+J+I's refined plans ran the red light, the stop sign and the occupied
//! crosswalk by 0.1–1.5 m and `w_b^t` B+M+J+I ran the limit drop: this test fails on them.
//! Margins (the gap to a cut-in) and progress (overtaking within a 5 s horizon) are the
//! weights' to trade and are printed by `cargo run --release -p learner --example careful`,
//! not asserted.

use planner::Weights;
use scenarios::careful::Kind;

#[test]
fn no_committed_weight_file_breaks_a_rule_on_the_synthetic_families() {
    let files =
        learner::careful::weight_files(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights")).unwrap();
    assert_eq!(files.len(), 9, "the nine files of the tables: {files:?}");
    let mut broken = Vec::new();
    for f in &files {
        let w = Weights::from_json(&std::fs::read_to_string(f).unwrap()).unwrap();
        let name = f.file_name().unwrap().to_string_lossy();
        for x in learner::careful::check(&w).unwrap().into_iter().filter(|x| x.kind == Kind::Rule) {
            broken.push(format!("{name} {} {}: {}", x.episode, x.stage, x.what));
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}
