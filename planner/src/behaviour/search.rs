//! The argmin: best-first ordering of the longitudinal profiles, a shared cursor over them, and
//! branch and bound on lower bounds of the candidates' totals.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

use ipc_types::{EgoState, SubCost};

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
    /// One per search of a plan: the first, and the fallback's when nothing is feasible. Each
    /// stays lent to its helpers until the plan's scope ends, so the fallback needs its own.
    rounds: [Round; 2],
    /// For costing the chosen candidate again, with its states.
    near: Near,
    /// The last plan's tensor and trajectory, handed back with [`SearchScratch::keep`].
    kept: Kept,
}

impl SearchScratch {
    /// Takes back a plan's tensor and trajectory, for the next plan to be written into.
    pub(crate) fn keep(&mut self, tensor: Box<[f64; TENSOR_LEN]>, trajectory: Vec<EgoState>) {
        self.kept = Some((tensor, trajectory));
    }

    /// Its parts, each borrowed on its own (the rounds for as long as their helpers may run).
    pub(super) fn parts(&mut self) -> ScratchParts<'_> {
        let [first, fallback] = &mut self.rounds;
        ScratchParts { first, fallback, near: &mut self.near, kept: &mut self.kept }
    }
}

/// [`SearchScratch`] split.
pub(super) struct ScratchParts<'a> {
    pub first: &'a mut Round,
    pub fallback: &'a mut Round,
    pub near: &'a mut Near,
    pub kept: &'a mut Kept,
}

/// The last plan's tensor and trajectory.
pub(super) type Kept = Option<(Box<[f64; TENSOR_LEN]>, Vec<EgoState>)>;

/// The kept tensor and (emptied) trajectory, or new ones.
pub(super) fn plan_buffers(kept: &mut Kept) -> (Box<[f64; TENSOR_LEN]>, Vec<EgoState>) {
    let (tensor, mut trajectory) = kept.take().unwrap_or_else(|| (Box::new([0.0; TENSOR_LEN]), Vec::new()));
    trajectory.clear();
    (tensor, trajectory)
}

/// One search's shared state: the profiles to search (`keys`) and their ordering estimates
/// (`estimates[i]` the bits of key `i`'s, written by whichever thread estimated it), the
/// ordered tasks, the cursors over both, the best total so far, and each thread's buffers
/// (`workers[0]` the calling thread's; `estimators[i]` and `helpers[i]` those of helper `i`
/// in each phase, apart because a helper left behind in the first may still hold its own).
#[derive(Debug, Default)]
pub(super) struct Round {
    keys: Vec<(usize, usize)>,
    estimates: Vec<AtomicU64>,
    next_estimate: AtomicUsize,
    estimators: Vec<Estimator>,
    estimating: Vec<AtomicBool>,
    tasks: Vec<(f64, usize, usize)>,
    workers: Vec<Worker>,
    helpers: Vec<Published>,
    cursor: AtomicUsize,
    best_bits: AtomicU64,
    cut: AtomicBool,
}

/// A helper's buffer for the ordering estimates.
#[derive(Debug, Default)]
struct Estimator {
    near: Near,
}

/// What a helper thread has found so far, readable while it works: the calling thread goes on
/// without a helper that the kernel has descheduled mid-task, with its results up to then.
#[derive(Debug, Default)]
struct Published {
    /// Set before the helper claims a task, cleared once that task's result is published.
    busy: AtomicBool,
    /// The helper's best candidate and its count of candidates costed in full, at its last
    /// improvement or finished task.
    result: Mutex<(Option<(f64, CandidateId)>, usize)>,
}

/// One worker's buffers.
#[derive(Debug)]
struct Worker {
    tensor: Box<[f64; TENSOR_LEN]>,
    near: Near,
    killers: Killers,
}

impl Worker {
    /// Room for a task's steps.
    fn reserve(&mut self, stride: usize) {
        self.near.reserve(stride);
        self.killers.reserve(stride);
    }
}

impl Default for Worker {
    fn default() -> Self {
        Worker { tensor: Box::new([0.0; TENSOR_LEN]), near: Near::default(), killers: Killers::default() }
    }
}

/// Steps between the states the ordering estimate looks at.
const ESTIMATE_STRIDE: usize = 10;

/// The lower of two (total, id) pairs; ties go to the lower id, so the minimum is one whatever
/// the order the threads found them in.
fn better(a: Option<(f64, CandidateId)>, b: Option<(f64, CandidateId)>) -> Option<(f64, CandidateId)> {
    match (a, b) {
        (None, x) | (x, None) => x,
        (Some(x), Some(y)) => Some(if y.0 < x.0 || (y.0 == x.0 && y.1 < x.1) { y } else { x }),
    }
}

