//! Imitation through the trajectory planner (paper Section V, Algorithm 2): the trajectory
//! planner, started from the human's own controls, optimises `f` under the current weights to
//! its optimum (the planner's own refinement: fit, then L-BFGS to convergence); `M` gradient
//! steps of `f` follow from there, and the loss `L = 1/T Σ_t γ^t ‖x_t − x_h,t‖²` of where they
//! end is back-propagated through those `M` steps alone (truncated back-propagation through
//! the optimisation: the optimum is held fixed) to an exact gradient with respect to the
//! weights (`planner::trajectory::adjoint::{unroll, backprop_unrolled}`).
//!
//! The loss says how far from the human `f`'s valley lies when the planner starts at the
//! human; its gradient, which weights to change so that the steps there move towards the
//! human. (`Start::Human` skips the optimisation: `M` steps from the human's controls, whose
//! loss is mostly the drift of those controls' rollout and barely depends on the weights.)
//! The problem is built in the human's behaviour's world with the human's trajectory as its
//! reference (so the side assignments are the sides the human passed on).

use ipc_types::EgoState;
use planner::frenet::Projection;
use planner::real::{Real, c};
use planner::trajectory::adjoint::{Gradient, StageCost, backprop_unrolled, unroll};
use planner::trajectory::dynamics::{Control, State, X, Y, controls_from, state_of};
use planner::trajectory::objective::Problem;
use planner::{ObstacleScope, Planner, Weights};

use crate::data::Demonstration;
use crate::maxmargin::{Term, Unusable};

/// Where the unrolled steps start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
pub enum Start {
    /// At the optimum the trajectory planner reaches from the human's controls (the paper's).
    Optimum,
    /// At the human's controls themselves (weight files trained before 2026-12-18 used this).
    Human,
}

impl Start {
    fn human() -> Self {
        Start::Human
    }
}

/// The imitation part's settings.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    /// Gradient steps back-propagated through (M).
    pub steps: usize,
    /// Step sizes `[jerk, wrench]` of the unrolled steps (they differ by orders of magnitude in
    /// effect: one size for both is unstable in wrench or frozen in jerk).
    pub eta: [f64; 2],
    /// Discount γ per 0.1 s step.
    pub gamma: f64,
    /// Where the steps start (a weight file without it was trained from the human's controls).
    #[serde(default = "Start::human")]
    pub start: Start,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { steps: 4, eta: [1e-4, 1e-10], gamma: 0.98, start: Start::Optimum }
    }
}

/// `1/T Σ γ^t ‖(x, y)_t − (x, y)_h,t‖²` over the problem's steps.
pub struct Loss<'a> {
    pub start: State,
    pub dt: f64,
    pub target: &'a [State],
    pub gamma: f64,
}

impl StageCost for Loss<'_> {
    fn start(&self) -> State {
        self.start
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn steps(&self) -> usize {
        self.target.len().saturating_sub(1)
    }
    fn point<T: Real>(&self, _: usize, _: &[T; 7], _: &mut Option<f64>) -> Projection<T> {
        Projection::zero()
    }
    fn cost_grad<T: Real>(
        &self,
        i: usize,
        _: (&[T; 7], &Projection<T>),
        (x, _): (&[T; 7], &Projection<T>),
    ) -> (T, [T; 7], [T; 7]) {
        let zero = c::<T>(0.0);
        let scale = self.gamma.powi(i as i32) / self.steps().max(1) as f64;
        let t = &self.target[i];
        let (ex, ey) = (x[X] - t[X], x[Y] - t[Y]);
        let mut g = [zero; 7];
        g[X] = ex * (2.0 * scale);
        g[Y] = ey * (2.0 * scale);
        ((ex * ex + ey * ey) * scale, [zero; 7], g)
    }
}

/// The pieces of one demonstration's imitation problem under some weights.
pub struct Setup {
    pub prepared: planner::Prepared,
    pub human: Vec<EgoState>,
    pub behaviour: ipc_types::Behaviour,
    /// The human's behaviour-stage cost tensor (what refinement from the human compares with).
    pub tensor: Box<[f64; planner::TENSOR_LEN]>,
}

/// Prepares a demonstration (the weights do not enter).
pub fn setup(planner: &Planner, demo: &Demonstration) -> Result<Setup, Unusable> {
    let prepared = planner.prepare_with(&demo.episode.snapshot, ObstacleScope::All)?;
    setup_from(prepared, demo)
}

/// [`setup`] from a preparation of the demonstration's snapshot (with every obstacle).
pub fn setup_from(prepared: planner::Prepared, demo: &Demonstration) -> Result<Setup, Unusable> {
    let ep = &demo.episode;
    let behaviour = ep.human_behaviour.ok_or(Unusable::NoBehaviour)?;
    let n = prepared.config().steps();
    let human = ep.human.as_deref().unwrap_or(&[]);
    if human.len() < n + 1 {
        return Err(Unusable::ShortFuture { have: human.len(), need: n + 1 });
    }
    if prepared.set(behaviour).is_none() {
        return Err(Unusable::NoBehaviour);
    }
    let human = human[..=n].to_vec();
    let (tensor, _) = prepared.cost_states(behaviour, &human)?;
    Ok(Setup { prepared, human, behaviour, tensor })
}

