//! The 30 sub-costs, written once for both stages, one file per family.
//!
//! Every family is generic over the scalar ([`Real`]: `f64`, or a dual number for exact
//! Hessian–vector products) and reports, with each per-step value, its partials over the step's
//! *features* ([`feat`]: Frenet `s` and `d`, heading, speed, …). The behaviour stage costs its
//! candidates with these functions on `f64` into sinks that ignore the partials (they inline
//! away); [`Prepared::cost_states`](crate::Prepared::cost_states) costs any trajectory with them;
//! the trajectory stage minimises the same functions and maps the partials to its states. So a
//! weight means the same thing in both stages, which is what learning `w` needs.
//!
//! The one place where the stages use different forms on purpose is the overlap slots,
//! [`OverlapForm`]: an indicator in the behaviour stage, the squared violation of a side
//! assignment in the trajectory stage (the indicator has no gradient).
//!
//! [`step`] is the one list of the families evaluated at a step. Values are time-integrated
//! (× dt) by the sinks, so a sub-cost's entry in bucket `t` is `Σ_{steps i in t} c_k(i)·dt`.
//! Families never allocate and read only the prepared [`BehaviourWorld`] and the [`StepState`].

pub mod dynamics;
pub mod headway;
pub mod obstacle;
pub mod path;
pub mod route;
pub mod speed;
pub mod yielding;

use ipc_types::{NUM_SUB_COSTS, NUM_TIME_BUCKETS, SubCost};

pub use obstacle::{Assigned, Discs, OverlapForm, Pose, Side};

use crate::config::CostParams;
use crate::frenet::Projection;
pub use crate::real::positive;
use crate::real::{Real, abs, c, small_sin_cos};
use crate::state::{A, K, KD, TH, V, X, Y};
use crate::weights::{TENSOR_LEN, tensor_index};
use crate::world::BehaviourWorld;

/// The features one step's sub-costs are functions of: the indices of the partials every family
/// reports. The trajectory stage maps them to its states ([`crate::trajectory::objective::Chain`]).
pub mod feat {
    pub const S: usize = 0;
    pub const D: usize = 1;
    pub const X: usize = 2;
    pub const Y: usize = 3;
    pub const TH: usize = 4;
    pub const K: usize = 5;
    pub const V: usize = 6;
    pub const A: usize = 7;
    pub const KD: usize = 8;
    /// Heading relative to the path at `s`.
    pub const REL: usize = 9;
    /// The previous state's `s`, `a`, `κ̇` and lateral acceleration `v²κ`.
    pub const SP: usize = 10;
    pub const AP: usize = 11;
    pub const KDP: usize = 12;
    pub const LP: usize = 13;
    pub const COUNT: usize = 14;
}

/// Where the families put each per-step value, with its partials over the [`feat`]ures.
/// Families skip terms that are exactly zero with zero partials (inactive violations).
pub trait Sink<T> {
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]);

    /// A term that is exactly zero, with zero partials, unless `active` (an inactive squared
    /// violation). Sinks that use the partials skip it; sinks that only sum values override
    /// this to add it regardless, since adding 0 costs less than a mispredicted branch.
    #[inline(always)]
    fn add_violation(&mut self, active: bool, k: SubCost, value: T, partials: &[(usize, T)]) {
        if active {
            self.add(k, value, partials);
        }
    }
}

/// What the dynamics family reads of a step: the SDV's own motion now and at the step before.
#[derive(Debug, Clone, Copy)]
pub struct Motion<T> {
    pub kappa: T,
    pub v: T,
    pub a: T,
    /// `κ̇`: the state's own (trajectory stage, any costed trajectory) or the backward
    /// difference of `κ` (candidates, whose profiles give no `κ̇`).
    pub kappa_dot: T,
    pub a_prev: T,
    pub kappa_dot_prev: T,
    /// The previous state's lateral acceleration `v²κ`.
    pub lat_prev: T,
}

