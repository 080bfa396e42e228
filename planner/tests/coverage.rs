//! Dropping the obstacle entries beyond every candidate's reach changes nothing: the argmin,
//! every candidate's cost tensor and the refined plan are bit for bit those of a world that
//! keeps them all; and a trajectory that leaves the coverage is refused, not costed wrongly.

use ipc_types::EgoState;
use planner::trajectory::RefineConfig;
use planner::{CostStatesError, ObstacleScope, Planner, PlannerConfig, Weights};
use scenarios::{Episode, commonroad, synthetic};

fn episodes() -> Vec<Episode> {
    let mut eps = synthetic::suite(0);
    for f in scenarios::ngsim_files().iter().take(4) {
        eps.extend(commonroad::load(f).unwrap().into_iter().step_by(15));
    }
    eps
}

#[test]
fn the_cut_changes_no_cost_and_no_plan() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let weights = Weights::hand_set();
    let refine = RefineConfig::default();
    let (mut kept, mut all_entries) = (0, 0);
    for ep in episodes() {
        let cut = planner.prepare(&ep.snapshot).unwrap();
        let full = planner.prepare_with(&ep.snapshot, ObstacleScope::All).unwrap();
        for (a, b) in cut.sets.iter().zip(&full.sets) {
            assert!(a.world.entries.len() <= b.world.entries.len(), "{}", ep.name);
            kept += a.world.entries.len();
            all_entries += b.world.entries.len();
        }
        let (ca, fa) = (cut.all_costs(), full.all_costs());
        assert_eq!(ca.ids, fa.ids, "{}", ep.name);
        assert_eq!(ca.feasible, fa.feasible, "{}", ep.name);
        for (i, (x, y)) in ca.tensors.iter().zip(&fa.tensors).enumerate() {
            assert_eq!(x.to_bits(), y.to_bits(), "{}: tensor entry {i}: {x} vs {y}", ep.name);
        }
        let (pc, pf) = (cut.plan_joint(&weights, &refine).unwrap(), full.plan_joint(&weights, &refine).unwrap());
        assert_eq!(pc.behaviour.id, pf.behaviour.id, "{}", ep.name);
        assert_eq!(pc.behaviour.total.to_bits(), pf.behaviour.total.to_bits(), "{}", ep.name);
        assert_eq!(pc.trajectory.status, pf.trajectory.status, "{}", ep.name);
        assert_eq!(pc.trajectory.trajectory, pf.trajectory.trajectory, "{}", ep.name);
    }
    // Not vacuous: the cut dropped entries somewhere.
    assert!(kept < all_entries, "kept {kept} of {all_entries}");
}

#[test]
fn a_trajectory_outside_the_coverage_is_refused() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let ep = synthetic::family("lead_vehicle", 0).unwrap();
    let cut = planner.prepare(&ep.snapshot).unwrap();
    let full = planner.prepare_with(&ep.snapshot, ObstacleScope::All).unwrap();
    let plan = cut.argmin(&Weights::hand_set()).unwrap();
    let b = plan.id.behaviour;
    assert!(cut.cost_states(b, &plan.trajectory).is_ok());
    // The same trajectory, far faster than any candidate: 40 m/s more than planned.
    let dt = planner.config().dt;
    let fast: Vec<EgoState> = plan
        .trajectory
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let ds = 40.0 * dt * i as f64;
            EgoState { x: s.x + ds * s.theta.cos(), y: s.y + ds * s.theta.sin(), v: s.v + 40.0, ..*s }
        })
        .collect();
    assert!(matches!(cut.cost_states(b, &fast), Err(CostStatesError::OutsideCoverage { .. })));
    assert!(full.cost_states(b, &fast).is_ok());
}
