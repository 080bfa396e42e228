//! The behaviour planner (paper Section IV-A): sample stitched-polynomial candidates for every
//! allowed behaviour, map them to Cartesian states with Γ⁻¹, prune infeasible ones, cost each
//! with all 30 sub-costs per time bucket, and take the argmin of `wᵀc`.
//!
//! Data flows one way: snapshot → [`Prepared`] (paths, per-behaviour worlds, longitudinal and
//! lateral profiles as struct-of-arrays: [`profiles`]; per-step obstacle pools: [`pools`]) →
//! per-candidate cost tensors ([`evaluate`], after [`screen`]ing) → argmin ([`search`]) →
//! trajectory → wire form ([`wire`]).

mod best;
mod buffers;
mod evaluate;
pub mod pools;
pub mod profiles;
mod screen;
mod search;
mod wire;

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use ipc_types::{Behaviour, EgoState, NUM_SUB_COSTS, PlanStatus, Snapshot, SnapshotError, StageTimings, SubCost};
use rayon::prelude::*;
use smallvec::SmallVec;

pub(crate) use buffers::Buffers;
pub use pools::{Near, Pools};
pub use profiles::{LatParams, LatProfiles, LonParams, LonProfiles};
pub(crate) use search::SearchScratch;

use crate::config::{ConfigError, PlannerConfig, PruneMode};
use crate::costs::{self, Discs};
use crate::path::PathError;
use crate::weights::{TENSOR_LEN, Weights};
use crate::world::{self, BehaviourWorld, Coverage, ProjectionCut};
use buffers::{SpareSet, refill_poses};
use evaluate::Costing;
use profiles::{lateral_profiles, longitudinal_profiles, longitudinal_rows};

/// Why a snapshot could not be planned in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("invalid snapshot: {0}")]
    InvalidSnapshot(#[from] SnapshotError),
    #[error("lane {lane} cannot be a reference path: {source}")]
    ReferencePath { lane: usize, source: PathError },
    #[error("the sampling grid produced no candidates")]
    NoCandidates,
    /// Every candidate leaves its path's Frenet frame (passes a centre of curvature): the SDV's
    /// state is one the candidates cannot start from (heading far off the lane, say, curving
    /// harder than the vehicle can).
    #[error("no candidate can be driven from this state: each leaves the frame of its path")]
    Undrivable,
    /// The deadline passed before the stage had an answer (while preparing, or before the
    /// search had costed any candidate in full).
    #[error("the deadline passed while {0}")]
    Deadline(&'static str),
}

/// Whether `deadline` (if any) has passed.
#[inline]
pub(crate) fn passed(deadline: Option<Instant>) -> bool {
    deadline.is_some_and(|d| Instant::now() >= d)
}

/// When a search stops: at `deadline` once it has an answer; with none yet, at `last` (at
/// `deadline` if there is no `last` or it is earlier).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stop {
    pub deadline: Option<Instant>,
    pub last: Option<Instant>,
}

impl Stop {
    /// Whether to stop now, `found` saying whether there is an answer yet.
    #[inline]
    pub fn now(&self, found: bool) -> bool {
        passed(self.deadline) && (found || self.last.is_none() || passed(self.last))
    }
}

/// `Err(PlanError::Deadline(during))` once `deadline` has passed.
#[inline]
fn check(deadline: Option<Instant>, during: &'static str) -> Result<(), PlanError> {
    if passed(deadline) { Err(PlanError::Deadline(during)) } else { Ok(()) }
}

/// Which obstacle entries a prepared snapshot keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObstacleScope {
    /// Those within reach of some candidate, with [`world::COVERAGE_SLACK_S`] and
    /// [`world::COVERAGE_SLACK_V`] to spare: exact for every candidate and for trajectories near
    /// them (refinements); [`Prepared::cost_states`] refuses others.
    #[default]
    Candidates,
    /// All of them: for costing any trajectory (a human's, say), at some cost in time.
    All,
}

