//! The training loop: minibatches of demonstrations, the max-margin subgradient averaged over
//! each (computed in parallel, summed in order: the same result on any number of threads), and
//! exponentiated-gradient steps that keep every weight positive.

use std::time::Instant;

use planner::{Planner, Weights};
use rayon::prelude::*;

use crate::data::Demonstration;
use crate::maxmargin::{self, Settings as Hinge};
use crate::metrics::{self, Summary};

/// How to train.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    pub epochs: usize,
    pub batch: usize,
    /// Step size of the exponentiated-gradient update (on RMS-normalised gradients).
    pub rate: f64,
    /// L2 regulariser on the weights (their gradient `l2 · w`).
    pub l2: f64,
    /// Shuffles the demonstrations each epoch.
    pub seed: u64,
    pub hinge: Hinge,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { epochs: 10, batch: 32, rate: 0.05, l2: 1e-4, seed: 1, hinge: Hinge::default() }
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Epoch {
    pub epoch: usize,
    pub loss: f64,
    pub used: usize,
    pub skipped: usize,
    pub seconds: f64,
    pub examples_per_s: f64,
    pub validation: Summary,
}

/// The behaviour planner's plan under `w` for every demonstration, and its metrics (those it
/// cannot plan are left out and counted).
pub fn evaluate(planner: &Planner, demos: &[Demonstration], w: &Weights, method: &str) -> (Summary, usize) {
    let ms: Vec<Option<metrics::Metrics>> = demos
        .par_iter()
        .map(|d| {
            let ep = &d.episode;
            let human = ep.human.as_deref()?;
            let plan = planner.plan(&ep.snapshot, w).ok()?;
            Some(metrics::of(&plan.trajectory, plan.id.behaviour, &ep.snapshot, human, ep.human_behaviour))
        })
        .collect();
    let failed = ms.iter().filter(|m| m.is_none()).count();
    let ms: Vec<metrics::Metrics> = ms.into_iter().flatten().collect();
    (metrics::summarise(method, &ms), failed)
}

/// A deterministic shuffle.
fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut rng = scenarios::Rng::new(seed);
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
    v
}

/// Trains from `w0`; `on_epoch` sees each epoch's figures and weights (to checkpoint or push).
pub fn train(
    planner: &Planner,
    train: &[Demonstration],
    validation: &[Demonstration],
    w0: &Weights,
    s: &Settings,
    mut on_epoch: impl FnMut(&Epoch, &Weights),
) -> Weights {
    let mut w = w0.clone();
    let layout = w.layout();
    let mut params = w.parameters().to_vec();
    // A zero weight would stay zero under multiplicative steps.
    for p in &mut params {
        *p = p.max(1e-3);
    }
    let mut rms = vec![0.0; params.len()];
    for epoch in 1..=s.epochs {
        let t0 = Instant::now();
        let order = shuffled(train.len(), s.seed.wrapping_add(epoch as u64));
        let (mut loss, mut used, mut skipped) = (0.0, 0usize, 0usize);
        for batch in order.chunks(s.batch.max(1)) {
            let current = Weights::from_parameters(layout, &params).unwrap_or_else(|_| w.clone());
            let terms: Vec<Option<maxmargin::Term>> = batch
                .par_iter()
                .map(|&i| {
                    maxmargin::cost(planner, &train[i], &s.hinge).ok().map(|c| maxmargin::term(&c, &current, &s.hinge))
                })
                .collect();
            let mut g = vec![0.0; params.len()];
            let mut n = 0usize;
            for t in terms.iter() {
                match t {
                    Some(t) => {
                        loss += t.loss;
                        n += 1;
                        for (a, b) in g.iter_mut().zip(&t.grad) {
                            *a += b;
                        }
                    }
                    None => skipped += 1,
                }
            }
            used += n;
            if n == 0 {
                continue;
            }
            for ((p, gi), r) in params.iter_mut().zip(&g).zip(rms.iter_mut()) {
                let gi = gi / n as f64 + s.l2 * *p;
                *r = 0.9 * *r + 0.1 * gi * gi;
                *p *= (-s.rate * gi / (r.sqrt() + 1e-12)).exp();
            }
        }
        if let Ok(mut next) = Weights::from_parameters(layout, &params) {
            next.version = w0.version + epoch as u64;
            w = next;
        }
        let seconds = t0.elapsed().as_secs_f64();
        let (validation, _) = evaluate(planner, validation, &w, "validation");
        let e = Epoch {
            epoch,
            loss: loss / used.max(1) as f64,
            used,
            skipped,
            seconds,
            examples_per_s: (used + skipped) as f64 / seconds,
            validation,
        };
        on_epoch(&e, &w);
    }
    w
}
