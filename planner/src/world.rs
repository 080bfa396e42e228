//! The world as one behaviour sees it: its driving path, the SDV and obstacles in that path's
//! Frenet frame, its corridor, and the stopping points it must respect. Built once per planning
//! cycle and behaviour; read-only while candidates are costed.

use std::sync::Arc;

use ipc_types::{Behaviour, Lane, NO_SIGNAL, ObstacleClass, PREDICTION_DT, SignalState, Snapshot, SubCost};
use rayon::prelude::*;

use crate::config::{CostClass, PlannerConfig};
use crate::frenet::Projection;
use crate::real::{Real, c};

use crate::path::{FrenetState, Heading, HeadingBounds, PathError, PathPoint, ReferencePath};

/// Steps are at most 10 s / 0.1 s plus the current one: a mask of 128 bits covers them.
pub type StepMask = [u64; 2];

pub fn mask_set(m: &mut StepMask, i: usize) {
    if i < 128 {
        m[i / 64] |= 1 << (i % 64);
    }
}

#[inline(always)]
pub fn mask_get(m: &StepMask, i: usize) -> bool {
    i < 128 && m[i / 64] & (1 << (i % 64)) != 0
}

/// A lane as seen from the behaviour's path frame.
#[derive(Debug, Clone)]
pub struct LaneView {
    pub half_width: f64,
    pub route_changes: f64,
    /// Path arc length where the lane ends, if it does.
    pub end_s: Option<f64>,
    /// `(s_start, limit)` in path arc length, sorted.
    pub zones: Vec<(f64, f64)>,
}

impl LaneView {
    /// The view of `lane`, its zones in `zones`' buffer.
    fn new(lane: &Lane, offset: f64, ego_s: f64, mut zones: Vec<(f64, f64)>) -> Self {
        zones.clear();
        zones.extend(lane.speed_zones.as_slice().iter().map(|z| (z.s_start + offset, z.limit)));
        LaneView {
            half_width: lane.width / 2.0,
            route_changes: f64::from(lane.route_changes.unsigned_abs()),
            end_s: (lane.ends == 1).then_some(ego_s + lane.distance_to_end),
            zones,
        }
    }

    #[inline]
    pub fn limit_at(&self, s: f64) -> f64 {
        let mut lim = self.zones.first().map_or(f64::INFINITY, |z| z.1);
        for &(s0, l) in &self.zones {
            if s >= s0 {
                lim = l;
            }
        }
        lim
    }
}

/// One obstacle mode at one step as predicted, with the previous step's pose for the swept
/// check. Independent of the behaviour: built once per cycle and shared by every behaviour's
/// world ([`ObstaclePoses`]), which keeps only the frame-dependent part ([`ObstacleEntry`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct ObstaclePose {
    pub x: f64,
    pub y: f64,
    pub cos: f64,
    pub sin: f64,
    pub prev_x: f64,
    pub prev_y: f64,
    pub prev_cos: f64,
    pub prev_sin: f64,
    pub half_length: f64,
    pub half_width: f64,
    /// Half diagonal: no point of the footprint is farther from its centre.
    pub reach: f64,
    /// How far any point of the footprint moved since the previous step (translation plus
    /// rotation sweep): bounds how much the clearance can change between the two.
    pub sweep: f64,
    /// Speed along the heading.
    pub v: f64,
    pub probability: f64,
    pub class: CostClass,
    pub mode: u8,
    /// Prediction step (index of the state).
    pub step: u16,
}

/// The poses of one obstacle: its modes' states, in mode and step order.
#[derive(Debug, Clone, Default)]
pub struct ObstacleTrack {
    /// `(first pose, number of poses)` of every mode with a positive probability.
    pub modes: Vec<(u16, u16)>,
    pub poses: Vec<ObstaclePose>,
}

/// Every obstacle's poses, by obstacle index in the snapshot.
#[derive(Debug, Clone, Default)]
pub struct ObstaclePoses {
    pub tracks: Vec<ObstacleTrack>,
    /// Half diagonal of the largest footprint.
    pub max_reach: f64,
}

impl ObstaclePoses {
    /// The poses of the snapshot's obstacles up to step `n`, one task per obstacle.
    pub fn of(snapshot: &Snapshot, n: usize) -> Self {
        let mut poses = ObstaclePoses::default();
        poses.fill(snapshot, n);
        poses
    }

    /// As [`Self::of`], into this value's buffers (a [`crate::Workspace`] keeps them from cycle
    /// to cycle).
    pub fn fill(&mut self, snapshot: &Snapshot, n: usize) {
        let obstacles = snapshot.obstacles.as_slice();
        self.tracks.truncate(obstacles.len());
        self.tracks.resize_with(obstacles.len(), ObstacleTrack::default);
        self.tracks.par_iter_mut().zip(obstacles).with_max_len(1).for_each(|(t, ob)| track(ob, n, t));
        self.max_reach = obstacles.iter().map(|ob| (ob.length / 2.0).hypot(ob.width / 2.0)).fold(0.0, f64::max);
    }

    /// The pose an entry stands for. Entries index the poses they were projected from.
    #[inline(always)]
    pub fn get(&self, e: &ObstacleEntry) -> &ObstaclePose {
        &self.tracks[e.obstacle as usize].poses[e.pose as usize]
    }
}

