//! The CommonRoad importer on the NGSIM US-101 recordings shipped in `data/ngsim/`.

use ipc_types::SubCost;
use planner::{Planner, PlannerConfig, Weights};
use scenarios::commonroad;

#[test]
fn every_shipped_file_imports_into_valid_episodes() {
    let files = scenarios::ngsim_files();
    assert_eq!(files.len(), 25, "data/ngsim holds the 25 US-101 files");
    let mut total = 0;
    for f in &files {
        let eps = commonroad::load(f).unwrap();
        for ep in &eps {
            ep.snapshot.validate().unwrap_or_else(|e| panic!("{}: {e}", ep.name));
            let human = ep.human.as_ref().unwrap();
            assert!(human.len() > commonroad::MIN_FUTURE_STEPS, "{}: at least 3 s of future", ep.name);
            assert!(ep.snapshot.lanes.len() >= 2, "{}: US-101 has 5-6 lanes", ep.name);
            for lane in ep.snapshot.lanes.as_slice() {
                // Surveyed lanes are 3.2–4.4 m wide; a bad pairing of the bounds gives tens of metres.
                assert!((2.5..6.0).contains(&lane.width), "{}: lane width {}", ep.name, lane.width);
            }
        }
        total += eps.len();
    }
    assert!(total > 300, "{total} episodes");
}

#[test]
fn ngsim_episodes_plan_mostly_without_collision_and_near_the_human() {
    // Predictions here are the other drivers' recorded futures: they do not react to the SDV, so
    // a vehicle closing in from behind can make every candidate overlap. Most episodes must still
    // be collision-free. With the hand-set weights the behaviour stage's choice overlaps in 26 of
    // the 170 episodes of these six (dense) files; refined, 11 % of all 537 shipped episodes
    // overlap (`planner demo --in-process --ngsim-files 25 --per-file 0`). Learned weights are
    // to bring that to 1 %; this guards the hand-set weights against getting worse.
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let weights = Weights::hand_set();
    let mut l2_1s = Vec::new();
    let mut colliding = Vec::new();
    for f in scenarios::ngsim_files().iter().take(6) {
        for ep in commonroad::load(f).unwrap().iter() {
            let p = planner.plan(&ep.snapshot, &weights).unwrap();
            let overlap = p.sub_costs[SubCost::OverlapVehicle.index()];
            if overlap > 0.0 {
                colliding.push(ep.name.clone());
            }
            let h = &ep.human.as_ref().unwrap()[10];
            let s = &p.trajectory[10];
            l2_1s.push((h.x - s.x).hypot(h.y - s.y));
        }
    }
    assert!(colliding.len() * 100 <= 20 * l2_1s.len(), "{} of {} overlap: {colliding:?}", colliding.len(), l2_1s.len());
    eprintln!("{} of {} overlap", colliding.len(), l2_1s.len());
    l2_1s.sort_by(f64::total_cmp);
    let median = l2_1s[l2_1s.len() / 2];
    assert!(median < 1.5, "median L2 at 1 s is {median} m over {} episodes", l2_1s.len());
}

#[test]
fn malformed_xml_is_an_error_not_a_panic() {
    assert!(commonroad::parse("<commonRoad><lanelet id=\"x\"></commonRoad>", "bad").is_err());
    assert!(matches!(
        commonroad::parse("<commonRoad></commonRoad>", "empty"),
        Err(commonroad::ImportError::NoLanelets)
    ));
    assert!(commonroad::load(std::path::Path::new("/nonexistent.xml")).is_err());
}

/// A recording builds any vehicle's episode at any recorded step: at step `START` the one
/// `load` gives; at step `START + k` the SDV is where its recorded drive is then, and its future
/// is the rest.
#[test]
fn a_recording_gives_each_vehicle_at_every_step() {
    let path = scenarios::ngsim_dir().join("USA_US101-1_1_T-1.xml.gz");
    let loaded = commonroad::load(&path).unwrap();
    let rec = commonroad::Recording::load(&path).unwrap();
    let first = &loaded[0];
    let start = commonroad::START;
    let id: u32 = first.name.rsplit("vehicle-").next().unwrap().split('@').next().unwrap().parse().unwrap();
    let at_start = rec.episode(id, start).unwrap();
    assert_eq!(at_start.name, first.name);
    assert_eq!(*at_start.snapshot, *first.snapshot);
    let human = first.human.as_ref().unwrap();
    for k in [1, 10, 25] {
        let ep = rec.episode(id, start + k).unwrap();
        ep.snapshot.validate().unwrap();
        assert_eq!(ep.snapshot.ego.x, human[k].x);
        assert_eq!(ep.snapshot.ego.y, human[k].y);
        assert_eq!(ep.snapshot.sequence, first.snapshot.sequence + k as u64);
        assert_eq!(ep.human.as_ref().unwrap()[0].x, human[k].x);
        assert!(ep.name.ends_with(&format!("@{}", start + k)));
    }
    assert!(rec.episode(id, 0).unwrap().name.ends_with(&format!("vehicle-{id}")));
    let (_, steps) = rec.vehicles().into_iter().find(|v| v.0 == id).unwrap();
    assert!(rec.episode(id, steps).is_none(), "no step past the recording");
}

/// Smoothing moves the recorded positions by centimetres to decimetres (the video tracker's
/// noise), never by metres, and gives the humans the curvature the recordings lack.
#[test]
fn smoothing_changes_positions_little_and_estimates_curvature() {
    let (mut all, mut curved, mut states) = (Vec::new(), 0usize, 0usize);
    for f in scenarios::ngsim_files() {
        let rec = commonroad::Recording::load(&f).unwrap();
        all.extend(rec.smoothing_residuals());
        for ep in commonroad::load(&f).unwrap() {
            for s in ep.human.as_deref().unwrap_or(&[]) {
                states += 1;
                curved += usize::from(s.kappa.abs() > 1e-4);
            }
        }
    }
    let r = commonroad::Residuals::of(all);
    eprintln!(
        "smoothing residuals over {} states: rms {:.3} m, p99 {:.3} m, max {:.3} m; {curved} of {states} human states with |κ| > 1e-4",
        r.states, r.rms, r.p99, r.max
    );
    assert!(r.states > 40_000, "{r:?}");
    assert!(r.rms > 0.005 && r.rms < 0.3, "{r:?}");
    assert!(r.max < 3.0, "{r:?}");
    assert!(curved * 2 > states, "{curved} of {states} states curved");
}