/// The next item from a shared cursor, for phase 1 and 2 alike. A helper (`busy`) is marked
/// busy before it claims (both SeqCst), and unmarked here when the items have run out, or by
/// [`done`] once its item's result is in: a thread that sees the cursor run out and then every
/// mark clear knows each claimed item's result is in.
fn claim<'a, T>(cursor: &AtomicUsize, items: &'a [T], busy: Option<&AtomicBool>) -> Option<(usize, &'a T)> {
    if let Some(b) = busy {
        b.store(true, Ordering::SeqCst);
    }
    let i = cursor.fetch_add(1, Ordering::SeqCst);
    let item = items.get(i);
    if item.is_none() {
        done(busy);
    }
    item.map(|t| (i, t))
}

/// A helper's claimed item is done (see [`claim`]).
fn done(busy: Option<&AtomicBool>) {
    if let Some(b) = busy {
        b.store(false, Ordering::SeqCst);
    }
}

/// Phase 2 of a search, as each thread sees it: everything shared, borrowed for the plan's
/// scope `'s` (a helper may still be in a task when the calling thread has answered).
#[derive(Clone, Copy)]
struct Costs<'s> {
    prepared: &'s Prepared,
    weights: &'s Weights,
    tasks: &'s [(f64, usize, usize)],
    cursor: &'s AtomicUsize,
    best_bits: &'s AtomicU64,
    cut: &'s AtomicBool,
    stop: Stop,
    prune: PruneMode,
    bound: bool,
    require_feasible: bool,
}

impl Costs<'_> {
    /// Takes tasks strictly in order from the shared cursor (rather than a share of the list),
    /// so no thread spends its time on the worst profiles while the best total is still
    /// unknown; which thread costs what varies, the minimum does not. A helper (`publish`) is
    /// marked busy while in a task (see [`claim`]) and publishes what it found as it goes.
    fn work(&self, wk: &mut Worker, publish: Option<&Published>) -> (Option<(f64, CandidateId)>, usize) {
        let (mut best, mut costed) = (None, 0);
        loop {
            if self.stop.now(found(self.best_bits)) {
                if self.cursor.load(Ordering::Relaxed) < self.tasks.len() {
                    self.cut.store(true, Ordering::Relaxed);
                }
                break;
            }
            let busy = publish.map(|p| &p.busy);
            let Some((_, task)) = claim(self.cursor, self.tasks, busy) else { break };
            best = better(best, self.task(wk, &mut costed, task, best, publish));
            if let Some(p) = publish {
                *p.result.lock().unwrap_or_else(PoisonError::into_inner) = (best, costed);
            }
            done(busy);
        }
        (best, costed)
    }

    /// One longitudinal profile with every lateral one: the best of them, if any.
    fn task(
        &self,
        wk: &mut Worker,
        costed: &mut usize,
        &(_, si, li): &(f64, usize, usize),
        prior: Option<(f64, CandidateId)>,
        publish: Option<&Published>,
    ) -> Option<(f64, CandidateId)> {
        let Worker { tensor, near, killers, .. } = wk;
        let p = self.prepared;
        let set = &p.sets[si];
        let b = set.world.behaviour;
        let wb = self.weights.behaviour(b.index());
        let lon_cost = lon_only_cost(set, li, wb);
        // The longitudinal part alone already loses: no lateral profile can win.
        if self.bound && exceeds_best(lon_cost, self.best_bits) {
            return None;
        }
        near.reset(set, li);
        let cx = Costing { set, cfg: &p.cfg, discs: &p.discs, ego: &p.ego, prune: self.prune };
        let mut local: Option<(f64, CandidateId)> = None;
        for lj in 0..set.lat.params.len() {
            if self.stop.now(found(self.best_bits)) {
                self.cut.store(true, Ordering::Relaxed);
                break;
            }
            if self.bound && !screen(&cx, (li, lj), near, wb, (lon_cost, self.best_bits), killers) {
                continue;
            }
            let bnd = self.bound.then_some((wb, self.best_bits, lon_cost));
            let o = evaluate(&cx, (li, lj), near, tensor, bnd, None);
            *costed += usize::from(o.finished);
            if !o.finished || (self.require_feasible && !o.feasible) {
                continue;
            }
            let total: f64 = wb.iter().zip(tensor.iter()).map(|(w, c)| w * c).sum();
            let id = CandidateId { behaviour: b, lon: li as u32, lat: lj as u32 };
            let improved = better(local, Some((total, id)));
            if improved != local {
                local = improved;
                if let Some(p) = publish {
                    *p.result.lock().unwrap_or_else(PoisonError::into_inner) = (better(prior, local), *costed);
                }
            }
            self.best_bits.fetch_min(ordered(total), Ordering::Relaxed);
        }
        local
    }
}

