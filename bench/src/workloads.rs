//! Fixed workloads.
//!
//! `peer` is the workload of the peer planners' scripts (bench/peers/common.py): 3 lanes of
//! 3.5 m on an 800 m arc, the SDV in the middle lane at 15 m/s, 5 cars following their lanes
//! at constant speed, 8 end times × 15 end speeds × (3 lanes × 5 lateral offsets) = 1800
//! candidates over 3 s at 0.1 s. `paper` is the paper-sized one: 10 s, 3 behaviours, ≥ 1000
//! candidates each, 20 obstacles with 3 prediction modes, 2 pedestrians and a stop line.

use ipc_types::{ObstacleClass, SignalState, Snapshot, StopLine, TrafficSignal};
use planner::config::{LateralGrid, LongitudinalGrid, LongitudinalMid, SpeedGrid, VehicleLimits};
use planner::{PlannerConfig, PruneMode};
use scenarios::road::{Road, Shape, follower, straight_mover};

const CAR: (f64, f64) = (4.5, 1.8);

/// Lanes 0, 1, 2 are the right, middle and left lanes; the SDV starts in lane 1 at 10 m from
/// the start of the peers' reference line.
fn three_lanes(length: f64) -> Road {
    Road { shape: Shape::Arc(800.0), length, lanes: 3, width: 3.5, behind: 10.0 }
}

fn snapshot(road: &Road, v: f64, limit: f64) -> Box<Snapshot> {
    let mut s = Snapshot::new_boxed();
    for k in 0..road.lanes {
        let _ = s.lanes.push(road.lane(k, limit));
    }
    let (x, y, theta) = road.pose(0.0, 3.5);
    s.ego = ipc_types::EgoState { x, y, theta, kappa: 1.0 / (800.0 - 3.5), v, a: 0.0, kappa_dot: 0.0 };
    s.ego_length = 4.508;
    s.ego_width = 1.61;
    s.ego_lane = 1;
    s
}

pub fn peer() -> (Box<Snapshot>, PlannerConfig) {
    let road = three_lanes(400.0);
    let mut s = snapshot(&road, 15.0, 16.0);
    // (id, s0, lane offset d relative to the middle lane, v), from common.py; s is from the SDV.
    for (id, s0, d, v) in
        [(1, 40.0, 0.0, 10.0), (2, 25.0, 3.5, 14.0), (3, 60.0, -3.5, 12.0), (4, 95.0, -3.5, 0.0), (5, 80.0, 3.5, 16.0)]
    {
        let f = move |t: f64| (s0 - 10.0 + v * t, d + 3.5, v);
        let _ = s.obstacles.push(follower(&road, id, ObstacleClass::Vehicle, CAR, &[(1.0, &f)]));
    }
    let end_times: Vec<f64> = (0..8).map(|i| ((0.9 + 0.3 * i as f64) * 1000.0).round() / 1000.0).collect();
    let end_speeds: Vec<f64> = (0..15).map(|i| 8.0 + i as f64).collect();
    let cfg = PlannerConfig {
        horizon: 3.0,
        longitudinal: LongitudinalGrid {
            mid: LongitudinalMid::Halfway,
            end_speeds: SpeedGrid::Absolute(end_speeds),
            end_times,
        },
        lateral: LateralGrid {
            mid_offsets: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            mid_times: vec![1.5],
            end_times: vec![1.5],
            min_speed: 4.0,
        },
        // BMW 320i (CommonRoad vehicle 2), as the peers use.
        limits: VehicleLimits {
            max_acceleration: 11.5,
            max_deceleration: 11.5,
            max_curvature: 1.066f64.tan() / 2.578,
            max_curvature_rate: 0.4 / 2.578,
            max_lateral_acceleration: 11.5,
        },
        // Every candidate fully costed, as the peers do.
        prune: PruneMode::CostAll,
        branch_and_bound: false,
        ..PlannerConfig::default()
    };
    (s, cfg)
}

pub fn paper() -> (Box<Snapshot>, PlannerConfig) {
    let road = three_lanes(500.0);
    let mut s = snapshot(&road, 14.0, 17.0);
    let mut id = 1;
    // 20 vehicles over the three lanes, each with three modes: keep speed, speed up, brake.
    for k in 0..20 {
        let lane = (k % 3) as f64 * 3.5;
        let s0 = -40.0 + 17.0 * k as f64;
        let v = 8.0 + (k % 5) as f64 * 2.0;
        let keep = move |t: f64| (s0 + v * t, lane, v);
        let fast = move |t: f64| (s0 + v * t + 0.25 * t * t, lane, v + 0.5 * t);
        let brake = move |t: f64| {
            let tb = (v / 2.0).min(t);
            (s0 + v * tb - tb * tb, lane, (v - 2.0 * t).max(0.0))
        };
        let _ = s.obstacles.push(follower(
            &road,
            id,
            ObstacleClass::Vehicle,
            CAR,
            &[(0.6, &keep), (0.2, &fast), (0.2, &brake)],
        ));
        id += 1;
    }
    // Two pedestrians walking along the right edge.
    for (k, s0) in [70.0, 140.0].into_iter().enumerate() {
        let (x, y, th) = road.pose(s0, -3.5);
        let _ = k;
        let _ = s.obstacles.push(straight_mover(id, ObstacleClass::Pedestrian, (0.5, 0.5), (x, y), th, 1.3));
        id += 1;
    }
    let _ = s.signals.push(TrafficSignal {
        id: 1,
        state: SignalState::Red.code(),
        time_to_change: 6.0,
        ..Default::default()
    });
    for lane in 0..3u8 {
        let _ =
            s.stop_lines.push(StopLine { s: road.lane_s(lane as usize, 150.0), lane, signal: 0, ..Default::default() });
    }
    (s, PlannerConfig::default())
}

/// A workload by name.
pub fn by_name(name: &str) -> Option<(Box<Snapshot>, PlannerConfig)> {
    match name {
        "peer" => Some(peer()),
        "paper" => Some(paper()),
        _ => None,
    }
}
