//! Dropping the obstacle entries beyond every candidate's reach (and leaving their poses
//! unprojected) changes nothing: the yield points, the argmin, every candidate's cost tensor and
//! the refined plan are bit for bit those of a world that keeps them all; and a trajectory that
//! leaves the coverage is refused, not costed wrongly.

use ipc_types::{EgoState, ObstacleClass, SubCost};
use planner::trajectory::RefineConfig;
use planner::world::{ObstacleEntry, ProjectionCut};
use planner::{CostStatesError, ObstacleScope, Planner, PlannerConfig, Weights};
use scenarios::road::straight_mover;
use scenarios::{Episode, commonroad, synthetic};

fn episodes() -> Vec<Episode> {
    let mut eps = synthetic::suite(0);
    for f in scenarios::ngsim_files().iter().take(4) {
        eps.extend(commonroad::load(f).unwrap().into_iter().step_by(15));
    }
    eps.extend(["lead_vehicle", "curved_road"].map(with_far_traffic));
    eps
}

/// A family's scene with vehicles far beyond the candidates' early reach, at the headings the
/// projection cut must tell apart: crossing the road (always projected: they make yield points
/// even where no entry is kept), diagonal (crossing too), and nearly aligned (left out).
fn with_far_traffic(family: &str) -> Episode {
    let mut ep = synthetic::family(family, 0).unwrap();
    let (e, lane) = (ep.snapshot.ego, ep.snapshot.ego_lane as usize);
    let centre = ep.snapshot.lanes.as_slice()[lane].centre.as_slice().to_vec();
    // The ego lane's centre `along` metres from the point nearest the SDV (along the polyline),
    // moved `right` metres to its right, and the centre's heading there.
    let ahead = |along: f64, right: f64| {
        let near = (0..centre.len())
            .min_by(|&a, &b| {
                let d = |i: usize| (centre[i].x - e.x).hypot(centre[i].y - e.y);
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let (mut i, mut left) = (near, along.abs());
        let step: isize = if along >= 0.0 { 1 } else { -1 };
        while left > 0.0 && (i as isize + step) >= 0 && ((i as isize + step) as usize) < centre.len() {
            let j = (i as isize + step) as usize;
            left -= (centre[j].x - centre[i].x).hypot(centre[j].y - centre[i].y);
            i = j;
        }
        let j = if i + 1 < centre.len() { i + 1 } else { i - 1 };
        let th = (centre[j].y - centre[i].y).atan2(centre[j].x - centre[i].x)
            + if j < i { std::f64::consts::PI } else { 0.0 };
        ((centre[i].x + right * th.sin(), centre[i].y - right * th.cos()), th)
    };
    let mover = |along: f64, right: f64, turn: f64, v: f64| {
        let (at, th) = ahead(along, right);
        (at, th + turn, v)
    };
    let movers = [
        mover(150.0, 30.0, std::f64::consts::FRAC_PI_2, 9.0),
        mover(230.0, 12.0, std::f64::consts::FRAC_PI_2, 8.0),
        mover(120.0, -40.0, -0.8, 12.0),
        mover(180.0, 6.0, 0.3, 10.0),
        mover(-120.0, 3.5, 0.0, 25.0),
    ];
    for (k, (at, heading, v)) in movers.into_iter().enumerate() {
        let ob = straight_mover(900 + k as u32, ObstacleClass::Vehicle, (4.5, 1.8), at, heading, v);
        ep.snapshot.obstacles.push(ob).unwrap();
    }
    ep.name = format!("{family} with far traffic");
    ep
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
            // The kept entries are exactly the full world's entries within the cut, projected
            // to the same bits although the projections started from other guesses.
            let cut = ProjectionCut::new(&a.world, planner.config(), &a.world.coverage);
            let key =
                |e: &ObstacleEntry| (e.step, e.obstacle, e.pose, e.fs.to_bits(), e.fd.to_bits(), e.v_along.to_bits());
            let mut want: Vec<_> = b
                .world
                .entries
                .iter()
                .filter(|e| {
                    let (lo, hi) = cut.cuts[e.step as usize];
                    e.fs + e.sweep >= lo && e.fs - e.sweep <= hi
                })
                .map(key)
                .collect();
            let mut got: Vec<_> = a.world.entries.iter().map(key).collect();
            want.sort_unstable();
            got.sort_unstable();
            assert_eq!(got, want, "{}", ep.name);
            // Poses left unprojected make no yield point the full world has.
            assert_eq!(a.world.yields, b.world.yields, "{}", ep.name);
            if ep.name.contains("far traffic") {
                let crossing = a.world.yields.iter().any(|y| y.kind == SubCost::YieldCrossingVehicle);
                assert!(crossing, "{}: the crossing vehicles make yield points", ep.name);
            }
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
