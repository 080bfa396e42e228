//! The trajectory stage's derivatives against central finite differences, on random controls
//! around the behaviour stage's choice in several synthetic scenarios, near obstacles too.

use ipc_types::SubCost;
use planner::trajectory::adjoint::{self, Gradient, hvp, weight_jacobian};
use planner::trajectory::dynamics::controls_from;
use planner::trajectory::objective::Problem;
use planner::{Planner, PlannerConfig, WeightLayout, Weights};
use scenarios::synthetic;

/// Deterministic noise in [-1, 1].
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Scenarios with obstacles close to the chosen trajectory.
const SCENES: [&str; 5] = ["cyclist_nudge", "overtake_slow", "cut_in", "lead_vehicle", "crosswalk_pedestrian"];

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    num / den.max(1e-12)
}

/// Scenes where pushing the SDV on (more jerk than `τ*`'s) drives it into the terms a careful
/// plan keeps at zero: past stopping points, over a limit before a zone, past a lane end, too
/// fast on a curve, into a leader's or a pedestrian's side.
const PUSHED: [(&str, f64); 9] = [
    ("red_light", 1.5),
    ("stop_sign", 1.5),
    ("crossing_vehicle", 1.5),
    ("crosswalk_pedestrian", 2.0),
    ("speed_limit_drop", 1.0),
    ("dead_end", -1.0),
    ("curved_road", 2.0),
    ("lead_vehicle", 3.0),
    ("cut_in", 2.0),
];

/// Runs `check` on each scene with a few random control perturbations of `τ*`'s controls, and
/// on the pushed scenes with `τ*`'s controls plus a jerk push over the first 2 s.
fn for_each_case(mut check: impl FnMut(&str, &Problem, &[[f64; 2]])) {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let weights = Weights::hand_set();
    let mut rng = Lcg(7);
    let around = |name: &str| {
        let ep = synthetic::family(name, 0).unwrap();
        let prepared = planner.prepare(&ep.snapshot).unwrap();
        let plan = prepared.argmin(&weights).unwrap();
        (prepared, plan)
    };
    for name in SCENES {
        let (prepared, plan) = around(name);
        let pb = Problem::around(&prepared, &plan, &weights).unwrap();
        let u0 = controls_from(&plan.trajectory, 0.1);
        for _ in 0..3 {
            let u: Vec<[f64; 2]> = u0.iter().map(|c| [c[0] + 0.3 * rng.next(), c[1] + 2e-4 * rng.next()]).collect();
            check(name, &pb, &u);
        }
    }
    for (name, push) in PUSHED {
        let (prepared, plan) = around(name);
        let pb = Problem::around(&prepared, &plan, &weights).unwrap();
        let u: Vec<[f64; 2]> = controls_from(&plan.trajectory, 0.1)
            .iter()
            .enumerate()
            .map(|(i, c)| [c[0] + if i < 20 { push } else { 0.0 } + 0.1 * rng.next(), c[1] + 1e-5 * rng.next()])
            .collect();
        check(&format!("{name} pushed"), &pb, &u);
    }
}

/// The step for each control: jerk is O(1) m/s³, wrench O(1e-3) 1/(m·s²).
fn step_for(j: usize) -> f64 {
    if j.is_multiple_of(2) { 1e-4 } else { 1e-7 }
}

#[test]
fn gradient_matches_central_differences() {
    let mut near_obstacles = 0;
    for_each_case(|name, pb, u| {
        let mut ws = Gradient::<f64>::new();
        let mut g = vec![[0.0; 2]; u.len()];
        let f = ws.value_grad(pb, u, &mut g);
        assert!((f - ws.value(pb, u)).abs() <= 1e-12 * f.abs().max(1.0));
        let (t, _) = adjoint::tensor(pb, u);
        let obstacle: f64 = [
            SubCost::DistanceVehicle,
            SubCost::DistanceCyclist,
            SubCost::DistancePedestrian,
            SubCost::OverlapVehicle,
            SubCost::OverlapCyclist,
            SubCost::OverlapPedestrian,
        ]
        .iter()
        .map(|k| (0..21).map(|b| t[planner::weights::tensor_index(k.index(), b)]).sum::<f64>())
        .sum();
        if obstacle > 0.0 {
            near_obstacles += 1;
        }
        let flat: Vec<f64> = g.iter().flatten().copied().collect();
        let mut fd = vec![0.0; flat.len()];
        for (j, o) in fd.iter_mut().enumerate() {
            let h = step_for(j);
            let mut up = u.to_vec();
            up[j / 2][j % 2] += h;
            let mut dn = u.to_vec();
            dn[j / 2][j % 2] -= h;
            *o = (ws.value(pb, &up) - ws.value(pb, &dn)) / (2.0 * h);
        }
        let e = relative_error(&flat, &fd);
        eprintln!("gradient {name}: relative error {e:.1e}");
        assert!(e <= 1e-5, "{name}: relative error {e:e}");
    });
    assert!(near_obstacles >= 3, "only {near_obstacles} cases had obstacle costs");
}

