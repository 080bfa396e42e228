//! The trajectory stage on the synthetic suite and on NGSIM episodes: it never returns anything
//! worse than the behaviour stage's choice, keeps obstacles on their sides, and smooths.

use ipc_types::{EgoState, PlanStatus, RefinementStatus, SubCost};
use planner::config::VehicleLimits;
use planner::costs::sum_over_time;
use planner::trajectory::dynamics::{self, rollout};
use planner::trajectory::objective::Problem;
use planner::trajectory::{RefineConfig, TrajectoryPlan};
use planner::{JointPlan, Planner, PlannerConfig, Prepared, TENSOR_LEN, Weights};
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

/// Both stages on `ep`, with what they were prepared from.
struct Planned {
    prepared: Prepared,
    joint: JointPlan,
}

fn plan(planner: &Planner, ep: &Episode, cfg: &RefineConfig) -> Planned {
    let prepared = planner.prepare(&ep.snapshot).unwrap();
    let joint = prepared.plan_joint(&weights(), cfg).unwrap();
    Planned { prepared, joint }
}

const OVERLAP: [SubCost; 3] = [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist];

/// Whether every state after the first is within the vehicle's limits, moving forwards:
/// written out here rather than asked of the planner.
fn drivable(states: &[EgoState], lim: &VehicleLimits) -> bool {
    states.iter().skip(1).all(|s| {
        s.a <= lim.max_acceleration + 1e-9
            && s.a >= -lim.max_deceleration - 1e-9
            && s.kappa.abs() <= lim.max_curvature + 1e-12
            && s.kappa_dot.abs() <= lim.max_curvature_rate + 1e-12
            && (s.v * s.v * s.kappa).abs() <= lim.max_lateral_acceleration + 1e-9
            && s.v >= -1e-3
    })
}

/// What must hold of every answer, refined or not, recomputed here from the returned states and
/// from `τ*`'s (not read off the metrics the stage decided by): neither cost rises, no new
/// overlap, the side assignments hold within the tolerance, and no limit breaks that `τ*` kept.
fn check_safe(name: &str, p: &Planned, cfg: &RefineConfig) {
    let (prepared, tau, t) = (&p.prepared, &p.joint.behaviour, &p.joint.trajectory);
    let w = weights();
    let b = tau.id.behaviour;
    assert_eq!(t.trajectory.len(), 101, "{name}");
    if !t.status.refined() {
        assert_eq!(t.trajectory, tau.trajectory, "{name}: an unrefined answer is τ* itself");
    }
    // The behaviour stage's cost, and overlap, of both trajectories: costed again.
    let (ret, _) = prepared.cost_states(b, &t.trajectory).unwrap_or_else(|e| panic!("{name}: {e}"));
    let (star, _) = prepared.cost_states(b, &tau.trajectory).unwrap();
    let (f_ret, f_star) = (w.dot(b.index(), &ret), w.dot(b.index(), &star));
    assert!(f_ret <= f_star + 1e-9 * f_star.abs().max(1.0), "{name}: behaviour-stage cost rose {f_star} → {f_ret}");
    let overlap = |t: &[f64; TENSOR_LEN]| OVERLAP.iter().map(|k| sum_over_time(t)[k.index()]).sum::<f64>();
    if overlap(&star) == 0.0 {
        assert_eq!(overlap(&ret), 0.0, "{name}: refinement made an overlap");
    }
    for (a, c) in t.tensor.iter().zip(ret.iter()) {
        assert!((a - c).abs() <= 1e-9 * c.abs().max(1.0), "{name}: the reported tensor is not the returned one's");
    }
    // The continuous cost and the side assignments, from a problem built afresh around τ*.
    let pb = Problem::around(prepared, tau, &w).unwrap();
    let xs = |s: &[EgoState]| s.iter().map(dynamics::state_of).collect::<Vec<_>>();
    let (x_ret, x_star) = (xs(&t.trajectory), xs(&tau.trajectory));
    let (c_ret, c_star) = (w.dot(b.index(), &pb.tensor(&x_ret)), w.dot(b.index(), &pb.tensor(&x_star)));
    assert!(c_ret <= c_star + 1e-9 * c_star.abs().max(1.0), "{name}: continuous cost rose {c_star} → {c_ret}");
    let (side_ret, side_star) = (pb.side_violation(&x_ret), pb.side_violation(&x_star));
    assert!(side_ret <= side_star.max(0.0) + cfg.side_tolerance, "{name}: side violated by {side_ret} m");
    let lim = &prepared.config().limits;
    if drivable(&tau.trajectory, lim) {
        assert!(drivable(&t.trajectory, lim), "{name}: a vehicle limit is broken");
    }
    if t.status.refined() {
        // The returned states are the rollout of the returned controls.
        let states = rollout(&x_ret[0], &t.controls, 0.1);
        for (a, b) in states.iter().zip(&t.trajectory) {
            assert!((a[0] - b.x).abs() < 1e-9 && (a[1] - b.y).abs() < 1e-9, "{name}");
        }
    }
}

