//! Each sub-cost against a value worked out by hand on a constructed case.

use ipc_types::{
    Behaviour, Crosswalk, EgoState, Lane, NO_LANE, NO_SIGNAL, ObstacleClass, Point2, SignalState, Snapshot, SpeedZone,
    StopLine, SubCost, TrafficSignal,
};
use planner::config::{CostClass, CostParams};
use planner::costs::obstacle::{Rect, clearance};
use planner::costs::{self, Acc, Context, Discs, Motion, OverlapForm, Pose, StepState};
use planner::world::{self, BehaviourWorld, ObstacleEntry, ObstaclePose, ObstacleTrack, YieldPoint};
use planner::{PlannerConfig, TENSOR_LEN};
use scenarios::road::straight_mover;
use std::sync::Arc;

const DT: f64 = 0.1;

/// One straight lane along +x from x = −30 (so path s = x + 30), 3.5 m wide, limit 10 m/s.
fn snapshot() -> Box<Snapshot> {
    let mut s = Snapshot::new_boxed();
    let mut lane = Lane { width: 3.5, left: NO_LANE, right: NO_LANE, on_route: 1, ..Lane::default() };
    for i in 0..=200 {
        lane.centre.push(Point2 { x: -30.0 + 2.0 * i as f64, y: 0.0 }).unwrap();
    }
    lane.speed_zones.push(SpeedZone { s_start: 0.0, limit: 10.0 }).unwrap();
    s.lanes.push(lane).unwrap();
    s.ego = EgoState { v: 10.0, ..EgoState::default() };
    s.ego_length = 4.5;
    s.ego_width = 1.8;
    s
}

fn world_of(s: &Snapshot) -> BehaviourWorld {
    let cfg = PlannerConfig::default();
    let paths = world::lane_paths(s, &cfg);
    let p = paths[0].as_ref().unwrap();
    world::prepare(s, &cfg, Behaviour::KeepLane, (0, p), p, Arc::new(world::ObstaclePoses::of(s, cfg.steps())))
}

/// The SDV at `x` (on the lane centre unless `d` says otherwise), heading +x, at 10 m/s, with
/// no acceleration, curvature or change since the previous step.
fn step(x: f64, d: f64) -> StepState<f64> {
    let motion =
        Motion { kappa: 0.0, v: 10.0, a: 0.0, kappa_dot: 0.0, a_prev: 0.0, kappa_dot_prev: 0.0, lat_prev: 0.0 };
    StepState {
        i: 1,
        s: x + 30.0,
        s_prev: x + 29.0,
        d,
        rel_sin: 0.0,
        rel_cos: 1.0,
        x,
        y: d,
        cos: 1.0,
        sin: 0.0,
        motion,
    }
}

/// Where the SDV of [`step`] was at the step before: 1 m behind.
fn before(st: &StepState<f64>) -> Pose {
    Pose { x: st.x - 1.0, y: st.y, cos: 1.0, sin: 0.0 }
}

fn context<'a>(w: &'a BehaviourWorld, p: &'a CostParams, discs: &'a Discs) -> Context<'a> {
    Context { world: w, params: p, discs, dt: DT }
}

fn run(f: impl FnOnce(&mut Acc)) -> [f64; TENSOR_LEN] {
    let mut t = [0.0; TENSOR_LEN];
    let mut acc = Acc { tensor: &mut t, bucket: 3, dt: DT };
    f(&mut acc);
    t
}

fn val(t: &[f64; TENSOR_LEN], k: SubCost) -> f64 {
    costs::sum_over_time(t)[k.index()]
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
}

/// An aligned obstacle pose at `(x, y)`, standing still.
fn pose(x: f64, y: f64, hl: f64, hw: f64, class: CostClass, p: f64) -> ObstaclePose {
    ObstaclePose {
        x,
        y,
        cos: 1.0,
        sin: 0.0,
        prev_x: x,
        prev_y: y,
        prev_cos: 1.0,
        prev_sin: 0.0,
        half_length: hl,
        half_width: hw,
        reach: hl.hypot(hw),
        sweep: 0.0,
        v: 0.0,
        probability: p,
        class,
        mode: 0,
        step: 1,
    }
}

