//! The continuous cost `f(τ, b*, W; w)` that the trajectory stage minimises: the behaviour
//! stage's 30 sub-costs, per time bucket, from the very functions that cost the candidates
//! ([`crate::costs::step`]) on the rolled-out states.
//!
//! The one difference is the overlap slots ([`OverlapForm`]): the discrete stage's indicator has
//! no useful gradient, so here each holds the squared distance by which the SDV violates the
//! *side* (front, behind, left, right) that the behaviour stage's trajectory `τ*` put each
//! obstacle mode on at that step, weighted by the mode's probability. The other terms are
//! squares, squared violations, smooth steps and `max`es, so they have gradients everywhere but
//! at kinks, where one side's is taken.
//!
//! Each step's value is a function of a few features ([`feat`]) of the state and of the one
//! before; each term reports its partials over them, and [`Chain`] maps them to the states once
//! per step. Which obstacle modes can matter at each step (the side assignments and the possible
//! leaders) is read off `τ*` when the problem is built, so the function being minimised is fixed.

use ipc_types::SubCost::{self, *};
use ipc_types::{EgoState, NUM_SUB_COSTS};

use super::dynamics::{self, A, K, KD, State, TH, V, X, Y};
use crate::behaviour::{BehaviourPlan, Prepared};
use crate::config::{CostClass, CostParams, PlannerConfig};
use crate::costs::{
    self, Acc, Assigned, Context, Discs, OverlapForm, Side, Sink, StepState, Terms, bucket_of, extents, feat,
};
use crate::frenet::{Projection, project};
use crate::path::wrap_angle;
use crate::real::{Real, c};
use crate::weights::{TENSOR_LEN, Weights, tensor_index};
use crate::world::{BehaviourWorld, Coverage};

use feat::COUNT as NF;

/// Maps one step's feature partials to gradients over the previous and the current state.
#[derive(Debug, Clone, Copy)]
pub struct Chain<T> {
    cur: Projection<T>,
    prev: Projection<T>,
    v_prev: T,
    k_prev: T,
}

impl<T: Real> Chain<T> {
    /// For costs of the states alone (no path features): the fitter's.
    pub fn states_only(prev: &[T; 7]) -> Self {
        let p = Projection::zero();
        Chain { cur: p, prev: p, v_prev: prev[V], k_prev: prev[K] }
    }

    #[inline(always)]
    pub fn apply(&self, p: &[T; NF]) -> ([T; 7], [T; 7]) {
        let zero = c::<T>(0.0);
        let mut g = [zero; 7];
        let mut gp = [zero; 7];
        let ps = p[feat::S] - p[feat::REL] * self.cur.kappa;
        g[X] = p[feat::X] + ps * self.cur.s_x + p[feat::D] * self.cur.d_x;
        g[Y] = p[feat::Y] + ps * self.cur.s_y + p[feat::D] * self.cur.d_y;
        g[TH] = p[feat::TH] + p[feat::REL];
        g[K] = p[feat::K];
        g[V] = p[feat::V];
        g[A] = p[feat::A];
        g[KD] = p[feat::KD];
        gp[X] = p[feat::SP] * self.prev.s_x;
        gp[Y] = p[feat::SP] * self.prev.s_y;
        gp[A] = p[feat::AP];
        gp[KD] = p[feat::KDP];
        gp[V] = p[feat::LP] * self.v_prev * self.k_prev * 2.0;
        gp[K] = p[feat::LP] * self.v_prev * self.v_prev;
        (gp, g)
    }
}

/// The weighted sum `Σ_k w[k]·c_k` of one step and its feature partials.
pub struct Weighted<'w, T> {
    pub w: &'w [f64],
    pub value: T,
    pub feat: [T; NF],
}

/// Callers skip terms that are exactly zero with zero partials (inactive violations): adding them
/// changes nothing in any sink.
impl<T: Real> Sink<T> for Weighted<'_, T> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]) {
        let w = self.w[k.index()];
        if w == 0.0 {
            return;
        }
        self.value += value * w;
        for &(f, p) in partials {
            self.feat[f] += p * w;
        }
    }
}

/// Each sub-cost's value and feature partials at one step, unweighted.
pub struct PerSubCost<T> {
    pub value: [T; NUM_SUB_COSTS],
    pub feat: [[T; NF]; NUM_SUB_COSTS],
}

