//! The argmin: best-first ordering of the longitudinal profiles, a shared cursor over them, and
//! branch and bound on lower bounds of the candidates' totals.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

use ipc_types::{EgoState, SubCost};
use rayon::prelude::*;

use crate::config::{PlannerConfig, PruneMode};
use crate::real::viol2;
use crate::weights::{TENSOR_LEN, Weights, tensor_index};

use super::best::{exceeds_best, ordered};
use super::evaluate::{Costing, evaluate};
use super::profiles::LON_ONLY;
use super::screen::{Killers, partial_cost, screen};
use super::{BehaviourSet, CandidateId, Near, Prepared, Stop, passed};

/// What a search found: the lowest-cost candidate (if any), how many candidates it costed in
/// full, and whether it stopped at the deadline with work left.
pub(super) struct Searched {
    pub best: Option<(f64, CandidateId)>,
    pub costed: usize,
    pub cut: bool,
}

/// The search's buffers, kept from cycle to cycle in the workspace (lent to the [`Prepared`]
/// that searches): they hold capacity only, never a result, so a search in them is the search
/// in fresh ones.
#[derive(Debug, Default)]
pub(crate) struct SearchScratch {
    keys: Vec<(usize, usize)>,
    tasks: Vec<(f64, usize, usize)>,
    workers: Vec<Worker>,
    /// The last plan's tensor and trajectory, handed back with [`SearchScratch::keep`].
    kept: Option<(Box<[f64; TENSOR_LEN]>, Vec<EgoState>)>,
}

impl SearchScratch {
    /// Takes back a plan's tensor and trajectory, for the next plan to be written into.
    pub(crate) fn keep(&mut self, tensor: Box<[f64; TENSOR_LEN]>, trajectory: Vec<EgoState>) {
        self.kept = Some((tensor, trajectory));
    }

    /// The kept tensor and (emptied) trajectory, or new ones.
    pub(super) fn plan_buffers(&mut self) -> (Box<[f64; TENSOR_LEN]>, Vec<EgoState>) {
        let (tensor, mut trajectory) = self.kept.take().unwrap_or_else(|| (Box::new([0.0; TENSOR_LEN]), Vec::new()));
        trajectory.clear();
        (tensor, trajectory)
    }

    /// A near-obstacle list for evaluating one candidate outside the search.
    pub(super) fn near(&mut self) -> &mut Near {
        if self.workers.is_empty() {
            self.workers.push(Worker::default());
        }
        &mut self.workers[0].near
    }
}

/// One worker's buffers.
#[derive(Debug)]
struct Worker {
    tensor: Box<[f64; TENSOR_LEN]>,
    near: Near,
    killers: Killers,
    estimates: Vec<(f64, usize, usize)>,
}

impl Worker {
    /// Room for a task's steps and every profile's estimate.
    fn reserve(&mut self, stride: usize, profiles: usize) {
        self.near.reserve(stride);
        self.killers.reserve(stride);
        self.estimates.reserve(profiles.saturating_sub(self.estimates.len()));
    }
}

impl Default for Worker {
    fn default() -> Self {
        Worker {
            tensor: Box::new([0.0; TENSOR_LEN]),
            near: Near::default(),
            killers: Killers::default(),
            estimates: Vec::new(),
        }
    }
}

/// Steps between the states the ordering estimate looks at.
const ESTIMATE_STRIDE: usize = 10;