fn track(ob: &ipc_types::Obstacle, n: usize, t: &mut ObstacleTrack) {
    t.modes.clear();
    t.poses.clear();
    let Ok(class) = ob.class() else { return };
    let (hl, hw) = (ob.length / 2.0, ob.width / 2.0);
    let reach = hl.hypot(hw);
    t.poses.reserve(ob.modes.len() * (n + 1));
    for (mi, mode) in ob.modes.as_slice().iter().enumerate() {
        if mode.probability <= 0.0 {
            continue;
        }
        let start = t.poses.len();
        let mut prev: Option<(f64, f64, f64, f64)> = None;
        // Over the whole horizon: a shorter prediction goes on at its last speed and heading.
        for (i, st) in (0..=n).map_while(|k| mode.state_at(k)).enumerate() {
            let (sn, cs) = st.theta.sin_cos();
            let (px, py, pc, ps) = prev.unwrap_or((st.x, st.y, cs, sn));
            prev = Some((st.x, st.y, cs, sn));
            t.poses.push(ObstaclePose {
                x: st.x,
                y: st.y,
                cos: cs,
                sin: sn,
                prev_x: px,
                prev_y: py,
                prev_cos: pc,
                prev_sin: ps,
                half_length: hl,
                half_width: hw,
                reach,
                sweep: ((st.x - px).powi(2) + (st.y - py).powi(2)).sqrt() + reach * (sn * pc - cs * ps).abs(),
                v: st.v,
                probability: mode.probability,
                class: CostClass::of(class),
                mode: mi as u8,
                step: i as u16,
            });
        }
        t.modes.push((start as u16, (t.poses.len() - start) as u16));
    }
}

/// An obstacle pose in one behaviour's path frame: what the costs filter on, and which pose
/// it is ([`BehaviourWorld::pose`]). Small, so that a world's entries are cheap to gather.
#[derive(Debug, Clone, Copy, Default)]
pub struct ObstacleEntry {
    pub fs: f64,
    pub fd: f64,
    /// Half extent of the footprint across the path at this step.
    pub lat_extent: f64,
    /// Speed along the path (negative when against it).
    pub v_along: f64,
    /// The pose's sweep since the previous step and its footprint's half width (here too, for
    /// the prefilters).
    pub sweep: f64,
    pub half_width: f64,
    pub class: CostClass,
    pub obstacle: u16,
    /// Index into the obstacle's [`ObstacleTrack::poses`].
    pub pose: u16,
    /// Prediction step.
    pub step: u16,
}

/// A point the SDV's front must not pass while `active` (per step).
#[derive(Debug, Clone, PartialEq)]
pub struct YieldPoint {
    pub kind: SubCost,
    pub s_stop: f64,
    pub probability: f64,
    pub active: StepMask,
}

#[derive(Debug, Clone)]
pub struct BehaviourWorld {
    pub behaviour: Behaviour,
    /// The target lane's path, shared with the cycle's other worlds on that lane.
    pub path: Arc<ReferencePath>,
    /// The SDV now, in this path's frame.
    pub start: FrenetState,
    /// Corridor boundaries in `d` (left > right).
    pub corridor_left: f64,
    pub corridor_right: f64,
    pub target: LaneView,
    pub origin: LaneView,
    /// Snapshot indices of the target and origin lanes, and the origin lane's arc-length offset
    /// to this path.
    pub target_idx: usize,
    pub origin_idx: usize,
    pub origin_offset: f64,
    /// The obstacles' poses, shared by every behaviour's world.
    pub poses: Arc<ObstaclePoses>,
    /// Obstacle entries of all steps, by step and, within a step, by `fs`.
    pub entries: Vec<ObstacleEntry>,
    /// Indices into `entries`, each step's sorted by `fs`: step `i` is
    /// `order[offsets[i]..offsets[i + 1]]`.
    pub order: Vec<u32>,
    pub offsets: Vec<usize>,
    /// Where the entries are complete.
    pub coverage: Coverage,
    pub max_reach: f64,
    pub yields: Vec<YieldPoint>,
    pub ego_half_length: f64,
    pub ego_half_width: f64,
    /// Half diagonal of the SDV footprint.
    pub ego_reach: f64,
    /// Largest safety distance of any class.
    pub max_safety: f64,
    /// Largest per-step sweep of any obstacle entry.
    pub max_sweep: f64,
    /// [`populate`]'s sort keys and write positions, kept for the next cycle's world.
    keyed: Vec<(f64, u32, u32)>,
    fill: Vec<usize>,
}

/// The buffers of a world that the next cycle's world of the same behaviour refills
/// ([`BehaviourWorld::into_buffers`]); empty ones for a first cycle.
#[derive(Debug, Default)]
pub struct WorldBuffers {
    entries: Vec<ObstacleEntry>,
    order: Vec<u32>,
    offsets: Vec<usize>,
    coverage: Coverage,
    yields: Vec<YieldPoint>,
    keyed: Vec<(f64, u32, u32)>,
    /// The counting sort's write positions.
    fill: Vec<usize>,
    /// The target's and the origin's speed zones.
    zones: [Vec<(f64, f64)>; 2],
}

impl BehaviourWorld {
    /// This world's buffers for the next cycle's (which empties each before it writes it); its
    /// shares of the paths and poses are given up, so that their owner can refill those in place.
    pub fn into_buffers(self) -> WorldBuffers {
        let BehaviourWorld { entries, order, offsets, coverage, yields, keyed, fill, target, origin, .. } = self;
        WorldBuffers { entries, order, offsets, coverage, yields, keyed, fill, zones: [target.zones, origin.zones] }
    }