impl<T: Real> Sink<T> for PerSubCost<T> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]) {
        let i = k.index();
        self.value[i] += value;
        for &(f, p) in partials {
            self.feat[i][f] += p;
        }
    }
}

/// A Gauss–Newton model of one step's weighted cost in feature space: a term of the form
/// `w·ρ·r²` (every square and squared violation here) reports partials `p = 2wρr∇r`, so its
/// Gauss–Newton Hessian `2wρ∇r∇rᵀ` is `p pᵀ / (2·value)`. Terms that are differences over the
/// step (jerk, wrench, lateral jerk) are modelled on the controls instead, and progress is linear.
pub struct GaussNewton<'w> {
    pub w: &'w [f64],
    pub h: [[f64; NF]; NF],
}

impl Sink<f64> for GaussNewton<'_> {
    fn add(&mut self, k: SubCost, value: f64, partials: &[(usize, f64)]) {
        if matches!(k, Jerk | JerkViolation | Wrench | LateralJerk | LateralJerkViolation | Progress) || value <= 1e-12
        {
            return;
        }
        let scale = self.w[k.index()] / (2.0 * value);
        for &(a, pa) in partials {
            for &(b, pb) in partials {
                self.h[a][b] += scale * pa * pb;
            }
        }
    }
}

/// The continuous problem around one behaviour-stage choice.
#[derive(Debug, Clone)]
pub struct Problem<'p> {
    pub world: &'p BehaviourWorld,
    pub costs: &'p CostParams,
    pub discs: Discs,
    pub dt: f64,
    /// Steps after the current state.
    pub n: usize,
    /// Steps of the planner's horizon: time buckets split it, whatever `n` (a shorter
    /// reference, a human's recorded few seconds, is costed in the same buckets as the
    /// candidates, so that a per-bucket weight means the same time span in both stages).
    horizon: usize,
    pub x0: State,
    /// The behaviour's weights (`[bucket][sub-cost]`), premultiplied by `dt`.
    pub weights: Box<[f64; TENSOR_LEN]>,
    /// `τ*`'s arc length at each step: where each projection's Newton iteration starts.
    pub hints: Vec<f64>,
    sides: Vec<Assigned>,
    side_offsets: Vec<usize>,
    /// Per step, the entries (sorted by `fs`) that could lead a trajectory near `τ*`.
    leaders: Vec<u32>,
    leader_offsets: Vec<usize>,
    /// Factor on the side-violation (continuous overlap) terms: 1 for `f` itself; refinement
    /// raises it only to pull iterates back inside their side assignments (a penalty
    /// continuation), and judges every result by `f`.
    pub side_scale: f64,
}

/// A [`Problem`]'s own buffers, kept for the next one ([`Problem::new_in`],
/// [`Problem::into_buffers`]); every one is refilled from empty.
#[derive(Debug)]
pub struct ProblemBuffers {
    weights: Box<[f64; TENSOR_LEN]>,
    hints: Vec<f64>,
    sides: Vec<Assigned>,
    side_offsets: Vec<usize>,
    leaders: Vec<u32>,
    leader_offsets: Vec<usize>,
}

impl Default for ProblemBuffers {
    fn default() -> Self {
        ProblemBuffers {
            weights: Box::new([0.0; TENSOR_LEN]),
            hints: Vec::new(),
            sides: Vec::new(),
            side_offsets: Vec::new(),
            leaders: Vec::new(),
            leader_offsets: Vec::new(),
        }
    }
}

/// How much farther than `τ*`'s reach an obstacle mode is still considered.
const NEAR_MARGIN: f64 = 6.0;

impl<'p> Problem<'p> {
    /// The problem around `reference` (`τ*`, state 0 the SDV's current one) in `world`, with the
    /// behaviour's weights `w` (`[bucket][sub-cost]`).
    ///
    /// `band` is where the behaviour's candidates are
    /// ([`LonProfiles::band`](crate::behaviour::LonProfiles::band)): leaders are looked for as far
    /// ahead as any trajectory in it could need, not only `τ*`, so that a refinement that drives
    /// on faster than `τ*` still sees the vehicle it closes in on.
    pub fn new(
        world: &'p BehaviourWorld,
        cfg: &'p PlannerConfig,
        discs: Discs,
        reference: &[EgoState],
        w: &[f64],
        band: &Coverage,
    ) -> Self {
        Self::new_in(world, cfg, discs, reference, w, band, ProblemBuffers::default())
    }

