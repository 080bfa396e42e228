//! The behaviour planner (paper Section IV-A): sample stitched-polynomial candidates for every
//! allowed behaviour, map them to Cartesian states with Γ⁻¹, prune infeasible ones, cost each
//! with all 30 sub-costs per time bucket, and take the argmin of `wᵀc`.
//!
//! Data flows one way: snapshot → [`Prepared`] (paths, per-behaviour worlds, longitudinal and
//! lateral profiles as struct-of-arrays) → per-candidate cost tensors → argmin → trajectory.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use ipc_types::{
    Behaviour, EgoState, NUM_SUB_COSTS, NUM_TIME_BUCKETS, Plan, PlanStatus, Snapshot, SnapshotError, StageTimings,
    SubCost,
};
use rayon::prelude::*;

use crate::config::{ConfigError, LongitudinalMid, PlannerConfig, PruneMode};
use crate::costs::obstacle::{Discs, Swept};
use crate::costs::{self, BucketRow, Sink, Step, bucket_of};
use crate::path::{CartesianState, FrenetState, PathError, frenet_to_cartesian};
use crate::poly::Stitched;
use crate::weights::{TENSOR_LEN, Weights, tensor_index};
use crate::world::{self, BehaviourWorld, Coverage, ObstaclePoses, ProjectionCut};