#[test]
fn refinement_is_safe_and_lowers_cost_jerk_and_lateral_acceleration() {
    // Mean |jerk| over all episodes; mean |lateral acceleration| where τ* is clear.
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let cfg = RefineConfig::default();
    let eps = episodes();
    let (mut refined, mut lowered) = (0, 0);
    let (mut jerk, mut lat, mut lat_clear, mut clear) = ([0.0; 2], [0.0; 2], [0.0; 2], 0);
    for ep in &eps {
        let p = plan(&planner, ep, &cfg);
        check_safe(&ep.name, &p, &cfg);
        let t = &p.joint.trajectory;
        if !in_conflict(&p) {
            clear += 1;
            lat_clear[0] += t.coarse.mean_abs_lateral_acceleration;
            lat_clear[1] += t.returned().mean_abs_lateral_acceleration;
        }
        if t.status.refined() {
            refined += 1;
            if t.refined.cost < t.coarse.cost {
                lowered += 1;
            }
        }
        let fin = t.returned();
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
        "{} episodes, {refined} refined, {lowered} lowered; mean jerk {:.3} → {:.3}, lat {:.3} → {:.3}; \
         {clear} with τ* clear: lat {:.3} → {:.3}",
        eps.len(),
        jerk[0] / n,
        jerk[1] / n,
        lat[0] / n,
        lat[1] / n,
        lat_clear[0] / clear as f64,
        lat_clear[1] / clear as f64
    );
    assert!(refined as f64 >= 0.9 * n, "only {refined} of {n} refined");
    assert!(lowered == refined, "a refined trajectory did not lower the cost");
    assert!(jerk[1] < jerk[0], "mean |jerk| {:.3} → {:.3}", jerk[0] / n, jerk[1] / n);
    // Where τ* is in conflict with the (non-reactive) traffic, refinement may spend lateral
    // comfort on clearance (see `in_conflict`); where it is clear, it must smooth.
    assert!(clear * 3 >= eps.len(), "{clear} of {} with τ* clear", eps.len());
    assert!(lat_clear[1] < lat_clear[0], "mean |lateral acceleration| where τ* is clear {:?}", lat_clear);
}

/// Whether the obstacle terms (overlap, safety distance, headway) are over half of `τ*`'s
/// positive weighted cost: there refinement buys clearance, with comfort if need be.
fn in_conflict(p: &Planned) -> bool {
    let b = p.joint.behaviour.id.behaviour;
    let weighted = weights().weighted_sub_costs(b.index(), &p.joint.behaviour.tensor);
    let safety = [
        SubCost::OverlapVehicle,
        SubCost::OverlapPedestrian,
        SubCost::OverlapCyclist,
        SubCost::DistanceVehicle,
        SubCost::DistancePedestrian,
        SubCost::DistanceCyclist,
        SubCost::Headway,
    ];
    let positive: f64 = weighted.iter().filter(|v| **v > 0.0).sum();
    safety.iter().map(|k| weighted[k.index()]).sum::<f64>() > 0.5 * positive
}