impl Setup {
    /// The trajectory planner's problem in the human's behaviour under `w`.
    pub fn problem(&self, w: &Weights) -> Option<Problem<'_>> {
        let set = self.prepared.set(self.behaviour)?;
        Some(Problem::new(
            &set.world,
            self.prepared.config(),
            *self.prepared.discs(),
            &self.human,
            w.behaviour(self.behaviour.index()),
            &set.lon.band,
        ))
    }

    /// Where the unrolled steps start under `w` (see [`Start`]): the controls of the trajectory
    /// planner's refinement of the human's trajectory (fitted, then optimised on `f` to
    /// convergence; the fit where refinement kept none), or the human's own controls.
    pub fn start(&self, w: &Weights, s: &Settings) -> Vec<Control> {
        let dt = self.prepared.config().dt;
        match s.start {
            Start::Human => controls_from(&self.human, dt),
            Start::Optimum => {
                let plan =
                    planner::BehaviourPlan::of_trajectory(self.behaviour, self.human.clone(), self.tensor.clone(), w);
                planner::trajectory::refine(&self.prepared, &plan, w, &planner::RefineConfig::default()).controls
            }
        }
    }

    /// The step sizes the unrolled planner takes under `w` from `u0`: `s.eta`, halved until no
    /// step raises `f` (a human state far from `f`'s valley has gradients that `s.eta` would
    /// overshoot by orders of magnitude). Held constant in the derivative, as a step-size
    /// schedule is in back-propagation through time.
    pub fn step_sizes(&self, w: &Weights, s: &Settings, u0: &[Control]) -> Option<[f64; 2]> {
        let pb = self.problem(w)?;
        let mut eta = s.eta;
        let mut g = Gradient::<f64>::new();
        for _ in 0..60 {
            let it = unroll(&pb, u0, eta, s.steps);
            let fs: Vec<f64> = it.iter().map(|u| g.value(&pb, u)).collect();
            // At an optimum the steps gain next to nothing: rounding may not count as a rise.
            if fs.iter().all(|f| f.is_finite()) && fs.windows(2).all(|p| p[1] <= p[0] + 1e-12 * p[0].abs().max(1.0)) {
                return Some(eta);
            }
            eta = [eta[0] / 2.0, eta[1] / 2.0];
        }
        None
    }

    /// The loss after `s.steps` unrolled steps from [`Self::start`] (with [`Self::step_sizes`])
    /// and its gradient with respect to `w`'s parameters.
    pub fn term(&self, w: &Weights, s: &Settings) -> Option<Term> {
        let u0 = self.start(w, s);
        let eta = self.step_sizes(w, s, &u0)?;
        self.term_with(w, s, eta, &u0)
    }

    /// [`Self::term`] with given step sizes and start (held fixed: the truncation).
    pub fn term_with(&self, w: &Weights, s: &Settings, eta: [f64; 2], u0: &[Control]) -> Option<Term> {
        let pb = self.problem(w)?;
        let target: Vec<State> = self.human.iter().map(state_of).collect();
        let it = unroll(&pb, u0, eta, s.steps);
        let last = it.last()?;
        let loss = Loss { start: pb.x0, dt: pb.dt, target: &target, gamma: s.gamma };
        let mut dl = vec![[0.0; 2]; u0.len()];
        let value = Gradient::<f64>::new().value_grad(&loss, last, &mut dl);
        let grad = backprop_unrolled(&pb, &it, eta, &dl, w.layout(), self.behaviour.index());
        (value.is_finite() && grad.iter().all(|g| g.is_finite())).then_some(Term { loss: value, grad })
    }

    /// The loss alone with given step sizes and start (for checks): the same steps, no gradient.
    pub fn loss_with(&self, w: &Weights, s: &Settings, eta: [f64; 2], u0: &[Control]) -> Option<f64> {
        let pb = self.problem(w)?;
        let target: Vec<State> = self.human.iter().map(state_of).collect();
        let it = unroll(&pb, u0, eta, s.steps);
        let loss = Loss { start: pb.x0, dt: pb.dt, target: &target, gamma: s.gamma };
        Some(Gradient::<f64>::new().value(&loss, it.last()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Split, demonstrations};
    use planner::WeightLayout;

    fn demos() -> Vec<Demonstration> {
        let f = &scenarios::ngsim_files()[0];
        let rec = scenarios::commonroad::Recording::load(f).unwrap();
        demonstrations(&rec, Split::Train, crate::data::HORIZON_S).into_iter().step_by(11).take(3).collect()
    }

    /// The gradient from back-propagation through the M steps equals central differences of
    /// the loss through the same M steps from the same start (the truncation), in every layout
    /// and from both starts (relative error over the checked entries ≤ 1e-4), and the checked
    /// entries include many non-zero ones.
    #[test]
    fn the_imitation_gradient_equals_finite_differences_through_the_unrolled_steps() {
        let planner = Planner::new(crate::planner_config()).unwrap();
        let demos = demos();
        assert!(!demos.is_empty());
        for start in [Start::Optimum, Start::Human] {
            let s = Settings { start, ..Settings::default() };
            for d in &demos {
                let setup = setup(&planner, d).unwrap();
                for layout in [WeightLayout::Global, WeightLayout::PerBehaviour, WeightLayout::PerBehaviourTime] {
                    let w = Weights::hand_set().expand_to(layout).unwrap();
                    let u0 = setup.start(&w, &s);
                    let eta = setup.step_sizes(&w, &s, &u0).unwrap();
                    let t = setup.term_with(&w, &s, eta, &u0).unwrap();
                    let l = setup.loss_with(&w, &s, eta, &u0).unwrap();
                    assert!((t.loss - l).abs() <= 1e-12 * t.loss.abs().max(1.0));
                    let p = w.parameters().to_vec();
                    let every = if layout == WeightLayout::PerBehaviourTime { 5 } else { 1 };
                    let (mut diff, mut norm, mut nonzero) = (0.0, 0.0, 0);
                    for i in (0..p.len()).step_by(every) {
                        let h = 1e-3 * p[i].abs().max(1e-2);
                        let at = |delta: f64| {
                            let mut q = p.clone();
                            q[i] += delta;
                            setup.loss_with(&Weights::from_parameters(layout, &q).unwrap(), &s, eta, &u0).unwrap()
                        };
                        let fd = (at(h) - at(-h)) / (2.0 * h);
                        diff += (fd - t.grad[i]).powi(2);
                        norm += fd * fd;
                        nonzero += usize::from(fd.abs() > 1e-9 * t.loss.max(1e-12));
                    }
                    let rel = (diff / norm).sqrt();
                    eprintln!(
                        "{start:?} {} {layout:?}: loss {:.4}, {nonzero} non-zero, relative error {rel:.2e}",
                        d.episode.name, t.loss
                    );
                    assert!(nonzero >= 5, "{} {layout:?}: only {nonzero} non-zero entries", d.episode.name);
                    assert!(rel <= 1e-4, "{start:?} {} {layout:?}: relative error {rel:.2e}", d.episode.name);
                }
            }
        }
    }

    /// The unrolled steps move the trajectory (else the loss would not depend on the weights),
    /// and a zero-step unroll from the human's controls is their rollout: near the human.
    #[test]
    fn the_steps_move_away_from_the_humans_own_rollout() {
        let planner = Planner::new(crate::planner_config()).unwrap();
        let w = Weights::hand_set();
        for d in demos() {
            let setup = setup(&planner, &d).unwrap();
            let s = Settings { start: Start::Human, ..Settings::default() };
            let u0 = setup.start(&w, &s);
            let eta = setup.step_sizes(&w, &s, &u0).unwrap();
            let l0 = setup.loss_with(&w, &Settings { steps: 0, ..s.clone() }, eta, &u0).unwrap();
            let lm = setup.loss_with(&w, &s, eta, &u0).unwrap();
            eprintln!("{}: rollout of the human's controls {l0:.4} m², after the steps {lm:.4} m²", d.episode.name);
            // Not 0: the smoothed recorded states are not exactly a rollout of the bicycle model
            // (their κ̇ and a are estimated separately), so their controls drift by decimetres.
            assert!(l0 < 0.25, "{}: the human's controls do not reproduce the human ({l0} m²)", d.episode.name);
            assert!(lm != l0);
        }
    }

    /// The optimum start is the trajectory planner's work: `f` there is below `f` at the
    /// human's own controls (recomputed here on the problem, not taken from the refinement).
    #[test]
    fn the_optimum_start_is_cheaper_than_the_humans_controls() {
        let planner = Planner::new(crate::planner_config()).unwrap();
        let w = Weights::hand_set();
        for d in demos() {
            let setup = setup(&planner, &d).unwrap();
            let pb = setup.problem(&w).unwrap();
            let human = controls_from(&setup.human, pb.dt);
            let opt = setup.start(&w, &Settings::default());
            let mut g = Gradient::<f64>::new();
            let (fh, fo) = (g.value(&pb, &human), g.value(&pb, &opt));
            eprintln!("{}: f at the human's controls {fh:.3}, at the optimum {fo:.3}", d.episode.name);
            assert!(fo < fh, "{}: {fo} not below {fh}", d.episode.name);
        }
    }
}