impl Prepared {
    /// Lowest-cost feasible (or, with `require_feasible = false`, any) candidate, costing under
    /// `prune` (the fallback for when nothing is feasible costs everything); and how many
    /// candidates were costed in full (the others were ruled out by bounds or limits on the way:
    /// which ones depends on the thread count, the minimum does not). Past `stop.deadline` no
    /// candidate is started: the search ends with the best so far, or, with none yet, goes on
    /// until it has one or `stop.last` passes.
    pub(super) fn search(
        &self,
        weights: &Weights,
        prune: PruneMode,
        bound: bool,
        require_feasible: bool,
        stop: Stop,
        scratch: &mut SearchScratch,
    ) -> Searched {
        let deadline = stop.deadline;
        let cut = AtomicBool::new(false);
        // Phase 1, per longitudinal profile: its near-obstacle lists, and an estimate of its best
        // candidate (the longitudinal-only part plus every 10th step of the lateral profile that
        // goes straight back to the path). Phase 2 costs candidates in that order, so a good total
        // is found early and the bounds bite; the order changes the time, never the answer.
        let costing =
            |si: usize| Costing { set: &self.sets[si], cfg: &self.cfg, discs: &self.discs, ego: &self.ego, prune };
        let SearchScratch { keys, tasks, workers: scratches, .. } = scratch;
        keys.clear();
        for (si, set) in self.sets.iter().enumerate() {
            for li in 0..set.lon.len() {
                if prune == PruneMode::Skip && !set.lon.feasible[li] {
                    continue;
                }
                keys.push((si, li));
            }
        }
        let workers = rayon::current_num_threads().max(1);
        scratches.resize_with(workers, Worker::default);
        let stride = self.sets.iter().map(|s| s.lon.stride).max().unwrap_or(0);
        for w in scratches.iter_mut() {
            w.killers.reset();
            // Which worker gets which profiles depends on the scheduling (one may take them
            // all while the other is descheduled), so each has room for the most any needs:
            // a buffer grown when first needed would allocate in whichever cycle that is.
            w.reserve(stride, keys.len());
        }
        tasks.clear();
        if bound {
            // Each worker takes profiles from a shared cursor and keeps its estimates in its own
            // list; the sort below fixes the order, whoever estimated what.
            let next = AtomicUsize::new(0);
            scratches.par_iter_mut().with_max_len(1).for_each(|wk| {
                wk.estimates.clear();
                while let Some(&(si, li)) = keys.get(next.fetch_add(1, Ordering::Relaxed)) {
                    if passed(deadline) {
                        // No time to estimate: last in the order (the search will stop anyway).
                        wk.estimates.push((f64::INFINITY, si, li));
                        continue;
                    }
                    let set = &self.sets[si];
                    let wb = weights.behaviour(set.world.behaviour.index());
                    wk.near.reset(set, li);
                    let n = set.lon.stride - 1;
                    let lj = set.lat.straight;
                    let coarse = (ESTIMATE_STRIDE..=n).step_by(ESTIMATE_STRIDE);
                    let est = partial_cost(&costing(si), (li, lj), &mut wk.near, wb, coarse, None, None)
                        .map_or(f64::INFINITY, |c| c * ESTIMATE_STRIDE as f64)
                        + lon_estimate(set, li, wb, &self.cfg);
                    wk.estimates.push((est, si, li));
                }
            });
            for wk in scratches.iter() {
                tasks.extend_from_slice(&wk.estimates);
            }
        } else {
            // No bound: the order does not matter.
            tasks.extend(keys.iter().map(|&(si, li)| (0.0, si, li)));
        }
        // (si, li) is unique, so the order is total and an unstable sort (which needs no
        // buffer) gives the one order.
        tasks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let tasks = &*tasks;
        let best_bits = AtomicU64::new(ordered(f64::INFINITY));
        // Workers take tasks strictly in order from a shared cursor (rather than splitting the
        // list), so no thread spends its time on the worst profiles while the best total is
        // still unknown. Which thread costs what varies; the minimum does not.
        let cursor = AtomicUsize::new(0);
        let run_task = |tensor: &mut [f64; TENSOR_LEN],
                        near: &mut Near,
                        killers: &mut Killers,
                        costed: &mut usize,
                        &(_, si, li): &(f64, usize, usize)| {
            let set = &self.sets[si];
            let b = set.world.behaviour;
            let wb = weights.behaviour(b.index());
            let lon_cost = lon_only_cost(set, li, wb);
            // The longitudinal part alone already loses: no lateral profile can win.
            if bound && exceeds_best(lon_cost, &best_bits) {
                return None;
            }
            near.reset(set, li);
            let cx = costing(si);
            let mut local: Option<(f64, CandidateId)> = None;
            for lj in 0..set.lat.params.len() {
                if stop.now(found(&best_bits)) {
                    cut.store(true, Ordering::Relaxed);
                    break;
                }
                if bound && !screen(&cx, (li, lj), near, wb, (lon_cost, &best_bits), killers) {
                    continue;
                }
                let bnd = bound.then_some((wb, &best_bits, lon_cost));
                let o = evaluate(&cx, (li, lj), near, tensor, bnd, None);
                *costed += usize::from(o.finished);
                if !o.finished || (require_feasible && !o.feasible) {
                    continue;
                }
                let total: f64 = wb.iter().zip(tensor.iter()).map(|(w, c)| w * c).sum();
                let id = CandidateId { behaviour: b, lon: li as u32, lat: lj as u32 };
                if local.is_none_or(|(bt, bid)| total < bt || (total == bt && id < bid)) {
                    local = Some((total, id));
                }
                best_bits.fetch_min(ordered(total), Ordering::Relaxed);
            }
            local
        };
        let better = |a: Option<(f64, CandidateId)>, b: Option<(f64, CandidateId)>| match (a, b) {
            (None, x) | (x, None) => x,
            (Some(x), Some(y)) => Some(if y.0 < x.0 || (y.0 == x.0 && y.1 < x.1) { y } else { x }),
        };
        let found = scratches
            .par_iter_mut()
            .with_max_len(1)
            .map(|wk| {
                let Worker { tensor, near, killers, .. } = wk;
                let (mut best, mut costed): (Option<(f64, CandidateId)>, usize) = (None, 0);
                loop {
                    if stop.now(found(&best_bits)) {
                        if cursor.load(Ordering::Relaxed) < tasks.len() {
                            cut.store(true, Ordering::Relaxed);
                        }
                        break;
                    }
                    let i = cursor.fetch_add(1, Ordering::Relaxed);
                    let Some(task) = tasks.get(i) else { break };
                    best = better(best, run_task(tensor, near, killers, &mut costed, task));
                }
                (best, costed)
            })
            .reduce(|| (None, 0), |a, b| (better(a.0, b.0), a.1 + b.1));
        Searched { best: found.0, costed: found.1, cut: cut.into_inner() }
    }
}