/// Every recorded vehicle of every shipped NGSIM file (537 episodes), both stages: no error,
/// and every answer passes the safety checks, including where nothing is feasible (first
/// recorded steps). Refinement
/// lowers mean |jerk| over all of them, and both mean |jerk| and |lateral acceleration| where
/// `τ*` is clear of the recorded traffic; where it is in conflict with it (the traffic does not
/// react, and in dense US-101 queues recorded headways are shorter than the hand-set rule
/// wants), refinement may spend lateral comfort on clearance, so comfort is not asserted there.
#[test]
fn every_ngsim_episode_plans_safely() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let cfg = RefineConfig::default();
    let (mut n, mut refined, mut infeasible, mut clear) = (0, 0, 0, 0);
    let (mut jerk, mut lat) = ([0.0; 2], [0.0; 2]);
    let (mut jerk_clear, mut lat_clear) = ([0.0; 2], [0.0; 2]);
    for f in scenarios::ngsim_files() {
        for ep in commonroad::load(&f).unwrap() {
            let p = plan(&planner, &ep, &cfg);
            check_safe(&ep.name, &p, &cfg);
            let (j, t) = (&p.joint, &p.joint.trajectory);
            n += 1;
            refined += usize::from(t.status.refined());
            infeasible += usize::from(j.behaviour.status == PlanStatus::NoFeasibleCandidate);
            let fin = t.returned();
            let (dj, dl) = (
                [t.coarse.mean_abs_jerk, fin.mean_abs_jerk],
                [t.coarse.mean_abs_lateral_acceleration, fin.mean_abs_lateral_acceleration],
            );
            for i in 0..2 {
                jerk[i] += dj[i];
                lat[i] += dl[i];
            }
            if !in_conflict(&p) {
                clear += 1;
                for i in 0..2 {
                    jerk_clear[i] += dj[i];
                    lat_clear[i] += dl[i];
                }
            }
        }
    }
    let (m, c) = (n as f64, clear as f64);
    eprintln!(
        "{n} episodes, {refined} refined, {infeasible} without a feasible candidate; mean |jerk| {:.3} → {:.3}, \
         |lateral acceleration| {:.3} → {:.3}; {clear} with τ* clear: {:.3} → {:.3}, {:.3} → {:.3}",
        jerk[0] / m,
        jerk[1] / m,
        lat[0] / m,
        lat[1] / m,
        jerk_clear[0] / c,
        jerk_clear[1] / c,
        lat_clear[0] / c,
        lat_clear[1] / c
    );
    // A vehicle's first recorded step (its state estimated from one side only) is where
    // nothing may be feasible: the fallback's answers must be safe too.
    for f in scenarios::ngsim_files().iter().take(8) {
        let rec = commonroad::Recording::load(f).unwrap();
        for (id, _) in rec.vehicles() {
            let Some(ep) = rec.episode(id, 0) else { continue };
            let p = plan(&planner, &ep, &cfg);
            if p.joint.behaviour.status == PlanStatus::NoFeasibleCandidate {
                check_safe(&ep.name, &p, &cfg);
                infeasible += 1;
            }
        }
    }
    eprintln!("{infeasible} first-step episodes without a feasible candidate");
    assert!(n > 500, "{n} episodes");
    assert!(infeasible > 0, "the fallback for when nothing is feasible is exercised");
    assert!(refined * 10 >= n * 9, "only {refined} of {n} refined");
    assert!(jerk[1] < jerk[0], "mean |jerk| rose over the NGSIM episodes: {:.3} → {:.3}", jerk[0] / m, jerk[1] / m);
    assert!(clear * 5 >= n, "{clear} of {n} with τ* clear: the group is not a corner");
    assert!(jerk_clear[1] < jerk_clear[0], "mean |jerk| rose where τ* is clear");
    assert!(lat_clear[1] < lat_clear[0], "mean |lateral acceleration| rose where τ* is clear");
}