/// Why [`Prepared::cost_states`] could not cost a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CostStatesError {
    #[error("behaviour {0:?} is not allowed in this snapshot")]
    NotAllowed(Behaviour),
    #[error("step {step} is outside the obstacle coverage (prepare with ObstacleScope::All)")]
    OutsideCoverage { step: usize },
}
/// One allowed behaviour, ready for costing.
#[derive(Debug, Clone)]
pub struct BehaviourSet {
    pub world: BehaviourWorld,
    pub lon: LonProfiles,
    pub lat: LatProfiles,
    pub pools: Pools,
}

impl BehaviourSet {
    pub fn candidates(&self) -> usize {
        self.lon.len() * self.lat.params.len()
    }
}

/// A candidate: behaviour, longitudinal profile, lateral profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CandidateId {
    pub behaviour: Behaviour,
    pub lon: u32,
    pub lat: u32,
}

/// One of a kind per allowed behaviour, inline (no heap: there are at most three).
type PerBehaviour<T> = SmallVec<[T; 3]>;

/// A cut preparation's buffers, back to the workspace: the next cycle would otherwise allocate
/// them again (megabytes on the paper workload, on a cycle that is already short of time).
fn give_back(
    spare: &mut Vec<SpareSet>,
    worlds: PerBehaviour<BehaviourWorld>,
    lons: PerBehaviour<LonProfiles>,
    tails: PerBehaviour<(LatProfiles, Pools)>,
) {
    spare.clear();
    for ((world, lon), (lat, pools)) in worlds.into_iter().zip(lons).zip(tails) {
        spare.push(SpareSet::of(world, lon, lat, pools));
    }
}

/// A snapshot prepared for costing: everything that does not depend on the weights.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub sets: Vec<BehaviourSet>,
    pub ego: EgoState,
    pub sequence: u64,
    discs: Discs,
    cfg: Arc<PlannerConfig>,
    prepare_us: f64,
    /// The search's buffers (the workspace's, when prepared in one).
    scratch: ScratchCell,
}

/// A [`SearchScratch`] behind a lock that is only ever tried: a search that finds it taken (two
/// searches of one `Prepared` at once) uses fresh buffers instead of waiting. A clone starts
/// with none, as buffers are not state.
#[derive(Debug, Default)]
struct ScratchCell(Mutex<SearchScratch>);

