//! The trajectory stage end to end: fit, refine with L-BFGS on `f`, and check the result.
//!
//! Anytime and safe: the caller's budget bounds the whole stage (problem set-up, fit,
//! refinement and checks); the optimiser never starts an evaluation it expects to overrun, and
//! returns its best iterate. The result replaces `τ*` only if it is within every vehicle limit,
//! no more costly than `τ*` by the continuous `f` *and* by the behaviour stage's own cost, does
//! not overlap an obstacle that `τ*` cleared, and keeps every obstacle on its side within
//! [`RefineConfig::side_tolerance`]. Otherwise `τ*` is returned and the status says why.

use std::time::{Duration, Instant};

use ipc_types::{EgoState, RefinementStatus, SubCost};
use serde::{Deserialize, Serialize};

use super::adjoint::{Controls, Gradient};
use super::dynamics::{self, State};
use super::fit::Fit;
use super::lbfgs::{self, Stop};
use super::objective::{Problem, ProblemBuffers};
use super::precond::{Riccati, StepModel};
use crate::behaviour::{BehaviourPlan, Prepared};
use crate::config::VehicleLimits;
use crate::weights::{TENSOR_LEN, Weights};

/// Settings of the trajectory stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineConfig {
    /// Wall-time budget of the whole stage; `None` runs to convergence.
    pub budget: Option<Duration>,
    pub fit_iterations: usize,
    /// Refinement iterations, per penalty phase (each side tightening starts a new one).
    pub max_iterations: usize,
    /// L-BFGS memory (pairs).
    pub memory: usize,
    /// Iterations between rebuilding the preconditioner at the current iterate.
    pub relinearize: usize,
    /// Convergence: the last `relinearize` iterations gained less than this fraction of the
    /// decrease since the start of refinement.
    pub window_gain: f64,
    /// Convergence, checked inside windows (after the first) too: the last `gain_span`
    /// iterations gained less than `window_gain × gain_span / relinearize` of the decrease
    /// up to the window's start — the same rate, seen without waiting for the window's end.
    pub gain_span: usize,
    /// Convergence: an iteration lowered `f` by less than this × max(1, |f|).
    pub ftol: f64,
    /// Convergence: preconditioned gradient norm (∞).
    pub gtol: f64,
    /// Weight of the fitter's orientation term, m² per unit of (Δcos² + Δsin²).
    pub lambda_theta: f64,
    /// Weight of the dynamics sub-costs in the fitter, relative to the behaviour's weights.
    pub lambda_dynamics: f64,
    /// Treat states beyond the vehicle's limits as infinitely costly during refinement.
    pub barrier: bool,
    /// Largest violation of a side assignment accepted beyond `τ*`'s own, m.
    pub side_tolerance: f64,
    /// Times refinement may multiply the side-violation penalty by 10 when an iterate goes past
    /// `side_tolerance` (0: never; such iterates are then only not kept as fallbacks).
    pub side_tightenings: usize,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            budget: None,
            fit_iterations: 4,
            max_iterations: 150,
            memory: 8,
            relinearize: 10,
            window_gain: 1e-2,
            gain_span: 5,
            ftol: 1e-7,
            gtol: 1e-6,
            lambda_theta: 10.0,
            lambda_dynamics: 0.01,
            side_tolerance: 0.05,
            side_tightenings: 2,
            barrier: true,
        }
    }
}

/// What one trajectory looks like to the checks and the report.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryMetrics {
    /// `f` of the trajectory stage (continuous overlap: side violations).
    pub cost: f64,
    /// `wᵀc` as the behaviour stage costs it (indicator overlap).
    pub behaviour_cost: f64,
    /// The behaviour stage's overlap sub-costs, summed.
    pub overlap: f64,
    /// Largest side-assignment violation, m (≤ 0: every obstacle clear of its side).
    pub side_violation: f64,
    pub mean_abs_jerk: f64,
    pub mean_abs_lateral_acceleration: f64,
    pub within_limits: bool,
}