    /// The pose an entry stands for.
    #[inline(always)]
    pub fn pose(&self, e: &ObstacleEntry) -> &ObstaclePose {
        self.poses.get(e)
    }

    #[inline(always)]
    /// Step `i`'s entry indices, sorted by `fs`.
    pub fn step_order(&self, i: usize) -> &[u32] {
        if i + 1 < self.offsets.len() { &self.order[self.offsets[i]..self.offsets[i + 1]] } else { &[] }
    }

    /// The SDV's current state (state 0 of every trajectory) as a projection onto the path: its
    /// Frenet coordinates as prepared, with no gradients (no trajectory can move it).
    pub fn start_projection<T: Real>(&self) -> Projection<T> {
        let zero = c::<T>(0.0);
        let p = self.path.eval(self.start.s);
        Projection {
            s: c(self.start.s),
            d: c(self.start.d),
            path_theta: c(p.theta),
            kappa: p.kappa,
            s_x: zero,
            s_y: zero,
            d_x: zero,
            d_y: zero,
        }
    }

    /// The lane the SDV occupies at lateral offset `d`: the target once within its half width.
    #[inline(always)]
    pub fn occupied(&self, d: f64) -> &LaneView {
        if d.abs() <= self.target.half_width { &self.target } else { &self.origin }
    }
}

/// A lane's reference path, or why it has none.
pub type LanePath = Result<Arc<ReferencePath>, PathError>;

/// Reference paths of every lane, built once per cycle.
pub fn lane_paths(snapshot: &Snapshot, cfg: &PlannerConfig) -> Vec<LanePath> {
    let mut cache = PathCache::default();
    cache.update(snapshot, cfg);
    cache.paths
}

/// The lanes' reference paths of the last cycle with the polylines they were fitted to: a lane
/// whose centre line and spacing are unchanged keeps its path (a map's lanes change far less
/// often than the planner cycles), any other is fitted again. The path is a function of the
/// polyline and the settings alone, so the plans are the same either way.
#[derive(Debug, Default)]
pub struct PathCache {
    paths: Vec<LanePath>,
    /// Per lane: the centre line, spacing and smoothing the path was fitted with.
    keys: Vec<(Vec<ipc_types::Point2>, f64, f64)>,
}

impl PathCache {
    /// Brings the paths up to date with `snapshot`'s lanes.
    pub fn update(&mut self, snapshot: &Snapshot, cfg: &PlannerConfig) {
        let lanes = snapshot.lanes.as_slice();
        let (h, smoothing) = (cfg.path_spacing, cfg.path_smoothing);
        self.paths.truncate(lanes.len());
        self.keys.truncate(lanes.len());
        // Bit for bit: 0.0 and -0.0 compare equal but may fit different paths.
        let bits = |p: &ipc_types::Point2| (p.x.to_bits(), p.y.to_bits());
        let same = |key: &(Vec<ipc_types::Point2>, f64, f64), l: &ipc_types::Lane| {
            let centre = l.centre.as_slice();
            key.0.len() == centre.len()
                && key.0.iter().zip(centre).all(|(a, b)| bits(a) == bits(b))
                && key.1.to_bits() == h.to_bits()
                && key.2.to_bits() == smoothing.to_bits()
        };
        let mut stale: Vec<usize> = Vec::new();
        for (i, l) in lanes.iter().enumerate() {
            if self.keys.get(i).is_none_or(|k| !same(k, l)) {
                stale.push(i);
            }
        }
        if stale.is_empty() {
            return;
        }
        let fitted: Vec<LanePath> = stale
            .par_iter()
            .map(|&i| ReferencePath::from_polyline(lanes[i].centre.as_slice(), h, smoothing).map(Arc::new))
            .collect();
        for (i, path) in stale.into_iter().zip(fitted) {
            let key = (lanes[i].centre.as_slice().to_vec(), h, smoothing);
            if i < self.paths.len() {
                self.paths[i] = path;
                self.keys[i] = key;
            } else {
                self.paths.push(path);
                self.keys.push(key);
            }
        }
    }

    /// Lane `i`'s path (`i` below the lane count of the last [`Self::update`]).
    pub fn get(&self, i: usize) -> Option<&LanePath> {
        self.paths.get(i)
    }
}

/// The lane a behaviour drives to, if the behaviour is allowed in this snapshot.
pub fn target_lane(snapshot: &Snapshot, b: Behaviour) -> Option<usize> {
    let ego = snapshot.lanes.as_slice().get(snapshot.ego_lane as usize)?;
    match b {
        Behaviour::KeepLane => Some(snapshot.ego_lane as usize),
        Behaviour::ChangeLeft => ego.left_lane().filter(|_| ego.change_left_permitted == 1),
        Behaviour::ChangeRight => ego.right_lane().filter(|_| ego.change_right_permitted == 1),
    }
}

/// Where, per step, a world's obstacle entries are complete: every entry that could touch,
/// crowd or lead an SDV whose path arc length at step `k` is within `[lo[k], hi[k]]`, at a speed
/// of at most `v_hi[k]`, is kept; the others are dropped when the world is populated (on the
/// paper workload more than a third lie beyond every candidate's reach).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Coverage {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub v_hi: Vec<f64>,
}

