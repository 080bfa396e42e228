//! Max-margin on the behaviour planner: the structured hinge with loss-augmented inference over
//! every sampled candidate of every behaviour and the top-K violators (paper Section V).
//!
//! For a demonstration with human trajectory `τ_h` in behaviour `b_h` and candidates `τ_k`:
//!
//! ```text
//! hinge_k = max(0, wᵀc(τ_h) − (wᵀc(τ_k) − Δ(τ_k, τ_h)))
//! ```
//!
//! over the K candidates with the lowest `wᵀc − Δ` (the most violating), and its subgradient
//! `∂(wᵀc(τ_h)) − ∂(wᵀc(τ_k))` averaged over the K (each `∂` the weights' layout's parameter
//! gradient of that candidate's behaviour). `Δ` is the task loss: the mean L1 distance between
//! the two trajectories' positions plus constant offsets for a different behaviour and for an
//! overlap. By default one more violator counts at full weight: the trajectory planner's
//! refined answer under the current weights ([`add_refined`]), so that the weights price what
//! the planner outputs with both stages and not only the lattice.

use ipc_types::{Behaviour, EgoState};
use planner::{ObstacleScope, Planner, TENSOR_LEN, Weights};
use rayon::prelude::*;

use crate::data::Demonstration;

/// What the hinge holds up as the demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
pub enum Target {
    /// The human's own trajectory (the paper's hinge).
    Human,
    /// The sampled candidate nearest to the human (least task loss): the best the behaviour
    /// planner can output, and the default. Where the human is cheaper than every candidate
    /// under the current weights (its lane offset or speed wiggle is not in the grid), the
    /// human's hinge is satisfied while the plan is still far off; this one is not. On the
    /// NGSIM test split (`w`, B+M, 2026-12-18): L2 at 3 s 1.53 m against 1.77 with the human
    /// with lattice violators alone; with the refined violator and even minibatches 1.63
    /// against 1.61, within what one epoch changes. Overlap at 3 s 0.7 % in all four.
    Nearest,
    /// Both hinges, averaged.
    Both,
}

/// The hinge's settings.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    pub target: Target,
    /// Violators averaged over.
    pub top_k: usize,
    /// Added to `Δ` for a candidate of another behaviour than the human's, m.
    pub behaviour_offset: f64,
    /// Added to `Δ` for a candidate that overlaps a road user, m.
    pub overlap_offset: f64,
    /// Also hold the target below the trajectory planner's refined answer under the current
    /// weights (see [`add_refined`]), the default. Weight files written before it was there
    /// read as without.
    #[serde(default)]
    pub refined_violator: bool,
    /// The refined violator's weight against the K sampled ones together (1: as much as all
    /// of them). Weight files written before it was there read as 1.
    #[serde(default = "one")]
    pub refined_weight: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            target: Target::Nearest,
            top_k: 8,
            behaviour_offset: 2.0,
            overlap_offset: 5.0,
            refined_violator: true,
            refined_weight: 1.0,
        }
    }
}

/// What one demonstration contributes under some weights.
#[derive(Debug, Clone)]
pub struct Term {
    /// The mean hinge over the top K.
    pub loss: f64,
    /// Its subgradient with respect to the weights' parameters.
    pub grad: Vec<f64>,
}

/// The human's tensor and every feasible candidate's, with their task losses: what the hinge
/// needs, none of it dependent on the weights but [`Costed::refined`], which [`add_refined`]
/// sets under the current ones.
pub struct Costed {
    pub human_behaviour: Behaviour,
    pub human: Box<[f64; TENSOR_LEN]>,
    /// (behaviour, tensor, Δ) of every feasible candidate.
    pub candidates: Vec<(Behaviour, Box<[f64; TENSOR_LEN]>, f64)>,
    /// The index in `candidates` of the one with the least Δ (ties: the lowest index).
    pub nearest: usize,
    /// The trajectory planner's answer under the current weights, (behaviour, tensor, Δ), when
    /// [`Settings::refined_violator`] asks for it (see [`add_refined`]).
    pub refined: Option<(Behaviour, Box<[f64; TENSOR_LEN]>, f64)>,
}

