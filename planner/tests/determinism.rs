//! The argmin is the brute-force minimum, and neither the bound nor the thread count changes it.

use ipc_types::PlanStatus;
use planner::{Planner, PlannerConfig, PruneMode, WeightLayout, Weights};
use scenarios::synthetic;

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap()
}

/// The hand-set weights, and per-entry perturbations of them in the finest layout (as a
/// learner would make): the bounds and the screening order must hold for any positive weights.
fn weight_sets() -> Vec<Weights> {
    let base = Weights::hand_set().expand_to(WeightLayout::PerBehaviourTime).unwrap();
    let mut sets = vec![Weights::hand_set()];
    for seed in 1..=2u64 {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let params: Vec<f64> = base
            .parameters()
            .iter()
            .map(|w| {
                // xorshift: a fixed, dependency-free sequence; factors in [e^-1, e^1].
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                w * (2.0 * u - 1.0).exp()
            })
            .collect();
        sets.push(Weights::from_parameters(WeightLayout::PerBehaviourTime, &params).unwrap());
    }
    sets
}

#[test]
fn argmin_equals_the_brute_force_minimum() {
    for weights in weight_sets() {
        argmin_is_brute_force(&weights);
    }
}

fn argmin_is_brute_force(weights: &Weights) {
    for ep in synthetic::suite(1) {
        let planner = Planner::new(PlannerConfig::default()).unwrap();
        let prepared = planner.prepare(&ep.snapshot).unwrap();
        let plan = prepared.argmin(weights).unwrap();
        let all = prepared.all_costs();
        let brute = (0..all.ids.len())
            .filter(|&i| all.feasible[i])
            .map(|i| {
                let b = all.ids[i].behaviour.index();
                (weights.behaviour(b).iter().zip(all.tensor(i)).map(|(w, c)| w * c).sum::<f64>(), all.ids[i])
            })
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .unwrap();
        assert_eq!(plan.id, brute.1, "{}", ep.name);
        assert!((plan.total - brute.0).abs() <= 1e-9 * brute.0.abs().max(1.0), "{}", ep.name);
    }
}

#[test]
fn same_plan_for_any_thread_count_and_with_or_without_bounds() {
    let weights = Weights::hand_set();
    let unbounded = PlannerConfig { branch_and_bound: false, ..PlannerConfig::default() };
    let mut cost_all = unbounded.clone();
    cost_all.prune = PruneMode::CostAll;
    for ep in synthetic::suite(2) {
        let mut plans = Vec::new();
        for threads in [1, 2, 3] {
            for cfg in [PlannerConfig::default(), unbounded.clone(), cost_all.clone()] {
                let planner = Planner::new(cfg).unwrap();
                plans.push(pool(threads).install(|| planner.plan(&ep.snapshot, &weights).unwrap()));
            }
        }
        for p in &plans[1..] {
            assert_eq!(p.id, plans[0].id, "{}", ep.name);
            assert_eq!(p.total.to_bits(), plans[0].total.to_bits(), "{}", ep.name);
            assert_eq!(p.trajectory, plans[0].trajectory, "{}", ep.name);
        }
    }
}

/// `speed_limit_drop` seed 2 has two candidates whose totals tie to the bit; the bounded search
/// must return the lower id whichever thread costs which first (it did not in ~1 run of 70 on 2
/// threads when a bound rounded an ulp above the tie).
#[test]
fn bit_for_bit_ties_go_to_the_lowest_id_on_every_run() {
    let weights = Weights::hand_set();
    let ep = synthetic::family("speed_limit_drop", 2).unwrap();
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let want = pool(1).install(|| planner.plan(&ep.snapshot, &weights).unwrap()).id;
    for threads in [2, 3] {
        let pool = pool(threads);
        for run in 0..150 {
            let got = pool.install(|| planner.plan(&ep.snapshot, &weights).unwrap()).id;
            assert_eq!(got, want, "{threads} threads, run {run}");
        }
    }
}

