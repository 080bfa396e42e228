//! The 30 sub-costs, one file per family. Each family adds its per-step values for one candidate
//! step into the candidate's cost tensor through [`Acc`]; the values are time-integrated (× dt)
//! there, so a sub-cost's entry in bucket `t` is `Σ_{steps i in t} c_k(i)·dt`.
//!
//! Families never allocate and read only the prepared
//! [`BehaviourWorld`](crate::world::BehaviourWorld) and the [`Step`].

pub mod dynamics;
pub mod headway;
pub mod obstacle;
pub mod path;
pub mod route;
pub mod speed;
pub mod yielding;

use ipc_types::{NUM_SUB_COSTS, NUM_TIME_BUCKETS, SubCost};

use crate::path::{CartesianState, PathPoint};
use crate::weights::{TENSOR_LEN, tensor_index};

/// One evaluated state of a candidate and what the dynamics need from the one before.
#[derive(Debug, Clone, Copy, Default)]
pub struct Step {
    /// Step index, 1..=n (0 is the current state, which no candidate can change).
    pub i: usize,
    /// Frenet coordinates along the behaviour's path.
    pub s: f64,
    pub s_prev: f64,
    pub d: f64,
    /// Heading of the path at `s`, as cosine and sine.
    pub path_cos: f64,
    pub path_sin: f64,
    pub x: f64,
    pub y: f64,
    pub cos: f64,
    pub sin: f64,
    pub prev_x: f64,
    pub prev_y: f64,
    pub prev_cos: f64,
    pub prev_sin: f64,
    pub kappa: f64,
    pub v: f64,
    pub a: f64,
    pub jerk: f64,
    pub kappa_dot: f64,
    pub wrench: f64,
    pub lat_acc: f64,
    pub lat_jerk: f64,
}

impl Step {
    /// Step `i` at `(s, s_prev, d)` on path point `pp` with Cartesian state `c`, with no previous
    /// state: its previous pose is its own (no sweep) and the differences are zero. The costing
    /// loop overrides those; screening uses it as is, with single-state sub-costs only.
    #[inline(always)]
    pub fn single_state(i: usize, (s, s_prev, d): (f64, f64, f64), pp: &PathPoint, c: &CartesianState) -> Step {
        Step {
            i,
            s,
            s_prev,
            d,
            path_cos: pp.cos,
            path_sin: pp.sin,
            x: c.x,
            y: c.y,
            cos: c.cos,
            sin: c.sin,
            prev_x: c.x,
            prev_y: c.y,
            prev_cos: c.cos,
            prev_sin: c.sin,
            kappa: c.kappa,
            v: c.v,
            a: c.a,
            ..Step::default()
        }
    }
}

/// Time bucket of step `i` of `n` (1 ≤ i ≤ n): buckets split (0, T] into 21 equal spans.
#[inline(always)]
pub fn bucket_of(i: usize, n: usize) -> usize {
    (((i - 1) * NUM_TIME_BUCKETS) / n).min(NUM_TIME_BUCKETS - 1)
}

/// Where families put their per-step values.
pub trait Sink {
    fn add(&mut self, k: SubCost, value: f64);
}

/// Adds per-step values into a `[bucket][sub-cost]` tensor (see [`tensor_index`]).
pub struct Acc<'t> {
    pub tensor: &'t mut [f64; TENSOR_LEN],
    pub bucket: usize,
    pub dt: f64,
}

impl Sink for Acc<'_> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: f64) {
        self.tensor[tensor_index(k.index(), self.bucket)] += value * self.dt;
    }
}

/// Accumulates one time bucket's 30 raw per-step sums (the hot loop's sink); scaled by `dt` and
/// written into the tensor as one row when the bucket is complete.
pub struct BucketRow {
    pub row: [f64; NUM_SUB_COSTS],
}

impl Sink for BucketRow {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: f64) {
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

#[inline(always)]
pub fn sq(x: f64) -> f64 {
    x * x
}

/// `max(0, x)²`: the squared violation of `x ≤ 0`.
#[inline(always)]
pub fn viol2(x: f64) -> f64 {
    if x > 0.0 { x * x } else { 0.0 }
}
