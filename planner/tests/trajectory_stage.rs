//! The trajectory stage on the synthetic suite and on NGSIM episodes: it never returns anything
//! worse than the behaviour stage's choice, keeps obstacles on their sides, and smooths.

use ipc_types::{PlanStatus, RefinementStatus};
use planner::trajectory::dynamics::{self, rollout};
use planner::trajectory::{RefineConfig, TrajectoryPlan};
use planner::{JointPlan, Planner, PlannerConfig, Weights};
use scenarios::{Episode, commonroad, synthetic};

fn episodes() -> Vec<Episode> {
    let mut eps: Vec<Episode> = (0..3).flat_map(synthetic::suite).collect();
    for f in scenarios::ngsim_files().iter().take(6) {
        eps.extend(commonroad::load(f).unwrap().into_iter().step_by(9));
    }
    eps
}

fn weights() -> Weights {
    let mut p = [0.0; 30];
    for k in ipc_types::SubCost::ALL {
        p[k.index()] = planner::weights::default_weight(k);
    }
    Weights::global(&p).unwrap()
}

fn plan(planner: &Planner, ep: &Episode, cfg: &RefineConfig) -> JointPlan {
    planner.plan_joint(&ep.snapshot, &weights(), cfg).unwrap()
}

/// What must hold of every answer, refined or not.
fn check_safe(name: &str, t: &TrajectoryPlan, cfg: &RefineConfig) {
    let fin = if t.status.refined() { &t.refined } else { &t.coarse };
    assert!(fin.cost <= t.coarse.cost, "{name}: continuous cost rose {} → {}", t.coarse.cost, fin.cost);
    assert!(fin.behaviour_cost <= t.coarse.behaviour_cost, "{name}: behaviour-stage cost rose");
    if t.coarse.overlap == 0.0 {
        assert_eq!(fin.overlap, 0.0, "{name}: refinement made an overlap");
    }
    assert!(
        fin.side_violation <= t.coarse.side_violation.max(0.0) + cfg.side_tolerance,
        "{name}: side violated by {} m",
        fin.side_violation
    );
    if t.coarse.within_limits {
        assert!(fin.within_limits, "{name}: a vehicle limit is broken");
    }
    assert_eq!(t.trajectory.len(), 101, "{name}");
    if t.status.refined() {
        // The returned states are the rollout of the returned controls.
        let x0 = dynamics::state_of(&t.trajectory[0]);
        let states = rollout(&x0, &t.controls, 0.1);
        for (a, b) in states.iter().zip(&t.trajectory) {
            assert!((a[0] - b.x).abs() < 1e-9 && (a[1] - b.y).abs() < 1e-9, "{name}");
        }
    }
}

#[test]
fn refinement_is_safe_and_lowers_cost_jerk_and_lateral_acceleration() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let cfg = RefineConfig::default();
    let eps = episodes();
    let (mut refined, mut lowered) = (0, 0);
    let (mut jerk, mut lat) = ([0.0; 2], [0.0; 2]);
    for ep in &eps {
        let j = plan(&planner, ep, &cfg);
        let t = &j.trajectory;
        check_safe(&ep.name, t, &cfg);
        if t.status.refined() {
            refined += 1;
            if t.refined.cost < t.coarse.cost {
                lowered += 1;
            }
        }
        let fin = if t.status.refined() { &t.refined } else { &t.coarse };
        jerk[0] += t.coarse.mean_abs_jerk;
        jerk[1] += fin.mean_abs_jerk;
        lat[0] += t.coarse.mean_abs_lateral_acceleration;
        lat[1] += fin.mean_abs_lateral_acceleration;
        eprintln!(
            "{:40} {:18} cost {:9.2} → {:9.2}  jerk {:.3} → {:.3}  lat {:.3} → {:.3}",
            ep.name,
            t.status.name(),
            t.coarse.cost,
            fin.cost,
            t.coarse.mean_abs_jerk,
            fin.mean_abs_jerk,
            t.coarse.mean_abs_lateral_acceleration,
            fin.mean_abs_lateral_acceleration
        );
    }
    let n = eps.len() as f64;
    eprintln!(
        "{} episodes, {refined} refined, {lowered} lowered; mean jerk {:.3} → {:.3}, lat {:.3} → {:.3}",
        eps.len(),
        jerk[0] / n,
        jerk[1] / n,
        lat[0] / n,
        lat[1] / n
    );
    assert!(refined as f64 >= 0.9 * n, "only {refined} of {n} refined");
    assert!(lowered == refined, "a refined trajectory did not lower the cost");
    assert!(jerk[1] < jerk[0], "mean |jerk| {:.3} → {:.3}", jerk[0] / n, jerk[1] / n);
    assert!(lat[1] < lat[0], "mean |lateral acceleration| {:.3} → {:.3}", lat[0] / n, lat[1] / n);
}