impl<T: Real> Motion<T> {
    /// From the previous state and this one (`[x, y, θ, κ, v, a, κ̇]`).
    #[inline(always)]
    pub fn of(xp: &[T; 7], x: &[T; 7]) -> Self {
        Motion {
            kappa: x[K],
            v: x[V],
            a: x[A],
            kappa_dot: x[KD],
            a_prev: xp[A],
            kappa_dot_prev: xp[KD],
            lat_prev: xp[V] * xp[V] * xp[K],
        }
    }
}

/// One step of a trajectory as every family reads it.
#[derive(Debug, Clone, Copy)]
pub struct StepState<T> {
    /// Step index, 1..=n (0 is the current state, which no trajectory can change).
    pub i: usize,
    /// Frenet coordinates along the behaviour's path, and the previous step's `s`.
    pub s: T,
    pub s_prev: T,
    pub d: T,
    /// Sine and cosine of the heading relative to the path at `s`.
    pub rel_sin: T,
    pub rel_cos: T,
    /// Position and heading (as cosine and sine).
    pub x: T,
    pub y: T,
    pub cos: T,
    pub sin: T,
    pub motion: Motion<T>,
}

impl<T: Real> StepState<T> {
    /// Step `i` from the previous state and this one with their projections onto the path: how
    /// the trajectory stage and [`Prepared::cost_states`](crate::Prepared::cost_states) see a
    /// state sequence (the behaviour stage builds its candidates' steps from their profiles).
    #[inline(always)]
    pub fn of(i: usize, (xp, pp): (&[T; 7], &Projection<T>), (x, pc): (&[T; 7], &Projection<T>)) -> Self {
        let rel = x[TH] - pc.path_theta;
        // Wrapped on its real part; the derivatives are unaffected.
        let rel = if rel.val().abs() > std::f64::consts::PI {
            rel - c::<T>(rel.val() - crate::path::wrap_angle(rel.val()))
        } else {
            rel
        };
        let (rel_sin, rel_cos) = small_sin_cos(rel);
        // The path's heading at `s` as cosine and sine: its normal is `∂d/∂(x, y) = (−sin, cos)`.
        let (pcos, psin) = (pc.d_y, -pc.d_x);
        StepState {
            i,
            s: pc.s,
            s_prev: pp.s,
            d: pc.d,
            rel_sin,
            rel_cos,
            x: x[X],
            y: x[Y],
            cos: pcos * rel_cos - psin * rel_sin,
            sin: psin * rel_cos + pcos * rel_sin,
            motion: Motion::of(xp, x),
        }
    }
}

/// What a step's costing reads besides the step itself.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    pub world: &'a BehaviourWorld,
    pub params: &'a CostParams,
    pub discs: &'a Discs,
    pub dt: f64,
}

/// Which families [`step`] evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Terms {
    /// Every family.
    All,
    /// All but progress and the yields, which depend only on the longitudinal profile
    /// ([`longitudinal`]): the behaviour stage computes them once per profile.
    Stepped,
    /// [`Terms::Stepped`] without the dynamics (differences over the step): what a single state
    /// gives. Every term left out is ≥ 0, so the sum is a lower bound of the full one (screening).
    SingleState,
}

/// The one list of the families evaluated at a step, for every caller: the behaviour stage's
/// candidates, [`Prepared::cost_states`](crate::Prepared::cost_states) and the trajectory
/// stage's objective. `overlap` says how the overlap slots are costed and which obstacle entries
/// are considered; `leaders` are the entries (sorted by `fs`) the headway term considers.
#[inline(always)]
pub fn step<T: Real>(
    cx: &Context,
    st: &StepState<T>,
    overlap: &OverlapForm,
    leaders: &[u32],
    terms: Terms,
    sink: &mut impl Sink<T>,
) {
    obstacle::add(cx, st, overlap, sink);
    path::add(cx, st, sink);
    headway::add(cx, st, leaders, sink);
    let lane = cx.world.occupied(st.d.val());
    route::add(cx, st, lane, sink);
    speed::add(cx, st, lane, sink);
    if terms != Terms::SingleState {
        dynamics::add(cx.params, cx.dt, &st.motion, sink);
    }
    if terms == Terms::All {
        longitudinal(cx.world, cx.dt, st.i, (st.s, st.s_prev), sink);
    }
}