/// Adds `o` to the world's poses (as a new obstacle) and its entry to the world's entries, at
/// `fs = x + 30` (the path starts 30 m behind the origin) and `fd = y`; returns the entry's index.
fn place(w: &mut BehaviourWorld, o: ObstaclePose) -> u32 {
    let poses = Arc::make_mut(&mut w.poses);
    poses.tracks.push(ObstacleTrack { modes: vec![(0, 1)], poses: vec![o] });
    poses.max_reach = poses.max_reach.max(o.reach);
    w.max_reach = w.max_reach.max(o.reach);
    w.max_sweep = w.max_sweep.max(o.sweep);
    let e = ObstacleEntry {
        fs: o.x + 30.0,
        fd: o.y,
        lat_extent: o.half_width,
        v_along: 0.0,
        sweep: o.sweep,
        half_width: o.half_width,
        class: o.class,
        obstacle: (poses.tracks.len() - 1) as u16,
        pose: 0,
        step: o.step,
    };
    w.entries.push(e);
    (w.entries.len() - 1) as u32
}

/// The obstacle family at `st` over the entries `near`, checked between steps from `before(st)`.
fn obstacles(w: &BehaviourWorld, discs: &Discs, st: &StepState<f64>, near: &[u32]) -> [f64; TENSOR_LEN] {
    let p = PlannerConfig::default().costs;
    let form = OverlapForm::Indicator { near, since: Some(before(st)) };
    run(|acc| costs::obstacle::add(&context(w, &p, discs), st, &form, acc))
}

#[test]
fn overlap_is_the_mode_probability_per_step() {
    let mut w = world_of(&snapshot());
    let cfg = PlannerConfig::default();
    let discs = Discs::cover(4.5, 1.8, cfg.costs.ego_circles);
    for (class, k) in [
        (CostClass::Vehicle, SubCost::OverlapVehicle),
        (CostClass::Pedestrian, SubCost::OverlapPedestrian),
        (CostClass::Cyclist, SubCost::OverlapCyclist),
    ] {
        let e = place(&mut w, pose(13.0, 0.5, 2.0, 0.9, class, 0.4));
        let t = obstacles(&w, &discs, &step(10.0, 0.0), &[e]);
        close(val(&t, k), 0.4 * DT);
    }
}

#[test]
fn overlap_is_decided_on_the_rectangles_not_on_the_covering_circles() {
    let mut w = world_of(&snapshot());
    let cfg = PlannerConfig::default();
    let discs = Discs::cover(4.5, 1.8, cfg.costs.ego_circles);
    // A car alongside in the next lane: the SDV's side at y = 0.9, the car's at y − 0.9.
    for (gap, overlaps) in [(0.05, false), (-0.01, true)] {
        let y = 1.8 + gap;
        let e = place(&mut w, pose(10.0, y, 2.25, 0.9, CostClass::Vehicle, 1.0));
        let rect = Rect { pose: Pose { x: 10.0, y, cos: 1.0, sin: 0.0 }, half_length: 2.25, half_width: 0.9 };
        // The circles bulge past the side (radius > half width), so they reach the car either way.
        assert!(clearance(&discs, (10.0, 0.0, 1.0, 0.0), &rect).0 < 0.0);
        let t = obstacles(&w, &discs, &step(10.0, 0.0), &[e]);
        close(val(&t, SubCost::OverlapVehicle), if overlaps { DT } else { 0.0 });
    }
}

/// Whether segments `p0 p1` and `q0 q1` cross or touch (orientation signs).
fn segments_meet(p0: (f64, f64), p1: (f64, f64), q0: (f64, f64), q1: (f64, f64)) -> bool {
    let orient = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    let (d1, d2) = (orient(q0, q1, p0), orient(q0, q1, p1));
    let (d3, d4) = (orient(p0, p1, q0), orient(p0, p1, q1));
    d1 * d2 <= 0.0 && d3 * d4 <= 0.0
}