/// How far a trajectory may stray from the candidates' band, in arc length (m) and speed
/// (m/s), and still be costed exactly in a world covering those candidates: room for the
/// trajectory stage's refinements of them.
pub const COVERAGE_SLACK_S: f64 = 10.0;
pub const COVERAGE_SLACK_V: f64 = 3.0;

/// Room beyond every window the costs look through (`Near`, the families' own cut-offs, the
/// trajectory stage's assignment), so that what the coverage keeps is a superset of what any of
/// them reads.
const COVERAGE_MARGIN: f64 = 10.0;

impl Coverage {
    /// No limits: every entry within the lateral reach is kept, whatever the trajectory.
    pub fn everything(steps: usize) -> Self {
        let mut c = Coverage::default();
        c.set_everything(steps);
        c
    }

    /// Makes this [`Self::everything`], in place.
    pub fn set_everything(&mut self, steps: usize) {
        self.fill(steps + 1, [f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY]);
    }

    /// `len` steps of `lo`, `hi` and `v_hi` (the values in that order), in place.
    fn fill(&mut self, len: usize, [lo, hi, v_hi]: [f64; 3]) {
        for (v, x) in [(&mut self.lo, lo), (&mut self.hi, hi), (&mut self.v_hi, v_hi)] {
            v.clear();
            v.resize(len, x);
        }
    }

    /// Makes this a copy of `other`, in place.
    pub fn copy_from(&mut self, other: &Coverage) {
        self.lo.clone_from(&other.lo);
        self.hi.clone_from(&other.hi);
        self.v_hi.clone_from(&other.v_hi);
    }

    /// The band of profiles of `stride` states each (`s` and `v` at `i * stride + k`), widened
    /// by the slack.
    pub fn of_profiles(s: &[f64], v: &[f64], stride: usize) -> Self {
        let mut c = Coverage::default();
        c.set_profiles(s, v, stride);
        c
    }

    /// Makes this [`Self::of_profiles`], in place.
    pub fn set_profiles(&mut self, s: &[f64], v: &[f64], stride: usize) {
        let c = self;
        c.fill(stride, [f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY]);
        for (ps, pv) in s.chunks_exact(stride).zip(v.chunks_exact(stride)) {
            for k in 0..stride {
                c.lo[k] = c.lo[k].min(ps[k]);
                c.hi[k] = c.hi[k].max(ps[k]);
                c.v_hi[k] = c.v_hi[k].max(pv[k]);
            }
        }
        for k in 0..stride {
            c.lo[k] -= COVERAGE_SLACK_S;
            c.hi[k] += COVERAGE_SLACK_S;
            // Speed along the path, ṡ, understates the Cartesian speed off the path on a curve:
            // padded as the costs' own windows pad it.
            c.v_hi[k] = c.v_hi[k].max(0.0) * 1.2 + 1.0 + COVERAGE_SLACK_V;
        }
    }

    /// Whether a state at step `k` with path arc length `s` and speed `v` is costed exactly.
    pub fn contains(&self, k: usize, s: f64, v: f64) -> bool {
        match (self.lo.get(k), self.hi.get(k), self.v_hi.get(k)) {
            (Some(&lo), Some(&hi), Some(&v_hi)) => s >= lo && s <= hi && v <= v_hi,
            _ => false,
        }
    }

    /// Per step, the `fs` interval outside which an entry (moved by at most its own sweep since
    /// the step before) cannot matter to an SDV in the band.
    fn cuts_into(&self, w: &BehaviourWorld, cfg: &PlannerConfig, out: &mut Vec<(f64, f64)>) {
        let behind_base = w.ego_reach + w.max_reach + w.max_safety.max(2.0) + COVERAGE_MARGIN;
        let max_turn = (cfg.limits.max_curvature * cfg.limits.max_lateral_acceleration).sqrt() * cfg.dt;
        out.clear();
        out.extend((0..self.lo.len()).map(|k| {
            let v_hi = self.v_hi[k];
            if !v_hi.is_finite() || !self.hi[k].is_finite() || !self.lo[k].is_finite() {
                return (f64::NEG_INFINITY, f64::INFINITY);
            }
            // The SDV's own motion in a step, as the swept checks see it.
            let behind = behind_base + v_hi * cfg.dt + w.ego_reach * max_turn;
            let lead = cfg.costs.required_gap(v_hi, 0.0) + w.ego_half_length + w.max_reach + COVERAGE_MARGIN;
            (self.lo[k] - behind, self.hi[k] + behind.max(lead))
        }));
    }
}

