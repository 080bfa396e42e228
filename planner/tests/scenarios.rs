//! With the hand-set weights, the planner drives every synthetic family as a careful driver
//! would, with zero overlap, on several seeds.

use ipc_types::{Behaviour, EgoState, SubCost};
use planner::config::CostClass;
use planner::{BehaviourPlan, Planner, PlannerConfig, Weights};
use scenarios::{Episode, synthetic};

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

/// Runs a family over the seeds, checks behaviour and zero overlap, then `extra`.
fn check(name: &str, extra: impl Fn(&Episode, &BehaviourPlan)) {
    for seed in SEEDS {
        let ep = synthetic::family(name, seed).unwrap();
        let p = plan(&ep);
        assert_eq!(Some(p.id.behaviour), ep.expected_behaviour, "{}: behaviour", ep.name);
        assert_eq!(overlap(&p), 0.0, "{}: overlap", ep.name);
        assert_eq!(p.status, ipc_types::PlanStatus::Ok, "{}", ep.name);
        assert_eq!(p.trajectory.len(), 101);
        extra(&ep, &p);
    }
}

fn x_front(s: &EgoState, half_len: f64) -> f64 {
    s.x + half_len * s.theta.cos()
}

#[test]
fn lead_vehicle_is_followed_at_a_safe_gap() {
    check("lead_vehicle", |ep, p| {
        let lead = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states;
        for (k, s) in p.trajectory.iter().enumerate() {
            let l = lead.as_slice()[k];
            assert!(l.x - s.x > 4.5 + 3.0, "{}: gap {} at step {k}", ep.name, l.x - s.x);
        }
    });
}

#[test]
fn slow_vehicle_is_overtaken() {
    check("overtake_slow", |ep, p| {
        let end = p.trajectory.last().unwrap();
        assert!((end.y - 3.5).abs() < 0.9, "{}: ends in the left lane, y {}", ep.name, end.y);
    });
}

#[test]
fn cyclist_is_passed_inside_the_lane() {
    check("cyclist_nudge", |ep, p| {
        let cyc = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states;
        let end = p.trajectory.last().unwrap();
        assert!(end.x > cyc.as_slice()[100].x + 3.0, "{}: passed the cyclist", ep.name);
        let max_y = p.trajectory.iter().map(|s| s.y).fold(f64::MIN, f64::max);
        assert!(max_y > 0.3, "{}: nudged left by {max_y}", ep.name);
        let lane_half = ep.snapshot.lanes.as_slice()[0].width / 2.0;
        for s in &p.trajectory {
            assert!(s.y + 0.9 <= lane_half + 1e-6 && s.y - 0.9 >= -lane_half - 1e-6, "{}: inside the lane", ep.name);
        }
        assert_eq!(p.sub_costs[SubCost::LaneBoundaryLeft.index()], 0.0);
    });
}

#[test]
fn parked_car_is_passed_in_the_next_lane_with_the_safety_distance() {
    let cfg = PlannerConfig::default();
    check("parked_car", |ep, p| {
        // The parked car: a 4.5 × 1.8 box at rest in the ego lane.
        let car = ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states.as_slice()[0];
        let (hl, hw) = (ep.snapshot.ego_length / 2.0, ep.snapshot.ego_width / 2.0);
        let mut beside = 0;
        for s in &p.trajectory {
            // Alongside it (any longitudinal overlap of the two footprints), the gap across the
            // lane between the footprints' sides must keep the vehicle safety distance.
            if (s.x - car.x).abs() < hl + 2.25 + cfg.costs.safety(CostClass::Vehicle) {
                beside += 1;
                let gap = (s.y - car.y).abs() - hw - 0.9;
                assert!(
                    gap >= cfg.costs.safety(CostClass::Vehicle) - 0.05,
                    "{}: {gap:.2} m beside the parked car at x {:.1}",
                    ep.name,
                    s.x
                );
            }
        }
        assert!(beside > 0, "{}: the plan reaches the parked car", ep.name);
        let end = p.trajectory.last().unwrap();
        assert!(end.x > car.x + 10.0, "{}: drives on past it, ends at x {}", ep.name, end.x);
    });
}

