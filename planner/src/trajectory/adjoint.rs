//! Derivatives of `f(τ(u))` over the controls: reverse mode (the adjoint of the dynamics) by
//! hand, exact.
//!
//! Forward, each step's Jacobian `∂τ_t/∂(τ_{t−1}, u_t)` is kept; each step's cost reports its
//! gradient over the previous and the current state; backward, `λ_t = ∂f/∂τ_t` accumulates
//! through the Jacobians and `∇_{u_t} f = (∂τ_t/∂u_t)ᵀ λ_t`.
//!
//! - [`Gradient::value_grad`] on `f64` is the optimiser's gradient.
//! - On [`Dual64`] the same code differentiates itself along a direction: [`hvp`] gives
//!   `∇²f · v` exactly (forward over reverse), at about three gradients' cost.
//! - [`weight_jacobian`] runs the backward pass per sub-cost and bucket: the columns
//!   `∂(∇_u f)/∂w`, since `∇_u f = Σ_{k,t} w_{k,t} ∇_u c_{k,t}`.

use ipc_types::{NUM_SUB_COSTS, NUM_TIME_BUCKETS};

use super::dynamics::{NQ, StepJacobian, TH, step_trig};
use super::objective::{PerSubCost, Problem, Weighted};
use crate::costs::feat;
use crate::frenet::Projection;
use crate::real::{Dual64, Real, c, lift};
use crate::weights::{TENSOR_LEN, WeightLayout};

pub type Controls<T> = [T; 2];

/// A cost that is a sum over steps of terms in the previous and the current state: what the
/// adjoint differentiates. [`Problem`] (the refinement's `f`) and the fitter's tracking cost are
/// the two.
pub trait StageCost {
    fn start(&self) -> [f64; 7];
    fn dt(&self) -> f64;
    fn steps(&self) -> usize;
    /// What step costs need of state `i` besides the state (its projection onto the path).
    /// `hint` is where the last projection of state `i` landed (updated).
    fn point<T: Real>(&self, i: usize, x: &[T; 7], hint: &mut Option<f64>) -> Projection<T>;
    /// Step `i`'s value and its gradients over the previous and the current state.
    fn cost_grad<T: Real>(
        &self,
        i: usize,
        prev: (&[T; 7], &Projection<T>),
        cur: (&[T; 7], &Projection<T>),
    ) -> (T, [T; 7], [T; 7]);
}

impl StageCost for Problem<'_> {
    fn start(&self) -> [f64; 7] {
        self.x0
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn steps(&self) -> usize {
        self.n
    }
    fn point<T: Real>(&self, i: usize, x: &[T; 7], hint: &mut Option<f64>) -> Projection<T> {
        let p = self.project_from(i, x, *hint);
        *hint = Some(p.s.val());
        p
    }
    #[inline]
    fn cost_grad<T: Real>(
        &self,
        i: usize,
        prev: (&[T; 7], &Projection<T>),
        cur: (&[T; 7], &Projection<T>),
    ) -> (T, [T; 7], [T; 7]) {
        let zero = c::<T>(0.0);
        let mut sink = Weighted { w: self.step_weights(i), value: zero, feat: [zero; feat::COUNT] };
        let chain = self.step(i, prev, cur, &mut sink);
        let (gp, g) = chain.apply(&sink.feat);
        (sink.value, gp, g)
    }
}

/// Buffers for one gradient evaluation, reused across evaluations (nothing is allocated per
/// call once they have grown to the horizon).
#[derive(Debug, Clone, Default)]
pub struct Gradient<T> {
    pub states: Vec<[T; 7]>,
    jacs: Vec<StepJacobian<T>>,
    proj: Vec<Projection<T>>,
    /// Where each state's last projection landed: the next one starts there.
    hints: Vec<Option<f64>>,
    /// `∂f/∂τ_t` (total, through the later states) of the last gradient evaluation.
    adjoints: Vec<[T; 7]>,
    g_cur: Vec<[T; 7]>,
    g_prev: Vec<[T; 7]>,
}

impl<T: Real> Gradient<T> {
    pub fn new() -> Self {
        Gradient {
            states: Vec::new(),
            jacs: Vec::new(),
            proj: Vec::new(),
            hints: Vec::new(),
            adjoints: Vec::new(),
            g_cur: Vec::new(),
            g_prev: Vec::new(),
        }
    }