/// Phase 1 of a search, as each thread sees it (see [`Costs`]).
#[derive(Clone, Copy)]
struct Estimation<'s> {
    prepared: &'s Prepared,
    weights: &'s Weights,
    keys: &'s [(usize, usize)],
    estimates: &'s [AtomicU64],
    next: &'s AtomicUsize,
    prune: PruneMode,
    deadline: Option<Instant>,
}

impl Estimation<'_> {
    /// Estimates profiles taken from the shared cursor (see [`claim`]), each into its own slot
    /// (so the order is the same whoever estimated what). Returns how many it estimated.
    fn work(&self, near: &mut Near, busy: Option<&AtomicBool>) -> u32 {
        let p = self.prepared;
        let mut estimated = 0;
        while let Some((i, &(si, li))) = claim(self.next, self.keys, busy) {
            // Past the deadline no estimate: the slot's infinity puts it last (the search will
            // stop anyway).
            if !passed(self.deadline) {
                let set = &p.sets[si];
                let wb = self.weights.behaviour(set.world.behaviour.index());
                near.reset(set, li);
                let n = set.lon.stride - 1;
                let lj = set.lat.straight;
                let coarse = (ESTIMATE_STRIDE..=n).step_by(ESTIMATE_STRIDE);
                let cx = Costing { set, cfg: &p.cfg, discs: &p.discs, ego: &p.ego, prune: self.prune };
                let est = partial_cost(&cx, (li, lj), near, wb, coarse, None, None)
                    .map_or(f64::INFINITY, |c| c * ESTIMATE_STRIDE as f64)
                    + lon_estimate(set, li, wb, &p.cfg);
                self.estimates[i].store(est.to_bits(), Ordering::SeqCst);
                estimated += 1;
            }
            done(busy);
        }
        estimated
    }
}

/// Waits while any of `busy` is set, yielding the core (the helper may be waiting for this
/// one), until `give_up` says to go on without it; returns whether it did.
fn wait_for<'a>(busy: impl IntoIterator<Item = &'a AtomicBool>, give_up: impl Fn() -> bool) -> bool {
    for b in busy {
        while b.load(Ordering::SeqCst) {
            if give_up() {
                return true;
            }
            std::thread::yield_now();
        }
    }
    false
}