fn corners(r: &Rect) -> [(f64, f64); 4] {
    let (c, s) = (r.pose.cos, r.pose.sin);
    [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)].map(|(a, b)| {
        (
            r.pose.x + a * r.half_length * c - b * r.half_width * s,
            r.pose.y + a * r.half_length * s + b * r.half_width * c,
        )
    })
}

fn inside(p: (f64, f64), r: &Rect) -> bool {
    let (dx, dy) = (p.0 - r.pose.x, p.1 - r.pose.y);
    (dx * r.pose.cos + dy * r.pose.sin).abs() <= r.half_length
        && (dy * r.pose.cos - dx * r.pose.sin).abs() <= r.half_width
}

proptest::proptest! {
    /// The separating-axis test against another way of deciding it: two rectangles meet when
    /// an edge of one crosses an edge of the other or one holds a corner of the other.
    #[test]
    fn rects_overlap_agrees_with_edges_and_corners(
        (x, y, ta, tb) in (-6.0f64..6.0, -4.0f64..4.0, -3.2f64..3.2, -3.2f64..3.2),
        (la, wa, lb, wb) in (0.5f64..10.0, 0.5f64..1.5, 0.5f64..10.0, 0.5f64..1.5),
    ) {
        let a = Rect { pose: Pose { x: 0.0, y: 0.0, cos: ta.cos(), sin: ta.sin() }, half_length: la, half_width: wa };
        let b = Rect { pose: Pose { x, y, cos: tb.cos(), sin: tb.sin() }, half_length: lb, half_width: wb };
        let (ca, cb) = (corners(&a), corners(&b));
        let edges = (0..4).any(|i| (0..4).any(|j| segments_meet(ca[i], ca[(i + 1) % 4], cb[j], cb[(j + 1) % 4])));
        let held = inside(ca[0], &b) || inside(cb[0], &a);
        proptest::prop_assert_eq!(planner::costs::obstacle::rects_overlap(&a, &b), edges || held);
    }
}

#[test]
fn overlap_catches_a_fast_crossing_obstacle_between_two_steps() {
    let mut w = world_of(&snapshot());
    let cfg = PlannerConfig::default();
    let discs = Discs::cover(4.5, 1.8, cfg.costs.ego_circles);
    // A 1 m box crossing at 50 and at 80 m/s: `y` m right of the SDV at the previous step,
    // `y` m left now, far enough that it is clear at both evaluation steps.
    for y in [2.5, 4.0] {
        let mut o = pose(10.0, y, 0.5, 0.5, CostClass::Vehicle, 1.0);
        o.prev_y = -y;
        o.cos = 0.0;
        o.sin = 1.0;
        o.prev_cos = 0.0;
        o.prev_sin = 1.0;
        o.sweep = 2.0 * y;
        let e = place(&mut w, o);
        let st = step(10.0, 0.0);
        let rect = |y: f64| Rect { pose: Pose { x: 10.0, y, cos: 0.0, sin: 1.0 }, half_length: 0.5, half_width: 0.5 };
        let (now, _) = clearance(&discs, (10.0, 0.0, 1.0, 0.0), &rect(y));
        let (then, _) = clearance(&discs, (10.0, 0.0, 1.0, 0.0), &rect(-y));
        assert!(now > 0.5 && then > 0.5, "clear at both evaluation steps");
        // The SDV stands still.
        let form = OverlapForm::Indicator { near: &[e], since: Some(Pose { x: 10.0, y: 0.0, cos: 1.0, sin: 0.0 }) };
        let t = run(|acc| costs::obstacle::add(&context(&w, &cfg.costs, &discs), &st, &form, acc));
        close(val(&t, SubCost::OverlapVehicle), DT);
        // Without the between-steps check it is not caught: that check is what finds it.
        let form = OverlapForm::Indicator { near: &[e], since: None };
        let t = run(|acc| costs::obstacle::add(&context(&w, &cfg.costs, &discs), &st, &form, acc));
        assert_eq!(val(&t, SubCost::OverlapVehicle), 0.0);
    }
}