    /// Forgets everything (the projections' hints too), keeping the buffers: the same as
    /// [`Self::new`] for what follows.
    pub fn clear(&mut self) {
        self.states.clear();
        self.jacs.clear();
        self.proj.clear();
        self.hints.clear();
        self.adjoints.clear();
        self.g_cur.clear();
        self.g_prev.clear();
    }

    /// Rolls the controls out from the cost's start; with `jacobians`, keeps each step's.
    pub fn rollout(&mut self, pb: &impl StageCost, u: &[Controls<T>], jacobians: bool) {
        let n = pb.steps().min(u.len());
        self.states.clear();
        self.states.push(lift(&pb.start()));
        self.jacs.resize(n, [[c(0.0); NQ]; 7]);
        let mut trig = self.states[0][TH].sin_cos();
        for (i, ui) in u.iter().enumerate().take(n) {
            let prev = self.states[i];
            let jac = if jacobians { Some(&mut self.jacs[i]) } else { None };
            let next;
            (next, trig) = step_trig(&prev, ui, pb.dt(), jac, trig);
            self.states.push(next);
        }
    }

    /// The states' projections of the last evaluation (value or gradient).
    pub fn projections(&self) -> &[Projection<T>] {
        &self.proj
    }

    /// `∂f/∂τ_t` for each state of the last gradient evaluation (0 for state 0).
    pub fn state_adjoints(&self) -> &[[T; 7]] {
        &self.adjoints
    }

    /// The step Jacobians of the last rollout made with them.
    pub fn jacobians(&self) -> &[StepJacobian<T>] {
        &self.jacs[..self.states.len().saturating_sub(1).min(self.jacs.len())]
    }

    fn project_all(&mut self, pb: &impl StageCost) {
        self.proj.clear();
        self.hints.resize(self.states.len(), None);
        for (i, x) in self.states.iter().enumerate() {
            self.proj.push(pb.point(i, x, &mut self.hints[i]));
        }
    }

    /// `f(u)`.
    pub fn value(&mut self, pb: &impl StageCost, u: &[Controls<T>]) -> T {
        self.rollout(pb, u, false);
        self.project_all(pb);
        let mut total = c::<T>(0.0);
        for i in 1..self.states.len() {
            total += pb.cost_grad(i, (&self.states[i - 1], &self.proj[i - 1]), (&self.states[i], &self.proj[i])).0;
        }
        total
    }

    /// `f(u)`, and `∇_u f` into `grad`.
    pub fn value_grad(&mut self, pb: &impl StageCost, u: &[Controls<T>], grad: &mut [Controls<T>]) -> T {
        self.rollout(pb, u, true);
        self.finish_grad(pb, grad)
    }

    /// [`Self::value_grad`] if the trajectory `u` drives passes `admit`; `None` (and nothing
    /// costed) otherwise, so that a line search probing past a limit pays for a rollout only.
    pub fn value_grad_admitted(
        &mut self,
        pb: &impl StageCost,
        u: &[Controls<T>],
        grad: &mut [Controls<T>],
        admit: impl Fn(&[[T; 7]]) -> bool,
    ) -> Option<T> {
        self.rollout(pb, u, true);
        if !admit(&self.states) {
            return None;
        }
        Some(self.finish_grad(pb, grad))
    }

    fn finish_grad(&mut self, pb: &impl StageCost, grad: &mut [Controls<T>]) -> T {
        self.project_all(pb);
        let n = self.states.len() - 1;
        let zero = c::<T>(0.0);
        self.g_cur.resize(n + 1, [zero; 7]);
        self.g_prev.resize(n + 1, [zero; 7]);
        let mut total = zero;
        for i in 1..=n {
            let (v, gp, g) =
                pb.cost_grad(i, (&self.states[i - 1], &self.proj[i - 1]), (&self.states[i], &self.proj[i]));
            total += v;
            (self.g_prev[i], self.g_cur[i]) = (gp, g);
        }
        for g in grad.iter_mut() {
            *g = [zero; 2];
        }
        let mut lam = [zero; 7];
        self.adjoints.resize(n + 1, [zero; 7]);
        for i in (1..=n).rev() {
            for (l, g) in lam.iter_mut().zip(&self.g_cur[i]) {
                *l += *g;
            }
            self.adjoints[i] = lam;
            let (gu, prev) = back(&self.jacs[i - 1], &lam);
            grad[i - 1] = gu;
            lam = prev;
            for (l, g) in lam.iter_mut().zip(&self.g_prev[i]) {
                *l += *g;
            }
        }
        total
    }
}