/// The trajectory stage's answer.
#[derive(Debug, Clone)]
pub struct TrajectoryPlan {
    /// States at 0.1 s, state 0 the SDV's current one: the refined trajectory or `τ*`.
    pub trajectory: Vec<EgoState>,
    /// The controls that drive it (for `τ*`, its finite differences, or where their rollout
    /// reverses after a stop, [`dynamics::stopping_controls_from`] if that one does not).
    pub controls: Vec<Controls<f64>>,
    pub status: RefinementStatus,
    /// Whether the refinement stopped at its budget (whatever was then returned).
    pub budget_cut: bool,
    /// The behaviour stage's cost tensor of the returned trajectory.
    pub tensor: Box<[f64; TENSOR_LEN]>,
    pub coarse: TrajectoryMetrics,
    /// Of the latest iterate checked, whether or not it was returned: the optimised one, or
    /// the latest one kept within the side tolerance if the optimised one was not.
    pub refined: TrajectoryMetrics,
    pub fit_iterations: usize,
    pub iterations: usize,
    /// How often the side-violation penalty was raised (see [`RefineConfig::side_tightenings`]).
    pub side_tightenings: usize,
    pub evaluations: usize,
    pub setup_us: f64,
    pub fit_us: f64,
    pub refine_us: f64,
    pub total_us: f64,
}

impl TrajectoryPlan {
    /// `τ*` itself, unrefined, with `status` (`NotRun`, or `NoTime` when the budget left none).
    /// Its metrics are not measured (zero): nothing was refined to compare with.
    pub fn unrefined(plan: &BehaviourPlan, dt: f64, status: RefinementStatus) -> Self {
        Self::unrefined_into(plan, dt, status, new_plan_vectors())
    }

    /// [`Self::unrefined`], written into `vectors`.
    fn unrefined_into(plan: &BehaviourPlan, dt: f64, status: RefinementStatus, vectors: PlanVectors) -> Self {
        let (mut trajectory, mut controls, mut tensor) = vectors;
        trajectory.clear();
        trajectory.extend_from_slice(&plan.trajectory);
        dynamics::controls_into(&plan.trajectory, dt, &mut controls);
        tensor.copy_from_slice(&plan.tensor[..]);
        TrajectoryPlan {
            trajectory,
            controls,
            status,
            budget_cut: false,
            tensor,
            coarse: TrajectoryMetrics::default(),
            refined: TrajectoryMetrics::default(),
            fit_iterations: 0,
            side_tightenings: 0,
            iterations: 0,
            evaluations: 0,
            setup_us: 0.0,
            fit_us: 0.0,
            refine_us: 0.0,
            total_us: 0.0,
        }
    }

    /// The metrics of the trajectory returned: the refined one's, or `τ*`'s.
    pub fn returned(&self) -> &TrajectoryMetrics {
        if self.status.refined() { &self.refined } else { &self.coarse }
    }
}

/// Whether every state after the first is within the vehicle's limits, moving forwards.
pub fn within_limits(states: &[State], lim: &VehicleLimits) -> bool {
    states.iter().skip(1).all(|s| {
        s[5] <= lim.max_acceleration + 1e-9
            && s[5] >= -lim.max_deceleration - 1e-9
            && s[3].abs() <= lim.max_curvature + 1e-12
            && s[6].abs() <= lim.max_curvature_rate + 1e-12
            && (s[4] * s[4] * s[3]).abs() <= lim.max_lateral_acceleration + 1e-9
            // No reversing: the stages plan forward motion only.
            && s[4] >= -1e-3
    })
}

/// Iterations before the first rebuild of the preconditioner.
const FIRST_WINDOW: usize = 3;

/// What each side tightening multiplies the side-violation penalty by.
const SIDE_TIGHTENING: f64 = 10.0;

/// Most iterates the final checks try before falling back to `τ*`.
const MAX_CHECKS: usize = 3;