#[test]
fn safety_distance_is_the_squared_violation_times_speed() {
    let mut w = world_of(&snapshot());
    let cfg = PlannerConfig::default();
    let discs = Discs::cover(4.5, 1.8, cfg.costs.ego_circles);
    for (class, k) in [
        (CostClass::Vehicle, SubCost::DistanceVehicle),
        (CostClass::Pedestrian, SubCost::DistancePedestrian),
        (CostClass::Cyclist, SubCost::DistanceCyclist),
    ] {
        // Aligned box beside the SDV: clearance = y − 0.9 (box half width) − circle radius = 0.3.
        let y = 0.9 + discs.radius + 0.3;
        let e = place(&mut w, pose(10.0, y, 2.0, 0.9, class, 0.5));
        let t = obstacles(&w, &discs, &step(10.0, 0.0), &[e]);
        let viol: f64 = cfg.costs.safety_distance[class.index()] - 0.3;
        close(val(&t, k), 0.5 * 10.0 * viol * viol * DT);
        assert_eq!(val(&t, SubCost::OverlapVehicle), 0.0);
    }
}

#[test]
fn driving_path_and_lane_boundaries() {
    let w = world_of(&snapshot());
    let p = PlannerConfig::default().costs;
    let discs = Discs::cover(4.5, 1.8, p.ego_circles);
    let cx = context(&w, &p, &discs);
    let t = run(|acc| costs::path::add(&cx, &step(10.0, 1.2), acc));
    close(val(&t, SubCost::DrivingPath), 1.44 * DT);
    close(val(&t, SubCost::LaneBoundaryLeft), (1.2f64 + 0.9 - 1.75).powi(2) * DT);
    assert_eq!(val(&t, SubCost::LaneBoundaryRight), 0.0);
    let t = run(|acc| costs::path::add(&cx, &step(10.0, -1.0), acc));
    close(val(&t, SubCost::LaneBoundaryRight), (1.0f64 + 0.9 - 1.75).powi(2) * DT);
}

#[test]
fn headway_is_the_gap_violation_weighted_by_lateral_overlap() {
    let mut w = world_of(&snapshot());
    let p = PlannerConfig::default().costs;
    let discs = Discs::cover(4.5, 1.8, p.ego_circles);
    let lead = place(&mut w, pose(30.0, 0.0, 2.25, 0.9, CostClass::Vehicle, 1.0)) as usize;
    w.entries[lead].v_along = 5.0;
    // need = 10²/(2·3) − 5²/(2·6) + 10·0.5 + 3 ; gap = 20 − 2.25 − 2.25
    let need = 100.0 / 6.0 - 25.0 / 12.0 + 5.0 + 3.0;
    let viol: f64 = need - 15.5;
    let t = run(|acc| costs::headway::add(&context(&w, &p, &discs), &step(10.0, 0.0), &[lead as u32], acc));
    close(val(&t, SubCost::Headway), viol * viol * DT);
    // Lateral extents 0.25 m apart with a 0.5 m fade: weight 1 − 0.5²·(3 − 2·0.5) = 0.5.
    w.entries[lead].fd = 1.8 + 0.25;
    let t = run(|acc| costs::headway::add(&context(&w, &p, &discs), &step(10.0, 0.0), &[lead as u32], acc));
    close(val(&t, SubCost::Headway), 0.5 * viol * viol * DT);
    // A pedestrian does not lead.
    let ped = place(&mut w, pose(30.0, 0.0, 0.3, 0.3, CostClass::Pedestrian, 1.0));
    let t = run(|acc| costs::headway::add(&context(&w, &p, &discs), &step(10.0, 0.0), &[ped], acc));
    assert_eq!(val(&t, SubCost::Headway), 0.0);
}

