//! The workloads have the shape their documentation promises.

use ipc_types::ObstacleClass;
use planner::Planner;

#[test]
fn peer_workload_is_1800_fully_costed_candidates_over_3_s() {
    let (snap, cfg) = bench::workloads::peer();
    assert_eq!(cfg.steps(), 30);
    assert_eq!(snap.obstacles.len(), 5);
    let prepared = Planner::new(cfg).unwrap().prepare(&snap).unwrap();
    assert_eq!(prepared.candidates(), 1800);
    assert_eq!(prepared.sets.len(), 3, "keep, left and right");
}

#[test]
fn paper_workload_matches_the_issue() {
    let (snap, cfg) = bench::workloads::paper();
    assert_eq!(cfg.steps(), 100);
    let obs = snap.obstacles.as_slice();
    let vehicles: Vec<_> = obs.iter().filter(|o| o.class() == Ok(ObstacleClass::Vehicle)).collect();
    assert_eq!(vehicles.len(), 20);
    assert!(vehicles.iter().all(|o| o.modes.len() == 3));
    assert_eq!(obs.iter().filter(|o| o.class() == Ok(ObstacleClass::Pedestrian)).count(), 2);
    assert!(!snap.stop_lines.is_empty());
    let prepared = Planner::new(cfg).unwrap().prepare(&snap).unwrap();
    assert_eq!(prepared.sets.len(), 3);
    for set in &prepared.sets {
        assert!(set.candidates() >= 1000, "{:?}: {}", set.world.behaviour, set.candidates());
    }
}
