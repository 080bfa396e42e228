//! With the hand-set weights, the planner drives every synthetic family as a careful driver
//! would, with zero overlap, on several seeds.

use ipc_types::{Behaviour, EgoState, SubCost};
use planner::config::CostClass;
use planner::{BehaviourPlan, Planner, PlannerConfig, Weights};
use scenarios::{Episode, careful, synthetic};

const SEEDS: [u64; 3] = [0, 1, 2];

fn plan(ep: &Episode) -> BehaviourPlan {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    planner.plan(&ep.snapshot, &Weights::hand_set()).unwrap()
}

fn overlap(p: &BehaviourPlan) -> f64 {
    [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist]
        .iter()
        .map(|k| p.sub_costs[k.index()])
        .sum()
}

/// Runs a family over the seeds: the expected behaviour, zero overlap, every geometric
/// expectation of the family (`scenarios::careful`), then `extra`.
fn check(name: &str, extra: impl Fn(&Episode, &BehaviourPlan)) {
    let safety = PlannerConfig::default().costs.safety(CostClass::Vehicle);
    for seed in SEEDS {
        let ep = synthetic::family(name, seed).unwrap();
        let p = plan(&ep);
        assert_eq!(Some(p.id.behaviour), ep.expected_behaviour, "{}: behaviour", ep.name);
        assert_eq!(overlap(&p), 0.0, "{}: overlap", ep.name);
        assert_eq!(p.status, ipc_types::PlanStatus::Ok, "{}", ep.name);
        assert_eq!(p.trajectory.len(), 101);
        let missed = careful::shortfalls(&ep, &p.trajectory, safety);
        assert!(
            missed.is_empty(),
            "{}: {}",
            ep.name,
            missed.iter().map(|m| m.to_string()).collect::<Vec<_>>().join("; ")
        );
        extra(&ep, &p);
    }
}

#[test]
fn lead_vehicle_is_followed_at_a_safe_gap() {
    check("lead_vehicle", |_, _| {});
}

#[test]
fn slow_vehicle_is_overtaken() {
    check("overtake_slow", |_, _| {});
}

#[test]
fn cyclist_is_passed_inside_the_lane() {
    check("cyclist_nudge", |_, p| assert_eq!(p.sub_costs[SubCost::LaneBoundaryLeft.index()], 0.0));
}

#[test]
fn parked_car_is_passed_in_the_next_lane_with_the_safety_distance() {
    check("parked_car", |_, _| {});
}

#[test]
fn stops_for_the_pedestrian_on_the_crosswalk() {
    check("crosswalk_pedestrian", |_, _| {});
}

#[test]
fn stops_before_the_red_light() {
    check("red_light", |_, _| {});
}

#[test]
fn stops_at_the_stop_sign() {
    check("stop_sign", |_, _| {});
}

#[test]
fn yields_to_the_crossing_vehicle() {
    // Whether it drives on afterwards is the weights' trade-off, not the yield's: with the
    // hand-set ones (jerk 10 against progress 1), the behaviour stage waits at the crossing
    // and the refinement drives on (62 m in 10 s on seed 0).
    check("crossing_vehicle", |ep, p| {
        // The family is only a test of yielding if the car is in reach of the lane in the horizon.
        let car = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states;
        let reach = (ep.snapshot.ego_length / 2.0).hypot(ep.snapshot.ego_width / 2.0);
        let half_lane = ep.snapshot.lanes.as_slice()[0].width / 2.0;
        let crosses = car.as_slice().iter().take(p.trajectory.len()).any(|c| c.y.abs() < half_lane + reach);
        assert!(crosses, "{}: the car crosses within the horizon", ep.name);
    });
}

#[test]
fn leaves_the_dead_end_lane_towards_the_route() {
    check("dead_end", |_, _| {});
}

#[test]
fn slows_before_the_speed_limit_drop() {
    check("speed_limit_drop", |_, _| {});
}

#[test]
fn curved_road_is_driven_within_lateral_limits() {
    check("curved_road", |_, p| {
        assert_eq!(
            p.sub_costs[SubCost::LaneBoundaryLeft.index()] + p.sub_costs[SubCost::LaneBoundaryRight.index()],
            0.0
        );
    });
}

#[test]
fn cut_in_is_answered_by_keeping_distance() {
    check("cut_in", |_, _| {});
}

/// The geometric checks can fail: driving straight on at the current speed misses every
/// family's expectation but the curved road's (a straight line has no lateral acceleration),
/// and that one is missed by the same line turning at 4 m/s² of lateral acceleration.
#[test]
fn the_careful_checks_catch_a_plan_that_ignores_the_family() {
    let safety = PlannerConfig::default().costs.safety(CostClass::Vehicle);
    for name in synthetic::FAMILIES {
        let ep = synthetic::family(name, 0).unwrap();
        let e = ep.snapshot.ego;
        let straight_on: Vec<EgoState> = (0..101)
            .map(|k| EgoState {
                x: e.x + e.v * e.theta.cos() * 0.1 * k as f64,
                y: e.y + e.v * e.theta.sin() * 0.1 * k as f64,
                ..e
            })
            .collect();
        let missed = careful::shortfalls(&ep, &straight_on, safety);
        assert_eq!(missed.is_empty(), name == "curved_road", "{name}: {missed:?}");
        if name == "curved_road" {
            let turning: Vec<EgoState> =
                straight_on.iter().map(|s| EgoState { kappa: 4.0 / (s.v * s.v), ..*s }).collect();
            assert_eq!(careful::shortfalls(&ep, &turning, safety).len(), 1, "{name}: lateral acceleration");
        }
    }
}

#[test]
fn every_family_is_in_the_suite_and_plans() {
    let suite = synthetic::suite(0);
    assert_eq!(suite.len(), synthetic::FAMILIES.len());
    for ep in &suite {
        assert!(ep.expected_behaviour.is_some());
        assert_ne!(plan(ep).id.behaviour, Behaviour::ChangeRight, "{}: no right lanes exist", ep.name);
    }
}

/// A prediction shorter than the horizon goes on at its last speed and heading
/// (`PredictionMode::state_at`): a lead vehicle at constant speed whose prediction stops after
/// 2 s is planned around exactly as with its whole 10 s, and not as if it vanished.
#[test]
fn a_short_prediction_is_extended_not_dropped() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let ep = synthetic::family("lead_vehicle", 0).unwrap();
    let full = planner.plan(&ep.snapshot, &w).unwrap();
    let mut short = ep.snapshot.clone();
    let states = &mut short.obstacles.as_mut_slice()[0].modes.as_mut_slice()[0].states;
    states.set_raw_len(21);
    short.validate().unwrap();
    let cut = planner.plan(&short, &w).unwrap();
    assert_eq!(cut.id, full.id);
    for (a, b) in cut.trajectory.iter().zip(&full.trajectory) {
        assert!((a.x - b.x).abs() < 1e-6 && (a.v - b.v).abs() < 1e-6, "{a:?} vs {b:?}");
    }
    assert!((cut.total - full.total).abs() <= 1e-6 * full.total.abs());
    let mut gone = ep.snapshot.clone();
    gone.obstacles.clear();
    let free = planner.plan(&gone, &w).unwrap();
    assert_ne!(free.id, full.id, "without the lead vehicle the plan differs: the test can tell");
}