/// Every recorded vehicle of every shipped NGSIM file (578 episodes), both stages: no error,
/// and every answer passes the safety checks, including where nothing is feasible.
#[test]
fn every_ngsim_episode_plans_safely() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let cfg = RefineConfig::default();
    let (mut n, mut refined, mut infeasible) = (0, 0, 0);
    let (mut jerk, mut lat) = ([0.0; 2], [0.0; 2]);
    for f in scenarios::ngsim_files() {
        for ep in commonroad::load(&f).unwrap() {
            let j = plan(&planner, &ep, &cfg);
            let t = &j.trajectory;
            check_safe(&ep.name, t, &cfg);
            n += 1;
            refined += usize::from(t.status.refined());
            infeasible += usize::from(j.behaviour.status == PlanStatus::NoFeasibleCandidate);
            let fin = if t.status.refined() { &t.refined } else { &t.coarse };
            jerk[0] += t.coarse.mean_abs_jerk;
            jerk[1] += fin.mean_abs_jerk;
            lat[0] += t.coarse.mean_abs_lateral_acceleration;
            lat[1] += fin.mean_abs_lateral_acceleration;
        }
    }
    let m = n as f64;
    eprintln!(
        "{n} episodes, {refined} refined, {infeasible} without a feasible candidate; mean |jerk| {:.3} → {:.3}, \
         |lateral acceleration| {:.3} → {:.3}",
        jerk[0] / m,
        jerk[1] / m,
        lat[0] / m,
        lat[1] / m
    );
    assert!(n > 500, "{n} episodes");
    assert!(infeasible > 0, "the fallback for when nothing is feasible is exercised");
    // 560 of 578 with the hand-set weights.
    assert!(refined * 10 >= n * 9, "only {refined} of {n} refined");
    assert!(jerk[1] < jerk[0], "mean |jerk| rose over the NGSIM episodes: {:.3} → {:.3}", jerk[0] / m, jerk[1] / m);
    assert!(lat[1] < lat[0], "mean |lateral acceleration| rose: {:.3} → {:.3}", lat[0] / m, lat[1] / m);
}

/// NGSIM episodes where the optimum of `f` lies past a side assignment by more than the
/// tolerance: without raising the side penalty the refinement can only fall back to an iterate
/// from before it went past (or to `τ*`); with it, it converges within the tolerance, lower.
#[test]
fn raising_the_side_penalty_keeps_refinements_within_their_sides() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    for (file, vehicle) in [("USA_US101-20_1_T-1", 484), ("USA_US101-26_1_T-1", 21), ("USA_US101-6_1_T-1", 408)] {
        let path = scenarios::ngsim_dir().join(format!("{file}.xml.gz"));
        let eps = commonroad::load(&path).unwrap();
        let ep = eps.iter().find(|e| e.name == format!("{file}/vehicle-{vehicle}")).unwrap();
        let loose = RefineConfig { side_tightenings: 0, ..RefineConfig::default() };
        let l = plan(&planner, ep, &loose).trajectory;
        check_safe(&ep.name, &l, &loose);
        let cfg = RefineConfig::default();
        let t = plan(&planner, ep, &cfg).trajectory;
        check_safe(&ep.name, &t, &cfg);
        let returned = |t: &TrajectoryPlan| if t.status.refined() { t.refined.cost } else { t.coarse.cost };
        eprintln!("{}: {:?} {:.1}, tightened {:?} {:.1}", ep.name, l.status, returned(&l), t.status, returned(&t));
        assert!(
            matches!(
                l.status,
                RefinementStatus::EarlierIterate | RefinementStatus::RejectedObstacle | RefinementStatus::RejectedCost
            ),
            "{}: {:?}",
            ep.name,
            l.status
        );
        assert_eq!(t.status, RefinementStatus::Converged, "{}", ep.name);
        assert!(t.side_tightenings > 0 && l.side_tightenings == 0, "{}", ep.name);
        assert!(returned(&t) < returned(&l), "{}", ep.name);
    }
}

#[test]
fn any_budget_gives_a_safe_answer() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    for us in [0, 100, 500, 2000] {
        let cfg = RefineConfig { budget: Some(std::time::Duration::from_micros(us)), ..RefineConfig::default() };
        for ep in synthetic::suite(0) {
            let j = plan(&planner, &ep, &cfg);
            check_safe(&ep.name, &j.trajectory, &cfg);
            if us == 0 {
                assert!(
                    !j.trajectory.status.refined() || j.trajectory.status == RefinementStatus::Budget,
                    "{}",
                    ep.name
                );
            }
        }
    }
}

#[test]
fn the_joint_plan_is_deterministic_whatever_the_thread_count() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let cfg = RefineConfig::default();
    for ep in synthetic::suite(1).iter().take(5) {
        let runs: Vec<JointPlan> = [1, 2, 3]
            .iter()
            .map(|&n| {
                rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| plan(&planner, ep, &cfg))
            })
            .collect();
        for r in &runs[1..] {
            assert_eq!(r.trajectory.trajectory, runs[0].trajectory.trajectory, "{}", ep.name);
            assert_eq!(r.trajectory.status, runs[0].trajectory.status, "{}", ep.name);
        }
    }
}

#[test]
fn the_wire_plan_carries_the_refined_trajectory_and_both_costs() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let ep = synthetic::family("overtake_slow", 0).unwrap();
    let w = weights();
    let j = plan(&planner, &ep, &RefineConfig::default());
    let wire = j.to_wire(7, 3, &w);
    assert_eq!(wire.refinement().unwrap(), j.trajectory.status);
    assert_eq!(wire.status().unwrap(), PlanStatus::Ok);
    assert_eq!(wire.coarse_cost, j.behaviour.total);
    assert!(wire.total_cost <= wire.coarse_cost);
    assert_eq!(wire.trajectory.as_slice(), j.trajectory.trajectory.as_slice());
    assert!(wire.timings.trajectory_us > 0.0);
}