/// The first part of a behaviour's world: its frame, corridor and lanes, with the shared
/// obstacle poses but no entries or stopping points yet ([`project`] and [`populate`] add
/// them; [`prepare`] does all three).
pub fn frame(
    snapshot: &Snapshot,
    cfg: &PlannerConfig,
    behaviour: Behaviour,
    (target_idx, target_path): (usize, &Arc<ReferencePath>),
    origin_path: &ReferencePath,
    poses: Arc<ObstaclePoses>,
    spare: WorldBuffers,
) -> BehaviourWorld {
    let lanes = snapshot.lanes.as_slice();
    let origin_idx = snapshot.ego_lane as usize;
    let (target_lane, origin_lane) = (&lanes[target_idx], &lanes[origin_idx]);
    let e = &snapshot.ego;
    let path = target_path.clone();
    let start = path.state_to_frenet(e.x, e.y, e.theta, e.kappa, e.v, e.a);
    let (origin_s, _) = origin_path.project(e.x, e.y, None);
    let origin_offset = start.s - origin_s;

    let wt = target_lane.width;
    let wo = origin_lane.width;
    let (corridor_left, corridor_right) = match behaviour {
        Behaviour::KeepLane => (wt / 2.0, -wt / 2.0),
        Behaviour::ChangeLeft => (wt / 2.0, -wt / 2.0 - wo),
        Behaviour::ChangeRight => (wt / 2.0 + wo, -wt / 2.0),
    };
    let mut spare = spare;
    let [target_zones, origin_zones] = std::mem::take(&mut spare.zones);
    let target = LaneView::new(target_lane, 0.0, start.s, target_zones);
    let origin = LaneView::new(origin_lane, origin_offset, start.s, origin_zones);
    let ego_half_length = snapshot.ego_length / 2.0;
    spare.offsets.clear();
    spare.offsets.resize(cfg.steps() + 2, 0);
    spare.coverage.set_everything(cfg.steps());
    BehaviourWorld {
        behaviour,
        path,
        start,
        corridor_left,
        corridor_right,
        target,
        origin,
        target_idx,
        origin_idx,
        origin_offset,
        max_reach: poses.max_reach,
        poses,
        entries: spare.entries,
        order: spare.order,
        offsets: spare.offsets,
        coverage: spare.coverage,
        yields: spare.yields,
        keyed: spare.keyed,
        fill: spare.fill,
        ego_half_length,
        ego_half_width: snapshot.ego_width / 2.0,
        ego_reach: ego_half_length.hypot(snapshot.ego_width / 2.0),
        max_safety: cfg.costs.safety_distance.iter().fold(0.0, |a: f64, b| a.max(*b)),
        max_sweep: 0.0,
    }
}

/// How far from the path an obstacle entry is kept at all.
fn lateral_reach(w: &BehaviourWorld) -> f64 {
    w.corridor_left.max(-w.corridor_right) + 12.0
}

/// Room for rounding in the bounds of [`ProjectionCut`] (m, and in cosines).
const CUT_EPS: f64 = 1e-6;

/// Which poses [`project`] may leave unprojected: those that provably give neither an entry
/// that [`populate`] keeps nor a crossing-vehicle yield point. Projection is the largest part
/// of preparing a world, and on the paper workload a third of the poses lie beyond the
/// coverage; a Euclidean test rules most of them out for the price of a distance.
///
/// Why it is exact: the path is parameterised by arc length, so a pose at `(fs, fd)` is at
/// least `|fs − s₀| − |fd|` from the path point at the SDV's `s₀` (a chord is no longer than
/// its arc). A pose farther than `max(hi − s₀, s₀ − lo) + sweep + lateral reach` therefore has
/// an `fs` beyond its step's cut, or an `fd` beyond the lateral reach: no kept entry. A vehicle
/// counts as crossing only within the corridor (`|fd| ≤ corridor + reach`) and at a relative
/// heading whose cosine is below `cos(crossing_heading)`. Where all of the path's headings lie
/// within `β < π/2` of their mean, a chord is at least `cos β` times its arc, so such a pose has
/// `|fs − s₀| ≤ (distance + corridor + reach)/cos β`; over that stretch the path's headings lie
/// within [`ReferencePath::heading_bounds`], and if the relative heading is not crossing at either
/// bound and the bounds are closer than the gap between crossing lobes (`π − 2·crossing_heading`),
/// it is not crossing anywhere in between.
#[derive(Debug, Clone, Default)]
pub struct ProjectionCut {
    /// Per step, the `fs` interval outside which entries are dropped.
    pub cuts: Vec<(f64, f64)>,
    /// The path point at the SDV's arc length `s0`.
    origin: (f64, f64),
    s0: f64,
    /// Per step: a pose farther than this plus its sweep from `origin` makes no kept entry.
    radius: Vec<f64>,
    /// `cos β`; 0 where the path turns by π or more (then vehicles are always projected).
    cos_beta: f64,
    /// The whole path's heading bounds: a pose aligned at both is aligned everywhere, which
    /// settles most poses without a stretch lookup.
    all: HeadingBounds,
    crossing_cos: f64,
    /// The widest stretch of path headings the crossing test accepts: the angular gap between
    /// crossing lobes, `π − 2·crossing_heading` (less a margin).
    max_heading_span: f64,
    /// `max(|corridor_left|, |corridor_right|)`: with a pose's reach, the largest `|fd|` at
    /// which a vehicle counts as crossing.
    corridor: f64,
}

impl ProjectionCut {
    /// The cut of `coverage` in world `w` (only its frame, paths and obstacle poses are read).
    pub fn new(w: &BehaviourWorld, cfg: &PlannerConfig, coverage: &Coverage) -> Self {
        Self::new_in(w, cfg, coverage, ProjectionCut::default())
    }

    /// As [`Self::new`], in `spare`'s buffers (an earlier cut's).
    pub fn new_in(w: &BehaviourWorld, cfg: &PlannerConfig, coverage: &Coverage, spare: ProjectionCut) -> Self {
        let ProjectionCut { mut cuts, mut radius, .. } = spare;
        coverage.cuts_into(w, cfg, &mut cuts);
        let s0 = w.start.s;
        let p0 = w.path.eval(s0);
        let reach = lateral_reach(w);
        radius.clear();
        radius.extend(cuts.iter().map(|&(lo, hi)| (hi - s0).max(s0 - lo) + reach + CUT_EPS));
        let all = w.path.heading_bounds(f64::NEG_INFINITY, f64::INFINITY);
        let beta = (all.hi.theta - all.lo.theta) / 2.0;
        let cos_beta = if beta < std::f64::consts::FRAC_PI_2 - 1e-3 { beta.cos() } else { 0.0 };
        let alpha = cfg.costs.crossing_heading;
        ProjectionCut {
            cuts,
            origin: (p0.x, p0.y),
            s0,
            radius,
            cos_beta,
            all,
            crossing_cos: alpha.cos(),
            max_heading_span: std::f64::consts::PI - 2.0 * alpha - 1e-3,
            corridor: w.corridor_left.abs().max(w.corridor_right.abs()),
        }
    }

