//! Every class of malformed snapshot gives its own typed error, never a panic.

use ipc_types::*;
use proptest::prelude::*;

/// A small valid snapshot: two lanes, one obstacle with two modes, a signal and a stop line.
fn valid() -> Box<Snapshot> {
    let mut s = Snapshot::new_boxed();
    for k in 0..2 {
        let mut lane = Lane { width: 3.5, on_route: 1, ..Lane::default() };
        for i in 0..50 {
            lane.centre.push(Point2 { x: 2.0 * i as f64, y: 3.5 * k as f64 }).unwrap();
        }
        lane.speed_zones.push(SpeedZone { s_start: 0.0, limit: 15.0 }).unwrap();
        lane.left = if k == 0 { 1 } else { NO_LANE };
        lane.right = if k == 1 { 0 } else { NO_LANE };
        s.lanes.push(lane).unwrap();
    }
    let mut ob =
        Obstacle { id: 1, class: ObstacleClass::Vehicle.code(), length: 4.5, width: 1.8, ..Obstacle::default() };
    for p in [0.7, 0.3] {
        let mut m = PredictionMode { probability: p, ..PredictionMode::default() };
        for i in 0..20 {
            m.states.push(PredictedState { x: 20.0 + i as f64, y: 0.0, theta: 0.0, v: 10.0 }).unwrap();
        }
        ob.modes.push(m).unwrap();
    }
    s.obstacles.push(ob).unwrap();
    s.signals
        .push(TrafficSignal { id: 1, state: SignalState::Red.code(), time_to_change: -1.0, ..Default::default() })
        .unwrap();
    s.stop_lines.push(StopLine { s: 40.0, lane: 0, signal: 0, ..Default::default() }).unwrap();
    s.ego = EgoState { x: 5.0, v: 10.0, ..EgoState::default() };
    s.ego_length = 4.5;
    s.ego_width = 1.8;
    s
}

#[test]
fn the_valid_snapshot_is_valid_and_survives_postcard() {
    let s = valid();
    assert_eq!(s.validate(), Ok(()));
    let bytes = postcard::to_allocvec(&*s).unwrap();
    let back = Snapshot::decode_boxed(&mut postcard::Deserializer::from_bytes(&bytes)).unwrap();
    assert_eq!(*back, *s);
}

#[test]
fn copy_used_gives_what_readers_see_over_a_dirty_destination() {
    let s = valid();
    let mut out = Snapshot::new_boxed();
    // A slot that held a bigger snapshot before: every byte set, lengths long.
    bytemuck::bytes_of_mut(&mut *out).fill(0x5a);
    s.copy_used_to(&mut out);
    assert_eq!(postcard::to_allocvec(&*out).unwrap(), postcard::to_allocvec(&*s).unwrap());
    assert_eq!(out.validate(), Ok(()));
    // Read back (zeros beyond each length), it is the original bit for bit.
    let bytes = postcard::to_allocvec(&*out).unwrap();
    let back = Snapshot::decode_boxed(&mut postcard::Deserializer::from_bytes(&bytes)).unwrap();
    assert_eq!(*back, *s);
    // A garbage length is clamped, not followed past the capacity.
    let mut bad = valid();
    bad.obstacles.set_raw_len(u32::MAX);
    bad.copy_used_to(&mut out);
    assert_eq!(out.obstacles.len(), MAX_OBSTACLES);
}