/// `λᵀ ∂τ_t/∂u_t` and `λᵀ ∂τ_t/∂τ_{t−1}`.
#[inline(always)]
fn back<T: Real>(jac: &StepJacobian<T>, lam: &[T; 7]) -> ([T; 2], [T; 7]) {
    let zero = c::<T>(0.0);
    let mut q = [zero; NQ];
    for (row, &l) in jac.iter().zip(lam) {
        for (qq, &j) in q.iter_mut().zip(row) {
            *qq += l * j;
        }
    }
    ([q[7], q[8]], [q[0], q[1], q[2], q[3], q[4], q[5], q[6]])
}

/// `∇f(u)` and the Hessian–vector product `∇²f(u)·v`, both exact.
pub fn hvp(pb: &impl StageCost, u: &[Controls<f64>], v: &[Controls<f64>]) -> (Vec<Controls<f64>>, Vec<Controls<f64>>) {
    let ud: Vec<Controls<Dual64>> =
        u.iter().zip(v).map(|(a, b)| [Dual64::new(a[0], b[0]), Dual64::new(a[1], b[1])]).collect();
    let mut g = vec![[Dual64::from(0.0); 2]; ud.len()];
    Gradient::new().value_grad(pb, &ud, &mut g);
    (g.iter().map(|x| [x[0].re, x[1].re]).collect(), g.iter().map(|x| [x[0].eps, x[1].eps]).collect())
}

/// `∂(∇_u f)/∂w`: for each sub-cost `k` and bucket `t` of the chosen behaviour, the gradient
/// over the controls of `c_{k,t}` (the sub-cost summed over the bucket, × dt).
#[derive(Debug, Clone)]
pub struct WeightJacobian {
    /// Control entries (2 per step).
    pub len: usize,
    /// `[k][t][len]`.
    cols: Vec<f64>,
}

impl WeightJacobian {
    pub fn column(&self, k: usize, t: usize) -> &[f64] {
        let at = (k * NUM_TIME_BUCKETS + t) * self.len;
        &self.cols[at..at + self.len]
    }

    /// `λᵀ ∂(∇_u f)/∂w` for every parameter of `layout` (the others' behaviours get 0): what
    /// back-propagation through a gradient step needs.
    pub fn vjp(&self, layout: WeightLayout, behaviour: usize, lam: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; layout.parameter_count()];
        for k in 0..NUM_SUB_COSTS {
            for t in 0..NUM_TIME_BUCKETS {
                let dot: f64 = self.column(k, t).iter().zip(lam).map(|(a, b)| a * b).sum();
                out[layout.parameter_index(behaviour, k, t)] += dot;
            }
        }
        out
    }

    /// The columns for every parameter of `layout`, tied entries summed.
    pub fn columns(&self, layout: WeightLayout, behaviour: usize) -> Vec<Vec<f64>> {
        let mut out = vec![vec![0.0; self.len]; layout.parameter_count()];
        for k in 0..NUM_SUB_COSTS {
            for t in 0..NUM_TIME_BUCKETS {
                let o = &mut out[layout.parameter_index(behaviour, k, t)];
                for (a, b) in o.iter_mut().zip(self.column(k, t)) {
                    *a += b;
                }
            }
        }
        out
    }
}