    /// Cuts nothing: every pose is projected.
    pub fn none(steps: usize) -> Self {
        ProjectionCut {
            cuts: vec![(f64::NEG_INFINITY, f64::INFINITY); steps + 1],
            origin: (0.0, 0.0),
            s0: 0.0,
            radius: vec![f64::INFINITY; steps + 1],
            cos_beta: 0.0,
            all: HeadingBounds::default(),
            crossing_cos: 1.0,
            max_heading_span: 0.0,
            corridor: 0.0,
        }
    }

    /// Whether pose `st` may be left unprojected (see the type's documentation).
    #[inline]
    fn skips(&self, path: &ReferencePath, st: &ObstaclePose) -> bool {
        let Some(&r) = self.radius.get(st.step as usize) else { return false };
        let (dx, dy) = (st.x - self.origin.0, st.y - self.origin.1);
        let far = r + st.sweep;
        let d2 = dx * dx + dy * dy;
        if !(far.is_finite() && d2 > far * far) {
            return false;
        }
        if st.class != CostClass::Vehicle {
            return true; // only vehicles make crossing yields
        }
        if self.cos_beta <= 0.0 {
            return false;
        }
        let aligned = |h: &Heading| (st.cos * h.cos + st.sin * h.sin).abs() >= self.crossing_cos + CUT_EPS;
        let within = |hb: &HeadingBounds| {
            hb.hi.theta - hb.lo.theta < self.max_heading_span && aligned(&hb.lo) && aligned(&hb.hi)
        };
        if within(&self.all) {
            return true;
        }
        let u = (d2.sqrt() + self.corridor + st.reach) / self.cos_beta + CUT_EPS;
        within(&path.heading_bounds(self.s0 - u, self.s0 + u))
    }
}

/// Obstacle `oi`'s poses in the world's frame, and the yield points it makes there, leaving
/// out the poses `cut` rules out. Independent per obstacle and behaviour: callers run them in
/// parallel.
pub fn project(w: &BehaviourWorld, cfg: &PlannerConfig, oi: usize, cut: &ProjectionCut) -> Projected {
    let mut out = Projected::default();
    project_into(w, cfg, oi, cut, &mut out);
    out
}

/// As [`project`], into `out`'s buffers.
pub fn project_into(w: &BehaviourWorld, cfg: &PlannerConfig, oi: usize, cut: &ProjectionCut, out: &mut Projected) {
    let (out, yields) = (&mut out.0, &mut out.1);
    out.clear();
    yields.clear();
    let Some(track) = w.poses.tracks.get(oi) else { return };
    let path = &w.path;
    let lateral_reach = lateral_reach(w);
    let (corridor_left, corridor_right) = (w.corridor_left, w.corridor_right);
    let ego_front0 = w.start.s + w.ego_half_length;
    out.reserve(track.poses.len());
    let crossing_cos = cfg.costs.crossing_heading.cos();
    // The obstacle's first projection: every mode starts where the obstacle is now, so it
    // starts each later mode's projections instead of a search along the whole path.
    let mut seed: Option<(f64, f64, PathPoint)> = None;
    for &(start, len) in &track.modes {
        let poses = &track.poses[start as usize..(start as usize + len as usize)];
        let Some(first) = poses.first() else { continue };
        // The last projected pose, from which the next projection starts.
        let mut last = seed;
        let mut crossing = StepMask::default();
        let mut crossing_s = f64::INFINITY;
        for (i, st) in poses.iter().enumerate() {
            if cut.skips(path, st) {
                continue;
            }
            // Guess: one Newton step from the last projection towards this position (exact to
            // first order, so the projection usually needs a single correction).
            let hint = last.map(|(fs, fd, pp)| {
                let (ex, ey) = (st.x - pp.x, st.y - pp.y);
                let along = ex * pp.cos + ey * pp.sin;
                fs + along / (1.0 - pp.kappa * fd).max(0.1)
            });
            let (fs, fd, pp) = hint
                .and_then(|h| path.project_from(st.x, st.y, h))
                .unwrap_or_else(|| path.project_point(st.x, st.y, hint));
            last = Some((fs, fd, pp));
            seed = seed.or(last);
            // Heading relative to the path, as cosine and sine.
            let (rc, rs) = (st.cos * pp.cos + st.sin * pp.sin, st.sin * pp.cos - st.cos * pp.sin);
            if fd.abs() <= lateral_reach {
                out.push(ObstacleEntry {
                    fs,
                    fd,
                    lat_extent: st.half_length * rs.abs() + st.half_width * rc.abs(),
                    v_along: st.v * rc,
                    sweep: st.sweep,
                    half_width: st.half_width,
                    class: st.class,
                    obstacle: oi as u16,
                    pose: (start as usize + i) as u16,
                    step: st.step,
                });
            }
            // A vehicle crossing the corridor ahead: yield to it while it is in the way.
            if st.class == CostClass::Vehicle
                && rc.abs() < crossing_cos
                && fd <= corridor_left + st.reach
                && fd >= corridor_right - st.reach
                && fs - st.reach > ego_front0
            {
                mask_set(&mut crossing, st.step as usize);
                crossing_s = crossing_s.min(fs - st.reach - cfg.costs.stop_margin);
            }
        }
        if crossing != StepMask::default() {
            yields.push(YieldPoint {
                kind: SubCost::YieldCrossingVehicle,
                s_stop: crossing_s,
                probability: first.probability,
                active: lead_in(crossing, cfg.costs.yield_lead_time),
            });
        }
    }
}