#[test]
fn hessian_vector_product_matches_differences_of_gradients() {
    let mut rng = Lcg(99);
    for_each_case(|name, pb, u| {
        let v: Vec<[f64; 2]> = u.iter().map(|_| [rng.next(), 1e-3 * rng.next()]).collect();
        let (g, hv) = hvp(pb, u, &v);
        let mut ws = Gradient::<f64>::new();
        let mut g0 = vec![[0.0; 2]; u.len()];
        ws.value_grad(pb, u, &mut g0);
        assert_eq!(g, g0, "{name}: the dual gradient's real part is the gradient");
        let eps = 1e-6;
        let shifted = |sign: f64| -> Vec<f64> {
            let us: Vec<[f64; 2]> =
                u.iter().zip(&v).map(|(a, b)| [a[0] + sign * eps * b[0], a[1] + sign * eps * b[1]]).collect();
            let mut gs = vec![[0.0; 2]; u.len()];
            Gradient::<f64>::new().value_grad(pb, &us, &mut gs);
            gs.iter().flatten().copied().collect()
        };
        let (gp, gm) = (shifted(1.0), shifted(-1.0));
        let fd: Vec<f64> = gp.iter().zip(&gm).map(|(a, b)| (a - b) / (2.0 * eps)).collect();
        let flat: Vec<f64> = hv.iter().flatten().copied().collect();
        let e = relative_error(&flat, &fd);
        eprintln!("hvp {name}: relative error {e:.1e}");
        assert!(e <= 1e-5, "{name}: relative error {e:e}");
    });
}

#[test]
fn weight_jacobian_matches_differences_in_every_layout() {
    for_each_case(|name, pb, u| {
        let wj = weight_jacobian(pb, u);
        // Σ_{k,t} w_{k,t}·column(k, t) is the gradient itself.
        let mut ws = Gradient::<f64>::new();
        let mut g = vec![[0.0; 2]; u.len()];
        ws.value_grad(pb, u, &mut g);
        let mut recon = vec![0.0; wj.len];
        for k in 0..30 {
            for t in 0..21 {
                let w = pb.weights[planner::weights::tensor_index(k, t)] / pb.dt;
                for (r, c) in recon.iter_mut().zip(wj.column(k, t)) {
                    *r += w * c;
                }
            }
        }
        let flat: Vec<f64> = g.iter().flatten().copied().collect();
        assert!(relative_error(&recon, &flat) < 1e-10, "{name}: Σ w·∂∇f/∂w ≠ ∇f");
        // Each layout's column by differences of ∇f in that parameter.
        for layout in [WeightLayout::Global, WeightLayout::PerBehaviour, WeightLayout::PerBehaviourTime] {
            let cols = wj.columns(layout, 0);
            for (param, k, t) in
                [(SubCost::Jerk, 0, 3), (SubCost::DrivingPath, 1, 10), (SubCost::LateralAcceleration, 2, 20)]
            {
                let _ = k;
                let pi = layout.parameter_index(0, param.index(), t);
                // ∇f is linear in w: a large step only shrinks the rounding error.
                let eps = 1e3;
                let grad_with = |delta: f64| -> Vec<f64> {
                    let mut q = pb.clone();
                    for kk in 0..30 {
                        for tt in 0..21 {
                            if layout.parameter_index(0, kk, tt) == pi {
                                q.weights[planner::weights::tensor_index(kk, tt)] += delta * q.dt;
                            }
                        }
                    }
                    let mut gs = vec![[0.0; 2]; u.len()];
                    Gradient::<f64>::new().value_grad(&q, u, &mut gs);
                    gs.iter().flatten().copied().collect()
                };
                let (gp, gm) = (grad_with(eps), grad_with(-eps));
                let fd: Vec<f64> = gp.iter().zip(&gm).map(|(a, b)| (a - b) / (2.0 * eps)).collect();
                let e = relative_error(&cols[pi], &fd);
                eprintln!("dgrad/dw {name} {layout:?} {param:?}: relative error {e:.1e}");
                assert!(e <= 1e-5, "{name} {layout:?} {param:?}: relative error {e:e}");
            }
        }
    });
}

/// Each sub-cost's own gradient (a column of the `w` layout) against differences of that
/// sub-cost alone: a wrong partial in a small family cannot hide behind a large one.
#[test]
fn every_sub_costs_gradient_matches_differences() {
    let mut checked = [0usize; 30];
    for_each_case(|name, pb, u| {
        let cols = weight_jacobian(pb, u).columns(WeightLayout::Global, 0);
        let total = |u: &[[f64; 2]], k: usize| -> f64 {
            let (t, _) = adjoint::tensor(pb, u);
            (0..21).map(|b| t[planner::weights::tensor_index(k, b)]).sum()
        };
        for (k, col) in cols.iter().enumerate() {
            if col.iter().all(|x| *x == 0.0) {
                continue;
            }
            let fd: Vec<f64> = (0..col.len())
                .map(|j| {
                    let h = step_for(j);
                    let mut up = u.to_vec();
                    up[j / 2][j % 2] += h;
                    let mut dn = u.to_vec();
                    dn[j / 2][j % 2] -= h;
                    (total(&up, k) - total(&dn, k)) / (2.0 * h)
                })
                .collect();
            let e = relative_error(col, &fd);
            eprintln!("sub-cost {name} {}: relative error {e:.1e}", SubCost::ALL[k].name());
            assert!(e <= 1e-5, "{name} {}: relative error {e:e}", SubCost::ALL[k].name());
            checked[k] += 1;
        }
    });
    eprintln!("checked per sub-cost: {checked:?}");
    // Every sub-cost with a gradient was checked somewhere. The lane changes still needed are a
    // step function of the occupied lane: zero gradient almost everywhere, nothing to check.
    for k in SubCost::ALL.into_iter().filter(|&k| k != SubCost::RouteLaneChanges) {
        assert!(checked[k.index()] > 0, "{} never had a gradient", k.name());
    }
}