impl Prepared {
    /// Lowest-cost feasible (or, with `require_feasible = false`, any) candidate, costing under
    /// `prune` (the fallback for when nothing is feasible costs everything); and how many
    /// candidates were costed in full (the others were ruled out by bounds or limits on the way:
    /// which ones depends on the thread count, the minimum does not). Past `stop.deadline` no
    /// candidate is started: the search ends with the best so far, or, with none yet, goes on
    /// until it has one or `stop.last` passes.
    ///
    /// The pool's other threads cost candidates as jobs spawned in `scope`. Without a deadline
    /// (or before it) this waits for each to finish its task; past it, it goes on without a
    /// helper still in one, with that helper's results so far, and the search counts as cut: a
    /// helper descheduled mid-task (the kernel's own threads can keep a core for milliseconds)
    /// then holds up only the end of `scope`, after the caller has answered.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn search<'s>(
        &'s self,
        scope: &rayon::Scope<'s>,
        weights: &'s Weights,
        prune: PruneMode,
        bound: bool,
        require_feasible: bool,
        stop: Stop,
        round: &'s mut Round,
    ) -> Searched {
        let deadline = stop.deadline;
        round.keys.clear();
        for (si, set) in self.sets.iter().enumerate() {
            for li in 0..set.lon.len() {
                if prune == PruneMode::Skip && !set.lon.feasible[li] {
                    continue;
                }
                round.keys.push((si, li));
            }
        }
        let workers = rayon::current_num_threads().max(1);
        round.workers.resize_with(workers, Worker::default);
        round.helpers.resize_with(workers - 1, Published::default);
        round.estimators.resize_with(workers - 1, Estimator::default);
        round.estimating.resize_with(workers - 1, AtomicBool::default);
        let stride = self.sets.iter().map(|s| s.lon.stride).max().unwrap_or(0);
        for w in round.workers.iter_mut() {
            w.killers.reset();
            // Which worker gets which profiles depends on the scheduling (one may take them
            // all while the other is descheduled), so each has room for the most any needs:
            // a buffer grown when first needed would allocate in whichever cycle that is.
            w.reserve(stride);
        }
        for e in round.estimators.iter_mut() {
            e.near.reserve(stride);
        }
        if bound {
            if round.estimates.len() < round.keys.len() {
                round.estimates.resize_with(round.keys.len(), AtomicU64::default);
            }
            for e in round.estimates.iter_mut() {
                *e.get_mut() = f64::INFINITY.to_bits();
            }
            *round.next_estimate.get_mut() = 0;
            for b in round.estimating.iter_mut() {
                *b.get_mut() = false;
            }
        }
        *round.cursor.get_mut() = 0;
        *round.best_bits.get_mut() = ordered(f64::INFINITY);
        *round.cut.get_mut() = false;
        for h in round.helpers.iter_mut() {
            *h.busy.get_mut() = false;
            *h.result.get_mut().unwrap_or_else(PoisonError::into_inner) = (None, 0);
        }
        // From here on the parts are lent to the helpers' jobs, for the plan's scope.
        let Round {
            keys,
            estimates,
            next_estimate,
            estimators,
            estimating,
            tasks,
            workers,
            helpers,
            cursor,
            best_bits,
            cut,
        } = round;
        tasks.clear();
        if bound {
            // Phase 1, per longitudinal profile: its near-obstacle lists, and an estimate of its
            // best candidate (the longitudinal-only part plus every 10th step of the lateral
            // profile that goes straight back to the path). Phase 2 costs candidates in that
            // order, so a good total is found early and the bounds bite; the order changes the
            // time, never the answer. Helpers estimate in jobs of the plan's scope too, and one
            // still in an estimate at the deadline is left behind (its profile goes last).
            let ordering = Estimation {
                prepared: self,
                weights,
                keys: &keys[..],
                estimates: &estimates[..],
                next: next_estimate,
                prune,
                deadline,
            };
            let estimating = &estimating[..];
            for (e, busy) in estimators.iter_mut().zip(estimating) {
                scope.spawn(move |_| {
                    ordering.work(&mut e.near, Some(busy));
                });
            }
            let t0 = Instant::now();
            let mine = ordering.work(&mut workers[0].near, None);
            // A helper's last estimate should take about as long as one of these: waited for
            // up to four times that (and 20 µs), it is left behind (its profile goes last).
            let patience = t0.elapsed() * 4 / mine.max(1) + Duration::from_micros(20);
            let waiting = Instant::now();
            wait_for(estimating, || passed(deadline) || waiting.elapsed() > patience);
            tasks.extend(
                keys.iter()
                    .zip(estimates.iter())
                    .map(|(&(si, li), e)| (f64::from_bits(e.load(Ordering::SeqCst)), si, li)),
            );
        } else {
            // No bound: the order does not matter.
            tasks.extend(keys.iter().map(|&(si, li)| (0.0, si, li)));
        }
        // (si, li) is unique, so the order is total and an unstable sort (which needs no
        // buffer) gives the one order.
        tasks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let tasks: &'s Vec<_> = tasks;
        let costs = Costs {
            prepared: self,
            weights,
            tasks: &tasks[..],
            cursor,
            best_bits,
            cut,
            stop,
            prune,
            bound,
            require_feasible,
        };
        let helpers = &helpers[..];
        let Some((mine, theirs)) = workers.split_first_mut() else {
            return Searched { best: None, costed: 0, cut: false };
        };
        for (wk, publish) in theirs.iter_mut().zip(helpers) {
            scope.spawn(move |_| {
                costs.work(wk, Some(publish));
            });
        }
        let (mut best, mut costed) = costs.work(mine, None);
        // The helpers' last tasks. A helper that has not started (its job still queued, the
        // thread asleep or busy elsewhere) is not busy: this thread did its share.
        let left_behind = wait_for(helpers.iter().map(|p| &p.busy), || stop.now(found(best_bits)));
        for p in helpers {
            // Held only for a copy; a helper caught in it (left behind there) is counted out.
            if let Ok(r) = p.result.try_lock() {
                best = better(best, r.0);
                costed += r.1;
            }
        }
        if left_behind {
            cut.store(true, Ordering::Relaxed);
        }
        Searched { best, costed, cut: cut.load(Ordering::Relaxed) }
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