impl Clone for ScratchCell {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// The chosen candidate of the behaviour stage.
#[derive(Debug, Clone)]
pub struct BehaviourPlan {
    pub id: CandidateId,
    pub total: f64,
    pub tensor: Box<[f64; TENSOR_LEN]>,
    pub sub_costs: [f64; NUM_SUB_COSTS],
    /// States at 0.1 s from now (state 0 is the SDV's current state).
    pub trajectory: Vec<EgoState>,
    pub status: PlanStatus,
    pub candidates: usize,
    pub lon_feasible: usize,
    /// Candidates costed in full (with all 30 sub-costs over the whole horizon); the others were
    /// ruled out early by the search's bounds or a limit. Depends on the thread count (which
    /// bound is known when); the choice does not.
    pub fully_costed: usize,
    /// Whether the search stopped at a deadline before it had considered every candidate: the
    /// plan is then the best candidate found so far, not necessarily the argmin.
    pub cut: bool,
    pub timings: StageTimings,
    /// The version of the weights the plan was made with.
    pub weights_version: u64,
}

impl BehaviourPlan {
    /// A given trajectory of behaviour `b` that was not searched for — a demonstration, say —
    /// as a behaviour-stage plan, with its cost tensor (from [`Prepared::cost_states`]), for
    /// the trajectory stage to start from: `Colliding` if the tensor has an overlap, `Ok`
    /// otherwise; no candidates, no timings.
    pub fn of_trajectory(
        b: Behaviour,
        trajectory: Vec<EgoState>,
        tensor: Box<[f64; TENSOR_LEN]>,
        weights: &Weights,
    ) -> Self {
        let sub_costs = costs::sum_over_time(&tensor);
        BehaviourPlan {
            id: CandidateId { behaviour: b, lon: 0, lat: 0 },
            total: weights.dot(b.index(), &tensor),
            status: if overlaps(&sub_costs) { PlanStatus::Colliding } else { PlanStatus::Ok },
            tensor,
            sub_costs,
            trajectory,
            candidates: 0,
            lon_feasible: 0,
            fully_costed: 0,
            cut: false,
            timings: StageTimings::default(),
            weights_version: weights.version,
        }
    }
}

/// Whether summed sub-costs hold an overlap with any class of road user.
fn overlaps(sub_costs: &[f64; NUM_SUB_COSTS]) -> bool {
    [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist]
        .iter()
        .map(|k| sub_costs[k.index()])
        .sum::<f64>()
        > 0.0
}

/// All candidates' cost tensors, for learning (top-K loss-augmented inference needs them all).
#[derive(Debug, Clone)]
pub struct CandidateCosts {
    pub ids: Vec<CandidateId>,
    /// `ids.len() × TENSOR_LEN`, each `[bucket][sub-cost]` (see [`crate::weights::tensor_index`]).
    pub tensors: Vec<f64>,
    pub feasible: Vec<bool>,
}

impl CandidateCosts {
    /// Candidate `i`'s tensor (`i < ids.len()`).
    pub fn tensor(&self, i: usize) -> &[f64; TENSOR_LEN] {
        &self.tensors.as_chunks::<TENSOR_LEN>().0[i]
    }
}

/// The behaviour planner. Holds only its configuration: no state survives a call.
#[derive(Debug, Clone)]
pub struct Planner {
    /// Shared with every [`Prepared`] it makes (a clone per cycle would allocate its grids).
    cfg: Arc<PlannerConfig>,
}

impl Planner {
    pub fn new(cfg: PlannerConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Planner { cfg: Arc::new(cfg) })
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Validates the snapshot and builds everything the costing needs, with the obstacle
    /// entries that the candidates can reach ([`ObstacleScope::Candidates`]).
    pub fn prepare(&self, snap: &Snapshot) -> Result<Prepared, PlanError> {
        self.prepare_with(snap, ObstacleScope::Candidates)
    }

    /// As [`Self::prepare`], with the obstacle entries of `scope`.
    pub fn prepare_with(&self, snap: &Snapshot, scope: ObstacleScope) -> Result<Prepared, PlanError> {
        self.prepare_until(snap, scope, None)
    }

    /// As [`Self::prepare_with`], giving up with [`PlanError::Deadline`] once `deadline` has
    /// passed: the clock is read between the phases and by every (behaviour, obstacle)
    /// projection, so no stretch without a check is longer than one phase of one behaviour
    /// (about 0.3 ms on the paper workload on the machine of `bench/README.md`).
    pub fn prepare_until(
        &self,
        snap: &Snapshot,
        scope: ObstacleScope,
        deadline: Option<Instant>,
    ) -> Result<Prepared, PlanError> {
        self.prepare_only_until(snap, scope, deadline, Behaviour::ALL)
    }

    /// As [`Self::prepare_until`] for the behaviours in `only` (those of them the snapshot
    /// allows): when there is no time for all three, keeping the lane alone still gives a plan.
    pub fn prepare_only_until(
        &self,
        snap: &Snapshot,
        scope: ObstacleScope,
        deadline: Option<Instant>,
        only: &[Behaviour],
    ) -> Result<Prepared, PlanError> {
        self.prepare_into(snap, scope, deadline, only, &mut Buffers::default())
    }

