//! The trajectory fitter (paper IV-B): controls whose rollout follows `τ*`.
//!
//! `τ*` comes from Frenet profiles, so its finite-difference controls, rolled out through the
//! bicycle model, drift from it. The fitter minimises
//! `Σ_t ‖p_t − p*_t‖² + λ_θ Σ_t ((cos θ_t − cos θ*_t)² + (sin θ_t − sin θ*_t)²) + λ_dyn c_dyn`
//! over the controls — positions, the paper's sin/cos orientation term, and the behaviour's
//! weighted dynamics sub-costs — so that refinement starts from a physically consistent
//! trajectory close to the behaviour stage's choice.

use ipc_types::NUM_SUB_COSTS;

use super::adjoint::StageCost;
use super::dynamics::{State, TH, X, Y};
use super::objective::{Chain, Problem, Weighted};
use crate::costs::{self, Motion, feat};
use crate::frenet::Projection;
use crate::real::{Real, c};

pub struct Fit<'a, 'p> {
    pub problem: &'a Problem<'p>,
    /// `τ*`, state 0 first.
    pub target: &'a [State],
    pub lambda_theta: f64,
    pub lambda_dynamics: f64,
}

impl StageCost for Fit<'_, '_> {
    fn start(&self) -> State {
        self.problem.x0
    }
    fn dt(&self) -> f64 {
        self.problem.dt
    }
    fn steps(&self) -> usize {
        self.problem.n.min(self.target.len().saturating_sub(1))
    }
    fn point<T: Real>(&self, _: usize, _: &[T; 7], _: &mut Option<f64>) -> Projection<T> {
        Projection::zero()
    }
    #[inline]
    fn cost_grad<T: Real>(
        &self,
        i: usize,
        (xp, _): (&[T; 7], &Projection<T>),
        (x, _): (&[T; 7], &Projection<T>),
    ) -> (T, [T; 7], [T; 7]) {
        let zero = c::<T>(0.0);
        let t = &self.target[i];
        let mut w = [0.0; NUM_SUB_COSTS];
        for (o, v) in w.iter_mut().zip(self.problem.step_weights(i)) {
            *o = v * self.lambda_dynamics;
        }
        let mut sink = Weighted { w: &w, value: zero, feat: [zero; feat::COUNT] };
        costs::dynamics::add(self.problem.costs, self.problem.dt, &Motion::of(xp, x), &mut sink);
        let (gp, mut g) = Chain::states_only(xp).apply(&sink.feat);
        let (ex, ey) = (x[X] - t[X], x[Y] - t[Y]);
        let (sn, cs) = x[TH].sin_cos();
        let (dc, ds) = (cs - t[TH].cos(), sn - t[TH].sin());
        let lt = self.lambda_theta;
        let value = sink.value + ex * ex + ey * ey + (dc * dc + ds * ds) * lt;
        g[X] += ex * 2.0;
        g[Y] += ey * 2.0;
        g[TH] += (ds * cs - dc * sn) * (2.0 * lt);
        (value, gp, g)
    }
}
