//! Costing one candidate in full, bucket by bucket with an early exit on the bound; and costing
//! any given trajectory with the same families ([`Prepared::cost_states`]).

use std::sync::atomic::AtomicU64;

use ipc_types::{Behaviour, EgoState, NUM_SUB_COSTS, NUM_TIME_BUCKETS};

use crate::config::{PlannerConfig, PruneMode, VehicleLimits};
use crate::costs::{self, Acc, BucketRow, Context, Discs, Motion, OverlapForm, Pose, StepState, Terms, bucket_of};
use crate::frenet;
use crate::path::{CartesianState, FrenetState, PathPoint, frenet_to_cartesian};
use crate::state::{TH, X, Y, state_of};
use crate::weights::{TENSOR_LEN, tensor_index};

use super::best::exceeds_best;
use super::profiles::LON_ONLY;
use super::{BehaviourSet, CostStatesError, Near, Prepared};

/// What costing the candidates of one behaviour reads: the behaviour's set, the configuration,
/// the SDV's footprint and current state, and whether a candidate is dropped at its first limit
/// violation ([`PruneMode::Skip`]: the search's mode, which the fallback for when nothing is
/// feasible overrides) or costed in full.
#[derive(Clone, Copy)]
pub(super) struct Costing<'a> {
    pub set: &'a BehaviourSet,
    pub cfg: &'a PlannerConfig,
    pub discs: &'a Discs,
    pub ego: &'a EgoState,
    pub prune: PruneMode,
}

impl Costing<'_> {
    /// What the cost families read.
    #[inline(always)]
    pub fn context(&self) -> Context<'_> {
        Context { world: &self.set.world, params: &self.cfg.costs, discs: self.discs, dt: self.cfg.dt }
    }
}

pub(super) struct Outcome {
    pub feasible: bool,
    pub finished: bool,
}

/// A candidate's step `i` at `(s, s_prev, d)` on path point `pp`, with Cartesian state `c`
/// (from Γ⁻¹) and its motion: what the cost families read.
#[inline(always)]
pub(super) fn candidate_step(
    i: usize,
    (s, s_prev, d): (f64, f64, f64),
    pp: &PathPoint,
    c: &CartesianState,
    motion: Motion<f64>,
) -> StepState<f64> {
    StepState {
        i,
        s,
        s_prev,
        d,
        rel_sin: c.sin * pp.cos - c.cos * pp.sin,
        rel_cos: c.cos * pp.cos + c.sin * pp.sin,
        x: c.x,
        y: c.y,
        cos: c.cos,
        sin: c.sin,
        motion,
    }
}

