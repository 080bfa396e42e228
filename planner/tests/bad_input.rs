//! Malformed snapshots and configurations give typed errors from the planner, never a panic.

use ipc_types::SnapshotError;
use planner::{PlanError, Planner, PlannerConfig, Weights, config::ConfigError};
use proptest::prelude::*;
use scenarios::synthetic;

#[test]
fn invalid_snapshots_are_rejected_with_the_validation_error() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut ep = synthetic::family("overtake_slow", 0).unwrap();
    ep.snapshot.ego.v = f64::NAN;
    let err = planner.plan(&ep.snapshot, &Weights::hand_set()).unwrap_err();
    assert!(matches!(err, PlanError::InvalidSnapshot(SnapshotError::NonFinite { .. })), "{err}");
}

#[test]
fn a_lane_too_short_for_a_path_is_a_typed_error() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut ep = synthetic::family("lead_vehicle", 0).unwrap();
    // Valid as a polyline (0.3 m long), but shorter than one knot of the reference path.
    let lane = &mut ep.snapshot.lanes.as_mut_slice()[0];
    let p = lane.centre.as_slice()[0];
    lane.centre = ipc_types::Bounded::from_slice(&[p, ipc_types::Point2 { x: p.x + 0.3, y: p.y }]).unwrap();
    ep.snapshot.validate().unwrap();
    let err = planner.plan(&ep.snapshot, &Weights::hand_set()).unwrap_err();
    assert!(matches!(err, PlanError::ReferencePath { lane: 0, .. }), "{err}");
}

#[test]
fn bad_configurations_are_typed_errors() {
    let cfg = PlannerConfig { horizon: 12.0, ..PlannerConfig::default() };
    assert_eq!(Planner::new(cfg).unwrap_err(), ConfigError::Horizon(12.0));
    let mut cfg = PlannerConfig::default();
    cfg.lateral.mid_offsets.clear();
    assert_eq!(Planner::new(cfg).unwrap_err(), ConfigError::EmptyGrid("lateral.mid_offsets"));
    let mut cfg = PlannerConfig::default();
    cfg.lateral.mid_times = vec![f64::NAN];
    assert_eq!(Planner::new(cfg).unwrap_err(), ConfigError::BadGridValue("lateral.mid_times"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Any finite perturbation of the SDV's state in a valid scene (off the road, facing
    /// backwards, braking or curving hard) is still a valid snapshot, so both stages must
    /// answer: with a plan, finite, never costlier after refinement than the behaviour stage's
    /// choice; `NoFeasibleCandidate` where nothing is feasible, never an error.
    #[test]
    fn perturbed_valid_scenes_always_plan(
        family in 0usize..synthetic::FAMILIES.len(),
        dx in -50.0f64..50.0,
        dtheta in -3.2f64..3.2,
        v in 0.0f64..40.0,
        a in -10.0f64..10.0,
        kappa in -0.5f64..0.5,
    ) {
        let planner = Planner::new(PlannerConfig::default()).unwrap();
        let mut ep = synthetic::family(synthetic::FAMILIES[family], 0).unwrap();
        let e = &mut ep.snapshot.ego;
        e.x += dx;
        e.theta += dtheta;
        e.v = v;
        e.a = a;
        e.kappa = kappa;
        prop_assert!(ep.snapshot.validate().is_ok(), "{:?}", ep.snapshot.validate());
        let plan = planner.plan(&ep.snapshot, &Weights::hand_set());
        prop_assert!(plan.is_ok(), "{}: {:?}", ep.name, plan.err());
        let plan = plan.unwrap();
        prop_assert_eq!(plan.trajectory.len(), 101);
        prop_assert!(plan.total.is_finite());
        prop_assert!(plan.trajectory.iter().all(|s| s.as_array().iter().all(|x| x.is_finite())));
        // Both stages: whatever the start state, the trajectory stage answers, and never with
        // anything costlier than the behaviour stage's choice.
        let cfg = planner::RefineConfig { max_iterations: 20, ..Default::default() };
        let j = planner.plan_joint(&ep.snapshot, &Weights::hand_set(), &cfg);
        prop_assert!(j.is_ok(), "{}: {:?}", ep.name, j.err());
        let j = j.unwrap();
        let t = &j.trajectory;
        prop_assert_eq!(t.trajectory.len(), 101);
        prop_assert!(t.trajectory.iter().all(|s| s.as_array().iter().all(|x| x.is_finite())));
        if t.status.refined() {
            prop_assert!(t.refined.cost <= t.coarse.cost && t.refined.behaviour_cost <= t.coarse.behaviour_cost);
        } else {
            prop_assert_eq!(&t.trajectory, &j.behaviour.trajectory);
        }
    }

    /// Short horizons and coarse steps reach the trajectory stage too.
    #[test]
    fn other_horizons_refine_safely(horizon in 1.0f64..10.0, family in 0usize..synthetic::FAMILIES.len()) {
        let cfg = PlannerConfig { horizon: (horizon * 10.0).round() / 10.0, ..PlannerConfig::default() };
        let planner = Planner::new(cfg).unwrap();
        let ep = synthetic::family(synthetic::FAMILIES[family], 1).unwrap();
        let j = planner.plan_joint(&ep.snapshot, &Weights::hand_set(), &planner::RefineConfig::default()).unwrap();
        let t = &j.trajectory;
        prop_assert_eq!(t.trajectory.len(), j.behaviour.trajectory.len());
        let fin = t.returned();
        prop_assert!(fin.cost <= t.coarse.cost);
    }
}
