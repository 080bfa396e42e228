//! Screening: cheap exact lower bounds of a candidate's total from single states, to drop it
//! before it is costed in full.

use std::sync::atomic::AtomicU64;

use ipc_types::NUM_SUB_COSTS;

use crate::config::PruneMode;
use crate::costs::{self, BucketRow, Motion, OverlapForm, Terms};
use crate::path::{FrenetState, frenet_to_cartesian};
use crate::weights::tensor_index;

use super::Near;
use super::best::exceeds_best;
use super::evaluate::{Costing, breaks_limits, candidate_step};

/// A lower bound on the weighted stepped sub-costs of candidate `(li, lj)`: the sub-costs that
/// need only the state at each given step — obstacle overlap (at the step; the between-steps
/// check needs the previous one) and distance, path, headway, route and speed — summed over
/// those steps. Every omitted term is ≥ 0, so it never exceeds the full sum. `None` if a state
/// there breaks a hard limit (under [`PruneMode::Skip`]) or the running sum plus `stop.0` exceeds
/// the best total in `stop.1`. `trace` receives each step's weighted cost.
pub(super) fn partial_cost(
    cx: &Costing,
    (li, lj): (usize, usize),
    near: &mut Near,
    wb: &[f64],
    steps: impl Iterator<Item = usize>,
    stop: Option<(f64, &AtomicU64)>,
    mut trace: Option<&mut Vec<(f64, usize)>>,
) -> Option<f64> {
    let (set, cfg) = (cx.set, cx.cfg);
    let context = cx.context();
    let w = &set.world;
    let lon = &set.lon;
    let lat = &set.lat.polys[lj];
    let lim = &cfg.limits;
    let base = li * lon.stride;
    let s0 = w.start.s;
    let mut partial = 0.0;
    for i in steps {
        near.ensure(set, cfg, i);
        let s = lon.s[base + i];
        let [d, dp, dpp] = lat.eval3(s - s0);
        let pp = near.points[i];
        let f = FrenetState { s, s_dot: lon.v[base + i], s_ddot: lon.a[base + i], d, dp, dpp };
        let c = frenet_to_cartesian(&pp, &f)?;
        // κ̇ needs the previous state: every other limit is checked here.
        let lat_acc = c.v * c.v * c.kappa;
        if cx.prune == PruneMode::Skip && breaks_limits(&c, 0.0, lat_acc, lim) {
            return None;
        }
        // A single state: no previous one, so no differences (the dynamics are left out).
        let motion = Motion {
            kappa: c.kappa,
            v: c.v,
            a: c.a,
            kappa_dot: 0.0,
            a_prev: c.a,
            kappa_dot_prev: 0.0,
            lat_prev: lat_acc,
        };
        let st = candidate_step(i, (s, lon.s[base + i - 1], d), &pp, &c, motion);
        let mut row = BucketRow { row: [0.0; NUM_SUB_COSTS] };
        let overlap = OverlapForm::Indicator { near: near.prox(&set.pools, i), since: None };
        costs::step(&context, &st, &overlap, near.lead(&set.pools, i), Terms::SingleState, &mut row);
        let t = lon.buckets[i] as usize;
        let wrow = &wb[tensor_index(0, t)..tensor_index(0, t) + NUM_SUB_COSTS];
        let here = wrow.iter().zip(row.row.iter()).map(|(a, b)| a * b).sum::<f64>() * cfg.dt;
        partial += here;
        if let Some(t) = trace.as_deref_mut() {
            t.push((here, i));
        }
        if let Some((lon_cost, best)) = stop
            && exceeds_best(partial + lon_cost, best)
        {
            return None;
        }
    }
    if let Some((lon_cost, best)) = stop
        && exceeds_best(partial + lon_cost, best)
    {
        return None;
    }
    Some(partial)
}

/// A cheap exact test before costing a candidate in full: the single-state sub-costs over the
/// steps of [`LonProfiles::screen_order`](super::LonProfiles) are a subset of its non-negative terms, so once they
/// and the longitudinal-only part exceed the best total the candidate cannot win. Costs that a
/// sequential pass would find late (a collision at 8 s) are found within a few steps.
///
/// `killers` are the steps that weighed most in the last candidate screened out, tried first:
/// the neighbours of a candidate (its other lateral profiles) mostly lose at the same steps.
/// Any order gives the same answer; the order only changes how soon a loser is found.
pub(super) fn screen(
    cx: &Costing,
    (li, lj): (usize, usize),
    near: &mut Near,
    wb: &[f64],
    (lon_cost, best): (f64, &AtomicU64),
    killers: &mut Killers,
) -> bool {
    let first = killers.steps;
    let order = first
        .into_iter()
        .filter(|&k| k != 0)
        .chain(cx.set.lon.screen_order.iter().copied().filter(|k| !first.contains(k)));
    killers.trace.clear();
    let stop = Some((lon_cost, best));
    let pass = partial_cost(cx, (li, lj), near, wb, order, stop, Some(&mut killers.trace)).is_some();
    if !pass {
        killers.learn();
    }
    pass
}

/// The steps that weighed most in recently screened-out candidates (0: none; step 0 is never
/// screened), and the per-step costs of the current screening.
#[derive(Debug, Clone, Default)]
pub(super) struct Killers {
    steps: [usize; KILLERS],
    trace: Vec<(f64, usize)>,
}

/// How many of a rejected candidate's heaviest steps the next screenings try first.
const KILLERS: usize = 8;

impl Killers {
    /// Forgets what the last search learnt (keeping the trace's buffer), so that each search
    /// starts from the same state.
    pub(super) fn reset(&mut self) {
        self.steps = [0; KILLERS];
        self.trace.clear();
    }

    /// Room for a screening's trace of `steps` steps.
    pub(super) fn reserve(&mut self, steps: usize) {
        self.trace.reserve(steps.saturating_sub(self.trace.len()));
    }

    /// Keeps the heaviest steps of the screening just rejected.
    fn learn(&mut self) {
        let mut top = [(f64::NEG_INFINITY, 0usize); KILLERS];
        for &(c, k) in &self.trace {
            if c > top[KILLERS - 1].0 {
                let mut j = KILLERS - 1;
                while j > 0 && c > top[j - 1].0 {
                    top[j] = top[j - 1];
                    j -= 1;
                }
                top[j] = (c, k);
            }
        }
        for (s, t) in self.steps.iter_mut().zip(top) {
            *s = if t.0 > 0.0 { t.1 } else { 0 };
        }
    }
}