/// Costs candidate `(li, lj)` into `tensor`. With a bound `(weights, best total, the
/// longitudinal-only cost)`, gives up (finished = false) once the cost is certain to exceed the
/// best found; with `PruneMode::Skip`, at the first limit violation. `out` receives the states.
pub(super) fn evaluate(
    cx: &Costing,
    (li, lj): (usize, usize),
    near: &mut Near,
    tensor: &mut [f64; TENSOR_LEN],
    bound: Option<(&[f64], &AtomicU64, f64)>,
    mut out: Option<&mut Vec<EgoState>>,
) -> Outcome {
    let (set, cfg, ego, prune) = (cx.set, cx.cfg, cx.ego, cx.prune);
    let w = &set.world;
    let lon = &set.lon;
    let lat = &set.lat.polys[lj];
    let lim = &cfg.limits;
    let dt = cfg.dt;
    let n = lon.stride - 1;
    let base = li * lon.stride;
    // The tensor is written bucket by bucket below; nothing needs clearing.
    let mut feasible = lon.feasible[li];
    if !feasible && prune == PruneMode::Skip {
        return Outcome { feasible, finished: false };
    }
    for k in 0..lon.stride {
        near.ensure(set, cfg, k);
    }
    let near = &*near;
    if let Some(o) = out.as_deref_mut() {
        o.clear();
        o.push(*ego);
    }
    let context = cx.context();
    let mut since = Pose { x: ego.x, y: ego.y, cos: ego.theta.cos(), sin: ego.theta.sin() };
    let (mut pa, mut pk, mut pkd) = (ego.a, ego.kappa, ego.kappa_dot);
    let mut plat = ego.v * ego.v * ego.kappa;
    let mut partial = 0.0;
    let mut bucket = 0;
    let mut row = BucketRow { row: [0.0; NUM_SUB_COSTS] };
    let lon_base = &lon.base[li];
    let s0 = w.start.s;
    let inv_dt = 1.0 / dt;
    // Slices of exactly n + 1 states, so indexing by 1..=n needs no bounds checks.
    let (ls, lv, la) = (&lon.s[base..base + n + 1], &lon.v[base..base + n + 1], &lon.a[base..base + n + 1]);
    let (pts, buckets) = (&near.points[..n + 1], &lon.buckets[..n + 1]);
    for i in 1..=n {
        let s = ls[i];
        let [d, dp, dpp] = lat.eval3(s - s0);
        let pp = pts[i];
        let f = FrenetState { s, s_dot: lv[i], s_ddot: la[i], d, dp, dpp };
        let Some(c) = frenet_to_cartesian(&pp, &f) else {
            // Past the path's centre of curvature: not a drivable state.
            return Outcome { feasible: false, finished: false };
        };
        // Candidates have no κ̇ of their own: it is the backward difference, as the trajectory
        // stage's controls define it.
        let kdot = (c.kappa - pk) * inv_dt;
        let lat_acc = c.v * c.v * c.kappa;
        if breaks_limits(&c, kdot, lat_acc, lim) {
            feasible = false;
            if prune == PruneMode::Skip {
                return Outcome { feasible, finished: false };
            }
        }
        let b = buckets[i] as usize;
        if b != bucket {
            let stepped = flush(&mut row, lon_base, tensor, (bucket, b), dt, bound.map(|x| x.0));
            if let Some((_, best, lon_cost)) = bound {
                partial += stepped;
                if exceeds_best(partial + lon_cost, best) {
                    return Outcome { feasible, finished: false };
                }
            }
            bucket = b;
        }
        let motion =
            Motion { kappa: c.kappa, v: c.v, a: c.a, kappa_dot: kdot, a_prev: pa, kappa_dot_prev: pkd, lat_prev: plat };
        let st = candidate_step(i, (s, ls[i - 1], d), &pp, &c, motion);
        let overlap = OverlapForm::Indicator { near: near.prox(&set.pools, i), since: Some(since) };
        costs::step(&context, &st, &overlap, near.lead(&set.pools, i), Terms::Stepped, &mut row);
        if let Some(o) = out.as_deref_mut() {
            o.push(EgoState { x: c.x, y: c.y, theta: c.theta(), kappa: c.kappa, v: c.v, a: c.a, kappa_dot: kdot });
        }
        since = Pose { x: c.x, y: c.y, cos: c.cos, sin: c.sin };
        (pa, pk, pkd, plat) = (c.a, c.kappa, kdot, lat_acc);
    }
    flush(&mut row, lon_base, tensor, (bucket, NUM_TIME_BUCKETS), dt, None);
    Outcome { feasible, finished: true }
}

/// Whether a state breaks a hard limit of the vehicle.
#[inline(always)]
pub(super) fn breaks_limits(c: &CartesianState, kdot: f64, lat_acc: f64, lim: &VehicleLimits) -> bool {
    c.a > lim.max_acceleration
        || c.a < -lim.max_deceleration
        || c.kappa.abs() > lim.max_curvature
        || kdot.abs() > lim.max_curvature_rate
        || lat_acc.abs() > lim.max_lateral_acceleration
}

