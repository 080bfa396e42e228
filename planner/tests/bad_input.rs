//! Malformed snapshots and configurations give typed errors from the planner, never a panic.

use ipc_types::{Lane, NO_SIGNAL, Snapshot, SnapshotError};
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
    #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(20261216), ..ProptestConfig::default() })]

    /// Any finite perturbation of the SDV's state in a valid scene (off the road, facing
    /// backwards, braking or curving hard) is still a valid snapshot. Where the candidates can
    /// start from it (heading within 60° of the lane, curvature within the vehicle's limit) both
    /// stages must answer with a plan — finite, never costlier after refinement than the
    /// behaviour stage's choice, `NoFeasibleCandidate` where nothing is feasible. Beyond that,
    /// a plan or `PlanError::Undrivable`, never another error.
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
        let lane_heading = {
            let paths = planner::world::lane_paths(&ep.snapshot, planner.config());
            let p = paths[ep.snapshot.ego_lane as usize].as_ref().unwrap();
            p.eval(p.project(ep.snapshot.ego.x, ep.snapshot.ego.y, None).0).theta
        };
        let off = planner::path::wrap_angle(ep.snapshot.ego.theta - lane_heading).abs();
        let representable = off <= std::f64::consts::FRAC_PI_3 && kappa.abs() <= planner.config().limits.max_curvature;
        if !representable && matches!(plan, Err(PlanError::Undrivable)) {
            return Ok(());
        }
        prop_assert!(plan.is_ok(), "{}: {:?} (heading {off:.2} rad off the lane)", ep.name, plan.err());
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

/// Byte ranges of `base` that hold data in use (headers and counts, used items): where a stray
/// write changes what the planner reads.
fn used_ranges(base: &Snapshot) -> Vec<(usize, usize)> {
    use std::mem::size_of;
    let at = |r: *const u8| r as usize - (base as *const Snapshot as usize);
    let span = |r: *const u8, len: usize| (at(r), at(r) + len);
    let mut out = vec![span(base as *const Snapshot as *const u8, at((&base.lanes as *const _) as *const u8) + 8)];
    for lane in base.lanes.as_slice() {
        let p = lane as *const Lane as *const u8;
        out.push(span(p, 8 + lane.centre.len() * size_of::<ipc_types::Point2>()));
        let w = &lane.width as *const f64 as *const u8;
        out.push(span(w, size_of::<Lane>() - (at(w) - at(p))));
    }
    out.push(span((&base.obstacles as *const _) as *const u8, 8));
    for ob in base.obstacles.as_slice() {
        let p = ob as *const ipc_types::Obstacle as *const u8;
        out.push(span(p, at((&ob.modes as *const _) as *const u8) - at(p) + 8));
        for m in ob.modes.as_slice() {
            out.push(span(m as *const _ as *const u8, 16 + m.states.len() * size_of::<ipc_types::PredictedState>()));
        }
    }
    let stop_lines = (&base.stop_lines as *const _) as *const u8;
    out.push(span(stop_lines, at((&base.crosswalks as *const _) as *const u8) - at(stop_lines) + 8));
    out
}