/// Everything but the continuous cost: the behaviour stage's tensor (`known`, or computed into
/// `trial`) and the summaries.
fn measure(
    prepared: &Prepared,
    plan: &BehaviourPlan,
    weights: &Weights,
    (pb, states): (&Problem, &[State]),
    known: Option<&[f64; TENSOR_LEN]>,
    lim: &VehicleLimits,
    (egos, cont, trial): (&mut Vec<EgoState>, &mut [f64; TENSOR_LEN], &mut [f64; TENSOR_LEN]),
) -> TrajectoryMetrics {
    let b = plan.id.behaviour;
    // A trajectory that strays out of the obstacle coverage cannot be costed exactly: an
    // infinite behaviour cost makes the checks reject it.
    let (tensor, costed): (&[f64; TENSOR_LEN], bool) = match known {
        Some(t) => (t, true),
        None => {
            egos.clear();
            egos.extend(states.iter().map(dynamics::ego_of));
            let costed = prepared.cost_states_into(b, egos, trial).is_ok();
            if !costed {
                trial.fill(0.0);
            }
            (trial, costed)
        }
    };
    let side_violation = pb.tensor_and_sides(states, cont);
    let totals = crate::costs::sum_over_time(tensor);
    let overlap = [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist]
        .iter()
        .map(|k| totals[k.index()])
        .sum();
    let n = states.len().saturating_sub(1).max(1) as f64;
    let dt = pb.dt;
    let jerk = states.windows(2).map(|w| ((w[1][5] - w[0][5]) / dt).abs()).sum::<f64>() / n;
    let lat = states.iter().skip(1).map(|s| (s[4] * s[4] * s[3]).abs()).sum::<f64>() / n;
    let within = within_limits(states, lim);
    TrajectoryMetrics {
        cost: weights.dot(b.index(), cont),
        behaviour_cost: if costed { weights.dot(b.index(), tensor) } else { f64::INFINITY },
        overlap,
        side_violation,
        mean_abs_jerk: jerk,
        mean_abs_lateral_acceleration: lat,
        within_limits: within,
    }
}

/// The linear-quadratic model of `f` at step `i` that preconditions refinement: the
/// Gauss–Newton Hessian `gn` of the step's state terms along the start of refinement, plus the
/// difference terms on what they mostly act on — jerk and wrench (the controls) and lateral
/// jerk (`≈ v²κ̇`) — from the behaviour's weights (× dt) at `τ*`'s speed.
fn refine_model(pb: &Problem, at: &[State], gn: &[[[f64; 7]; 7]], reversed: &[bool], i: usize) -> StepModel {
    use SubCost::*;
    let w = pb.step_weights(i);
    let wk = |k: SubCost| w[k.index()];
    let last = at.len().saturating_sub(1);
    let (x, xp) = (&at[i.min(last)], &at[i.saturating_sub(1).min(last)]);
    let v4 = x[4].powi(4);
    let mut q = gn.get(i.wrapping_sub(1)).copied().unwrap_or([[0.0; 7]; 7]);
    for (r, row) in q.iter_mut().enumerate() {
        row[r] += 1e-6;
    }
    let p = pb.costs;
    // Comfort-limit violations active at the linearisation point add their curvature too.
    let jerk = (x[5] - xp[5]) / pb.dt;
    let lat_jerk = (x[4] * x[4] * x[3] - xp[4] * xp[4] * xp[3]) / pb.dt;
    let jv = if jerk.abs() > p.comfort_jerk { wk(JerkViolation) } else { 0.0 };
    let ljv = if lat_jerk.abs() > p.comfort_lateral_jerk { wk(LateralJerkViolation) } else { 0.0 };
    q[6][6] += 2.0 * (wk(LateralJerk) + ljv) * v4;
    // Near standstill the reversing penalty is about to act: model its curvature already, or
    // the steps run into the no-reversing limit.
    // Near standstill at steps where line-search probes have reversed, the reversing penalty is
    // about to act: model its curvature, or the steps keep running into the no-reversing limit.
    // Elsewhere it would only hold the SDV back, so it is left out until a probe shows it is
    // needed.
    if x[4] < 0.5 && reversed.get(i).copied().unwrap_or(false) {
        q[4][4] += 2.0 * wk(SpeedLimit) * crate::costs::speed::REVERSING;
    }
    StepModel { q, r: [2.0 * (wk(Jerk) + jv) + 1e-6, 2.0 * wk(Wrench) + 1e-6] }
}