/// Why a demonstration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum Unusable {
    #[error("the human's behaviour is unknown")]
    NoBehaviour,
    #[error("the human's recorded future is shorter than the horizon ({have} of {need} steps)")]
    ShortFuture { have: usize, need: usize },
    #[error("planning: {0}")]
    Plan(#[from] planner::PlanError),
    #[error("the human's trajectory: {0}")]
    Human(#[from] planner::CostStatesError),
    #[error("no feasible candidate")]
    NoCandidate,
}

/// Mean L1 distance between positions, over steps 1..=n.
pub fn l1(a: &[EgoState], b: &[EgoState], n: usize) -> f64 {
    let n = n.min(a.len().saturating_sub(1)).min(b.len().saturating_sub(1)).max(1);
    (1..=n).map(|i| (a[i].x - b[i].x).abs() + (a[i].y - b[i].y).abs()).sum::<f64>() / n as f64
}

/// Costs the human and every candidate of a demonstration (the weights do not enter).
pub fn cost(planner: &Planner, demo: &Demonstration, s: &Settings) -> Result<Costed, Unusable> {
    let prepared = planner.prepare_with(&demo.episode.snapshot, ObstacleScope::All)?;
    cost_prepared(&prepared, demo, s)
}

/// [`cost`] from a preparation of the demonstration's snapshot (with every obstacle).
pub fn cost_prepared(prepared: &planner::Prepared, demo: &Demonstration, s: &Settings) -> Result<Costed, Unusable> {
    let ep = &demo.episode;
    let hb = ep.human_behaviour.ok_or(Unusable::NoBehaviour)?;
    let human = ep.human.as_deref().unwrap_or(&[]);
    let n = prepared.config().steps();
    if human.len() < n + 1 {
        return Err(Unusable::ShortFuture { have: human.len(), need: n + 1 });
    }
    let (human_tensor, _) = prepared.cost_states(hb, human)?;
    let ids = crate::candidates::all_ids(prepared);
    let candidates: Vec<_> = ids
        .par_iter()
        .filter_map(|id| {
            let mut t = Box::new([0.0; TENSOR_LEN]);
            let mut traj = Vec::with_capacity(n + 1);
            if !prepared.evaluate_id(*id, &mut t, Some(&mut traj)) {
                return None;
            }
            let mut delta = l1(&traj, human, n);
            if id.behaviour != hb {
                delta += s.behaviour_offset;
            }
            if crate::candidates::overlaps(&t) {
                delta += s.overlap_offset;
            }
            Some((id.behaviour, t, delta))
        })
        .collect();
    let nearest = (0..candidates.len())
        .min_by(|&a, &b| candidates[a].2.total_cmp(&candidates[b].2).then(a.cmp(&b)))
        .ok_or(Unusable::NoCandidate)?;
    Ok(Costed { human_behaviour: hb, human: human_tensor, candidates, nearest, refined: None })
}

/// Sets [`Costed::refined`]: the trajectory planner's answer under `w` (its behaviour stage's
/// argmin, refined) with its task loss, when refinement moved it. The sampled candidates price
/// only the lattice; what the planner outputs with both stages is `f`'s continuous optimum near
/// the argmin, and a hinge that holds the target below that too asks for weights under which
/// refinement does not run away from it. Its hinge is added to the top-K mean at full weight
/// (counted as one of the K it changed nothing, measured). Its tensor is the behaviour stage's
/// sub-costs of the refined states (the same cost; the overlap in its indicator form). Returns
/// whether one was set.
pub fn add_refined(
    c: &mut Costed,
    prepared: &planner::Prepared,
    demo: &Demonstration,
    w: &Weights,
    s: &Settings,
) -> bool {
    let Some(human) = demo.episode.human.as_deref() else { return false };
    let Ok(j) = prepared.plan_joint(w, &planner::RefineConfig::default()) else { return false };
    let t = j.trajectory;
    if !t.status.refined() {
        return false;
    }
    let b = j.behaviour.id.behaviour;
    let n = prepared.config().steps();
    let mut delta = l1(&t.trajectory, human, n);
    if b != c.human_behaviour {
        delta += s.behaviour_offset;
    }
    if crate::candidates::overlaps(&t.tensor) {
        delta += s.overlap_offset;
    }
    c.refined = Some((b, t.tensor, delta));
    true
}

/// The hinge (of [`Settings::target`]) and its subgradient under `w`.
pub fn term(c: &Costed, w: &Weights, s: &Settings) -> Term {
    let (nb, nt, _) = &c.candidates[c.nearest];
    match s.target {
        Target::Human => hinge(c, c.human_behaviour, &c.human, w, s),
        Target::Nearest => hinge(c, *nb, nt, w, s),
        Target::Both => {
            let (a, b) = (hinge(c, c.human_behaviour, &c.human, w, s), hinge(c, *nb, nt, w, s));
            Term {
                loss: 0.5 * (a.loss + b.loss),
                grad: a.grad.iter().zip(&b.grad).map(|(x, y)| 0.5 * (x + y)).collect(),
            }
        }
    }
}

/// The top-K hinge with `target` (a behaviour and its tensor) as the demonstration.
fn hinge(c: &Costed, tb: Behaviour, target: &[f64; TENSOR_LEN], w: &Weights, s: &Settings) -> Term {
    let human_cost = w.dot(tb.index(), target);
    // The K lowest `wᵀc − Δ`; ties by index, so the choice does not depend on anything else.
    let mut scored: Vec<(f64, usize)> =
        c.candidates.iter().enumerate().map(|(i, (b, t, d))| (w.dot(b.index(), t) - d, i)).collect();
    let k = s.top_k.max(1).min(scored.len());
    scored.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut top: Vec<(f64, usize)> = scored[..k].to_vec();
    top.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut grad = vec![0.0; w.layout().parameter_count()];
    let mut loss = 0.0;
    let gh = w.parameter_gradient(tb.index(), target);
    // A violator's hinge against the target's cost, and its subgradient `∂target − ∂violator`.
    let violate = |loss: &mut f64, grad: &mut [f64], score: f64, b: Behaviour, t: &[f64; TENSOR_LEN], by: f64| {
        let hinge = human_cost - score;
        if hinge > 0.0 {
            *loss += by * hinge;
            let gk = w.parameter_gradient(b.index(), t);
            for ((g, h), k) in grad.iter_mut().zip(&gh).zip(&gk) {
                *g += by * (h - k);
            }
        }
    };
    for &(score, i) in &top {
        let (b, t, _) = &c.candidates[i];
        violate(&mut loss, &mut grad, score, *b, t, 1.0);
    }
    let kf = k as f64;
    grad.iter_mut().for_each(|g| *g /= kf);
    loss /= kf;
    if let Some((b, t, d)) = &c.refined {
        violate(&mut loss, &mut grad, w.dot(b.index(), t) - d, *b, t, s.refined_weight);
    }
    Term { loss, grad }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::SubCost;

    /// A tiny problem: two candidates' tensors and a human's, by hand.
    fn toy() -> Costed {
        let mut h = Box::new([0.0; TENSOR_LEN]);
        h[planner::weights::tensor_index(SubCost::Jerk.index(), 0)] = 1.0;
        let mut a = Box::new([0.0; TENSOR_LEN]);
        a[planner::weights::tensor_index(SubCost::Jerk.index(), 0)] = 3.0;
        let mut b = Box::new([0.0; TENSOR_LEN]);
        b[planner::weights::tensor_index(SubCost::Acceleration.index(), 0)] = 1.0;
        Costed {
            human_behaviour: Behaviour::KeepLane,
            human: h,
            candidates: vec![(Behaviour::KeepLane, a, 0.5), (Behaviour::ChangeLeft, b, 4.0)],
            nearest: 0,
            refined: None,
        }
    }

    #[test]
    fn the_subgradient_is_the_hinges_against_brute_force_and_finite_differences() {
        // With and without a refined answer (a cheap one of another behaviour: it violates).
        let mut r = Box::new([0.0; TENSOR_LEN]);
        r[planner::weights::tensor_index(SubCost::Acceleration.index(), 0)] = 0.5;
        let with_refined = Costed { refined: Some((Behaviour::ChangeLeft, r, 1.0)), ..toy() };
        let layouts = [
            planner::WeightLayout::Global,
            planner::WeightLayout::PerBehaviour,
            planner::WeightLayout::PerBehaviourTime,
        ];
        let cases = [toy(), with_refined];
        for (c, target, layout) in cases.iter().flat_map(|c| {
            [Target::Human, Target::Nearest, Target::Both].into_iter().flat_map(move |t| layouts.map(|l| (c, t, l)))
        }) {
            // The refined violator at other than its default weight, where there is one.
            let refined_weight = if c.refined.is_some() { 2.5 } else { 1.0 };
            let s = Settings { top_k: 2, target, refined_weight, ..Settings::default() };
            let w = Weights::hand_set().expand_to(layout).unwrap();
            let t = term(c, &w, &s);
            // Brute force: every candidate's hinge against a target's cost, the two lowest
            // `wᵀc − Δ` averaged.
            let brute = |target_cost: f64| {
                let mut hinges: Vec<(f64, f64)> = c
                    .candidates
                    .iter()
                    .map(|(b, t, d)| (w.dot(b.index(), t) - d, (target_cost - (w.dot(b.index(), t) - d)).max(0.0)))
                    .collect();
                hinges.sort_by(|a, b| a.0.total_cmp(&b.0));
                let refined =
                    c.refined.as_ref().map_or(0.0, |(b, t, d)| (target_cost - (w.dot(b.index(), t) - d)).max(0.0));
                hinges.iter().take(2).map(|h| h.1).sum::<f64>() / 2.0 + refined_weight * refined
            };
            let (nb, nt, _) = &c.candidates[c.nearest];
            let (human, nearest) = (brute(w.dot(0, &c.human)), brute(w.dot(nb.index(), nt)));
            let expect = match target {
                Target::Human => human,
                Target::Nearest => nearest,
                Target::Both => 0.5 * (human + nearest),
            };
            assert!(human != nearest, "the toy tells the targets apart");
            assert!(
                c.refined.is_none() || t.loss > term(&cases[0], &w, &s).loss,
                "the refined answer violates in the toy"
            );
            assert!((t.loss - expect).abs() < 1e-12, "{target:?} {layout:?}: {} vs {expect}", t.loss);
            // Finite differences of the loss, parameter by parameter (it is piecewise linear;
            // steps small enough not to cross a kink here).
            let p = w.parameters().to_vec();
            for i in 0..p.len() {
                let mut q = p.clone();
                q[i] += 1e-6;
                let wq = Weights::from_parameters(layout, &q).unwrap();
                let fd = (term(c, &wq, &s).loss - t.loss) / 1e-6;
                assert!((fd - t.grad[i]).abs() < 1e-6, "{target:?} {layout:?} parameter {i}: {fd} vs {}", t.grad[i]);
            }
        }
    }
}