fn bad_float() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, rng_seed: proptest::test_runner::RngSeed::Fixed(20261216), ..ProptestConfig::default() })]

    #[test]
    fn non_finite_values_anywhere(v in bad_float(), which in 0usize..8, idx in 0usize..20) {
        let mut s = valid();
        match which {
            0 => s.ego.x = v,
            1 => s.ego.kappa_dot = v,
            2 => s.lanes.as_mut_slice()[1].centre.as_mut_slice()[idx].y = v,
            3 => s.lanes.as_mut_slice()[0].width = v,
            4 => s.obstacles.as_mut_slice()[0].modes.as_mut_slice()[1].states.as_mut_slice()[idx].theta = v,
            5 => s.obstacles.as_mut_slice()[0].length = v,
            6 => s.stop_lines.as_mut_slice()[0].s = v,
            _ => s.signals.as_mut_slice()[0].time_to_change = v,
        }
        prop_assert!(matches!(s.validate(), Err(SnapshotError::NonFinite { .. })), "{:?}", s.validate());
    }

    #[test]
    fn counts_over_capacity(which in 0usize..5, extra in 1u32..1000) {
        let mut s = valid();
        match which {
            0 => s.lanes.set_raw_len(MAX_LANES as u32 + extra),
            1 => s.obstacles.set_raw_len(MAX_OBSTACLES as u32 + extra),
            2 => s.lanes.as_mut_slice()[0].centre.set_raw_len(MAX_LANE_POINTS as u32 + extra),
            3 => s.obstacles.as_mut_slice()[0].modes.set_raw_len(MAX_MODES as u32 + extra),
            _ => s.obstacles.as_mut_slice()[0].modes.as_mut_slice()[0].states.set_raw_len(MAX_PREDICTION_STEPS as u32 + extra),
        }
        prop_assert!(matches!(s.validate(), Err(SnapshotError::OverCapacity { .. })), "{:?}", s.validate());
    }

    #[test]
    fn empty_or_zero_length_lanes(points in 0usize..2, repeat in any::<bool>()) {
        let mut s = valid();
        let lane = &mut s.lanes.as_mut_slice()[1];
        if repeat {
            let p = lane.centre.as_slice()[0];
            lane.centre = Bounded::from_slice(&[p, p, p]).unwrap();
            prop_assert!(matches!(s.validate(), Err(SnapshotError::ZeroLengthLane { lane: 1 })), "{:?}", s.validate());
        } else {
            lane.centre.set_raw_len(points as u32);
            prop_assert!(matches!(s.validate(), Err(SnapshotError::EmptyLane { lane: 1, .. })), "{:?}", s.validate());
        }
    }

    #[test]
    fn non_monotone_polylines(at in 1usize..48, back in 0.0f64..10.0) {
        let mut s = valid();
        let c = s.lanes.as_mut_slice()[0].centre.as_mut_slice();
        // Repeat a point (back = 0) or reverse past the previous one.
        c[at].x = c[at - 1].x - back;
        c[at].y = c[at - 1].y;
        prop_assert!(matches!(s.validate(), Err(SnapshotError::NonMonotoneLane { lane: 0, .. })), "{:?}", s.validate());
    }

    #[test]
    fn probabilities_not_summing_to_one(p in 0.0f64..1.0) {
        prop_assume!((p + 0.3 - 1.0).abs() > 2e-3);
        let mut s = valid();
        s.obstacles.as_mut_slice()[0].modes.as_mut_slice()[0].probability = p;
        prop_assert!(matches!(s.validate(), Err(SnapshotError::ProbabilitySum { obstacle: 0, .. })), "{:?}", s.validate());
    }

    #[test]
    fn unknown_enum_values(code in 4u8..=255, which in 0usize..4) {
        let mut s = valid();
        match which {
            0 => s.obstacles.as_mut_slice()[0].class = code,
            1 => s.signals.as_mut_slice()[0].state = code,
            2 => s.lanes.as_mut_slice()[0].change_left_permitted = code,
            _ => s.lanes.as_mut_slice()[0].ends = code,
        }
        prop_assert!(matches!(s.validate(), Err(SnapshotError::UnknownCode { .. })), "{:?}", s.validate());
    }

    #[test]
    fn dangling_references(lane in 2u8..255, which in 0usize..3) {
        let mut s = valid();
        match which {
            0 => s.ego_lane = lane,
            1 => s.lanes.as_mut_slice()[0].left = lane.min(254),
            _ => s.stop_lines.as_mut_slice()[0].lane = lane,
        }
        prop_assert!(matches!(s.validate(), Err(SnapshotError::BadLaneRef { .. })), "{:?}", s.validate());
    }

    /// What another process may have left in shared memory: random bytes over a valid
    /// snapshot's own bytes, anywhere, or where its data lies. `validate()` answers with
    /// `Ok` or a typed error, never a panic.
    #[test]
    fn random_bytes_in_a_snapshot_are_validated_without_panic(
        writes in proptest::collection::vec((0.0f64..1.0, proptest::collection::vec(any::<u8>(), 1..24)), 1..6),
    ) {
        let mut s = valid();
        let len = std::mem::size_of::<Snapshot>();
        // The first 16 KiB hold the header, the first lanes and the obstacle: bias writes there.
        for (at, bytes) in &writes {
            let bytes_of = bytemuck::bytes_of_mut(&mut *s);
            let span = if *at < 0.7 { 16 * 1024 } else { len };
            let start = ((at * span as f64) as usize).min(len - bytes.len());
            bytes_of[start..start + bytes.len()].copy_from_slice(bytes);
        }
        let _ = s.validate();
    }
}