    /// As [`Self::new`], in `buffers` (an earlier problem's, [`Self::into_buffers`]).
    pub fn new_in(
        world: &'p BehaviourWorld,
        cfg: &'p PlannerConfig,
        discs: Discs,
        reference: &[EgoState],
        w: &[f64],
        band: &Coverage,
        buffers: ProblemBuffers,
    ) -> Self {
        let dt = cfg.dt;
        let n = reference.len().saturating_sub(1).min(cfg.steps());
        let ProblemBuffers { mut weights, mut hints, mut sides, mut side_offsets, mut leaders, mut leader_offsets } =
            buffers;
        *weights = [0.0; TENSOR_LEN];
        for (o, x) in weights.iter_mut().zip(w) {
            *o = x * dt;
        }
        let x0 = reference.first().map_or([0.0; 7], dynamics::state_of);
        hints.clear();
        sides.clear();
        side_offsets.clear();
        leaders.clear();
        leader_offsets.clear();
        // One offset per step (growing them one push at a time was a dozen reallocations).
        hints.reserve(n + 1);
        side_offsets.reserve(n + 1);
        leader_offsets.reserve(n + 1);
        hints.push(world.start.s);
        side_offsets.push(0);
        leader_offsets.push(0);
        let p = &cfg.costs;
        let reach_e = discs.reach();
        for (i, st) in reference.iter().enumerate().skip(1).take(n) {
            let prev = hints[i - 1];
            let hint = prev + st.v.max(0.0) * dt;
            let (s, d) = match world.path.project_from(st.x, st.y, hint) {
                Some((s, d, _)) => (s, d),
                None => world.path.project(st.x, st.y, Some(hint)),
            };
            hints.push(s);
            let rel = wrap_angle(st.theta - world.path.eval(s).theta);
            let ext = extents(rel.sin(), rel.cos(), world.ego_half_length, world.ego_half_width);
            let (lon, lat) = (ext.lon, ext.lat);
            let lead_tail = world.ego_half_length + world.max_reach + 10.0;
            let own_reach = p.required_gap(st.v.max(0.0) + 3.0, 0.0) + lead_tail;
            // Within the entries every world keeps (the coverage cut reaches this far ahead of
            // the band too), so a cut world and a full one see the same leaders.
            let band_reach = match (band.hi.get(i), band.v_hi.get(i)) {
                (Some(&hi), Some(&v)) if hi.is_finite() && v.is_finite() => {
                    (hi - s).max(0.0) + p.required_gap(v, 0.0) + lead_tail
                }
                _ => 0.0,
            };
            let lead_reach = own_reach.max(band_reach);
            // Entries are sorted by `fs`; none farther along the path than the Euclidean radius
            // (plus slack for curvature) can be near.
            let order = world.step_order(i);
            let back = reach_e + world.max_reach + world.max_safety.max(2.0) + NEAR_MARGIN + 4.0;
            let ahead = back.max(lead_reach);
            let first = order.partition_point(|&ix| world.entries[ix as usize].fs < s - back);
            for &ix in &order[first..] {
                let e = &world.entries[ix as usize];
                if e.fs > s + ahead {
                    break;
                }
                let o = world.pose(e);
                let near = reach_e + o.reach + p.safety(e.class).max(2.0) + NEAR_MARGIN;
                let (dx, dy) = (o.x - st.x, o.y - st.y);
                if dx * dx + dy * dy < near * near {
                    // The obstacle's heading relative to the path at its `s`, as cosine and sine.
                    let pe = world.path.eval(e.fs);
                    let (rc, rs) = (o.cos * pe.cos + o.sin * pe.sin, o.sin * pe.cos - o.cos * pe.sin);
                    let lon_extent = o.half_length * rc.abs() + o.half_width * rs.abs();
                    let (g_lon, lon_side) = if e.fs >= s {
                        ((e.fs - lon_extent) - (s + lon), Side::Front)
                    } else {
                        ((s - lon) - (e.fs + lon_extent), Side::Behind)
                    };
                    let (g_lat, lat_side) = if e.fd >= d {
                        ((e.fd - e.lat_extent) - (d + lat), Side::Left)
                    } else {
                        ((d - lat) - (e.fd + e.lat_extent), Side::Right)
                    };
                    let side = if g_lat >= g_lon { lat_side } else { lon_side };
                    sides.push(Assigned { entry: ix, side, lon_extent });
                }
                let sep = (e.fd - d).abs() - (world.ego_half_width + o.half_width);
                if e.class != CostClass::Pedestrian
                    && e.fs > s - 2.0
                    && e.fs - s < lead_reach
                    && sep < p.headway_lateral_fade + 1.5
                {
                    leaders.push(ix);
                }
            }
            side_offsets.push(sides.len());
            leader_offsets.push(leaders.len());
        }
        Problem {
            world,
            costs: &cfg.costs,
            discs,
            dt,
            n,
            horizon: cfg.steps(),
            x0,
            weights,
            hints,
            sides,
            side_offsets,
            leaders,
            leader_offsets,
            side_scale: 1.0,
        }
    }