/// Why a snapshot could not be planned in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("invalid snapshot: {0}")]
    InvalidSnapshot(#[from] SnapshotError),
    #[error("lane {lane} cannot be a reference path: {source}")]
    ReferencePath { lane: usize, source: PathError },
    #[error("the sampling grid produced no candidates")]
    NoCandidates,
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

/// Sub-costs that depend only on the longitudinal profile, precomputed once per profile.
const LON_ONLY: [SubCost; 5] = [
    SubCost::Progress,
    SubCost::YieldPedestrian,
    SubCost::YieldCrossingVehicle,
    SubCost::YieldStopLine,
    SubCost::YieldRedSignal,
];

/// One profile's [`LON_ONLY`] rows, `[row][bucket]`.
type LonRows = [[f64; NUM_TIME_BUCKETS]; LON_ONLY.len()];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LonParams {
    pub mid_speed: f64,
    pub mid_time: f64,
    pub end_speed: f64,
    pub end_time: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatParams {
    pub mid_offset: f64,
    pub mid_arc: f64,
    pub end_arc: f64,
}

/// Longitudinal profiles of one behaviour as struct-of-arrays: profile `i`, state `k` at
/// `i * stride + k` (k = 0..=n).
#[derive(Debug, Clone)]
pub struct LonProfiles {
    pub stride: usize,
    pub params: Vec<LonParams>,
    pub s: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub feasible: Vec<bool>,
    /// Where the profiles are, per step ([`Coverage::of_profiles`]): the world's obstacle
    /// coverage, and how far ahead the trajectory stage looks for leaders.
    pub band: Coverage,
    /// The [`LON_ONLY`] rows of the cost tensor, `[profile][row][bucket]`.
    base: Vec<LonRows>,
    /// Time bucket of each step.
    buckets: Vec<u8>,
    /// Steps the screening pass visits: every step, coarse to fine (every 16th, then every 8th,
    /// 4th, 2nd, the rest) and late to early within each level, so a violation anywhere in the
    /// horizon shows within a few steps (costs tend to pile up late: braking leaders, stop points).
    screen_order: Vec<usize>,
}

impl LonProfiles {
    pub fn len(&self) -> usize {
        self.params.len()
    }
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }
}

#[derive(Debug, Clone)]
pub struct LatProfiles {
    pub params: Vec<LatParams>,
    pub polys: Vec<Stitched>,
    /// Range of `d` over every profile: the band that obstacles are looked for in.
    pub d_lo: f64,
    pub d_hi: f64,
    /// Largest |d'| of any profile, which bounds the SDV's heading relative to the path.
    pub max_slope: f64,
    /// The profile that returns to the path soonest with no offset (for ordering estimates).
    pub straight: usize,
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

/// A snapshot prepared for costing: everything that does not depend on the weights.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub sets: Vec<BehaviourSet>,
    pub ego: EgoState,
    pub sequence: u64,
    discs: Discs,
    cfg: PlannerConfig,
    prepare_us: f64,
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
    pub timings: StageTimings,
}

impl BehaviourPlan {
    /// The wire form of this plan.
    pub fn to_wire(&self, sequence: u64, weights_version: u64) -> Box<Plan> {
        let mut p = Box::new(Plan::default());
        p.sequence = sequence;
        p.weights_version = weights_version;
        p.behaviour = self.id.behaviour.code();
        p.status = self.status as u8;
        p.candidates_evaluated = self.candidates as u32;
        p.candidates_feasible = self.lon_feasible as u32;
        p.total_cost = self.total;
        p.coarse_cost = self.total;
        p.sub_costs = self.sub_costs;
        for s in self.trajectory.iter().take(ipc_types::MAX_PLAN_STEPS) {
            // Capacity is checked by `take`.
            let _ = p.trajectory.push(*s);
        }
        p.timings = self.timings;
        p
    }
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
    cfg: PlannerConfig,
}

struct Outcome {
    feasible: bool,
    finished: bool,
}

/// f64 → u64 preserving order, for a lock-free shared minimum.
fn ordered(f: f64) -> u64 {
    let b = f.to_bits();
    if b >> 63 == 0 { b | (1 << 63) } else { !b }
}

fn unordered(u: u64) -> f64 {
    if u >> 63 == 1 { f64::from_bits(u & !(1 << 63)) } else { f64::from_bits(!u) }
}

/// Whether a lower bound on a candidate's total rules it out against the best total so far.
/// The bounds are sums in other orders than the total's, so a candidate that ties the best
/// (two profiles can cost the same to the bit) may see its bound a few ulps above it: the
/// slack keeps ties costed, so the lowest id wins whichever thread found the other first.
#[inline]
fn exceeds_best(bound: f64, best: &AtomicU64) -> bool {
    let best = unordered(best.load(Ordering::Relaxed));
    bound > best + 1e-9 * best.abs().max(bound.abs()).max(1.0)
}

impl Planner {
    pub fn new(cfg: PlannerConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Planner { cfg })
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
        let t0 = Instant::now();
        snap.validate()?;
        let cfg = &self.cfg;
        // In phases, each parallel over everything of its kind (the behaviours' tails being
        // short), so that two threads share three behaviours evenly: the lanes' paths with the
        // obstacles' poses; every behaviour's longitudinal profiles, which fix its coverage;
        // every (behaviour, obstacle) projection, leaving out what the coverage cannot use;
        // then each behaviour's merge, stopping points and pools.
        let (paths, poses) =
            rayon::join(|| world::lane_paths(snap, cfg), || Arc::new(ObstaclePoses::of(snap, cfg.steps())));
        let ego_lane = snap.ego_lane as usize;
        let path_of = |lane: usize| match &paths[lane] {
            Ok(p) => Ok(p),
            Err(e) => Err(PlanError::ReferencePath { lane, source: e.clone() }),
        };
        let origin = path_of(ego_lane)?;
        let mut worlds = Vec::new();
        for &b in Behaviour::ALL {
            if let Some(t) = world::target_lane(snap, b) {
                worlds.push(world::frame(snap, cfg, b, (t, path_of(t)?), origin, poses.clone()));
            }
        }
        let discs = Discs::cover(snap.ego_length, snap.ego_width, cfg.costs.ego_circles);
        let obstacles = poses.tracks.len();
        let jobs: Vec<(usize, usize)> =
            (0..worlds.len()).flat_map(|wi| (0..obstacles).map(move |oi| (wi, oi))).collect();
        let lons: Vec<LonProfiles> = worlds.par_iter().map(|w| longitudinal_profiles(w, cfg)).collect();
        let (coverages, cuts): (Vec<Coverage>, Vec<ProjectionCut>) = worlds
            .iter()
            .zip(&lons)
            .map(|(w, lon)| match scope {
                ObstacleScope::Candidates => (lon.band.clone(), ProjectionCut::new(w, cfg, &lon.band)),
                ObstacleScope::All => (Coverage::everything(cfg.steps()), ProjectionCut::none(cfg.steps())),
            })
            .unzip();
        let projected: Vec<world::Projected> =
            jobs.par_iter().map(|&(wi, oi)| world::project(&worlds[wi], cfg, oi, &cuts[wi])).collect();
        let mut projected = projected.into_iter();
        let per_world: Vec<Vec<world::Projected>> =
            (0..worlds.len()).map(|_| projected.by_ref().take(obstacles).collect()).collect();
        worlds.par_iter_mut().zip(coverages).zip(per_world.into_par_iter().zip(&cuts)).for_each(
            |((w, coverage), (projected, cut))| {
                world::populate(w, snap, cfg, projected, coverage, cut);
            },
        );
        // Rows and pools of every behaviour as six tasks rather than three: three behaviours'
        // tails on two threads would leave one idle.
        let (rows, tails): (Vec<_>, Vec<_>) = rayon::join(
            || worlds.par_iter().zip(&lons).map(|(w, lon)| longitudinal_rows(w, cfg, lon)).collect(),
            || {
                worlds
                    .par_iter()
                    .zip(&lons)
                    .map(|(w, lon)| {
                        let lat = lateral_profiles(w, cfg);
                        let pools = Pools::build(w, lon, &lat, cfg, &discs);
                        (lat, pools)
                    })
                    .collect()
            },
        );
        let sets: Vec<BehaviourSet> = worlds
            .into_iter()
            .zip(lons)
            .zip(rows.into_iter().zip(tails))
            .map(|((world, mut lon), (base, (lat, pools)))| {
                lon.base = base;
                BehaviourSet { world, lon, lat, pools }
            })
            .collect();
        if sets.iter().all(|s| s.candidates() == 0) {
            return Err(PlanError::NoCandidates);
        }
        Ok(Prepared {
            sets,
            ego: snap.ego,
            sequence: snap.sequence,
            discs,
            cfg: cfg.clone(),
            prepare_us: t0.elapsed().as_secs_f64() * 1e6,
        })
    }

    /// Prepares the snapshot and returns the argmin candidate with its trajectory.
    pub fn plan(&self, snap: &Snapshot, weights: &Weights) -> Result<BehaviourPlan, PlanError> {
        self.prepare(snap)?.argmin(weights)
    }
}