/// Whether some candidate has been costed in full (and accepted) by any worker.
fn found(best_bits: &AtomicU64) -> bool {
    best_bits.load(Ordering::Relaxed) != ordered(f64::INFINITY)
}

/// The weighted longitudinal-only part of a profile's cost, over the whole horizon. Every other
/// sub-cost is ≥ 0 and every weight ≥ 0, so this plus the other sub-costs of the buckets costed
/// so far is a lower bound on the candidate's total.
fn lon_only_cost(set: &BehaviourSet, li: usize, wb: &[f64]) -> f64 {
    let base = &set.lon.base[li];
    let mut v = 0.0;
    for (r, k) in LON_ONLY.iter().enumerate() {
        for (t, c) in base[r].iter().enumerate() {
            v += wb[tensor_index(k.index(), t)] * c;
        }
    }
    v
}

/// A cheap longitudinal-only cost estimate for ordering.
fn lon_estimate(set: &BehaviourSet, li: usize, wb: &[f64], cfg: &PlannerConfig) -> f64 {
    let base = lon_only_cost(set, li, wb);
    let st = set.lon.stride;
    let w_acc = wb[tensor_index(SubCost::Acceleration.index(), 0)];
    let w_lim = wb[tensor_index(SubCost::SpeedLimit.index(), 0)];
    let mut extra = 0.0;
    for k in 1..st {
        let (v, a, s) = (set.lon.v[li * st + k], set.lon.a[li * st + k], set.lon.s[li * st + k]);
        extra += (w_acc * a * a + w_lim * viol2(v - set.world.origin.limit_at(s)).0) * cfg.dt;
    }
    base + extra
}