/// The last part: every obstacle's [`project`]ion, in obstacle order, merged and sorted by step
/// and `fs`; and the stopping points of crosswalks and stop lines.
///
/// Only entries within `coverage` are kept: an entry outside it, moved by at most its own sweep
/// since the previous step, is beyond every window that the costs of a covered trajectory read.
pub fn populate(
    w: &mut BehaviourWorld,
    snapshot: &Snapshot,
    cfg: &PlannerConfig,
    projected: &[Projected],
    coverage: &Coverage,
    cut: &ProjectionCut,
) {
    let n = cfg.steps();
    let ego_front0 = w.start.s + w.ego_half_length;
    let cuts = &cut.cuts;
    let keep = |e: &ObstacleEntry| {
        let (lo, hi) = cuts.get(e.step as usize).copied().unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        e.fs + e.sweep >= lo && e.fs - e.sweep <= hi
    };
    let mut yields = std::mem::take(&mut w.yields);
    yields.clear();
    for (_, ys) in projected {
        yields.extend_from_slice(ys);
    }
    let lists = projected;
    w.coverage.copy_from(coverage);
    // Bucket the kept entries by step (counting sort), sort each step's by `fs`, and gather them
    // in that order: each step's entries are then contiguous and sorted, so `order` is the
    // identity and the costs read them front to back. The input order is fixed (obstacle, mode,
    // step) and the unstable sort is deterministic for a given input, so ties need no further
    // keys, whatever the thread count.
    let mut offsets = std::mem::take(&mut w.offsets);
    offsets.clear();
    offsets.resize(n + 2, 0);
    for e in lists.iter().flat_map(|l| &l.0).filter(|e| keep(e)) {
        offsets[e.step as usize + 1] += 1;
    }
    for i in 0..=n {
        offsets[i + 1] += offsets[i];
    }
    let total = offsets[n + 1];
    let mut keyed = std::mem::take(&mut w.keyed);
    keyed.clear();
    keyed.resize(total, (0.0, 0, 0));
    let mut fill = std::mem::take(&mut w.fill);
    fill.clone_from(&offsets);
    for (l, list) in lists.iter().enumerate() {
        for (j, e) in list.0.iter().enumerate().filter(|(_, e)| keep(e)) {
            let k = e.step as usize;
            keyed[fill[k]] = (e.fs, l as u32, j as u32);
            fill[k] += 1;
        }
    }
    // Each step's slice sorted on its own, in parallel.
    sort_steps(&mut keyed, &offsets[..=n + 1], 0);
    let mut entries = std::mem::take(&mut w.entries);
    entries.clear();
    entries.extend(keyed.iter().map(|&(_, l, j)| lists[l as usize].0[j as usize]));
    w.order.clear();
    w.order.extend(0..total as u32);
    w.max_sweep = entries.iter().map(|e| e.sweep).fold(0.0, f64::max);
    w.entries = entries;
    w.offsets = offsets;
    w.keyed = keyed;
    w.fill = fill;

    crosswalk_yields(snapshot, cfg, w, &mut yields);
    let lanes = [(w.target_idx, 0.0), (w.origin_idx, w.origin_offset)];
    stop_line_yields(snapshot, cfg, lanes, ego_front0, &mut yields);
    w.yields = yields;
}

/// Sorts each step's run of `keyed` by `fs`: step `i` is `offsets[i]..offsets[i + 1]` (less
/// `base`, where `keyed` starts). Halves of the steps in parallel, runs of up to 8 steps on one
/// thread: no list of the runs is built.
fn sort_steps(keyed: &mut [(f64, u32, u32)], offsets: &[usize], base: usize) {
    let steps = offsets.len().saturating_sub(1);
    if steps <= 8 {
        for i in 0..steps {
            keyed[offsets[i] - base..offsets[i + 1] - base].sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        }
        return;
    }
    let mid = steps / 2;
    let (lo, hi) = keyed.split_at_mut(offsets[mid] - base);
    rayon::join(|| sort_steps(lo, &offsets[..=mid], base), || sort_steps(hi, &offsets[mid..], offsets[mid]));
}

/// A behaviour's whole world: [`frame`], [`project`] for every obstacle, [`populate`].
pub fn prepare(
    snapshot: &Snapshot,
    cfg: &PlannerConfig,
    behaviour: Behaviour,
    target: (usize, &Arc<ReferencePath>),
    origin_path: &ReferencePath,
    poses: Arc<ObstaclePoses>,
) -> BehaviourWorld {
    let mut w = frame(snapshot, cfg, behaviour, target, origin_path, poses, WorldBuffers::default());
    let cut = ProjectionCut::none(cfg.steps());
    let projected: Vec<Projected> =
        (0..w.poses.tracks.len()).into_par_iter().map(|oi| project(&w, cfg, oi, &cut)).collect();
    populate(&mut w, snapshot, cfg, &projected, &Coverage::everything(cfg.steps()), &cut);
    w
}