impl Prepared {
    pub fn candidates(&self) -> usize {
        self.sets.iter().map(BehaviourSet::candidates).sum()
    }

    pub fn set(&self, b: Behaviour) -> Option<&BehaviourSet> {
        self.sets.iter().find(|s| s.world.behaviour == b)
    }

    /// The argmin of `wᵀc` over every candidate of every allowed behaviour; ties go to the
    /// lowest [`CandidateId`], so the answer does not depend on the number of threads.
    pub fn argmin(&self, weights: &Weights) -> Result<BehaviourPlan, PlanError> {
        let t0 = Instant::now();
        let mut best = self.search(weights, self.cfg.prune, self.cfg.branch_and_bound, true);
        let mut status = PlanStatus::Ok;
        if best.is_none() {
            // Nothing feasible: return the least-cost candidate anyway and say so. The bounds
            // hold whatever the feasibility, and this is when a deadline matters most.
            best = self.search(weights, PruneMode::CostAll, self.cfg.branch_and_bound, false);
            status = PlanStatus::NoFeasibleCandidate;
        }
        let (_, id) = best.ok_or(PlanError::NoCandidates)?;
        let mut tensor = Box::new([0.0; TENSOR_LEN]);
        let mut trajectory = Vec::with_capacity(self.cfg.steps() + 1);
        self.evaluate_id(id, &mut tensor, Some(&mut trajectory));
        let total = weights.dot(id.behaviour.index(), &tensor);
        let sub_costs = costs::sum_over_time(&tensor);
        if status == PlanStatus::Ok
            && (sub_costs[SubCost::OverlapVehicle.index()]
                + sub_costs[SubCost::OverlapPedestrian.index()]
                + sub_costs[SubCost::OverlapCyclist.index()])
                > 0.0
        {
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
        let Some(set) = self.set(id.behaviour) else { return false };
        let mut near = Near::default();
        near.reset(set, id.lon as usize);
        let o = evaluate(
            set,
            &self.cfg,
            &self.discs,
            &self.ego,
            id.lon as usize,
            id.lat as usize,
            &mut near,
            tensor,
            PruneMode::CostAll,
            None,
            out,
        );
        o.feasible
    }

    /// The behaviour stage's cost tensor of any trajectory in behaviour `b`'s world — a refined
    /// one, the human's — with the very families that cost the candidates, on the states as
    /// given (their own κ̇; jerk and wrench as backward differences, as for candidates). Also
    /// whether every state is within the vehicle's limits. An error if `b` is not allowed here,
    /// or if the trajectory leaves the obstacle coverage this snapshot was prepared with (where
    /// its tensor could miss an obstacle: prepare with [`ObstacleScope::All`] for any trajectory).
    pub fn cost_states(
        &self,
        b: Behaviour,
        states: &[EgoState],
    ) -> Result<(Box<[f64; TENSOR_LEN]>, bool), CostStatesError> {
        let set = self.set(b).ok_or(CostStatesError::NotAllowed(b))?;
        let w = &set.world;
        let (cfg, dt) = (&self.cfg, self.cfg.dt);
        let n = cfg.steps();
        let mut tensor = Box::new([0.0; TENSOR_LEN]);
        let mut feasible = true;
        let Some(first) = states.first() else { return Ok((tensor, feasible)) };
        let mut prev = *first;
        let mut s_prev = w.start.s;
        for (i, st) in states.iter().enumerate().skip(1).take(n) {
            let (s, _) = w.path.project(st.x, st.y, Some(s_prev + st.v.max(0.0) * dt));
            if !w.coverage.contains(i, s, st.v) {
                return Err(CostStatesError::OutsideCoverage { step: i });
            }
            let pp = w.path.eval(s);
            let d = -(st.x - pp.x) * pp.sin + (st.y - pp.y) * pp.cos;
            let (sin, cos) = st.theta.sin_cos();
            let c = CartesianState { x: st.x, y: st.y, cos, sin, kappa: st.kappa, v: st.v, a: st.a };
            let lat_acc = st.v * st.v * st.kappa;
            feasible &= !breaks_limits(&c, st.kappa_dot, lat_acc, &cfg.limits);
            let (pc, ps) = (prev.theta.cos(), prev.theta.sin());
            let step = Step {
                prev_x: prev.x,
                prev_y: prev.y,
                prev_cos: pc,
                prev_sin: ps,
                jerk: (st.a - prev.a) / dt,
                kappa_dot: st.kappa_dot,
                wrench: (st.kappa_dot - prev.kappa_dot) / dt,
                lat_acc,
                lat_jerk: (lat_acc - prev.v * prev.v * prev.kappa) / dt,
                ..Step::single_state(i, (s, s_prev, d), &pp, &c)
            };
            let mut acc = costs::Acc { tensor: &mut tensor, bucket: bucket_of(i, n), dt };
            let near = w.step_order(i);
            costs::obstacle::add(&step, &w.entries, near, w, &cfg.costs, &self.discs, Swept::Yes, &mut acc);
            costs::path::add(&step, w, &cfg.costs, &mut acc);
            costs::headway::add(&step, &w.entries, near, w, &cfg.costs, &mut acc);
            let lane = w.occupied(d);
            costs::route::add(&step, lane, w, &cfg.costs, &mut acc);
            costs::speed::add(&step, lane, w, &cfg.costs, &mut acc);
            costs::dynamics::add(&step, &cfg.costs, &mut acc);
            acc.add(SubCost::Progress, costs::speed::progress(s, s_prev, dt));
            costs::yielding::add(i, s, w, &mut acc);
            prev = *st;
            s_prev = s;
        }
        Ok((tensor, feasible))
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

    /// Lowest-cost feasible (or, with `require_feasible = false`, any) candidate.
    fn search(
        &self,
        weights: &Weights,
        prune: PruneMode,
        bound: bool,
        require_feasible: bool,
    ) -> Option<(f64, CandidateId)> {
        // Phase 1, per longitudinal profile: its near-obstacle lists, and an estimate of its best
        // candidate (the longitudinal-only part plus every 10th step of the lateral profile that
        // goes straight back to the path). Phase 2 costs candidates in that order, so a good total
        // is found early and the bounds bite; the order changes the time, never the answer.
        let mut keys: Vec<(usize, usize)> = Vec::new();
        for (si, set) in self.sets.iter().enumerate() {
            for li in 0..set.lon.len() {
                if prune == PruneMode::Skip && !set.lon.feasible[li] {
                    continue;
                }
                keys.push((si, li));
            }
        }
        let mut tasks: Vec<(f64, usize, usize)> = if bound {
            keys.par_iter()
                .map_init(Near::default, |near, &(si, li)| {
                    let set = &self.sets[si];
                    let wb = weights.behaviour(set.world.behaviour.index());
                    near.reset(set, li);
                    let n = set.lon.stride - 1;
                    let lj = set.lat.straight;
                    let coarse = (ESTIMATE_STRIDE..=n).step_by(ESTIMATE_STRIDE);
                    let est = partial_cost(set, &self.cfg, &self.discs, (li, lj), near, wb, coarse, prune, None, None)
                        .map_or(f64::INFINITY, |c| c * ESTIMATE_STRIDE as f64)
                        + lon_estimate(set, li, wb, &self.cfg);
                    (est, si, li)
                })
                .collect()
        } else {
            // No bound: the order does not matter.
            keys.iter().map(|&(si, li)| (0.0, si, li)).collect()
        };
        tasks.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let best_bits = AtomicU64::new(ordered(f64::INFINITY));
        // Workers take tasks strictly in order from a shared cursor (rather than splitting the
        // list), so no thread spends its time on the worst profiles while the best total is
        // still unknown. Which thread costs what varies; the minimum does not.
        let cursor = AtomicUsize::new(0);
        let workers = rayon::current_num_threads().max(1);
        let run_task = |tensor: &mut [f64; TENSOR_LEN],
                        near: &mut Near,
                        killers: &mut Killers,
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
            let mut local: Option<(f64, CandidateId)> = None;
            for lj in 0..set.lat.params.len() {
                if bound
                    && !screen(set, &self.cfg, &self.discs, (li, lj), near, wb, prune, lon_cost, &best_bits, killers)
                {
                    continue;
                }
                let bnd = bound.then_some((wb, &best_bits, lon_cost));
                let o = evaluate(set, &self.cfg, &self.discs, &self.ego, li, lj, near, tensor, prune, bnd, None);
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
        (0..workers)
            .into_par_iter()
            .with_max_len(1)
            .map(|_| {
                let mut tensor = Box::new([0.0; TENSOR_LEN]);
                let mut near = Near::default();
                let mut killers = Killers::default();
                let mut best: Option<(f64, CandidateId)> = None;
                loop {
                    let i = cursor.fetch_add(1, Ordering::Relaxed);
                    let Some(task) = tasks.get(i) else { break };
                    best = better(best, run_task(&mut tensor, &mut near, &mut killers, task));
                }
                best
            })
            .reduce(|| None, better)
    }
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
        extra += (w_acc * a * a + w_lim * costs::viol2(v - set.world.origin.limit_at(s))) * cfg.dt;
    }
    base + extra
}

/// Per step of one behaviour, the obstacle entries (indices into the world's entries, in `fs`
/// order) inside the lateral band that any of its candidates could be charged for: `prox` for
/// overlap and safety distance, `lead` for headway. Built once per behaviour; each longitudinal
/// profile then only cuts an `s` window out of them ([`Near`]).
#[derive(Debug, Default, Clone)]
pub struct Pools {
    prox: Vec<u32>,
    prox_fs: Vec<f64>,
    prox_off: Vec<u32>,
    lead: Vec<u32>,
    lead_fs: Vec<f64>,
    lead_off: Vec<u32>,
    /// How far behind or ahead in `s` an entry can still touch or crowd the SDV.
    back: f64,
}

impl Pools {
    fn build(w: &BehaviourWorld, lon: &LonProfiles, lat: &LatProfiles, cfg: &PlannerConfig, discs: &Discs) -> Self {
        let p = &cfg.costs;
        let (d_lo, d_hi) = (lat.d_lo, lat.d_hi);
        // The SDV's circles reach at most this far across the path, at the steepest heading.
        let slope_sin = lat.max_slope / (1.0 + lat.max_slope * lat.max_slope).sqrt();
        let reach_e = discs.offsets[discs.count - 1].abs();
        let ego_lat = reach_e * slope_sin.min(1.0) + discs.radius;
        // Fastest the SDV's circles move in a step: a padded speed bound plus the rotation sweep
        // of a feasible candidate (yaw rate vκ ≤ √(κ_max·a_lat,max)).
        let v_max = lon.v.iter().fold(0.0f64, |a, b| a.max(*b)) * 1.2 + 1.0;
        let max_turn = (cfg.limits.max_curvature * cfg.limits.max_lateral_acceleration).sqrt() * cfg.dt;
        let ego_sweep = v_max * cfg.dt + reach_e * max_turn;
        let back = reach_e + discs.radius + w.max_reach + w.max_safety.max(w.max_sweep + ego_sweep) + 4.0;
        let n = w.entries.len();
        let mut pools = Pools {
            back,
            prox: Vec::with_capacity(n),
            prox_fs: Vec::with_capacity(n),
            prox_off: Vec::with_capacity(lon.stride + 1),
            lead: Vec::with_capacity(n),
            lead_fs: Vec::with_capacity(n),
            lead_off: Vec::with_capacity(lon.stride + 1),
        };
        for k in 0..lon.stride {
            pools.prox_off.push(pools.prox.len() as u32);
            pools.lead_off.push(pools.lead.len() as u32);
            for &ix in w.step_order(k) {
                let x = &w.entries[ix as usize];
                // As the obstacle family's own prefilter, with the largest SDV sweep of a step.
                let lat_prox = ego_lat + x.lat_extent + p.safety_distance[x.class].max(ego_sweep + x.sweep) + 0.2;
                if x.fd >= d_lo - lat_prox && x.fd <= d_hi + lat_prox {
                    pools.prox.push(ix);
                    pools.prox_fs.push(x.fs);
                }
                let lat_hw = w.ego_half_width + x.half_width + p.headway_lateral_fade;
                if x.class != 1 && x.fd > d_lo - lat_hw && x.fd < d_hi + lat_hw {
                    pools.lead.push(ix);
                    pools.lead_fs.push(x.fs);
                }
            }
        }
        pools.prox_off.push(pools.prox.len() as u32);
        pools.lead_off.push(pools.lead.len() as u32);
        pools
    }
}

/// For one longitudinal profile: the path point of each step (shared by all its lateral
/// profiles) and, per step, the `s` window of each pool that can matter at the profile's `s`.
/// Filled lazily, step by step, as candidates need them: a screened-out candidate touches few.
#[derive(Debug, Default, Clone)]
pub struct Near {
    li: usize,
    filled: Vec<bool>,
    points: Vec<crate::path::PathPoint>,
    prox: Vec<(u32, u32)>,
    lead: Vec<(u32, u32)>,
}

impl Near {
    fn prox<'p>(&self, pools: &'p Pools, i: usize) -> &'p [u32] {
        let (lo, hi) = self.prox[i];
        &pools.prox[lo as usize..hi as usize]
    }
    fn lead<'p>(&self, pools: &'p Pools, i: usize) -> &'p [u32] {
        let (lo, hi) = self.lead[i];
        &pools.lead[lo as usize..hi as usize]
    }

    /// Starts over for longitudinal profile `li`.
    fn reset(&mut self, set: &BehaviourSet, li: usize) {
        let st = set.lon.stride;
        let zero = crate::path::PathPoint { x: 0.0, y: 0.0, theta: 0.0, cos: 1.0, sin: 0.0, kappa: 0.0 };
        self.li = li;
        self.filled.clear();
        self.filled.resize(st, false);
        self.points.resize(st, zero);
        self.prox.resize(st, (0, 0));
        self.lead.resize(st, (0, 0));
    }

    #[inline]
    fn ensure(&mut self, set: &BehaviourSet, cfg: &PlannerConfig, k: usize) {
        if self.filled[k] {
            return;
        }
        self.filled[k] = true;
        let w = &set.world;
        let pools = &set.pools;
        let st = set.lon.stride;
        let s = set.lon.s[self.li * st + k];
        self.points[k] = w.path.eval(s);
        // Cartesian speed can exceed ṡ off the path on a curve: pad it for the headway reach.
        let v = set.lon.v[self.li * st + k].max(0.0) * 1.2 + 1.0;
        let fwd = costs::headway::required_gap(v, 0.0, &cfg.costs) + w.ego_half_length + w.max_reach;
        let window = |fs: &[f64], off: &[u32], from: f64, to: f64| {
            let (o0, o1) = (off[k] as usize, off[k + 1] as usize);
            let step = &fs[o0..o1];
            let lo = step.partition_point(|x| *x < from);
            let hi = step.partition_point(|x| *x <= to).max(lo);
            ((o0 + lo) as u32, (o0 + hi) as u32)
        };
        self.prox[k] = window(&pools.prox_fs, &pools.prox_off, s - pools.back, s + pools.back);
        self.lead[k] = window(&pools.lead_fs, &pools.lead_off, s, s + fwd);
    }
}