/// Back-propagation of an imitation loss through M truncated gradient steps of the trajectory
/// planner gives `dL/dw` equal to differences of the unrolled loss, in every layout.
#[test]
fn imitation_loss_backpropagates_through_unrolled_gradient_steps() {
    use planner::trajectory::adjoint::{StageCost, backprop_unrolled, unroll};
    use planner::trajectory::fit::Fit;
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let weights = Weights::hand_set();
    let mut moved = std::collections::HashSet::new();
    for name in ["cyclist_nudge", "cut_in"] {
        let ep = synthetic::family(name, 0).unwrap();
        let prepared = planner.prepare(&ep.snapshot).unwrap();
        let plan = prepared.argmin(&weights).unwrap();
        let b = plan.id.behaviour;
        let pb = Problem::around(&prepared, &plan, &weights).unwrap();
        let u0 = controls_from(&plan.trajectory, 0.1);
        // A stand-in "human": τ* shifted 0.4 m to the left.
        let human: Vec<[f64; 7]> = plan
            .trajectory
            .iter()
            .map(|s| [s.x - 0.4 * s.theta.sin(), s.y + 0.4 * s.theta.cos(), s.theta, s.kappa, s.v, s.a, s.kappa_dot])
            .collect();
        let loss = Fit { problem: &pb, target: &human, lambda_theta: 0.0, lambda_dynamics: 0.0 };
        let (eta, m) = ([1e-4, 1e-10], 4);
        let loss_of = |q: &Problem| -> f64 {
            let it = unroll(q, &u0, eta, m);
            Gradient::<f64>::new().value(&loss, it.last().unwrap())
        };
        let it = unroll(&pb, &u0, eta, m);
        let (tensor0, _) = adjoint::tensor(&pb, &u0);
        // The steps descend f (so the unrolled planner is a sensible one).
        let fs: Vec<f64> = it.iter().map(|u| Gradient::<f64>::new().value(&pb, u)).collect();
        assert!(fs.windows(2).all(|w| w[1] < w[0]), "{name}: {fs:?}");
        let mut dl = vec![[0.0; 2]; u0.len()];
        Gradient::<f64>::new().value_grad(&loss, it.last().unwrap(), &mut dl);
        assert!(loss.steps() > 0);
        for layout in [WeightLayout::Global, WeightLayout::PerBehaviour, WeightLayout::PerBehaviourTime] {
            let g = backprop_unrolled(&pb, &it, eta, &dl, layout, b.index());
            for k in [SubCost::DrivingPath, SubCost::DistanceCyclist, SubCost::Headway, SubCost::Progress] {
                // The bucket where this sub-cost weighs most along the unrolled iterates: there
                // its weight moves the loss (elsewhere both sides would be 0 and prove nothing).
                let t = (0..21)
                    .max_by(|&a, &c| {
                        let at = |t: usize| tensor0[planner::weights::tensor_index(k.index(), t)].abs();
                        at(a).total_cmp(&at(c))
                    })
                    .unwrap();
                let pi = layout.parameter_index(b.index(), k.index(), t);
                let shifted = |delta: f64| {
                    let mut q = pb.clone();
                    for kk in 0..30 {
                        for tt in 0..21 {
                            if layout.parameter_index(b.index(), kk, tt) == pi {
                                q.weights[planner::weights::tensor_index(kk, tt)] += delta * q.dt;
                            }
                        }
                    }
                    loss_of(&q)
                };
                let h = 1e-3;
                let fd = (shifted(h) - shifted(-h)) / (2.0 * h);
                let e = (g[pi] - fd).abs() / fd.abs().max(1e-9);
                eprintln!("unrolled {name} {layout:?} {}: relative error {e:.1e}", k.name());
                assert!(e <= 1e-5, "{name} {layout:?} {}: {} vs {fd} ({e:e})", k.name(), g[pi]);
                if fd.abs() > 1e-9 {
                    moved.insert(k);
                }
            }
        }
    }
    // Each checked weight moved the loss somewhere: no check passed by comparing two zeros.
    for k in [SubCost::DrivingPath, SubCost::DistanceCyclist, SubCost::Headway, SubCost::Progress] {
        assert!(moved.contains(&k), "{}: dL/dw was 0 in every case", k.name());
    }
}