#[test]
fn wire_layouts_are_fixed() {
    use std::mem::{align_of, size_of};
    // Any change here changes what another process reads: bump LAYOUT_VERSION with it.
    assert_eq!(LAYOUT_VERSION, 2);
    assert_eq!((size_of::<Snapshot>(), align_of::<Snapshot>()), (347_088, 8));
    assert_eq!((size_of::<Plan>(), align_of::<Plan>()), (6_000, 8));
    assert_eq!((size_of::<WeightsMessage>(), align_of::<WeightsMessage>()), (15_144, 8));
    assert_eq!((size_of::<ipc_types::PlanResponse>(), align_of::<ipc_types::PlanResponse>()), (6_304, 8));
    // The version leads each message, so a reader can check it before anything else.
    let s = Snapshot::new_boxed();
    let p = Plan::new_boxed();
    let w = WeightsMessage::new_boxed();
    for bytes in [bytemuck::bytes_of(&*s), bytemuck::bytes_of(&*p), bytemuck::bytes_of(&*w)] {
        assert_eq!(u32::from_ne_bytes(bytes[..4].try_into().unwrap()), LAYOUT_VERSION);
    }
    assert_eq!(Plan::default().layout_version, LAYOUT_VERSION);
}

#[test]
fn another_layout_version_is_refused() {
    let mut s = valid();
    s.layout_version = 0;
    assert_eq!(s.validate(), Err(SnapshotError::LayoutVersion { got: 0, expected: LAYOUT_VERSION }));
    let mut w = WeightsMessage::new_boxed();
    w.layout = LAYOUT_GLOBAL;
    w.count = NUM_SUB_COSTS as u32;
    assert_eq!(w.parameters().map(<[f64]>::len), Ok(NUM_SUB_COSTS));
    w.count = 31;
    assert_eq!(w.parameters(), Err(WeightsMessageError::Count { layout: 0, expected: 30, got: 31 }));
    w.layout = 9;
    assert_eq!(w.parameters(), Err(WeightsMessageError::UnknownLayout(9)));
    w.layout_version = LAYOUT_VERSION + 1;
    let got = LAYOUT_VERSION + 1;
    assert_eq!(w.parameters(), Err(WeightsMessageError::LayoutVersion { got, expected: LAYOUT_VERSION }));
}

#[test]
fn a_short_prediction_goes_on_at_its_last_speed_and_heading() {
    let mut m = PredictionMode { probability: 1.0, ..PredictionMode::default() };
    m.states.push(PredictedState { x: 1.0, y: 2.0, theta: 0.0, v: 3.0 }).unwrap();
    m.states.push(PredictedState { x: 1.3, y: 2.0, theta: std::f64::consts::FRAC_PI_2, v: 4.0 }).unwrap();
    assert_eq!(m.state_at(1), Some(m.states.as_slice()[1]));
    // 5 steps past the last: 0.5 s at 4 m/s along +y.
    let s = m.state_at(6).unwrap();
    assert!((s.x - 1.3).abs() < 1e-12 && (s.y - 4.0).abs() < 1e-12, "{s:?}");
    assert_eq!((s.theta, s.v), (std::f64::consts::FRAC_PI_2, 4.0));
    assert_eq!(PredictionMode::default().state_at(0), None);
}

#[test]
fn other_out_of_range_values() {
    let mut s = valid();
    s.obstacles.as_mut_slice()[0].modes.as_mut_slice()[0].probability = -0.2;
    assert!(matches!(s.validate(), Err(SnapshotError::OutOfRange { .. })));
    let mut s = valid();
    s.lanes.as_mut_slice()[0].width = 0.0;
    assert!(matches!(s.validate(), Err(SnapshotError::OutOfRange { .. })));
    let mut s = valid();
    s.obstacles.as_mut_slice()[0].modes.clear();
    assert_eq!(s.validate(), Err(SnapshotError::NoModes { obstacle: 0 }));
    let mut s = valid();
    s.stop_lines.as_mut_slice()[0].signal = 5;
    assert_eq!(s.validate(), Err(SnapshotError::BadSignalRef { stop_line: 0, signal: 5 }));
    let mut s = valid();
    s.lanes.clear();
    assert_eq!(s.validate(), Err(SnapshotError::NoLanes));
}