/// The fitter's model: its position and heading terms exactly, plus its share of the dynamics.
fn fit_model(pb: &Problem, reference: &[State], i: usize, cfg: &RefineConfig) -> StepModel {
    let mut m = refine_model(pb, reference, &[], &[], i);
    let l = cfg.lambda_dynamics;
    for r in 0..7 {
        for c in 0..7 {
            m.q[r][c] *= l;
        }
    }
    m.q[0][0] = 2.0;
    m.q[1][1] = 2.0;
    m.q[0][1] = 0.0;
    m.q[1][0] = 0.0;
    m.q[2][2] = 2.0 * cfg.lambda_theta;
    m.r = [m.r[0] * l + 1e-9, m.r[1] * l + 1e-9];
    m
}

/// Runs the trajectory stage on the behaviour stage's `plan` (made from `prepared` with `weights`).
pub fn refine(prepared: &Prepared, plan: &BehaviourPlan, weights: &Weights, cfg: &RefineConfig) -> TrajectoryPlan {
    refine_in(prepared, plan, weights, cfg, &mut RefineScratch::default())
}

/// The trajectory stage's buffers, kept from cycle to cycle by a [`crate::Workspace`]: the
/// rollout and its Jacobians, the two preconditioners, the Gauss–Newton blocks and the L-BFGS
/// pairs. Each is emptied before use, so what a refinement returns does not depend on what an
/// earlier one left.
#[derive(Debug)]
pub struct RefineScratch {
    gradient: Gradient<f64>,
    fit_pre: Riccati,
    pre: Riccati,
    gauss_newton: Vec<[[f64; 7]; 7]>,
    at: Vec<State>,
    fit_memory: lbfgs::Memory,
    memory: lbfgs::Memory,
    problem: Option<ProblemBuffers>,
    coarse_states: Vec<State>,
    egos: Vec<EgoState>,
    continuous: Box<[f64; TENSOR_LEN]>,
    reversed: Vec<bool>,
    checkpoints: Checkpoints,
    /// The behaviour-stage tensor of the iterate being checked.
    trial: Box<[f64; TENSOR_LEN]>,
    /// `τ*`'s controls, where the fit starts.
    start: Vec<Controls<f64>>,
    /// Iterate and gradient vectors between refinements.
    spares: Spares,
    /// The last plan's own vectors, handed back with [`RefineScratch::keep`].
    kept: Option<PlanVectors>,
}

impl RefineScratch {
    /// [`TrajectoryPlan::unrefined`] in the last plan's vectors: `τ*` as the answer when the
    /// trajectory stage does not run.
    pub fn unrefined(&mut self, plan: &BehaviourPlan, dt: f64, status: RefinementStatus) -> TrajectoryPlan {
        TrajectoryPlan::unrefined_into(plan, dt, status, self.kept.take().unwrap_or_else(new_plan_vectors))
    }

    /// Takes back a refinement's vectors (the service's, once the plan is on the wire), for
    /// the next refinement to write its plan into.
    pub fn keep(&mut self, plan: TrajectoryPlan) {
        self.kept = Some((plan.trajectory, plan.controls, plan.tensor));
    }
}

impl Default for RefineScratch {
    fn default() -> Self {
        RefineScratch {
            gradient: Gradient::default(),
            fit_pre: Riccati::default(),
            pre: Riccati::default(),
            gauss_newton: Vec::new(),
            at: Vec::new(),
            fit_memory: lbfgs::Memory::default(),
            memory: lbfgs::Memory::default(),
            problem: None,
            coarse_states: Vec::new(),
            egos: Vec::new(),
            continuous: Box::new([0.0; TENSOR_LEN]),
            reversed: Vec::new(),
            checkpoints: Checkpoints::default(),
            trial: Box::new([0.0; TENSOR_LEN]),
            start: Vec::new(),
            spares: Spares::default(),
            kept: None,
        }
    }
}

/// A trajectory-stage plan's own vectors: its states, controls and tensor.
type PlanVectors = (Vec<EgoState>, Vec<Controls<f64>>, Box<[f64; TENSOR_LEN]>);

fn new_plan_vectors() -> PlanVectors {
    (Vec::new(), Vec::new(), Box::new([0.0; TENSOR_LEN]))
}