#[test]
fn stops_for_the_pedestrian_on_the_crosswalk() {
    check("crosswalk_pedestrian", |ep, p| {
        let cw = ep.snapshot.crosswalks.as_slice()[0].corners[0].x;
        let ped = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states;
        for (k, s) in p.trajectory.iter().enumerate() {
            let on = ped.as_slice()[k].y.abs() < 3.5 + 1.0;
            if on {
                assert!(
                    x_front(s, 2.25) <= cw + 0.05,
                    "{}: front {} past the crosswalk {cw} at {k}",
                    ep.name,
                    x_front(s, 2.25)
                );
            }
        }
    });
}

/// The front never passes the family's stop line, and the SDV ends stopped.
fn stops_before_the_line(family: &str) {
    check(family, |ep, p| {
        let line = ep.snapshot.stop_lines.as_slice()[0].s - 30.0; // lanes start 30 m behind
        let max_front = p.trajectory.iter().map(|s| x_front(s, 2.25)).fold(f64::MIN, f64::max);
        assert!(max_front <= line, "{}: front {max_front} past line {line}", ep.name);
        assert!(p.trajectory.last().unwrap().v < 0.3, "{}: stopped", ep.name);
    });
}

#[test]
fn stops_before_the_red_light() {
    stops_before_the_line("red_light");
}

#[test]
fn stops_at_the_stop_sign() {
    stops_before_the_line("stop_sign");
}

#[test]
fn yields_to_the_crossing_vehicle() {
    check("crossing_vehicle", |ep, p| {
        let car = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[0].states;
        let x_cross = car.as_slice()[0].x;
        let reach = 2.25f64.hypot(0.9);
        let mut waited = false;
        for (k, s) in p.trajectory.iter().enumerate() {
            // While the car is within reach of the lane, the SDV's front stays short of its path.
            let y = car.as_slice()[k].y;
            if y > -1.75 - reach && y < 1.75 + reach {
                waited = true;
                let front = x_front(s, 2.25);
                assert!(front < x_cross - reach, "{}: front {front:.1} at the crossing at step {k}", ep.name);
            }
        }
        assert!(waited, "{}: the car crosses within the horizon", ep.name);
        // Whether it drives on afterwards is the weights' trade-off, not the yield's: with the
        // hand-set ones (jerk 10 against progress 1), the behaviour stage waits at the crossing
        // and the refinement drives on (62 m in 10 s on seed 0).
    });
}

#[test]
fn leaves_the_dead_end_lane_towards_the_route() {
    check("dead_end", |ep, p| {
        let end = ep.snapshot.lanes.as_slice()[0].distance_to_end;
        for s in &p.trajectory {
            if s.y < 1.75 {
                assert!(x_front(s, 2.25) < end, "{}: past the lane end in the dead-end lane", ep.name);
            }
        }
        assert!((p.trajectory.last().unwrap().y - 3.5).abs() < 0.9, "{}: ends in the route lane", ep.name);
    });
}

#[test]
fn slows_before_the_speed_limit_drop() {
    check("speed_limit_drop", |ep, p| {
        let zone = ep.snapshot.lanes.as_slice()[0].speed_zones.as_slice()[1];
        let start = zone.s_start - 30.0;
        for s in &p.trajectory {
            if x_front(s, 2.25) >= start {
                assert!(s.v <= zone.limit + 1.0, "{}: {} m/s at x {}", ep.name, s.v, s.x);
            }
        }
    });
}

#[test]
fn curved_road_is_driven_within_lateral_limits() {
    check("curved_road", |ep, p| {
        for s in &p.trajectory {
            assert!((s.v * s.v * s.kappa).abs() < 3.0, "{}: lateral acceleration", ep.name);
        }
        assert_eq!(
            p.sub_costs[SubCost::LaneBoundaryLeft.index()] + p.sub_costs[SubCost::LaneBoundaryRight.index()],
            0.0
        );
    });
}

#[test]
fn cut_in_is_answered_by_keeping_distance() {
    check("cut_in", |ep, p| {
        // Clear of the cut-in mode at every step (not just by overlap): 1 m at least.
        let cut = &ep.snapshot.obstacles.as_slice()[0].modes.as_slice()[1].states;
        for (k, s) in p.trajectory.iter().enumerate() {
            let c = cut.as_slice()[k];
            let apart = (c.x - s.x).abs() - 4.5 > 1.0 || (c.y - s.y).abs() - 1.8 > 0.5;
            assert!(apart, "{}: too close to the cut-in at step {k}", ep.name);
        }
    });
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