/// Costs one candidate into `tensor`. With a bound, gives up (finished = false) once the cost
/// is certain to exceed the best found; with `PruneMode::Skip`, at the first limit violation.
#[allow(clippy::too_many_arguments)]
fn evaluate(
    set: &BehaviourSet,
    cfg: &PlannerConfig,
    discs: &Discs,
    ego: &EgoState,
    li: usize,
    lj: usize,
    near: &mut Near,
    tensor: &mut [f64; TENSOR_LEN],
    prune: PruneMode,
    bound: Option<(&[f64], &AtomicU64, f64)>,
    mut out: Option<&mut Vec<EgoState>>,
) -> Outcome {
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
    let (mut px, mut py, mut pc, mut ps) = (ego.x, ego.y, ego.theta.cos(), ego.theta.sin());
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
        let jerk = (c.a - pa) * inv_dt;
        let kdot = (c.kappa - pk) * inv_dt;
        let wrench = (kdot - pkd) * inv_dt;
        let lat_acc = c.v * c.v * c.kappa;
        let lat_jerk = (lat_acc - plat) * inv_dt;
        if breaks_limits(&c, kdot, lat_acc, lim) {
            feasible = false;
            if prune == PruneMode::Skip {
                return Outcome { feasible, finished: false };
            }
        }
        let b = buckets[i] as usize;
        if b != bucket {
            let stepped = flush(&mut row, lon_base, tensor, bucket, b, dt, bound.map(|x| x.0));
            if let Some((_, best, lon_cost)) = bound {
                partial += stepped;
                if exceeds_best(partial + lon_cost, best) {
                    return Outcome { feasible, finished: false };
                }
            }
            bucket = b;
        }
        let step = Step {
            prev_x: px,
            prev_y: py,
            prev_cos: pc,
            prev_sin: ps,
            jerk,
            kappa_dot: kdot,
            wrench,
            lat_acc,
            lat_jerk,
            ..Step::single_state(i, (s, ls[i - 1], d), &pp, &c)
        };
        step_costs(&step, set, cfg, discs, near, StepKind::Full, &mut row);
        if let Some(o) = out.as_deref_mut() {
            o.push(EgoState { x: c.x, y: c.y, theta: c.theta(), kappa: c.kappa, v: c.v, a: c.a, kappa_dot: kdot });
        }
        (px, py, pc, ps) = (c.x, c.y, c.cos, c.sin);
        (pa, pk, pkd, plat) = (c.a, c.kappa, kdot, lat_acc);
    }
    flush(&mut row, lon_base, tensor, bucket, NUM_TIME_BUCKETS, dt, None);
    Outcome { feasible, finished: true }
}

