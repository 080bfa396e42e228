//! Planning by a deadline: what each stage answers when time runs out. Not how fast it is (that
//! is `bench`'s), but that an answer cut short is a real, honest one.

use std::time::{Duration, Instant};

use ipc_types::{Behaviour, CUT_NO_REFINEMENT, CUT_SEARCH, RefinementStatus};
use planner::joint::StageTimes;
use planner::{ObstacleScope, PlanError, Planner, PlannerConfig, RefineConfig, Weights};
use scenarios::synthetic;

fn paper_like() -> scenarios::Episode {
    // The densest family: the cut-in's two lanes and two prediction modes.
    synthetic::family("cut_in", 0).unwrap()
}

#[test]
fn a_deadline_already_passed_is_a_typed_error() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let ep = paper_like();
    let past = Some(Instant::now());
    let err = planner.prepare_until(&ep.snapshot, ObstacleScope::Candidates, past).unwrap_err();
    assert!(matches!(err, PlanError::Deadline(_)), "{err}");
    let prepared = planner.prepare(&ep.snapshot).unwrap();
    let err = prepared.argmin_until(&Weights::hand_set(), Some(Instant::now())).unwrap_err();
    assert_eq!(err, PlanError::Deadline("searching"));
    let err = planner
        .plan_until(
            &ep.snapshot,
            &Weights::hand_set(),
            &RefineConfig::default(),
            Instant::now(),
            &mut StageTimes::default(),
        )
        .unwrap_err();
    assert!(matches!(err, PlanError::Deadline(_)), "{err}");
}

#[test]
fn a_generous_deadline_gives_the_argmin() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    for ep in synthetic::suite(0) {
        let prepared = planner.prepare(&ep.snapshot).unwrap();
        let full = prepared.argmin(&w).unwrap();
        let timed = prepared.argmin_until(&w, Some(Instant::now() + Duration::from_secs(60))).unwrap();
        assert_eq!((timed.id, timed.total.to_bits(), timed.cut), (full.id, full.total.to_bits(), false), "{}", ep.name);
    }
}

/// Deadlines swept across the search: every answer is either the argmin (not cut) or a real
/// candidate (its states and costs are that candidate's) that costs no less, flagged as cut on
/// the wire; before the first candidate is costed, a typed error.
#[test]
fn a_search_cut_short_answers_with_a_real_candidate_no_better_than_the_argmin() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let ep = paper_like();
    let prepared = planner.prepare(&ep.snapshot).unwrap();
    let full = prepared.argmin(&w).unwrap();
    let all = prepared.all_costs();
    let t0 = Instant::now();
    let _ = prepared.argmin(&w).unwrap();
    let search = t0.elapsed();
    let (mut cut, mut errors) = (0, 0);
    for k in 0..60 {
        let deadline = Instant::now() + search.mul_f64(k as f64 / 40.0);
        match prepared.argmin_until(&w, Some(deadline)) {
            Err(e) => {
                assert_eq!(e, PlanError::Deadline("searching"));
                errors += 1;
            }
            Ok(p) if !p.cut => assert_eq!((p.id, p.total.to_bits()), (full.id, full.total.to_bits())),
            Ok(p) => {
                cut += 1;
                assert!(p.total >= full.total, "cut {} below the argmin {}", p.total, full.total);
                let i = all.ids.iter().position(|id| *id == p.id).unwrap();
                let total = w.dot(p.id.behaviour.index(), all.tensor(i));
                assert!((total - p.total).abs() <= 1e-9 * total.abs().max(1.0), "{total} vs {}", p.total);
                assert_eq!(p.trajectory, prepared.trajectory(p.id));
                assert_eq!(p.to_wire(0).cut & CUT_SEARCH, CUT_SEARCH);
            }
        }
    }
    eprintln!("search {search:?}: {errors} errors, {cut} cut answers of 60");
    assert!(cut > 0, "no deadline fell inside the search");
}