/// NGSIM episodes where the optimum of `f` lies past a side assignment by more than the
/// tolerance: without raising the side penalty the refinement can only fall back to an iterate
/// from before it went past (or to `τ*`); with it, it converges within the tolerance, lower.
#[test]
fn raising_the_side_penalty_keeps_refinements_within_their_sides() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    // Three of the 31 such episodes among the shipped files' (found by a scan of them all).
    for (file, vehicle) in [("USA_US101-10_1_T-1", 557), ("USA_US101-11_1_T-1", 117), ("USA_US101-14_1_T-1", 34)] {
        let path = scenarios::ngsim_dir().join(format!("{file}.xml.gz"));
        let eps = commonroad::load(&path).unwrap();
        let name = format!("{file}/vehicle-{vehicle}@{}", commonroad::START);
        let ep = eps.iter().find(|e| e.name == name).unwrap();
        let loose = RefineConfig { side_tightenings: 0, ..RefineConfig::default() };
        let l = plan(&planner, ep, &loose);
        check_safe(&ep.name, &l, &loose);
        let l = l.joint.trajectory;
        let cfg = RefineConfig::default();
        let t = plan(&planner, ep, &cfg);
        check_safe(&ep.name, &t, &cfg);
        let t = t.joint.trajectory;
        let returned = |t: &TrajectoryPlan| t.returned().cost;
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
            let p = plan(&planner, &ep, &cfg);
            check_safe(&ep.name, &p, &cfg);
            let j = &p.joint;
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
                let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
                pool.install(|| plan(&planner, ep, &cfg).joint)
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
    let mut w = weights();
    w.version = 3;
    let j = planner.plan_joint(&ep.snapshot, &w, &RefineConfig::default()).unwrap();
    let wire = j.to_wire(7);
    assert_eq!(wire.sequence, 7);
    assert_eq!(wire.weights_version, 3, "the version of the weights the plan was made with");
    assert_eq!(wire.refinement().unwrap(), j.trajectory.status);
    assert_eq!(wire.status().unwrap(), PlanStatus::Ok);
    assert_eq!(wire.coarse_cost, j.behaviour.total);
    let total = w.dot(j.behaviour.id.behaviour.index(), &j.trajectory.tensor);
    assert!((wire.total_cost - total).abs() <= 1e-9 * total.abs(), "{} vs {total}", wire.total_cost);
    assert!(wire.total_cost <= wire.coarse_cost);
    assert_eq!(wire.trajectory.as_slice(), j.trajectory.trajectory.as_slice());
    assert!(wire.timings.trajectory_us > 0.0);
}

/// The wire status describes the trajectory that is sent, not `τ*`: colliding exactly when the
/// sent trajectory overlaps an obstacle (costed again here), so a refinement that clears `τ*`'s
/// overlap is published as feasible.
#[test]
fn the_wire_status_is_the_sent_trajectorys() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let w = weights();
    let (mut cleared, mut colliding) = (0, 0);
    for f in scenarios::ngsim_files().iter().take(10) {
        for ep in commonroad::load(f).unwrap() {
            let p = plan(&planner, &ep, &RefineConfig::default());
            let wire = p.joint.to_wire(1);
            let b = p.joint.behaviour.id.behaviour;
            let (sent, _) = p.prepared.cost_states(b, wire.trajectory.as_slice()).unwrap();
            let overlap: f64 = OVERLAP.iter().map(|k| sum_over_time(&sent)[k.index()]).sum();
            let status = wire.status().unwrap();
            assert_eq!(status == PlanStatus::Colliding, overlap > 0.0, "{}: {status:?}, overlap {overlap}", ep.name);
            if p.joint.behaviour.status == PlanStatus::Colliding {
                colliding += 1;
                cleared += usize::from(status == PlanStatus::Ok);
            }
            assert!((wire.total_cost - w.dot(b.index(), &sent)).abs() <= 1e-9 * wire.total_cost.abs().max(1.0));
        }
    }
    eprintln!("{colliding} episodes with a colliding τ*, {cleared} cleared by refinement");
    assert!(cleared > 0, "no refinement cleared an overlap: the case is not exercised");
}