/// What another process may leave in the shared-memory snapshot: bytes written at random over
/// a valid one — anywhere, or (mostly) where its data lies, as random bytes, as nasty but finite
/// numbers, or as small changes to the numbers there. 100 000 cases: each is refused with a
/// typed error or planned (both stages), and a plan is finite throughout.
#[test]
fn random_bytes_over_a_valid_snapshot_give_an_error_or_a_finite_plan() {
    use rayon::prelude::*;
    const CASES: u64 = 100_000;
    // A small grid: the same code paths, a fraction of the time per plan.
    let mut cfg = PlannerConfig { horizon: 5.0, ..PlannerConfig::default() };
    cfg.longitudinal.end_times = vec![5.0];
    cfg.lateral.mid_offsets = vec![-0.5, 0.0, 0.5];
    let planner = Planner::new(cfg).unwrap();
    let refine = planner::RefineConfig { max_iterations: 10, fit_iterations: 5, ..Default::default() };
    let weights = Weights::hand_set();
    let mut base = synthetic::family("cut_in", 0).unwrap().snapshot;
    // A stop line and a crosswalk too, so their bytes are in use.
    base.stop_lines.push(ipc_types::StopLine { s: 90.0, lane: 0, signal: NO_SIGNAL, ..Default::default() }).unwrap();
    base.crosswalks
        .push(ipc_types::Crosswalk {
            corners: [(70.0, -4.0), (74.0, -4.0), (74.0, 8.0), (70.0, 8.0)].map(|(x, y)| ipc_types::Point2 { x, y }),
        })
        .unwrap();
    assert_eq!(base.validate(), Ok(()));
    let ranges = used_ranges(&base);
    let len = std::mem::size_of::<Snapshot>();
    let nasty = [0.0, -0.0, 1e-300, 1e6, -1e6, 1e12, -1e12, 1e300, -1e300, f64::MAX, f64::MIN, f64::EPSILON];
    let (planned, refused) = (0..CASES)
        .into_par_iter()
        .map_init(
            || base.clone(),
            |s, case| {
                let mut rng = scenarios::Rng::new(case);
                let bytes = bytemuck::bytes_of_mut(&mut **s);
                // Where and what: 80 % in data in use, 20 % anywhere (counts, unused capacity).
                let (lo, hi) = if rng.range(0.0, 1.0) < 0.8 {
                    ranges[(rng.next_u64() % ranges.len() as u64) as usize]
                } else {
                    (0, len)
                };
                let width = [1, 2, 4, 8, 16][(rng.next_u64() % 5) as usize].min(hi - lo);
                let start = lo + (rng.next_u64() as usize % (hi - lo - width + 1));
                let start = if width == 8 { start - (start % 8).min(start - lo) } else { start };
                let saved: Vec<u8> = bytes[start..start + width].to_vec();
                match rng.next_u64() % 3 {
                    0 => bytes[start..start + width].iter_mut().for_each(|b| *b = rng.next_u64() as u8),
                    1 if width == 8 => {
                        let v = nasty[(rng.next_u64() % nasty.len() as u64) as usize];
                        bytes[start..start + 8].copy_from_slice(&v.to_ne_bytes());
                    }
                    _ if width == 8 => {
                        let old = f64::from_ne_bytes(bytes[start..start + 8].try_into().unwrap());
                        let v = if rng.range(0.0, 1.0) < 0.5 {
                            old * rng.range(0.5, 1.5)
                        } else {
                            old + rng.range(-5.0, 5.0)
                        };
                        bytes[start..start + 8].copy_from_slice(&v.to_ne_bytes());
                    }
                    _ => bytes[start] = rng.next_u64() as u8,
                }
                let outcome = match s.validate() {
                    Err(_) => {
                        // The planner refuses it with the same error.
                        assert!(matches!(planner.plan(s, &weights), Err(PlanError::InvalidSnapshot(_))), "case {case}");
                        (0, 1)
                    }
                    Ok(()) => match planner.plan_joint(s, &weights, &refine) {
                        Ok(j) => {
                            let finite = |t: &[ipc_types::EgoState]| {
                                t.iter().all(|e| e.as_array().iter().all(|x| x.is_finite()))
                            };
                            assert!(
                                finite(&j.behaviour.trajectory) && finite(&j.trajectory.trajectory),
                                "case {case}: non-finite states"
                            );
                            let wire = j.to_wire(case);
                            assert!(
                                wire.total_cost.is_finite() && wire.coarse_cost.is_finite(),
                                "case {case}: cost {}",
                                wire.total_cost
                            );
                            assert!(wire.sub_costs.iter().all(|c| c.is_finite()), "case {case}: sub-costs");
                            (1, 0)
                        }
                        // A valid snapshot may still be one the planner cannot plan in (a lane too
                        // short for a path): a typed error too.
                        Err(e) => {
                            assert!(!matches!(e, PlanError::InvalidSnapshot(_)), "case {case}: {e}");
                            (0, 1)
                        }
                    },
                };
                bytemuck::bytes_of_mut(&mut **s)[start..start + width].copy_from_slice(&saved);
                outcome
            },
        )
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    eprintln!("{CASES} cases: {planned} planned, {refused} refused");
    assert_eq!(planned + refused, CASES as usize);
    assert!(planned > CASES as usize / 10 && refused > CASES as usize / 10, "both outcomes are exercised");
}

