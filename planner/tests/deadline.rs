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

/// The paper-like episode prepared, the hand-set weights, their argmin and every candidate's
/// costs.
fn paper_like_search() -> (planner::Prepared, Weights, planner::BehaviourPlan, planner::CandidateCosts) {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let prepared = planner.prepare(&paper_like().snapshot).unwrap();
    let full = prepared.argmin(&w).unwrap();
    let all = prepared.all_costs();
    (prepared, w, full, all)
}

/// `p` is the candidate it names: its total recomputed from that candidate's own cost tensor
/// (`all_costs`, every candidate costed in full), its states that candidate's.
fn assert_a_real_candidate(
    prepared: &planner::Prepared,
    all: &planner::CandidateCosts,
    w: &Weights,
    p: &planner::BehaviourPlan,
) {
    let i = all.ids.iter().position(|id| *id == p.id).unwrap();
    let total = w.dot(p.id.behaviour.index(), all.tensor(i));
    assert!((total - p.total).abs() <= 1e-9 * total.abs().max(1.0), "{total} vs {}", p.total);
    assert_eq!(p.trajectory, prepared.trajectory(p.id));
}

/// A search with nothing by its deadline but time after it finishes one candidate and stops:
/// a real one (its own states and costs), flagged as cut.
#[test]
fn a_search_with_nothing_by_its_deadline_finishes_one_candidate_if_it_may() {
    let (prepared, w, full, all) = paper_like_search();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let now = Instant::now();
    let p = pool.install(|| prepared.argmin_until_or(&w, Some(now), Some(now + Duration::from_secs(60)))).unwrap();
    assert!(p.cut);
    assert_eq!(p.fully_costed, 1, "it stops at the first candidate costed in full");
    assert!(full.fully_costed > 1);
    assert!(p.total >= full.total);
    assert_a_real_candidate(&prepared, &all, &w, &p);
    // With `last` passed too (or no later than the deadline), still the typed error.
    let now = Instant::now();
    assert_eq!(prepared.argmin_until_or(&w, Some(now), Some(now)).unwrap_err(), PlanError::Deadline("searching"));
    let err = prepared.argmin_until_or(&w, Some(Instant::now()), Some(now - Duration::from_millis(1))).unwrap_err();
    assert_eq!(err, PlanError::Deadline("searching"));
}

/// Deadlines swept across the search: every answer is either the argmin (not cut) or a real
/// candidate (its states and costs are that candidate's) that costs no less, flagged as cut on
/// the wire; before the first candidate is costed, a typed error.
#[test]
fn a_search_cut_short_answers_with_a_real_candidate_no_better_than_the_argmin() {
    let (prepared, w, full, all) = paper_like_search();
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
                assert_a_real_candidate(&prepared, &all, &w, &p);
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
    times.observe(Some(&slow));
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
    times.observe_prepare(true, Duration::from_secs(100), true);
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
    times.observe_prepare(true, ms(1.0), true);
    assert!(times.prepare_all_fits(share));
    // One stalled preparation (7 ms) moves the average to 2.2 ms: 3.3 ms with the search's
    // room does not fit 3 ms, but it does not lock everything out for good.
    times.observe_prepare(true, ms(7.0), true);
    assert!(!times.prepare_all_fits(share));
    // The lane alone in 0.5 ms: everything estimated at 3 × 0.5 (the default ratio) fits.
    times.observe_prepare(false, ms(0.5), true);
    assert!(times.prepare_all_fits(share));
    // Everything in 1.2 ms learns the ratio: 3 + 0.2 × (1.2 / 0.5 − 3) = 2.88.
    times.observe_prepare(true, ms(1.2), true);
    assert!(times.prepare_all_fits(share));
    // The machine gets 4× slower: a preparation of everything is given up at the share.
    times.observe_prepare(true, ms(3.0), false);
    assert!(!times.prepare_all_fits(share));
    // The lane alone now takes 2 ms: everything stays out however long this goes on.
    for _ in 0..200 {
        times.observe_prepare(false, ms(2.0), true);
        assert!(!times.prepare_all_fits(share));
    }
    // The machine recovers (the lane in 0.5 ms again): the lane's average falls as
    // 0.5 + 1.5 × 0.8^k, and everything is tried again once 1.5 × 2.88 × that ≤ 3 ms, i.e.
    // 0.8^k ≤ 0.1296: k = 10.
    let mut cycles = 0;
    while !times.prepare_all_fits(share) {
        times.observe_prepare(false, ms(0.5), true);
        cycles += 1;
        assert!(cycles < 100);
    }
    assert_eq!(cycles, 10);
}

#[test]
fn a_refinement_set_up_seen_as_slow_once_is_tried_again_later() {
    let ms = |v: f64| Duration::from_secs_f64(v / 1e3);
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = Weights::hand_set();
    let ep = paper_like();
    let mut times = StageTimes::default();
    let slow = planner::trajectory::TrajectoryPlan {
        setup_us: 200_000.0, // a stall: 800 ms before it is worth starting
        ..planner::trajectory::TrajectoryPlan::unrefined(
            &planner.plan(&ep.snapshot, &w).unwrap(),
            0.1,
            RefinementStatus::NotRun,
        )
    };
    times.observe(Some(&slow));
    // With 200 ms per cycle the stage is skipped while the estimate decays by 5 % a cycle, and
    // run again once 4 × 200 ms × 0.95^k ≤ what is left: at least 50 ms (the behaviour stage
    // takes at most 75 %), at most 200 ms: after 27 to 54 cycles.
    let mut skipped = 0;
    loop {
        let j = planner
            .plan_until(&ep.snapshot, &w, &RefineConfig::default(), Instant::now() + ms(200.0), &mut times)
            .unwrap();
        if j.trajectory.status != RefinementStatus::NoTime {
            break;
        }
        skipped += 1;
        assert!(skipped <= 54, "the trajectory stage was not tried again");
    }
    assert!(skipped >= 27, "skipped only {skipped} cycles: the slow set-up was forgotten at once");
}