/// The sub-costs that depend only on the arc length along the path: progress and the yields.
#[inline(always)]
pub fn longitudinal<T: Real>(w: &BehaviourWorld, dt: f64, i: usize, (s, s_prev): (T, T), sink: &mut impl Sink<T>) {
    speed::progress(s, s_prev, dt, sink);
    yielding::add(w, i, s, sink);
}

/// The SDV's half extents along and across the path at a relative heading (given as sine and
/// cosine), and their derivatives in that heading.
#[derive(Debug, Clone, Copy)]
pub struct Extents<T> {
    pub lon: T,
    pub dlon: T,
    pub lat: T,
    pub dlat: T,
}

#[inline(always)]
pub fn extents<T: Real>(rel_sin: T, rel_cos: T, half_length: f64, half_width: f64) -> Extents<T> {
    let (asn, ssn) = abs(rel_sin);
    let (acs, scs) = abs(rel_cos);
    // d|sin|/drel = sgn(sin)·cos, d|cos|/drel = −sgn(cos)·sin.
    let (dsn, dcs) = (rel_cos * ssn, rel_sin * (-scs));
    Extents {
        lon: acs * half_length + asn * half_width,
        dlon: dcs * half_length + dsn * half_width,
        lat: acs * half_width + asn * half_length,
        dlat: dcs * half_width + dsn * half_length,
    }
}

/// Time bucket of step `i` of `n` (1 ≤ i ≤ n): buckets split (0, T] into 21 equal spans.
#[inline(always)]
pub fn bucket_of(i: usize, n: usize) -> usize {
    (((i - 1) * NUM_TIME_BUCKETS) / n).min(NUM_TIME_BUCKETS - 1)
}

/// Adds per-step values (× dt, partials dropped) into a `[bucket][sub-cost]` tensor (see
/// [`tensor_index`]).
pub struct Acc<'t> {
    pub tensor: &'t mut [f64; TENSOR_LEN],
    pub bucket: usize,
    pub dt: f64,
}

impl<T: Real> Sink<T> for Acc<'_> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, _: &[(usize, T)]) {
        self.tensor[tensor_index(k.index(), self.bucket)] += value.val() * self.dt;
    }
    #[inline(always)]
    fn add_violation(&mut self, _: bool, k: SubCost, value: T, partials: &[(usize, T)]) {
        self.add(k, value, partials);
    }
}

/// Accumulates one time bucket's 30 raw per-step sums (the behaviour stage's hot loop); scaled
/// by `dt` and written into the tensor as one row when the bucket is complete.
pub struct BucketRow {
    pub row: [f64; NUM_SUB_COSTS],
}

impl Sink<f64> for BucketRow {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: f64, _: &[(usize, f64)]) {
        self.row[k.index()] += value;
    }
    #[inline(always)]
    fn add_violation(&mut self, _: bool, k: SubCost, value: f64, _: &[(usize, f64)]) {
        self.row[k.index()] += value;
    }
}

/// Sums a tensor over time buckets: the plan's 30-entry sub-cost vector.
pub fn sum_over_time(tensor: &[f64; TENSOR_LEN]) -> [f64; NUM_SUB_COSTS] {
    let mut out = [0.0; NUM_SUB_COSTS];
    for (k, o) in out.iter_mut().enumerate() {
        *o = (0..NUM_TIME_BUCKETS).map(|t| tensor[tensor_index(k, t)]).sum();
    }
    out
}
