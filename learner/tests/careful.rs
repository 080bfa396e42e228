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

/// The floored file (`weights/floored/`, `train --floor distance_vehicle=1`) is there for the
/// margin the nine lack: it keeps every rule *and* every margin (the cut-in's 1 m along or
/// 0.5 m across among them) in both stages. Its weights keep the floor it records.
#[test]
fn the_floored_file_keeps_every_rule_and_margin_on_the_synthetic_families() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/floored/ngsim-w-bmi-floor1.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let file: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        file["learned"]["settings"]["floors"],
        serde_json::json!([{ "sub_cost": "distance_vehicle", "min": 1.0 }])
    );
    let w = Weights::from_json(&text).unwrap();
    let k = ipc_types::SubCost::DistanceVehicle.index();
    for b in 0..ipc_types::NUM_BEHAVIOURS {
        for t in 0..ipc_types::NUM_TIME_BUCKETS {
            assert!(w.get(b, k, t) >= 1.0, "b {b} t {t}: {}", w.get(b, k, t));
        }
    }
    let missed: Vec<String> = learner::careful::check(&w)
        .unwrap()
        .into_iter()
        .filter(|x| matches!(x.kind, Kind::Rule | Kind::Margin))
        .map(|x| format!("{:?} {} {}: {}", x.kind, x.episode, x.stage, x.what))
        .collect();
    assert!(missed.is_empty(), "{}", missed.join("\n"));
}