/// Whether a state breaks a hard limit of the vehicle.
#[inline(always)]
fn breaks_limits(c: &crate::path::CartesianState, kdot: f64, lat_acc: f64, lim: &crate::config::VehicleLimits) -> bool {
    c.a > lim.max_acceleration
        || c.a < -lim.max_deceleration
        || c.kappa.abs() > lim.max_curvature
        || kdot.abs() > lim.max_curvature_rate
        || lat_acc.abs() > lim.max_lateral_acceleration
}

/// What a step's costing can use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StepKind {
    /// The previous states too: every stepped family, overlap also between the steps.
    Full,
    /// This state alone: no dynamics (they are differences) and overlap only at the step. Every
    /// term left out is ≥ 0, so the sum is a lower bound of the full one.
    SingleState,
}

/// The stepped families' values for one step (the longitudinal-only ones are precomputed).
#[inline(always)]
fn step_costs(
    step: &Step,
    set: &BehaviourSet,
    cfg: &PlannerConfig,
    discs: &Discs,
    near: &Near,
    kind: StepKind,
    row: &mut BucketRow,
) {
    let w = &set.world;
    let swept = if kind == StepKind::Full { Swept::Yes } else { Swept::No };
    costs::obstacle::add(step, &w.entries, near.prox(&set.pools, step.i), w, &cfg.costs, discs, swept, row);
    costs::path::add(step, w, &cfg.costs, row);
    costs::headway::add(step, &w.entries, near.lead(&set.pools, step.i), w, &cfg.costs, row);
    let lane = w.occupied(step.d);
    costs::route::add(step, lane, w, &cfg.costs, row);
    costs::speed::add(step, lane, w, &cfg.costs, row);
    if kind == StepKind::Full {
        costs::dynamics::add(step, &cfg.costs, row);
    }
}

