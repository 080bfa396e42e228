//! The built-in synthetic suite: named scenario families, deterministic from a seed, that
//! together exercise every sub-cost. The seed jitters distances and speeds by a few percent;
//! seed 0 is the canonical layout.

use ipc_types::{
    Behaviour, Crosswalk, EgoState, NO_SIGNAL, ObstacleClass, Point2, SignalState, Snapshot, SpeedZone, StopLine,
    TrafficSignal,
};

use crate::road::{Road, Shape, follower, straight_mover};
use crate::{Episode, Rng};

const CAR: (f64, f64) = (4.5, 1.8);
const EGO: (f64, f64) = (4.5, 1.8);

/// Names of the families, in suite order.
pub const FAMILIES: [&str; 12] = [
    "lead_vehicle",
    "overtake_slow",
    "cyclist_nudge",
    "parked_car",
    "crosswalk_pedestrian",
    "red_light",
    "stop_sign",
    "crossing_vehicle",
    "dead_end",
    "speed_limit_drop",
    "curved_road",
    "cut_in",
];

/// Every family for one seed.
pub fn suite(seed: u64) -> Vec<Episode> {
    FAMILIES.iter().filter_map(|f| family(f, seed)).collect()
}

/// One family by name.
pub fn family(name: &str, seed: u64) -> Option<Episode> {
    let mut rng = Rng::new(seed ^ hash(name));
    let j = |rng: &mut Rng, x: f64| if seed == 0 { x } else { x * rng.range(0.95, 1.05) };
    let ep = match name {
        "lead_vehicle" => {
            let road = straight(1, 3.5);
            let (gap, v_lead) = (j(&mut rng, 35.0), j(&mut rng, 10.0));
            let mut s = base(&road, 0, j(&mut rng, 15.0), 20.0);
            push_ob(
                &mut s,
                follower(&road, 1, ObstacleClass::Vehicle, CAR, &[(1.0, &move |t| (gap + v_lead * t, 0.0, v_lead))]),
            );
            (s, Some(Behaviour::KeepLane))
        }
        "overtake_slow" => {
            let road = straight(2, 3.5);
            let (gap, v_slow) = (j(&mut rng, 60.0), j(&mut rng, 5.0));
            let mut s = base(&road, 0, j(&mut rng, 14.0), 20.0);
            push_ob(
                &mut s,
                follower(&road, 1, ObstacleClass::Vehicle, CAR, &[(1.0, &move |t| (gap + v_slow * t, 0.0, v_slow))]),
            );
            (s, Some(Behaviour::ChangeLeft))
        }
        "cyclist_nudge" => {
            let road = straight(1, 3.75);
            let (gap, v_cyc) = (j(&mut rng, 30.0), j(&mut rng, 4.0));
            let mut s = base(&road, 0, j(&mut rng, 10.0), 13.0);
            push_ob(
                &mut s,
                follower(
                    &road,
                    1,
                    ObstacleClass::Cyclist,
                    (1.8, 0.6),
                    &[(1.0, &move |t| (gap + v_cyc * t, -1.4, v_cyc))],
                ),
            );
            (s, Some(Behaviour::KeepLane))
        }
        "parked_car" => {
            let road = straight(2, 3.5);
            let gap = j(&mut rng, 50.0);
            let mut s = base(&road, 0, j(&mut rng, 12.0), 16.0);
            push_ob(&mut s, follower(&road, 1, ObstacleClass::Vehicle, CAR, &[(1.0, &move |_| (gap, 0.0, 0.0))]));
            (s, Some(Behaviour::ChangeLeft))
        }
        "crosswalk_pedestrian" => {
            let road = straight(1, 3.5);
            let cw_s = j(&mut rng, 40.0);
            let mut s = base(&road, 0, j(&mut rng, 12.0), 14.0);
            let _ = s.crosswalks.push(Crosswalk {
                corners: [
                    Point2 { x: cw_s, y: -3.5 },
                    Point2 { x: cw_s + 4.0, y: -3.5 },
                    Point2 { x: cw_s + 4.0, y: 3.5 },
                    Point2 { x: cw_s, y: 3.5 },
                ],
            });
            let v_ped = j(&mut rng, 1.2);
            push_ob(
                &mut s,
                straight_mover(
                    1,
                    ObstacleClass::Pedestrian,
                    (0.5, 0.5),
                    (cw_s + 2.0, -3.0),
                    std::f64::consts::FRAC_PI_2,
                    v_ped,
                ),
            );
            (s, Some(Behaviour::KeepLane))
        }
        "red_light" => {
            let road = straight(1, 3.5);
            let line = j(&mut rng, 45.0);
            let mut s = base(&road, 0, j(&mut rng, 12.0), 14.0);
            let _ = s.signals.push(TrafficSignal {
                id: 1,
                state: SignalState::Red.code(),
                time_to_change: -1.0,
                ..Default::default()
            });
            let _ = s.stop_lines.push(StopLine { s: road.lane_s(0, line), lane: 0, signal: 0, ..Default::default() });
            (s, Some(Behaviour::KeepLane))
        }
        "stop_sign" => {
            let road = straight(1, 3.5);
            let line = j(&mut rng, 40.0);
            let mut s = base(&road, 0, j(&mut rng, 12.0), 14.0);
            let _ = s.stop_lines.push(StopLine {
                s: road.lane_s(0, line),
                lane: 0,
                signal: NO_SIGNAL,
                ..Default::default()
            });
            (s, Some(Behaviour::KeepLane))
        }
        "crossing_vehicle" => {
            // A car crossing the road from the right, in the lane from about 2.5 s to 3.6 s: the
            // SDV at speed would reach the crossing then.
            let road = straight(1, 3.5);
            let (at, v) = (j(&mut rng, 45.0), j(&mut rng, 8.0));
            let mut s = base(&road, 0, j(&mut rng, 12.0), 14.0);
            push_ob(
                &mut s,
                straight_mover(1, ObstacleClass::Vehicle, CAR, (at, -25.0), std::f64::consts::FRAC_PI_2, v),
            );
            (s, Some(Behaviour::KeepLane))
        }
        "dead_end" => {
            let road = straight(2, 3.5);
            let end = j(&mut rng, 90.0);
            let mut s = base(&road, 0, j(&mut rng, 14.0), 16.0);
            let lane = &mut s.lanes.as_mut_slice()[0];
            lane.ends = 1;
            lane.distance_to_end = end;
            lane.on_route = 0;
            lane.route_changes = 1;
            // Traffic behind in the target lane keeps the change honest but leaves room.
            push_ob(
                &mut s,
                follower(&road, 1, ObstacleClass::Vehicle, CAR, &[(1.0, &|t| (-30.0 + 14.0 * t, 3.5, 14.0))]),
            );
            (s, Some(Behaviour::ChangeLeft))
        }
        "speed_limit_drop" => {
            let road = straight(1, 3.5);
            let drop_at = j(&mut rng, 70.0);
            let mut s = base(&road, 0, j(&mut rng, 22.0), 25.0);
            let lane = &mut s.lanes.as_mut_slice()[0];
            let _ = lane.speed_zones.push(SpeedZone { s_start: road.lane_s(0, drop_at), limit: 12.0 });
            (s, Some(Behaviour::KeepLane))
        }
        "curved_road" => {
            let road =
                Road { shape: Shape::Arc(j(&mut rng, 120.0)), length: 360.0, lanes: 1, width: 3.5, behind: 30.0 };
            let s = base(&road, 0, j(&mut rng, 16.0), 20.0);
            (s, Some(Behaviour::KeepLane))
        }
        "cut_in" => {
            let road = straight(2, 3.5);
            let (gap, v) = (j(&mut rng, 8.0), j(&mut rng, 13.0));
            let mut s = base(&road, 0, j(&mut rng, 15.0), 20.0);
            let cut = move |t: f64| {
                let u = (t / 3.0).min(1.0);
                let d = 3.5 * (1.0 - u * u * u * (10.0 - 15.0 * u + 6.0 * u * u));
                (gap + v * t, d, v)
            };
            push_ob(
                &mut s,
                follower(&road, 1, ObstacleClass::Vehicle, CAR, &[(0.6, &move |t| (gap + v * t, 3.5, v)), (0.4, &cut)]),
            );
            (s, Some(Behaviour::KeepLane))
        }
        _ => return None,
    };
    let (snapshot, expected) = ep;
    Some(Episode {
        name: format!("{name}/{seed}"),
        family: name.to_string(),
        snapshot,
        human: None,
        human_behaviour: None,
        expected_behaviour: expected,
        recorded: None,
    })
}

fn straight(lanes: usize, width: f64) -> Road {
    Road { shape: Shape::Straight, length: 400.0, lanes, width, behind: 30.0 }
}

/// A snapshot with the road's lanes and the SDV in `lane` at lane-0 arc length 0.
fn base(road: &Road, lane: usize, v: f64, limit: f64) -> Box<Snapshot> {
    let mut s = Snapshot::new_boxed();
    for k in 0..road.lanes {
        let _ = s.lanes.push(road.lane(k, limit));
    }
    let (x, y, theta) = road.pose(0.0, lane as f64 * road.width);
    let kappa = match road.shape {
        Shape::Straight => 0.0,
        Shape::Arc(r) => 1.0 / (r - lane as f64 * road.width),
    };
    s.ego = EgoState { x, y, theta, kappa, v, a: 0.0, kappa_dot: 0.0 };
    s.ego_length = EGO.0;
    s.ego_width = EGO.1;
    s.ego_lane = lane as u8;
    s
}

fn push_ob(s: &mut Snapshot, ob: ipc_types::Obstacle) {
    // Synthetic scenarios hold a handful of obstacles: far below capacity.
    let _ = s.obstacles.push(ob);
}

fn hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}