    /// The problem around the behaviour stage's `plan` (made from `prepared` with `weights`), in
    /// its behaviour's world. `None` if that behaviour is not in `prepared`.
    pub fn around(prepared: &'p Prepared, plan: &BehaviourPlan, weights: &Weights) -> Option<Self> {
        Self::around_in(prepared, plan, weights, &mut None)
    }

    /// As [`Self::around`], in the buffers `spare` holds (taken only when the behaviour is there).
    pub fn around_in(
        prepared: &'p Prepared,
        plan: &BehaviourPlan,
        weights: &Weights,
        spare: &mut Option<ProblemBuffers>,
    ) -> Option<Self> {
        let b = plan.id.behaviour;
        let set = prepared.set(b)?;
        Some(Problem::new_in(
            &set.world,
            prepared.config(),
            *prepared.discs(),
            &plan.trajectory,
            weights.behaviour(b.index()),
            &set.lon.band,
            spare.take().unwrap_or_default(),
        ))
    }

    /// This problem's buffers, for the next one.
    pub fn into_buffers(self) -> ProblemBuffers {
        let Problem { weights, hints, sides, side_offsets, leaders, leader_offsets, .. } = self;
        ProblemBuffers { weights, hints, sides, side_offsets, leaders, leader_offsets }
    }

    /// The side assignments of step `i` (1..=n).
    pub fn sides(&self, i: usize) -> &[Assigned] {
        &self.sides[self.side_offsets[i - 1]..self.side_offsets[i]]
    }

    fn leaders(&self, i: usize) -> &[u32] {
        &self.leaders[self.leader_offsets[i - 1]..self.leader_offsets[i]]
    }

    /// The weights of step `i`'s bucket, × dt.
    pub fn step_weights(&self, i: usize) -> &[f64] {
        let t = bucket_of(i, self.horizon);
        &self.weights[tensor_index(0, t)..tensor_index(0, t) + NUM_SUB_COSTS]
    }

    pub fn bucket(&self, i: usize) -> usize {
        bucket_of(i, self.horizon)
    }

    /// Projection of state `i` (state 0 is the SDV's current one, fixed).
    #[inline]
    pub fn project<T: Real>(&self, i: usize, x: &[T; 7]) -> Projection<T> {
        self.project_from(i, x, None)
    }

    /// [`Self::project`] starting from `hint` rather than `τ*`'s arc length.
    #[inline]
    pub fn project_from<T: Real>(&self, i: usize, x: &[T; 7], hint: Option<f64>) -> Projection<T> {
        if i == 0 {
            return self.world.start_projection();
        }
        project(&self.world.path, x[X], x[Y], hint.unwrap_or(self.hints[i]))
    }

    /// Step `i`'s sub-costs from the previous state `xp` and this one `x` with their
    /// projections, into `sink`; returns the chain that maps feature partials to the states.
    #[inline]
    pub fn step<T: Real>(
        &self,
        i: usize,
        (xp, pp): (&[T; 7], &Projection<T>),
        (x, pc): (&[T; 7], &Projection<T>),
        sink: &mut impl Sink<T>,
    ) -> Chain<T> {
        let st = StepState::of(i, (xp, pp), (x, pc));
        let overlap = OverlapForm::SideViolation { sides: self.sides(i), scale: self.side_scale };
        costs::step(&self.context(), &st, &overlap, self.leaders(i), Terms::All, sink);
        Chain { cur: *pc, prev: *pp, v_prev: xp[V], k_prev: xp[K] }
    }