/// One obstacle's entries in a path's frame, and the yield points it makes.
pub type Projected = (Vec<ObstacleEntry>, Vec<YieldPoint>);

/// Extends a mask backwards by `lead` seconds from each first active step.
fn lead_in(mask: StepMask, lead: f64) -> StepMask {
    let k = (lead / PREDICTION_DT).round() as usize;
    let mut out = mask;
    for i in 0..128 {
        if mask_get(&mask, i) {
            for j in i.saturating_sub(k)..i {
                mask_set(&mut out, j);
            }
        }
    }
    out
}

/// Stopping points before the crosswalks across `w`'s corridor that a pedestrian or cyclist is on.
fn crosswalk_yields(snapshot: &Snapshot, cfg: &PlannerConfig, w: &BehaviourWorld, yields: &mut Vec<YieldPoint>) {
    let (path, left, right) = (&w.path, w.corridor_left, w.corridor_right);
    let ego_front0 = w.start.s + w.ego_half_length;
    let n = cfg.steps();
    for cw in snapshot.crosswalks.as_slice() {
        let fr: Vec<(f64, f64)> = cw.corners.iter().map(|c| path.project(c.x, c.y, None)).collect();
        let s_min = fr.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let d_min = fr.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let d_max = fr.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let s_stop = s_min - cfg.costs.stop_margin;
        if d_max < right || d_min > left || s_stop < ego_front0 - 0.5 {
            continue; // not across this corridor, or already entered
        }
        for ob in snapshot.obstacles.as_slice() {
            if !matches!(ob.class(), Ok(ObstacleClass::Pedestrian | ObstacleClass::Cyclist)) {
                continue;
            }
            for mode in ob.modes.as_slice() {
                let mut on = StepMask::default();
                for (i, st) in (0..=n).map_while(|k| mode.state_at(k)).enumerate() {
                    if inside_convex(&cw.corners, st.x, st.y, 1.0) {
                        mask_set(&mut on, i);
                    }
                }
                if on != StepMask::default() {
                    yields.push(YieldPoint {
                        kind: SubCost::YieldPedestrian,
                        s_stop,
                        probability: mode.probability,
                        active: lead_in(on, cfg.costs.yield_lead_time),
                    });
                }
            }
        }
    }
}

/// Whether `(x, y)` is inside the convex quadrilateral grown by `margin`.
pub fn inside_convex(c: &[ipc_types::Point2; 4], x: f64, y: f64, margin: f64) -> bool {
    let mut area2 = 0.0;
    for j in 0..4 {
        let (a, b) = (c[j], c[(j + 1) % 4]);
        area2 += a.x * b.y - b.x * a.y;
    }
    let sign = if area2 >= 0.0 { 1.0 } else { -1.0 };
    (0..4).all(|j| {
        let (a, b) = (c[j], c[(j + 1) % 4]);
        let (ex, ey) = (b.x - a.x, b.y - a.y);
        let len = ex.hypot(ey).max(1e-12);
        // Signed distance of the point to the edge's line, positive inside.
        let dist = sign * (ex * (y - a.y) - ey * (x - a.x)) / len;
        dist >= -margin
    })
}

fn stop_line_yields(
    snapshot: &Snapshot,
    cfg: &PlannerConfig,
    lanes: [(usize, f64); 2],
    ego_front0: f64,
    yields: &mut Vec<YieldPoint>,
) {
    let v0 = snapshot.ego.v;
    let lines = snapshot.stop_lines.as_slice();
    for (k, sl) in lines.iter().enumerate() {
        let Some(&(_, offset)) = lanes.iter().find(|(l, _)| *l == sl.lane as usize) else { continue };
        // The same line given twice counts once (the earlier one).
        if lines[..k].iter().any(|o| o.lane == sl.lane && o.s.to_bits() == sl.s.to_bits()) {
            continue;
        }
        // Stop lines are given in their lane's arc length; the origin lane's is shifted to the path.
        let s_line = sl.s + offset;
        let s_stop = s_line - cfg.costs.stop_margin;
        if s_stop < ego_front0 - 0.5 {
            continue; // already at or over the line: nothing to stop for
        }
        let (kind, steps) = if sl.signal == NO_SIGNAL {
            if sl.cleared == 1 {
                continue;
            }
            (SubCost::YieldStopLine, usize::MAX)
        } else {
            let Some(sig) = snapshot.signals.as_slice().get(sl.signal as usize) else { continue };
            let stoppable = v0 * v0 / (2.0 * cfg.costs.comfort_deceleration) < s_stop - ego_front0;
            // Unknown states are held as red: the cautious reading.
            match sig.state() {
                Ok(SignalState::Green) => continue,
                Ok(SignalState::Amber) if !stoppable => continue,
                _ => {}
            }
            let steps = if sig.time_to_change >= 0.0 {
                (sig.time_to_change / PREDICTION_DT).floor() as usize
            } else {
                usize::MAX
            };
            (SubCost::YieldRedSignal, steps)
        };
        let mut active = StepMask::default();
        for i in 0..128.min(steps.saturating_add(1)) {
            mask_set(&mut active, i);
        }
        yields.push(YieldPoint { kind, s_stop, probability: 1.0, active });
    }
}