#[test]
fn the_wire_plan_carries_behaviour_costs_and_trajectory() {
    let ep = synthetic::family("overtake_slow", 0).unwrap();
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut weights = Weights::hand_set();
    weights.version = 7;
    let plan = planner.plan(&ep.snapshot, &weights).unwrap();
    let wire = plan.to_wire(ep.snapshot.sequence);
    assert_eq!(wire.behaviour(), Ok(plan.id.behaviour));
    assert_eq!(wire.status(), Ok(plan.status));
    assert_eq!(wire.weights_version, 7, "the version of the weights the plan was made with");
    assert_eq!(wire.total_cost, plan.total);
    assert_eq!(wire.sub_costs, plan.sub_costs);
    assert_eq!(wire.trajectory.as_slice(), &plan.trajectory[..]);
    assert_eq!(wire.candidates_evaluated as usize, plan.candidates);
    // The total is the weighted sum of the tensor, and the sub-costs are its sums over time.
    let w = Weights::hand_set();
    let total: f64 = w.behaviour(plan.id.behaviour.index()).iter().zip(plan.tensor.iter()).map(|(a, b)| a * b).sum();
    assert!((total - plan.total).abs() <= 1e-9 * total.abs().max(1.0));
    let summed: f64 = plan.sub_costs.iter().zip(0..).map(|(c, k)| c * w.get(plan.id.behaviour.index(), k, 0)).sum();
    assert!((summed - plan.total).abs() <= 1e-9 * summed.abs().max(1.0), "global weights: Σ_k w_k c_k = f");
}

/// Where no candidate is feasible (recorded NGSIM states whose every continuation breaks a
/// limit: a vehicle's first recorded step, where its state is estimated from one side only), the
/// plan is the least-cost candidate of all, says so, and is the same with or without the bounds
/// and on any thread count.
#[test]
fn with_nothing_feasible_the_least_cost_candidate_is_returned() {
    let weights = Weights::hand_set();
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut found = 0;
    for f in scenarios::ngsim_files().iter().take(8) {
        let rec = scenarios::commonroad::Recording::load(f).unwrap();
        for (id, _) in rec.vehicles() {
            let Some(ep) = rec.episode(id, 0) else { continue };
            let Ok(p) = planner.plan(&ep.snapshot, &weights) else { continue };
            if p.status != PlanStatus::NoFeasibleCandidate || found >= 3 {
                continue;
            }
            found += 1;
            let mut plans = Vec::new();
            for threads in [1, 2] {
                for bound in [false, true] {
                    let cfg = PlannerConfig { branch_and_bound: bound, ..PlannerConfig::default() };
                    let prepared = Planner::new(cfg).unwrap().prepare(&ep.snapshot).unwrap();
                    let plan = pool(threads).install(|| prepared.argmin(&weights).unwrap());
                    assert_eq!(plan.status, PlanStatus::NoFeasibleCandidate, "{}", ep.name);
                    let all = prepared.all_costs();
                    assert!(all.feasible.iter().all(|f| !f), "{}", ep.name);
                    let brute = (0..all.ids.len())
                        .map(|i| {
                            let b = all.ids[i].behaviour.index();
                            (
                                weights.behaviour(b).iter().zip(all.tensor(i)).map(|(w, c)| w * c).sum::<f64>(),
                                all.ids[i],
                            )
                        })
                        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                        .unwrap();
                    assert_eq!(plan.id, brute.1, "{} (bound {bound}, {threads} threads)", ep.name);
                    plans.push(plan);
                }
            }
            for p in &plans[1..] {
                assert_eq!(p.id, plans[0].id, "{}", ep.name);
                assert_eq!(p.total.to_bits(), plans[0].total.to_bits(), "{}", ep.name);
            }
        }
    }
    assert!(found > 0, "no episode without a feasible candidate: the test tests nothing");
}