/// Vectors of `f64` (iterates, gradients) that a refinement takes and hands back.
#[derive(Debug, Default)]
struct Spares(Vec<Vec<f64>>);

impl Spares {
    /// An empty vector, with the capacity of one handed back before if there is one.
    fn take(&mut self) -> Vec<f64> {
        let mut v = self.0.pop().unwrap_or_default();
        v.clear();
        v
    }

    /// Keeps `v` for a later `take` (an empty one is not worth keeping, and a few are enough: a
    /// refinement takes three).
    fn give(&mut self, v: Vec<f64>) {
        if v.capacity() > 0 && self.0.len() < 4 {
            self.0.push(v);
        }
    }
}

/// Iterates the final checks may fall back to, oldest first, in buffers kept for the next
/// refinement.
#[derive(Debug, Default)]
struct Checkpoints {
    kept: Vec<Vec<f64>>,
    len: usize,
}

impl Checkpoints {
    fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, x: &[f64]) {
        if self.len == self.kept.len() {
            self.kept.push(Vec::new());
        }
        let v = &mut self.kept[self.len];
        v.clear();
        v.extend_from_slice(x);
        self.len += 1;
    }

    fn newest_first(&self) -> impl Iterator<Item = &Vec<f64>> {
        self.kept[..self.len].iter().rev()
    }
}