#[test]
fn yield_is_the_squared_overshoot_of_the_stopping_point_while_active() {
    let mut w = world_of(&snapshot());
    let mut active = [0u64; 2];
    world::mask_set(&mut active, 1);
    w.yields = vec![YieldPoint { kind: SubCost::YieldCrossingVehicle, s_stop: 40.0, probability: 0.3, active }];
    // Front at s = 39.75 + 2.25 = 42: 2 m past the point.
    let t = run(|acc| costs::yielding::add(&w, 1, 39.75, acc));
    close(val(&t, SubCost::YieldCrossingVehicle), 0.3 * 4.0 * DT);
    let t = run(|acc| costs::yielding::add(&w, 2, 39.75, acc));
    assert_eq!(val(&t, SubCost::YieldCrossingVehicle), 0.0, "inactive at step 2");
}

#[test]
fn yield_points_come_from_signals_stop_signs_crosswalks_and_crossing_vehicles() {
    let cfg = PlannerConfig::default();
    let mut s = snapshot();
    s.signals
        .push(TrafficSignal { id: 7, state: SignalState::Red.code(), time_to_change: 2.0, ..Default::default() })
        .unwrap();
    s.stop_lines.push(StopLine { s: 70.0, lane: 0, signal: 0, ..Default::default() }).unwrap();
    s.stop_lines.push(StopLine { s: 90.0, lane: 0, signal: NO_SIGNAL, ..Default::default() }).unwrap();
    s.crosswalks
        .push(Crosswalk {
            corners: [(50.0, -3.0), (54.0, -3.0), (54.0, 3.0), (50.0, 3.0)].map(|(x, y)| Point2 { x, y }),
        })
        .unwrap();
    s.obstacles.push(straight_mover(1, ObstacleClass::Pedestrian, (0.5, 0.5), (52.0, -2.0), 1.57, 1.0)).unwrap();
    // A car crossing 60 m ahead, from the right, at 10 m/s.
    s.obstacles
        .push(straight_mover(2, ObstacleClass::Vehicle, (4.5, 1.8), (60.0, -20.0), std::f64::consts::FRAC_PI_2, 10.0))
        .unwrap();
    let w = world_of(&s);
    let find = |k: SubCost| w.yields.iter().find(|y| y.kind == k).unwrap_or_else(|| panic!("no {k:?}"));
    let red = find(SubCost::YieldRedSignal);
    close(red.s_stop, 70.0 - cfg.costs.stop_margin);
    assert!(world::mask_get(&red.active, 20) && !world::mask_get(&red.active, 21), "red for 2 s");
    close(find(SubCost::YieldStopLine).s_stop, 90.0 - cfg.costs.stop_margin);
    close(find(SubCost::YieldPedestrian).s_stop, 80.0 - cfg.costs.stop_margin);
    let cross = find(SubCost::YieldCrossingVehicle);
    close(cross.s_stop, 90.0 - 2.25f64.hypot(0.9) - cfg.costs.stop_margin);
    // It reaches the lane (|y| ≤ 1.75 + reach) after about 1.5 s, and yielding starts 1 s before.
    assert!(!world::mask_get(&cross.active, 0) && world::mask_get(&cross.active, 10));
}

#[test]
fn route_lane_changes_and_lane_end() {
    let mut s = snapshot();
    s.lanes.as_mut_slice()[0].route_changes = -2;
    s.lanes.as_mut_slice()[0].ends = 1;
    s.lanes.as_mut_slice()[0].distance_to_end = 50.0;
    let w = world_of(&s);
    let p = PlannerConfig::default().costs;
    let discs = Discs::cover(4.5, 1.8, p.ego_circles);
    // Lane end at s = 30 + 50 = 80; front at 40 + 30 + 2.25: 7.75 m left, threshold 60.
    let t = run(|acc| costs::route::add(&context(&w, &p, &discs), &step(40.0, 0.0), w.occupied(0.0), acc));
    close(val(&t, SubCost::RouteLaneChanges), 2.0 * DT);
    close(val(&t, SubCost::RouteLaneEnd), (60.0f64 - 7.75).powi(2) * DT);
}