    /// As [`Self::prepare_only_until`], in the buffers `ws` (the last cycle's, handed back with
    /// [`Buffers::recycle`]; [`Self::prepare_in`] with a workspace is the public way in): the
    /// same result, without allocating them again.
    pub(crate) fn prepare_into(
        &self,
        snap: &Snapshot,
        scope: ObstacleScope,
        deadline: Option<Instant>,
        only: &[Behaviour],
        ws: &mut Buffers,
    ) -> Result<Prepared, PlanError> {
        let t0 = Instant::now();
        snap.validate()?;
        let cfg: &PlannerConfig = &self.cfg;
        // The last cycle's sets (their worlds hold no share of the paths or poses, which can
        // then be refilled in place).
        let spare = &mut ws.spare;
        // In phases, each parallel over everything of its kind (the behaviours' tails being
        // short), so that two threads share three behaviours evenly: the lanes' paths with the
        // obstacles' poses; every behaviour's longitudinal profiles, which fix its coverage;
        // every (behaviour, obstacle) projection, leaving out what the coverage cannot use;
        // then each behaviour's merge, stopping points and pools.
        let (_, poses) = {
            let (paths, poses) = (&mut ws.paths, &mut ws.poses);
            rayon::join(|| paths.update(snap, cfg), || refill_poses(poses, snap, cfg.steps()))
        };
        let paths = &ws.paths;
        let ego_lane = snap.ego_lane as usize;
        let path_of = |lane: usize| match paths.get(lane) {
            Some(Ok(p)) => Ok(p),
            Some(Err(e)) => Err(PlanError::ReferencePath { lane, source: e.clone() }),
            // Validation keeps the lane indices within the lanes.
            None => Err(PlanError::ReferencePath { lane, source: PathError::TooShort }),
        };
        let origin = path_of(ego_lane)?;
        check(deadline, "preparing the paths")?;
        // One entry per behaviour, on the stack (there are at most three).
        let mut worlds: PerBehaviour<BehaviourWorld> = SmallVec::new();
        let mut lons: PerBehaviour<LonProfiles> = SmallVec::new();
        let mut tails: PerBehaviour<(LatProfiles, Pools)> = SmallVec::new();
        let mut spare = spare.drain(..);
        for &b in Behaviour::ALL.iter().filter(|b| only.contains(b)) {
            if let Some(t) = world::target_lane(snap, b) {
                let SpareSet { world: buffers, lon, lat, pools } = spare.next().unwrap_or_default();
                worlds.push(world::frame(snap, cfg, b, (t, path_of(t)?), origin, poses.clone(), buffers));
                lons.push(lon);
                tails.push((lat, pools));
            }
        }
        drop(spare);
        let discs = Discs::cover(snap.ego_length, snap.ego_width, cfg.costs.ego_circles);
        let obstacles = poses.tracks.len();
        worlds.par_iter().zip(lons.par_iter_mut()).for_each(|(w, lon)| {
            let spare = std::mem::take(lon);
            *lon = longitudinal_profiles(w, cfg, spare);
        });
        if let Err(e) = check(deadline, "sampling the profiles") {
            give_back(&mut ws.spare, worlds, lons, tails);
            return Err(e);
        }
        let mut cuts = std::mem::take(&mut ws.cuts);
        cuts.resize_with(worlds.len(), Default::default);
        for ((cut, w), lon) in cuts.iter_mut().zip(&worlds).zip(&lons) {
            *cut = match scope {
                ObstacleScope::Candidates => ProjectionCut::new_in(w, cfg, &lon.band, std::mem::take(cut)),
                ObstacleScope::All => ProjectionCut::none(cfg.steps()),
            };
        }
        // Only `ObstacleScope::All` keeps every entry; the candidates' band is the coverage else.
        let everything = matches!(scope, ObstacleScope::All).then(|| Coverage::everything(cfg.steps()));
        let projected = &mut ws.projected;
        projected.resize_with(worlds.len() * obstacles, Default::default);
        projected.par_iter_mut().enumerate().for_each(|(job, out)| {
            let (wi, oi) = (job / obstacles.max(1), job % obstacles.max(1));
            if passed(deadline) {
                out.0.clear();
                out.1.clear();
            } else {
                world::project_into(&worlds[wi], cfg, oi, &cuts[wi], out);
            }
        });
        if let Err(e) = check(deadline, "projecting the obstacles") {
            ws.cuts = cuts;
            give_back(&mut ws.spare, worlds, lons, tails);
            return Err(e);
        }
        // Every world with its run of projections (empty when there are no obstacles: each
        // world is still populated, with its stopping points).
        let projected = &*projected;
        worlds.par_iter_mut().zip(lons.par_iter()).zip(cuts.par_iter()).enumerate().for_each(
            |(wi, ((w, lon), cut))| {
                let coverage = everything.as_ref().unwrap_or(&lon.band);
                world::populate(w, snap, cfg, &projected[wi * obstacles..(wi + 1) * obstacles], coverage, cut);
            },
        );
        ws.cuts = cuts;
        if let Err(e) = check(deadline, "merging the obstacles") {
            give_back(&mut ws.spare, worlds, lons, tails);
            return Err(e);
        }
        // Rows and pools of every behaviour as six tasks rather than three: three behaviours'
        // tails on two threads would leave one idle.
        let mut bases: PerBehaviour<Vec<profiles::LonRows>> =
            lons.iter_mut().map(|l| std::mem::take(&mut l.base)).collect();
        rayon::join(
            || {
                worlds.par_iter().zip(lons.par_iter()).zip(bases.par_iter_mut()).for_each(|((w, lon), base)| {
                    longitudinal_rows(w, cfg, lon, base);
                })
            },
            || {
                worlds.par_iter().zip(lons.par_iter()).zip(tails.par_iter_mut()).for_each(|((w, lon), tail)| {
                    let (spare_lat, spare_pools) = std::mem::take(tail);
                    let lat = lateral_profiles(w, cfg, spare_lat);
                    let pools = Pools::build(w, lon, &lat, cfg, &discs, spare_pools);
                    *tail = (lat, pools);
                })
            },
        );
        let mut sets = std::mem::take(&mut ws.sets);
        sets.clear();
        sets.extend(worlds.into_iter().zip(lons).zip(bases.into_iter().zip(tails)).map(
            |((world, mut lon), (base, (lat, pools)))| {
                lon.base = base;
                BehaviourSet { world, lon, lat, pools }
            },
        ));
        let done = if sets.iter().all(|s| s.candidates() == 0) {
            Err(PlanError::NoCandidates)
        } else {
            check(deadline, "building the pools")
        };
        if let Err(e) = done {
            ws.keep_sets(sets);
            return Err(e);
        }
        Ok(Prepared {
            sets,
            ego: snap.ego,
            sequence: snap.sequence,
            discs,
            cfg: Arc::clone(&self.cfg),
            prepare_us: t0.elapsed().as_secs_f64() * 1e6,
            scratch: ScratchCell(Mutex::new(std::mem::take(&mut ws.search))),
        })
    }

