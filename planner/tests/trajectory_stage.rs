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
    for f in scenarios::ngsim_files() {
        for ep in commonroad::load(&f).unwrap() {
            let j = plan(&planner, &ep, &cfg);
            check_safe(&ep.name, &j.trajectory, &cfg);
            n += 1;
            refined += usize::from(j.trajectory.status.refined());
            infeasible += usize::from(j.behaviour.status == PlanStatus::NoFeasibleCandidate);
        }
    }
    eprintln!("{n} episodes, {refined} refined, {infeasible} without a feasible candidate");
    assert!(n > 500, "{n} episodes");
    assert!(infeasible > 0, "the fallback for when nothing is feasible is exercised");
    assert!(refined * 10 >= n * 8, "only {refined} of {n} refined");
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