/// Steps between the states the ordering estimate looks at.
const ESTIMATE_STRIDE: usize = 10;

/// A lower bound on the weighted stepped sub-costs of candidate `(li, lj)`: the sub-costs that
/// need only the state at each given step — obstacle overlap (at the step; the between-steps
/// check needs the previous one) and distance, path, headway, route and speed — summed over
/// those steps. Every omitted term is ≥ 0, so it never exceeds the full sum. `None` if a state
/// there breaks a hard limit (under `PruneMode::Skip`: the search's mode, not the
/// configuration's, which the fallback for when nothing is feasible overrides) or the running
/// sum plus `stop.0` exceeds the best total in `stop.1`.
#[allow(clippy::too_many_arguments)]
fn partial_cost(
    set: &BehaviourSet,
    cfg: &PlannerConfig,
    discs: &Discs,
    (li, lj): (usize, usize),
    near: &mut Near,
    wb: &[f64],
    steps: impl Iterator<Item = usize>,
    prune: PruneMode,
    stop: Option<(f64, &AtomicU64)>,
    mut trace: Option<&mut Vec<(f64, usize)>>,
) -> Option<f64> {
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
        if prune == PruneMode::Skip && breaks_limits(&c, 0.0, c.v * c.v * c.kappa, lim) {
            return None;
        }
        let step = Step::single_state(i, (s, lon.s[base + i - 1], d), &pp, &c);
        let mut row = BucketRow { row: [0.0; NUM_SUB_COSTS] };
        step_costs(&step, set, cfg, discs, near, StepKind::SingleState, &mut row);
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
/// steps of [`LonProfiles::screen_order`] are a subset of its non-negative terms, so once they
/// and the longitudinal-only part exceed the best total the candidate cannot win. Costs that a
/// sequential pass would find late (a collision at 8 s) are found within a few steps.
///
/// `killers` are the steps that weighed most in the last candidate screened out, tried first:
/// the neighbours of a candidate (its other lateral profiles) mostly lose at the same steps. Any order gives the same answer; the
/// order only changes how soon a loser is found.
#[allow(clippy::too_many_arguments)]
fn screen(
    set: &BehaviourSet,
    cfg: &PlannerConfig,
    discs: &Discs,
    (li, lj): (usize, usize),
    near: &mut Near,
    wb: &[f64],
    prune: PruneMode,
    lon_cost: f64,
    best: &AtomicU64,
    killers: &mut Killers,
) -> bool {
    let first = killers.steps;
    let order = first
        .into_iter()
        .filter(|&k| k != 0)
        .chain(set.lon.screen_order.iter().copied().filter(|k| !first.contains(k)));
    killers.trace.clear();
    let stop = Some((lon_cost, best));
    let pass =
        partial_cost(set, cfg, discs, (li, lj), near, wb, order, prune, stop, Some(&mut killers.trace)).is_some();
    if !pass {
        killers.learn();
    }
    pass
}

/// The steps that weighed most in recently screened-out candidates (0: none; step 0 is never
/// screened), and the per-step costs of the current screening.
#[derive(Debug, Clone, Default)]
struct Killers {
    steps: [usize; KILLERS],
    trace: Vec<(f64, usize)>,
}

/// How many of a rejected candidate's heaviest steps the next screenings try first.
const KILLERS: usize = 8;

impl Killers {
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

/// The longitudinal-only sub-costs of one step, in [`LON_ONLY`] order.
struct LonRow {
    row: [f64; LON_ONLY.len()],
}

impl Sink for LonRow {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: f64) {
        // Only progress and the yields are ever added here, in `LON_ONLY` order.
        let r = match k {
            SubCost::Progress => 0,
            SubCost::YieldPedestrian => 1,
            SubCost::YieldCrossingVehicle => 2,
            SubCost::YieldStopLine => 3,
            SubCost::YieldRedSignal => 4,
            _ => return,
        };
        self.row[r] += value;
    }
}

/// Writes bucket `t` into the tensor: the stepped sub-costs accumulated in `row` (× dt) and the
/// precomputed longitudinal-only ones, plus rows of only the latter for any bucket before `next`
/// that no step fell into. Returns the weighted sum of the stepped part when weights are given.
#[inline]
fn flush(
    row: &mut BucketRow,
    lon_base: &[[f64; NUM_TIME_BUCKETS]; LON_ONLY.len()],
    tensor: &mut [f64; TENSOR_LEN],
    t: usize,
    next: usize,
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

fn longitudinal_profiles(w: &BehaviourWorld, cfg: &PlannerConfig) -> LonProfiles {
    let n = cfg.steps();
    let stride = n + 1;
    let st = &w.start;
    let limit = w.origin.limit_at(st.s);
    let limit = if limit.is_finite() { limit } else { 30.0 };
    let ends = &cfg.longitudinal;
    let end_speeds = ends.end_speeds.resolve(limit);
    let mut params = Vec::new();
    for &te in &ends.end_times {
        for &ve in &end_speeds {
            match &ends.mid {
                LongitudinalMid::Grid { speeds, times } => {
                    for &t1 in times {
                        if t1 >= te {
                            continue;
                        }
                        for v1 in speeds.resolve(limit) {
                            params.push(LonParams { mid_speed: v1, mid_time: t1, end_speed: ve, end_time: te });
                        }
                    }
                }
                LongitudinalMid::Halfway => params.push(LonParams {
                    mid_speed: (st.s_dot + ve) / 2.0,
                    mid_time: te / 2.0,
                    end_speed: ve,
                    end_time: te,
                }),
            }
        }
    }
    let mut s = vec![0.0; params.len() * stride];
    let mut v = vec![0.0; params.len() * stride];
    let mut a = vec![0.0; params.len() * stride];
    let mut feasible = vec![true; params.len()];
    let lim = &cfg.limits;
    let buckets: Vec<u8> = (0..stride).map(|k| if k == 0 { 0 } else { bucket_of(k, n) as u8 }).collect();
    // Each profile is independent: fill them in parallel, each into its own slices.
    s.par_chunks_mut(stride)
        .zip(v.par_chunks_mut(stride))
        .zip(a.par_chunks_mut(stride))
        .zip(feasible.par_iter_mut())
        .zip(params.par_iter())
        .for_each(|((((s, v), a), feasible), p)| {
            let Some(poly) =
                Stitched::longitudinal(st.s, st.s_dot, st.s_ddot, p.mid_speed, p.mid_time, p.end_speed, p.end_time)
            else {
                // Never feasible; standing still keeps it out of the obstacle coverage's way.
                s.fill(st.s);
                *feasible = false;
                return;
            };
            for k in 0..stride {
                let [x, xd, xdd, _] = poly.eval(k as f64 * cfg.dt);
                s[k] = x;
                v[k] = xd;
                a[k] = xdd;
                if k > 0 && (xd < -0.05 || xdd > lim.max_acceleration || xdd < -lim.max_deceleration) {
                    *feasible = false;
                }
            }
        });
    let mut screen_order = Vec::with_capacity(n);
    for stride in [16, 8, 4, 2, 1] {
        for i in (stride..n + 1).step_by(stride).rev() {
            if !screen_order.contains(&i) {
                screen_order.push(i);
            }
        }
    }
    let band = Coverage::of_profiles(&s, &v, stride);
    LonProfiles { stride, params, s, v, a, feasible, band, base: Vec::new(), buckets, screen_order }
}

/// The [`LON_ONLY`] rows of every profile: progress and the yield stopping points (which need
/// the populated world).
fn longitudinal_rows(w: &BehaviourWorld, cfg: &PlannerConfig, lon: &LonProfiles) -> Vec<LonRows> {
    let (n, stride) = (cfg.steps(), lon.stride);
    let mut base: Vec<LonRows> = vec![[[0.0; NUM_TIME_BUCKETS]; LON_ONLY.len()]; lon.len()];
    base.par_iter_mut().zip(lon.s.par_chunks(stride)).for_each(|(base, s)| {
        let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
        for k in 1..=n {
            let b = lon.buckets[k] as usize;
            row.row = [0.0; LON_ONLY.len()];
            row.add(SubCost::Progress, costs::speed::progress(s[k], s[k - 1], cfg.dt));
            if !w.yields.is_empty() {
                costs::yielding::add(k, s[k], w, &mut row);
            }
            for (r, v) in row.row.iter().enumerate() {
                base[r][b] += v * cfg.dt;
            }
        }
    });
    base
}

fn lateral_profiles(w: &BehaviourWorld, cfg: &PlannerConfig) -> LatProfiles {
    let g = &cfg.lateral;
    let speed = w.start.s_dot.max(g.min_speed);
    let start = [w.start.d, w.start.dp, w.start.dpp];
    let mut params = Vec::new();
    let mut polys = Vec::new();
    for &t1 in &g.mid_times {
        for &t2 in &g.end_times {
            for &d1 in &g.mid_offsets {
                let (u1, u2) = (speed * t1, speed * (t1 + t2));
                if let Some(p) = Stitched::lateral(start, d1, u1, u2) {
                    params.push(LatParams { mid_offset: d1, mid_arc: u1, end_arc: u2 });
                    polys.push(p);
                }
            }
        }
    }
    let (mut d_lo, mut d_hi, mut max_slope) = (start[0], start[0], start[1].abs());
    for (p, q) in polys.iter().zip(&params) {
        for k in 0..=64 {
            let [d, dp, ..] = p.eval(q.end_arc * k as f64 / 64.0);
            d_lo = d_lo.min(d);
            d_hi = d_hi.max(d);
            max_slope = max_slope.max(dp.abs());
        }
    }
    let straight = (0..params.len())
        .min_by(|&a, &b| {
            let key = |i: usize| (params[i].mid_offset.abs(), params[i].mid_arc);
            key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal)
        })
        .unwrap_or(0);
    LatProfiles { params, polys, d_lo, d_hi, max_slope, straight }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lon_row_slots_follow_lon_only() {
        for (r, k) in LON_ONLY.iter().enumerate() {
            let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
            row.add(*k, 1.0);
            assert_eq!(row.row[r], 1.0, "{k:?}");
            assert_eq!(row.row.iter().sum::<f64>(), 1.0);
        }
        let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
        row.add(SubCost::Headway, 1.0);
        assert_eq!(row.row, [0.0; LON_ONLY.len()], "stepped sub-costs are not longitudinal-only");
    }
}