    /// Prepares the snapshot and returns the argmin candidate with its trajectory.
    pub fn plan(&self, snap: &Snapshot, weights: &Weights) -> Result<BehaviourPlan, PlanError> {
        self.prepare(snap)?.argmin(weights)
    }
}

impl Prepared {
    /// The search's buffers, for the workspace to keep.
    pub(crate) fn take_scratch(&mut self) -> SearchScratch {
        std::mem::take(self.scratch.0.get_mut().unwrap_or_else(PoisonError::into_inner))
    }

    pub fn candidates(&self) -> usize {
        self.sets.iter().map(BehaviourSet::candidates).sum()
    }

    pub fn set(&self, b: Behaviour) -> Option<&BehaviourSet> {
        self.sets.iter().find(|s| s.world.behaviour == b)
    }

    /// The argmin of `wᵀc` over every candidate of every allowed behaviour; ties go to the
    /// lowest [`CandidateId`], so the answer does not depend on the number of threads.
    pub fn argmin(&self, weights: &Weights) -> Result<BehaviourPlan, PlanError> {
        self.argmin_until(weights, None)
    }

    /// [`Self::argmin`], anytime: once `deadline` passes the search stops and the best
    /// candidate costed in full so far is the answer (with [`BehaviourPlan::cut`] set; the
    /// search takes the most promising longitudinal profiles first, so that is a good one), or
    /// [`PlanError::Deadline`] if there is none yet. The clock is read before every lateral
    /// candidate. Without a deadline, or when the search ends before it, the answer is the
    /// argmin, whatever the thread count.
    pub fn argmin_until(&self, weights: &Weights, deadline: Option<Instant>) -> Result<BehaviourPlan, PlanError> {
        self.argmin_until_or(weights, deadline, deadline)
    }