/// When the behaviour stage leaves less than the trajectory stage needs at least, `τ*` is sent
/// unrefined, saying so, with `τ*`'s own total.
#[test]
fn no_time_left_for_the_refinement_sends_tau_star_and_says_so() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let ep = paper_like();
    // A set-up learned as very long: the refinement never fits.
    let mut times = StageTimes::default();
    let slow = planner::trajectory::TrajectoryPlan {
        setup_us: 1e7,
        ..planner::trajectory::TrajectoryPlan::unrefined(
            &planner.plan(&ep.snapshot, &w).unwrap(),
            0.1,
            RefinementStatus::NotRun,
        )
    };
    times.observe(&slow);
    let j = planner
        .plan_until(&ep.snapshot, &w, &RefineConfig::default(), Instant::now() + Duration::from_secs(5), &mut times)
        .unwrap();
    assert_eq!(j.trajectory.status, RefinementStatus::NoTime);
    assert_eq!(j.trajectory.trajectory, j.behaviour.trajectory);
    let wire = j.to_wire(3);
    assert_eq!(wire.cut, CUT_NO_REFINEMENT);
    assert_eq!(wire.total_cost, j.behaviour.total);
    assert_eq!(wire.refinement().unwrap(), RefinementStatus::NoTime);
    // With the default estimate and the same deadline, it refines.
    let j = planner
        .plan_until(
            &ep.snapshot,
            &w,
            &RefineConfig::default(),
            Instant::now() + Duration::from_secs(5),
            &mut StageTimes::default(),
        )
        .unwrap();
    assert!(j.trajectory.status.refined(), "{:?}", j.trajectory.status);
    assert_eq!(j.to_wire(3).cut, 0);
}

#[test]
fn with_no_time_to_prepare_every_behaviour_the_lane_is_kept_and_the_cut_said() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let ep = paper_like();
    let only_lane = planner.prepare_only_until(&ep.snapshot, ObstacleScope::Candidates, None, &[Behaviour::KeepLane]);
    let only_lane = only_lane.unwrap().argmin(&w).unwrap();
    let everything = planner.plan(&ep.snapshot, &w).unwrap();
    assert!(everything.candidates > only_lane.candidates, "the family must allow a lane change");
    // A preparation learned as taking far longer than any share: only the lane is prepared.
    let mut times = StageTimes::default();
    times.observe_prepare(true, Duration::from_secs(100));
    let deadline = Instant::now() + Duration::from_secs(5);
    let j = planner.plan_until(&ep.snapshot, &w, &RefineConfig::default(), deadline, &mut times).unwrap();
    assert_eq!(j.behaviour.id.behaviour, Behaviour::KeepLane);
    assert_eq!((j.behaviour.candidates, j.behaviour.total), (only_lane.candidates, only_lane.total));
    assert!(j.behaviour.cut);
    assert_ne!(j.to_wire(0).cut & CUT_SEARCH, 0);
}

#[test]
fn the_preparation_estimate_follows_the_machine() {
    let ms = |v: f64| Duration::from_secs_f64(v / 1e3);
    let mut times = StageTimes::default();
    let share = ms(3.0);
    assert!(times.prepare_all_fits(share), "unknown: everything is tried");
    times.observe_prepare(true, ms(4.0));
    assert!(!times.prepare_all_fits(share));
    // The lane alone takes 1 ms: everything is estimated at 3 ms (the default ratio), which
    // does not fit 3 ms with room for the search, however long this goes on.
    for _ in 0..500 {
        times.observe_prepare(false, ms(1.0));
        assert!(!times.prepare_all_fits(share));
    }
    // The machine gets faster (the lane in 0.4 ms): the lane's peak decays 5 % a cycle and
    // everything is tried again once 1.5 × 3 × peak ≤ 3 ms, i.e. peak ≤ 0.667 ms: 0.95^8.
    let mut cycles = 0;
    while !times.prepare_all_fits(share) {
        times.observe_prepare(false, ms(0.4));
        cycles += 1;
        assert!(cycles < 100);
    }
    assert_eq!(cycles, 8);
    // Everything then took 2.6 ms: the ratio is learnt (2.6 / 0.663), and the next lane-only
    // cycle estimates everything from it, not from the default.
    times.observe_prepare(true, ms(2.6));
    assert!(!times.prepare_all_fits(share));
    times.observe_prepare(false, ms(0.5));
    let lane_peak = 1.0 * 0.95f64.powi(8) * 0.95; // 0.630 ms, above the 0.5 ms observed
    let estimate = lane_peak * (2.6 / (1.0 * 0.95f64.powi(8)));
    assert!(times.prepare_all_fits(ms(1.5 * estimate + 1e-4)));
    assert!(!times.prepare_all_fits(ms(1.5 * estimate - 1e-4)));
}