/// The per-sub-cost, per-bucket gradients at `u` ([`WeightJacobian`]).
pub fn weight_jacobian(pb: &Problem, u: &[Controls<f64>]) -> WeightJacobian {
    let mut ws = Gradient::<f64>::new();
    ws.rollout(pb, u, true);
    ws.project_all(pb);
    let n = ws.states.len() - 1;
    // Per step and sub-cost: gradients over the previous and the current state (× dt).
    let mut g_prev = vec![[[0.0; 7]; NUM_SUB_COSTS]; n + 1];
    let mut g_cur = vec![[[0.0; 7]; NUM_SUB_COSTS]; n + 1];
    let mut used = [false; NUM_SUB_COSTS];
    for i in 1..=n {
        let mut sink = PerSubCost { value: [0.0; NUM_SUB_COSTS], feat: [[0.0; feat::COUNT]; NUM_SUB_COSTS] };
        let chain = pb.step(i, (&ws.states[i - 1], &ws.proj[i - 1]), (&ws.states[i], &ws.proj[i]), &mut sink);
        for k in 0..NUM_SUB_COSTS {
            let (gp, g) = chain.apply(&sink.feat[k]);
            g_prev[i][k] = gp.map(|x| x * pb.dt);
            g_cur[i][k] = g.map(|x| x * pb.dt);
            used[k] |= gp.iter().chain(&g).any(|x| *x != 0.0);
        }
    }
    let len = 2 * u.len();
    let mut cols = vec![0.0; NUM_SUB_COSTS * NUM_TIME_BUCKETS * len];
    for k in (0..NUM_SUB_COSTS).filter(|&k| used[k]) {
        // One adjoint per bucket, all run together backwards.
        let mut lam = [[0.0; 7]; NUM_TIME_BUCKETS];
        let mut live = [false; NUM_TIME_BUCKETS];
        for i in (1..=n).rev() {
            let t = pb.bucket(i);
            live[t] = true;
            for (l, g) in lam[t].iter_mut().zip(&g_cur[i][k]) {
                *l += g;
            }
            for tb in (0..NUM_TIME_BUCKETS).filter(|&tb| live[tb]) {
                let (gu, prev) = back(&ws.jacs[i - 1], &lam[tb]);
                let at = (k * NUM_TIME_BUCKETS + tb) * len + 2 * (i - 1);
                cols[at] = gu[0];
                cols[at + 1] = gu[1];
                lam[tb] = prev;
            }
            for (l, g) in lam[t].iter_mut().zip(&g_prev[i][k]) {
                *l += g;
            }
        }
    }
    WeightJacobian { len, cols }
}

/// The continuous cost tensor of the trajectory that `u` drives, and its states.
pub fn tensor(pb: &Problem, u: &[Controls<f64>]) -> (Box<[f64; TENSOR_LEN]>, Vec<[f64; 7]>) {
    let mut ws = Gradient::<f64>::new();
    ws.rollout(pb, u, false);
    (pb.tensor(&ws.states), ws.states)
}

/// The iterates `u_0 … u_M` of `M` gradient steps `u_m = u_{m−1} − η ⊙ ∇_u f(u_{m−1})`: the
/// truncated trajectory planner the imitation loss is back-propagated through. `η` is
/// `[jerk, wrench]`: the two differ by orders of magnitude in effect, and one step size for
/// both is either unstable in wrench or frozen in jerk.
pub fn unroll(pb: &Problem, u0: &[Controls<f64>], eta: [f64; 2], steps: usize) -> Vec<Vec<Controls<f64>>> {
    let mut ws = Gradient::<f64>::new();
    let mut g = vec![[0.0; 2]; u0.len()];
    let mut out = vec![u0.to_vec()];
    for _ in 0..steps {
        let Some(u) = out.last() else { break };
        ws.value_grad(pb, u, &mut g);
        let next: Vec<Controls<f64>> =
            u.iter().zip(&g).map(|(a, b)| [a[0] - eta[0] * b[0], a[1] - eta[1] * b[1]]).collect();
        out.push(next);
    }
    out
}

/// `dL/dw` for a loss `L(u_M)` of the last of [`unroll`]'s iterates, given `∂L/∂u_M`: reverse
/// through the steps with `λ_M = ∂L/∂u_M`, `dL/dw −= (∂∇f/∂w at u_{m−1})ᵀ (η ⊙ λ_m)` and
/// `λ_{m−1} = λ_m − ∇²f(u_{m−1}) (η ⊙ λ_m)` (Hessian–vector products), for every parameter of
/// `layout` (behaviour `behaviour`'s; the others get 0).
pub fn backprop_unrolled(
    pb: &Problem,
    iterates: &[Vec<Controls<f64>>],
    eta: [f64; 2],
    dl_du: &[Controls<f64>],
    layout: WeightLayout,
    behaviour: usize,
) -> Vec<f64> {
    let mut grad = vec![0.0; layout.parameter_count()];
    let mut lam: Vec<Controls<f64>> = dl_du.to_vec();
    for u in iterates[..iterates.len().saturating_sub(1)].iter().rev() {
        let scaled: Vec<Controls<f64>> = lam.iter().map(|l| [eta[0] * l[0], eta[1] * l[1]]).collect();
        let flat: Vec<f64> = scaled.iter().flatten().copied().collect();
        for (g, v) in grad.iter_mut().zip(weight_jacobian(pb, u).vjp(layout, behaviour, &flat)) {
            *g -= v;
        }
        let (_, hv) = hvp(pb, u, &scaled);
        for (l, h) in lam.iter_mut().zip(&hv) {
            l[0] -= h[0];
            l[1] -= h[1];
        }
    }
    grad
}