    /// [`Self::argmin_until`], except that a search with no candidate costed in full by
    /// `deadline` goes on until it has one (the first it finishes is the answer), or until
    /// `last`: a caller that has time after the search (the trajectory stage's share) would
    /// rather send an unrefined plan than none.
    pub fn argmin_until_or(
        &self,
        weights: &Weights,
        deadline: Option<Instant>,
        last: Option<Instant>,
    ) -> Result<BehaviourPlan, PlanError> {
        self.argmin_until_or_then(weights, deadline, last, |plan| plan)
    }

    /// [`Self::argmin_until_or`], handing the plan to `then` as soon as it is made, on this
    /// thread, and returning what `then` returns. Past `deadline` the search goes on without a
    /// helper thread that is still in a task (one the kernel has descheduled, say) and counts
    /// as cut; one still in an ordering estimate is left behind sooner (its profile is searched
    /// last, which changes the time, not the answer). This waits for them only after `then`, so
    /// a caller that sends the plan from `then` is not held up by them. Before the deadline, or
    /// without one, every task is waited for, and the plan is the argmin whatever the thread
    /// count.
    pub fn argmin_until_or_then<R>(
        &self,
        weights: &Weights,
        deadline: Option<Instant>,
        last: Option<Instant>,
        then: impl FnOnce(Result<BehaviourPlan, PlanError>) -> R,
    ) -> R {
        self.with_scratch(|scratch| {
            rayon::in_place_scope(|scope| then(self.argmin_in(scope, weights, Stop { deadline, last }, scratch)))
        })
    }

    /// Calls `f` with the search's buffers: the workspace's, or fresh ones when another search
    /// of this `Prepared` has them.
    pub(crate) fn with_scratch<R>(&self, f: impl FnOnce(&mut SearchScratch) -> R) -> R {
        let (mut guard, mut fresh) = (self.scratch.0.try_lock().ok(), None);
        let scratch = match guard.as_deref_mut() {
            Some(s) => s,
            None => fresh.insert(SearchScratch::default()),
        };
        f(scratch)
    }