#[test]
fn speeds_around_the_current_one_are_validated_like_the_others() {
    use planner::config::{LongitudinalMid, SpeedGrid};
    // Negative offsets are speeds below the current one: allowed. Non-finite ones are not, and
    // fractions stay non-negative.
    let with = |g: SpeedGrid| {
        let mut cfg = PlannerConfig::default();
        cfg.longitudinal.end_speeds = g;
        Planner::new(cfg).map(|_| ())
    };
    assert_eq!(with(SpeedGrid::LimitAndCurrent { fractions: vec![0.0], offsets: vec![-3.0, 0.0] }), Ok(()));
    assert_eq!(
        with(SpeedGrid::LimitAndCurrent { fractions: vec![-0.1], offsets: vec![] }),
        Err(ConfigError::BadGridValue("longitudinal.end_speeds"))
    );
    assert_eq!(
        with(SpeedGrid::LimitAndCurrent { fractions: vec![0.5], offsets: vec![f64::INFINITY] }),
        Err(ConfigError::BadGridValue("longitudinal.end_speeds"))
    );
    assert_eq!(
        with(SpeedGrid::LimitAndCurrent { fractions: vec![], offsets: vec![] }),
        Err(ConfigError::EmptyGrid("longitudinal.end_speeds"))
    );
    let mut cfg = PlannerConfig::default();
    cfg.longitudinal.mid = LongitudinalMid::Grid {
        speeds: SpeedGrid::LimitAndCurrent { fractions: vec![], offsets: vec![f64::NAN] },
        times: vec![3.0],
    };
    assert_eq!(Planner::new(cfg).unwrap_err(), ConfigError::BadGridValue("longitudinal.mid.speeds"));
}

#[test]
fn a_grid_around_the_current_speed_samples_it() {
    use planner::config::{LongitudinalMid, SpeedGrid};
    assert_eq!(
        SpeedGrid::LimitAndCurrent { fractions: vec![0.0, 0.5], offsets: vec![-4.0, 0.0, 2.0] }.resolve(30.0, 3.0),
        vec![0.0, 15.0, 0.0, 3.0, 5.0],
        "fractions of the limit, then the current speed's offsets, none below 0"
    );
    // In traffic far below the limit, the grid holds a profile that keeps the SDV's speed: every
    // step at the current speed (the snapshot's ego does not accelerate).
    let mut ep = synthetic::family("lead_vehicle", 0).unwrap();
    ep.snapshot.ego.a = 0.0;
    let v0 = ep.snapshot.ego.v;
    let mut cfg = PlannerConfig::default();
    cfg.longitudinal.end_speeds = SpeedGrid::LimitAndCurrent { fractions: vec![0.3], offsets: vec![0.0] };
    cfg.longitudinal.mid = LongitudinalMid::Grid {
        speeds: SpeedGrid::LimitAndCurrent { fractions: vec![0.3], offsets: vec![0.0] },
        times: vec![3.0],
    };
    let prepared = Planner::new(cfg).unwrap().prepare(&ep.snapshot).unwrap();
    let lon = &prepared.set(ipc_types::Behaviour::KeepLane).unwrap().lon;
    let holding = lon.v.chunks(lon.stride).filter(|v| v.iter().all(|x| (x - v0).abs() < 1e-9)).count();
    assert_eq!(holding, lon.len() / 4, "one profile of the four per end time (v0 at mid and end) holds v0 = {v0}");
}