/// As [`refine`], in `scratch`'s buffers.
pub fn refine_in(
    prepared: &Prepared,
    plan: &BehaviourPlan,
    weights: &Weights,
    cfg: &RefineConfig,
    scratch: &mut RefineScratch,
) -> TrajectoryPlan {
    let RefineScratch {
        gradient: ws,
        fit_pre,
        pre,
        gauss_newton: gn,
        at,
        fit_memory,
        memory: mem,
        problem,
        coarse_states,
        egos,
        continuous,
        reversed,
        checkpoints,
        trial,
        start,
        spares,
        kept,
    } = scratch;
    ws.clear();
    fit_memory.forget();
    mem.forget();
    let t0 = Instant::now();
    let deadline = cfg.budget.map(|b| t0 + b);
    let pcfg = prepared.config();
    coarse_states.clear();
    coarse_states.extend(plan.trajectory.iter().map(dynamics::state_of));
    let coarse_states = &*coarse_states;
    checkpoints.clear();
    dynamics::controls_into(&plan.trajectory, pcfg.dt, start);
    let pb = Problem::around_in(prepared, plan, weights, problem).filter(|_| plan.trajectory.len() >= 2);
    let Some(mut pb) = pb else {
        // Not reachable for a plan made from `prepared` (a behaviour it has, at least one step):
        // answer with τ* all the same.
        return TrajectoryPlan::unrefined_into(
            plan,
            pcfg.dt,
            RefinementStatus::NotRun,
            kept.take().unwrap_or_else(new_plan_vectors),
        );
    };
    let coarse = measure(
        prepared,
        plan,
        weights,
        (&pb, coarse_states),
        Some(&plan.tensor),
        &pcfg.limits,
        (egos, continuous, trial),
    );
    let setup = t0.elapsed();
    // A check of an iterate costs about as much as the set-up: keep back enough for the final
    // iterate's and one fallback's.
    let opt_deadline = deadline.map(|d| d.checked_sub(setup * 5 / 2).unwrap_or(t0));
    // Linearise the dynamics once, along the finite-difference controls' rollout, or, where that
    // reverses after a stop, along controls that stop exactly (both stages then start drivable).
    ws.rollout(&pb, start, true);
    let mut coarse_drivable = within_limits(&ws.states, &pcfg.limits);
    if !coarse_drivable {
        let stopping = dynamics::stopping_controls_from(&plan.trajectory, pcfg.dt);
        ws.rollout(&pb, &stopping, true);
        if within_limits(&ws.states, &pcfg.limits) {
            (*start, coarse_drivable) = (stopping, true);
        } else {
            ws.rollout(&pb, start, true);
        }
    }
    fit_pre.rebuild(ws.jacobians(), |i| fit_model(&pb, coarse_states, i, cfg));

    // Fit.
    let t_fit = Instant::now();
    let fit = Fit {
        problem: &pb,
        target: coarse_states,
        lambda_theta: cfg.lambda_theta,
        lambda_dynamics: cfg.lambda_dynamics,
    };
    let fit_opts = lbfgs::Options {
        memory: cfg.memory,
        max_iterations: cfg.fit_iterations,
        gtol: cfg.gtol,
        ftol: cfg.ftol,
        deadline: opt_deadline,
        ..lbfgs::Options::default()
    };
    let mut x0 = spares.take();
    x0.extend(start.iter().flatten());
    let fitted = if opt_deadline.is_none_or(|d| Instant::now() < d) {
        lbfgs::minimize(
            x0,
            None,
            |q, o| fit_pre.apply(q, o),
            |x, g| ws.value_grad(&fit, x.as_chunks::<2>().0, g.as_chunks_mut::<2>().0),
            &fit_opts,
            fit_memory,
        )
    } else {
        let mut g = spares.take();
        g.resize(x0.len(), 0.0);
        lbfgs::Outcome { x: x0, g, f: 0.0, f_start: 0.0, iterations: 0, evaluations: 0, stop: Stop::Deadline }
    };
    let fit_us = t_fit.elapsed().as_secs_f64() * 1e6;

    // Refine on f. The preconditioner is a model linearised at the current iterate, rebuilt
    // every `relinearize` iterations; the curvature pairs carry over. Close to Gauss–Newton
    // where the model is good, quasi-Newton where it is not.
    let t_ref = Instant::now();
    // Iterates the checks may fall back to, oldest first; the fit's result is the first.
    checkpoints.push(&fitted.x);
    // The refinement's own tally; its final iterate is `refined_x`, or the fit's when it does not run.
    let mut out = lbfgs::Outcome { x: Vec::new(), g: Vec::new(), iterations: 0, evaluations: 0, ..fitted };
    let mut tightenings = 0;
    let refined_x = if fitted.stop != Stop::Deadline || fitted.iterations > 0 {
        let mut x = spares.take();
        x.extend_from_slice(&fitted.x);
        // `known` is f at x when `g` holds ∇f there; the two go round the windows together.
        let (mut known, mut g) = (None, spares.take());
        ws.rollout(&pb, x.as_chunks::<2>().0, false);
        // The barrier needs a drivable start: the fit if it is, else the fit's own start if that
        // is; without one the final check decides.
        let mut barrier = cfg.barrier && within_limits(&ws.states, &pcfg.limits);
        if cfg.barrier && !barrier && coarse_drivable {
            x.clear();
            x.extend(start.iter().flatten());
            barrier = true;
            // Refinement starts from here, so here is its first fallback.
            checkpoints.push(&x);
        }
        let mut f_prev = f64::INFINITY;
        let mut f_start = None;
        let mut rebuild = Duration::ZERO;
        let n_states = coarse_states.len();
        let mut at_x = false;
        reversed.clear();
        reversed.resize(n_states, false);
        let mut eval_time = Duration::ZERO;
        let allowed_side = coarse.side_violation.max(0.0) + cfg.side_tolerance;
        let mut phase_start = 0;
        loop {
            if opt_deadline.is_some_and(|d| Instant::now() + rebuild + eval_time > d) {
                out.stop = Stop::Deadline;
                break;
            }
            let t_pre = Instant::now();
            if out.iterations == 0 {
                // At the start, the gradient says where the cost pulls the speed down near
                // standstill: seed the reversing curvature there (and start L-BFGS with it).
                g.clear();
                g.resize(x.len(), 0.0);
                known = Some(ws.value_grad(&pb, x.as_chunks::<2>().0, g.as_chunks_mut::<2>().0));
                for ((r, l), st) in reversed.iter_mut().zip(ws.state_adjoints()).zip(&ws.states) {
                    *r |= st[4] < 0.5 && l[4] > 0.0;
                }
            } else if !at_x {
                ws.rollout(&pb, x.as_chunks::<2>().0, true);
            }
            // After a gradient evaluation at x its projections are x's; after a bare rollout not.
            let fresh = out.iterations == 0 || at_x;
            pb.gauss_newton_into(&ws.states, fresh.then(|| ws.projections()), gn);
            at.clone_from(&ws.states);
            pre.rebuild(ws.jacobians(), |i| refine_model(&pb, at, gn, reversed, i));
            rebuild = rebuild.max(t_pre.elapsed());
            let phase_iterations = out.iterations - phase_start;
            let left = cfg.max_iterations.saturating_sub(phase_iterations);
            let stall = f_start.filter(|_| cfg.gain_span > 0 && cfg.gain_span < cfg.relinearize).map(|f0: f64| {
                let rate = cfg.window_gain * cfg.gain_span as f64 / cfg.relinearize as f64;
                (cfg.gain_span, rate * (f0 - f_prev).max(0.0))
            });
            let opts = lbfgs::Options {
                // A short first window: a model rebuilt early knows where probes ran into limits.
                max_iterations: if phase_iterations == 0 { FIRST_WINDOW.min(cfg.relinearize) } else { cfg.relinearize }
                    .min(left),
                expected_evaluation: eval_time,
                stall,
                ..fit_opts
            };
            let t_win = Instant::now();
            let o = lbfgs::minimize(
                x,
                known.take().map(|f| (f, std::mem::take(&mut g))),
                |q, o| pre.apply(q, o),
                |x, g| {
                    // Outside the limits f is +∞ (an extreme barrier): the line search backs off,
                    // so every accepted iterate is drivable. Such a probe costs a rollout only.
                    let (u, g) = (x.as_chunks::<2>().0, g.as_chunks_mut::<2>().0);
                    let admitted = ws.value_grad_admitted(&pb, u, g, |st| !barrier || within_limits(st, &pcfg.limits));
                    if admitted.is_none() {
                        // Remember where the probe reversed (and the steps around it).
                        for (i, st) in ws.states.iter().enumerate() {
                            if st[4] < -1e-3 {
                                for r in &mut reversed[i.saturating_sub(2)..(i + 3).min(n_states)] {
                                    *r = true;
                                }
                            }
                        }
                    }
                    admitted.unwrap_or(f64::INFINITY)
                },
                &opts,
                mem,
            );
            if o.evaluations > 0 {
                eval_time = eval_time.max(t_win.elapsed() / o.evaluations as u32);
            }
            let f0 = *f_start.get_or_insert(o.f_start);
            out.iterations += o.iterations;
            out.evaluations += o.evaluations;
            x = o.x;
            out.f = o.f;
            known = Some(o.f);
            // The buffer `g` was, if this window did not take it, goes to the next evaluation.
            mem.keep(std::mem::replace(&mut g, o.g));
            // A window that ran out of iterations ended on an accepted evaluation: the workspace
            // holds x's rollout and Jacobians, which the next rebuild can use as they are.
            at_x = o.stop == Stop::MaxIterations && o.evaluations > 0;
            let done = match o.stop {
                Stop::MaxIterations => {
                    if out.iterations - phase_start >= cfg.max_iterations {
                        Some(Stop::MaxIterations)
                    } else if f_prev - o.f <= cfg.ftol * o.f.abs().max(1.0) * cfg.relinearize as f64
                        || f_prev - o.f <= cfg.window_gain * (f0 - o.f)
                    {
                        Some(Stop::Converged)
                    } else {
                        None
                    }
                }
                other => Some(other),
            };
            f_prev = o.f;
            if let Some(stop) = done {
                out.stop = stop;
            }
            // The squared side violations are a penalty: where the other terms pull hard enough,
            // iterates go past a side by more than the checks accept. Such an iterate is no
            // fallback; the penalty is raised and refinement goes on from it (a fresh L-BFGS,
            // as the curvature changed). Results are judged by `f` all the same.
            if o.iterations > 0 {
                if !at_x {
                    ws.rollout(&pb, x.as_chunks::<2>().0, false);
                }
                if pb.side_violation(&ws.states) <= allowed_side {
                    checkpoints.push(&x);
                } else if tightenings < cfg.side_tightenings && done != Some(Stop::Deadline) {
                    tightenings += 1;
                    pb.side_scale *= SIDE_TIGHTENING;
                    phase_start = out.iterations;
                    mem.forget();
                    (f_prev, f_start, known, at_x) = (f64::INFINITY, None, None, false);
                    continue;
                }
            }
            if done.is_some() {
                break;
            }
        }
        pb.side_scale = 1.0;
        spares.give(g);
        Some(x)
    } else {
        None
    };
    let final_x: &[f64] = refined_x.as_deref().unwrap_or(&fitted.x);
    let refine_us = t_ref.elapsed().as_secs_f64() * 1e6;

    // The checks, on the final iterate first and then on earlier window ends (each no worse
    // than the one before it), so that a late iterate that fails still leaves a refinement.
    let reached = match out.stop {
        Stop::Converged => RefinementStatus::Converged,
        Stop::Deadline => RefinementStatus::Budget,
        Stop::MaxIterations => RefinementStatus::MaxIterations,
        Stop::LineSearch => RefinementStatus::Stalled,
    };
    // The checkpoints are the fit and the window ends within the side tolerance: a run that
    // ended past it falls back to them.
    let mut verdict: Option<(RefinementStatus, TrajectoryMetrics)> = None;
    // The iterate chosen: the loop stops there, so the rollout and `trial` are still its own.
    let mut chosen: Option<&[f64]> = None;
    let mut check_time = Duration::ZERO;
    for x in checkpoints.newest_first().take(MAX_CHECKS) {
        if verdict.is_some() && deadline.is_some_and(|d| Instant::now() + check_time > d) {
            break;
        }
        let t_check = Instant::now();
        ws.rollout(&pb, x.as_chunks::<2>().0, false);
        let states = &ws.states;
        let m = measure(prepared, plan, weights, (&pb, states), None, &pcfg.limits, (egos, continuous, trial));
        check_time = check_time.max(t_check.elapsed());
        let status = if !m.within_limits {
            RefinementStatus::RejectedLimits
        } else if m.overlap > coarse.overlap || m.side_violation > coarse.side_violation.max(0.0) + cfg.side_tolerance {
            RefinementStatus::RejectedObstacle
        } else if m.cost > coarse.cost || m.behaviour_cost > coarse.behaviour_cost {
            RefinementStatus::RejectedCost
        } else if x.as_slice() == final_x {
            reached
        } else {
            RefinementStatus::EarlierIterate
        };
        if verdict.is_none() {
            verdict = Some((status, m));
        }
        if status.refined() {
            verdict = Some((status, m));
            chosen = Some(x);
            break;
        }
    }
    let (status, refined) = verdict.unwrap_or((RefinementStatus::NotRun, TrajectoryMetrics::default()));
    // The plan's own vectors: the last plan's, when it was handed back.
    let (mut trajectory, mut controls, mut tensor) = kept.take().unwrap_or_else(new_plan_vectors);
    trajectory.clear();
    controls.clear();
    match chosen {
        Some(x) => {
            trajectory.extend(ws.states.iter().map(dynamics::ego_of));
            controls.extend(x.chunks_exact(2).map(|c| [c[0], c[1]]));
            tensor.copy_from_slice(&trial[..]);
        }
        None => {
            trajectory.extend_from_slice(&plan.trajectory);
            controls.extend_from_slice(start);
            tensor.copy_from_slice(&plan.tensor[..]);
        }
    }
    *problem = Some(pb.into_buffers());
    let lbfgs::Outcome { x: fit_x, g: fit_g, iterations: fit_iterations, evaluations: fit_evaluations, .. } = fitted;
    spares.give(fit_x);
    fit_memory.keep(fit_g);
    if let Some(x) = refined_x {
        spares.give(x);
    }
    TrajectoryPlan {
        trajectory,
        controls,
        status,
        budget_cut: out.stop == Stop::Deadline,
        tensor,
        coarse,
        refined,
        fit_iterations,
        side_tightenings: tightenings,
        iterations: out.iterations,
        evaluations: fit_evaluations + out.evaluations,
        setup_us: setup.as_secs_f64() * 1e6,
        fit_us,
        refine_us,
        total_us: t0.elapsed().as_secs_f64() * 1e6,
    }
}