#[test]
fn speed_limit_cost_to_go_and_progress() {
    let mut s = snapshot();
    s.lanes.as_mut_slice()[0].speed_zones.push(SpeedZone { s_start: 80.0, limit: 5.0 }).unwrap();
    let w = world_of(&s);
    let p = PlannerConfig::default().costs;
    let discs = Discs::cover(4.5, 1.8, p.ego_circles);
    let mut st = step(10.0, 0.0);
    st.motion.v = 15.0;
    // Front at 42.25; zone at 80: gap 37.75; needed (225 − 25)/(2·37.75); comfortable 2.
    let needed = 200.0 / 75.5;
    let t = run(|acc| costs::speed::add(&context(&w, &p, &discs), &st, w.occupied(0.0), acc));
    close(val(&t, SubCost::SpeedLimit), 25.0 * DT);
    close(val(&t, SubCost::CostToGo), (needed - 2.0f64).powi(2) * DT);
    // Reversing at 0.5 m/s costs 10⁴ × 0.25.
    st.motion.v = -0.5;
    let t = run(|acc| costs::speed::add(&context(&w, &p, &discs), &st, w.occupied(0.0), acc));
    close(val(&t, SubCost::SpeedLimit), 1e4 * 0.25 * DT);
    let t = run(|acc| costs::speed::progress(41.5, 40.0, DT, acc));
    close(val(&t, SubCost::Progress), -1.5);
}

#[test]
fn dynamics_terms() {
    let p = PlannerConfig::default().costs;
    // a: −4.3 → −4 (jerk 3); v²κ: 30·0.1 = 3 after 6 (lateral jerk −30); κ̇ 0.15 → 0.2 (wrench 0.5).
    let v = 30f64.sqrt();
    let m = Motion { kappa: 0.1, v, a: -4.0, kappa_dot: 0.2, a_prev: -4.3, kappa_dot_prev: 0.15, lat_prev: 6.0 };
    let t = run(|acc| costs::dynamics::add(&p, DT, &m, acc));
    close(val(&t, SubCost::Jerk), 9.0 * DT);
    close(val(&t, SubCost::JerkViolation), 0.25 * DT);
    close(val(&t, SubCost::Acceleration), 16.0 * DT);
    close(val(&t, SubCost::AccelerationViolation), 1.0 * DT);
    close(val(&t, SubCost::LateralAcceleration), 9.0 * DT);
    close(val(&t, SubCost::LateralAccelerationViolation), 0.25 * DT);
    close(val(&t, SubCost::LateralJerk), 900.0 * DT);
    close(val(&t, SubCost::LateralJerkViolation), (30.0f64 - 2.5).powi(2) * DT);
    close(val(&t, SubCost::Curvature), 0.01 * DT);
    close(val(&t, SubCost::Twist), 0.04 * DT);
    close(val(&t, SubCost::Wrench), 0.25 * DT);
}

#[test]
fn buckets_split_the_horizon_evenly() {
    let n = 100;
    let mut counts = [0; 21];
    for i in 1..=n {
        counts[costs::bucket_of(i, n)] += 1;
    }
    assert!(counts.iter().all(|&c| (4..=5).contains(&c)), "{counts:?}");
    assert_eq!(costs::bucket_of(n, n), 20);
    assert_eq!(costs::bucket_of(1, 30), 0);
    assert_eq!(costs::bucket_of(30, 30), 20);
}

/// `Prepared::cost_states` on the chosen candidate's own states gives back its tensor: any
/// trajectory (refined, human) is costed by the same families as the candidates.
#[test]
fn cost_states_reproduces_the_candidates_tensor() {
    let planner = planner::Planner::new(planner::PlannerConfig::default()).unwrap();
    let weights = planner::Weights::hand_set();
    for ep in scenarios::synthetic::suite(0) {
        let prepared = planner.prepare(&ep.snapshot).unwrap();
        let plan = prepared.argmin(&weights).unwrap();
        let (tensor, feasible) = prepared.cost_states(plan.id.behaviour, &plan.trajectory).unwrap();
        assert!(feasible, "{}", ep.name);
        for (i, (a, b)) in tensor.iter().zip(plan.tensor.iter()).enumerate() {
            assert!((a - b).abs() <= 1e-6 * (1.0 + b.abs()), "{} entry {i}: {a} vs {b}", ep.name);
        }
    }
}