    /// What the cost families read besides the step.
    pub fn context(&self) -> Context<'_> {
        Context { world: self.world, params: self.costs, discs: &self.discs, dt: self.dt }
    }
}

impl Problem<'_> {
    /// The continuous cost tensor of a state sequence (state 0 first), `[bucket][sub-cost]`.
    pub fn tensor(&self, states: &[State]) -> Box<[f64; TENSOR_LEN]> {
        let mut t = Box::new([0.0; TENSOR_LEN]);
        self.tensor_and_sides(states, &mut t);
        t
    }

    /// [`Self::tensor`] into `t` (overwritten) and, in the same pass, the largest
    /// side-assignment violation (m), returned.
    pub fn tensor_and_sides(&self, states: &[State], t: &mut [f64; TENSOR_LEN]) -> f64 {
        t.fill(0.0);
        let mut worst: f64 = 0.0;
        let Some(first) = states.first() else { return worst };
        let mut pp = self.project(0, first);
        for i in 1..=self.n.min(states.len().saturating_sub(1)) {
            let pc = self.project(i, &states[i]);
            let mut sink = Acc { tensor: t, bucket: self.bucket(i), dt: self.dt };
            self.step(i, (&states[i - 1], &pp), (&states[i], &pc), &mut sink);
            worst = worst.max(self.step_side_violation(i, &states[i], &pc));
            pp = pc;
        }
        worst
    }

    /// The Gauss–Newton Hessian of each step's cost over its own state (7 × 7, steps 1..=n at
    /// indices 0..n), along `states`: the state part of the refinement's preconditioner.
    /// `proj`, when given, holds the states' projections (from the gradient evaluation there).
    pub fn gauss_newton(&self, states: &[State], proj: Option<&[Projection<f64>]>) -> Vec<[[f64; 7]; 7]> {
        let mut out = Vec::new();
        self.gauss_newton_into(states, proj, &mut out);
        out
    }

    /// As [`Self::gauss_newton`], into `out`.
    pub fn gauss_newton_into(&self, states: &[State], proj: Option<&[Projection<f64>]>, out: &mut Vec<[[f64; 7]; 7]>) {
        let m = self.n.min(states.len().saturating_sub(1));
        out.clear();
        out.resize(m, [[0.0; 7]; 7]);
        if states.is_empty() {
            return;
        }
        let proj = proj.filter(|p| p.len() == states.len());
        let project = |i: usize| proj.map_or_else(|| self.project(i, &states[i]), |p| p[i]);
        let mut pp = project(0);
        for i in 1..=m {
            let pc = project(i);
            let mut sink = GaussNewton { w: self.step_weights(i), h: [[0.0; NF]; NF] };
            let chain = self.step(i, (&states[i - 1], &pp), (&states[i], &pc), &mut sink);
            // Cᵀ H C, keeping the current state's block.
            let mut g = [[0.0; NF]; 7];
            for j in 0..NF {
                let col: [f64; NF] = std::array::from_fn(|r| sink.h[r][j]);
                let (_, gc) = chain.apply(&col);
                for (row, v) in g.iter_mut().zip(gc) {
                    row[j] = v;
                }
            }
            for (o, row) in out[i - 1].iter_mut().zip(&g) {
                *o = chain.apply(row).1;
            }
            pp = pc;
        }
    }

    /// The largest side-assignment violation along `states`, m (≤ 0 where every obstacle mode
    /// is clear of its side; 0 without any).
    pub fn side_violation(&self, states: &[State]) -> f64 {
        (1..=self.n.min(states.len().saturating_sub(1)))
            .map(|i| self.step_side_violation(i, &states[i], &self.project(i, &states[i])))
            .fold(0.0, f64::max)
    }

    /// Largest side-assignment violation at step `i`, m.
    fn step_side_violation(&self, i: usize, x: &State, pc: &Projection<f64>) -> f64 {
        let rel = wrap_angle(x[TH] - pc.path_theta);
        let w = self.world;
        let mut worst = f64::NEG_INFINITY;
        for a in self.sides(i) {
            let e = &w.entries[a.entry as usize];
            let v = costs::obstacle::side_excess_value(
                a,
                e,
                (pc.s, pc.d),
                (rel.sin(), rel.cos()),
                (w.ego_half_length, w.ego_half_width),
            );
            worst = worst.max(v);
        }
        worst
    }
}