/// Writes bucket `t` into the tensor: the stepped sub-costs accumulated in `row` (× dt) and the
/// precomputed longitudinal-only ones, plus rows of only the latter for any bucket before `next`
/// that no step fell into. Returns the weighted sum of the stepped part when weights are given.
#[inline]
fn flush(
    row: &mut BucketRow,
    lon_base: &[[f64; NUM_TIME_BUCKETS]; LON_ONLY.len()],
    tensor: &mut [f64; TENSOR_LEN],
    (t, next): (usize, usize),
    dt: f64,
    weights: Option<&[f64]>,
) -> f64 {
    let mut stepped = 0.0;
    for tb in t..next.max(t + 1) {
        let out = &mut tensor[tensor_index(0, tb)..tensor_index(0, tb) + NUM_SUB_COSTS];
        for (o, r) in out.iter_mut().zip(row.row.iter()) {
            *o = r * dt;
        }
        if let Some(w) = weights {
            let wrow = &w[tensor_index(0, tb)..tensor_index(0, tb) + NUM_SUB_COSTS];
            stepped += wrow.iter().zip(out.iter()).map(|(a, b)| a * b).sum::<f64>();
        }
        for (r, k) in LON_ONLY.iter().enumerate() {
            out[k.index()] = lon_base[r][tb];
        }
        row.row = [0.0; NUM_SUB_COSTS];
    }
    stepped
}

impl Prepared {
    /// The behaviour stage's cost tensor of any trajectory in behaviour `b`'s world — a refined
    /// one, the human's — with the very families that cost the candidates ([`costs::step`]),
    /// on the states as given (their own κ̇; jerk and wrench as backward differences, as for
    /// candidates), each projected onto the path as the trajectory stage projects its states.
    /// State 0 is the SDV's current state. Also whether every state is within the vehicle's
    /// limits. An error if `b` is not allowed here, or if the trajectory leaves the obstacle
    /// coverage this snapshot was prepared with (where its tensor could miss an obstacle: prepare
    /// with [`ObstacleScope::All`](super::ObstacleScope::All) for any trajectory).
    pub fn cost_states(
        &self,
        b: Behaviour,
        states: &[EgoState],
    ) -> Result<(Box<[f64; TENSOR_LEN]>, bool), CostStatesError> {
        let mut tensor = Box::new([0.0; TENSOR_LEN]);
        let feasible = self.cost_states_into(b, states, &mut tensor)?;
        Ok((tensor, feasible))
    }

    /// [`Self::cost_states`] into `tensor` (overwritten; partly written on an error), returning
    /// whether the trajectory keeps to the limits.
    pub fn cost_states_into(
        &self,
        b: Behaviour,
        states: &[EgoState],
        tensor: &mut [f64; TENSOR_LEN],
    ) -> Result<bool, CostStatesError> {
        let set = self.set(b).ok_or(CostStatesError::NotAllowed(b))?;
        let w = &set.world;
        let (cfg, dt) = (&self.cfg, self.cfg.dt);
        let n = cfg.steps();
        let context = Context { world: w, params: &cfg.costs, discs: &self.discs, dt };
        tensor.fill(0.0);
        let mut feasible = true;
        let Some(first) = states.first() else { return Ok(feasible) };
        let mut xp = state_of(first);
        let mut pp = w.start_projection();
        for (i, e) in states.iter().enumerate().skip(1).take(n) {
            let x = state_of(e);
            let pc = frenet::project(&w.path, x[X], x[Y], pp.s + e.v.max(0.0) * dt);
            if !w.coverage.contains(i, pc.s, e.v) {
                return Err(CostStatesError::OutsideCoverage { step: i });
            }
            let (sin, cos) = e.theta.sin_cos();
            let c = CartesianState { x: e.x, y: e.y, cos, sin, kappa: e.kappa, v: e.v, a: e.a };
            feasible &= !breaks_limits(&c, e.kappa_dot, e.v * e.v * e.kappa, &cfg.limits);
            let st = StepState::of(i, (&xp, &pp), (&x, &pc));
            let near = w.step_order(i);
            let since = Pose { x: xp[X], y: xp[Y], cos: xp[TH].cos(), sin: xp[TH].sin() };
            let overlap = OverlapForm::Indicator { near, since: Some(since) };
            let mut acc = Acc { tensor, bucket: bucket_of(i, n), dt };
            costs::step(&context, &st, &overlap, near, Terms::All, &mut acc);
            (xp, pp) = (x, pc);
        }
        Ok(feasible)
    }
}