    /// [`Self::argmin_until_or`] in `scope`: the search's helper jobs are spawned in it, and
    /// one left behind past the deadline (see `search`) may still run when this returns.
    pub(crate) fn argmin_in<'s>(
        &'s self,
        scope: &rayon::Scope<'s>,
        weights: &'s Weights,
        stop: Stop,
        scratch: &'s mut SearchScratch,
    ) -> Result<BehaviourPlan, PlanError> {
        let t0 = Instant::now();
        let search::ScratchParts { first, fallback, near, kept } = scratch.parts();
        let bb = self.cfg.branch_and_bound;
        let first = self.search(scope, weights, self.cfg.prune, bb, true, stop, first);
        let (mut best, mut costed, mut cut) = (first.best, first.costed, first.cut);
        let mut status = PlanStatus::Ok;
        if best.is_none() && !cut {
            // Nothing feasible: return the least-cost candidate anyway and say so. The bounds
            // hold whatever the feasibility, and this is when a deadline matters most.
            let fallback = self.search(scope, weights, PruneMode::CostAll, bb, false, stop, fallback);
            (best, costed, cut) = (fallback.best, costed + fallback.costed, fallback.cut);
            status = PlanStatus::NoFeasibleCandidate;
        }
        let (_, id) = best.ok_or(if cut { PlanError::Deadline("searching") } else { PlanError::Undrivable })?;
        let (mut tensor, mut trajectory) = search::plan_buffers(kept);
        trajectory.reserve(self.cfg.steps() + 1);
        self.evaluate_id_in(id, &mut tensor, Some(&mut trajectory), near);
        let total = weights.dot(id.behaviour.index(), &tensor);
        let sub_costs = costs::sum_over_time(&tensor);
        if status == PlanStatus::Ok && overlaps(&sub_costs) {
            status = PlanStatus::Colliding;
        }
        let behaviour_us = t0.elapsed().as_secs_f64() * 1e6;
        Ok(BehaviourPlan {
            id,
            total,
            tensor,
            sub_costs,
            trajectory,
            status,
            candidates: self.candidates(),
            fully_costed: costed,
            cut,
            lon_feasible: self
                .sets
                .iter()
                .map(|s| s.lon.feasible.iter().filter(|f| **f).count() * s.lat.params.len())
                .sum(),
            timings: StageTimings {
                prepare_us: self.prepare_us,
                behaviour_us,
                trajectory_us: 0.0,
                total_us: self.prepare_us + behaviour_us,
            },
            weights_version: weights.version,
        })
    }

    /// Every candidate's cost tensor (no pruning, no bounds).
    pub fn all_costs(&self) -> CandidateCosts {
        let mut ids = Vec::with_capacity(self.candidates());
        for set in &self.sets {
            for li in 0..set.lon.len() {
                for lj in 0..set.lat.params.len() {
                    ids.push(CandidateId { behaviour: set.world.behaviour, lon: li as u32, lat: lj as u32 });
                }
            }
        }
        let mut tensors = vec![0.0; ids.len() * TENSOR_LEN];
        let feasible: Vec<bool> = tensors
            .par_chunks_mut(TENSOR_LEN)
            .zip(ids.par_iter())
            .map(|(chunk, id)| {
                let mut t = [0.0; TENSOR_LEN];
                let ok = self.evaluate_id(*id, &mut t, None);
                chunk.copy_from_slice(&t);
                ok
            })
            .collect();
        CandidateCosts { ids, tensors, feasible }
    }

    /// Re-evaluates one candidate fully; returns whether it is feasible.
    pub fn evaluate_id(
        &self,
        id: CandidateId,
        tensor: &mut [f64; TENSOR_LEN],
        out: Option<&mut Vec<EgoState>>,
    ) -> bool {
        self.evaluate_id_in(id, tensor, out, &mut Near::default())
    }

    /// [`Self::evaluate_id`] with `near`'s buffers.
    fn evaluate_id_in(
        &self,
        id: CandidateId,
        tensor: &mut [f64; TENSOR_LEN],
        out: Option<&mut Vec<EgoState>>,
        near: &mut Near,
    ) -> bool {
        let Some(set) = self.set(id.behaviour) else { return false };
        near.reset(set, id.lon as usize);
        let cx = Costing { set, cfg: &self.cfg, discs: &self.discs, ego: &self.ego, prune: PruneMode::CostAll };
        evaluate::evaluate(&cx, (id.lon as usize, id.lat as usize), near, tensor, None, out).feasible
    }

    /// The SDV's footprint circles.
    pub fn discs(&self) -> &Discs {
        &self.discs
    }

    /// The configuration it was prepared with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The trajectory of any candidate (for drawing them all).
    pub fn trajectory(&self, id: CandidateId) -> Vec<EgoState> {
        let mut out = Vec::with_capacity(self.cfg.steps() + 1);
        let mut t = [0.0; TENSOR_LEN];
        self.evaluate_id(id, &mut t, Some(&mut out));
        out
    }
}
