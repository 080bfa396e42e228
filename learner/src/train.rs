//! The training loop (paper Algorithm 2): minibatches of demonstrations; per demonstration the
//! max-margin subgradient and, in joint training, the imitation gradient through the unrolled
//! trajectory planner (computed in parallel, summed in order: the same result on any number of
//! threads); exponentiated-gradient steps that keep every weight positive. Max-margin alone for
//! the first `pretrain_epochs`, then both.

use std::time::Instant;

use ipc_types::{Behaviour, EgoState, NUM_BEHAVIOURS, NUM_TIME_BUCKETS, SubCost};
use planner::{Planner, WeightLayout, Weights};
use rayon::prelude::*;

use crate::data::Demonstration;
use crate::imitation::{self, Settings as Unrolled};
use crate::maxmargin::{self, Settings as Hinge};
use crate::metrics::{self, Summary};

/// What is optimised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Objective {
    /// Max-margin on the behaviour planner alone (B+M).
    MaxMargin,
    /// Max-margin, then max-margin and imitation through the trajectory planner (B+M+J+I).
    Joint,
}

/// How to train.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    pub objective: Objective,
    pub epochs: usize,
    /// Epochs of max-margin alone before joint training (ignored for [`Objective::MaxMargin`]).
    pub pretrain_epochs: usize,
    /// Weight of the imitation direction against the max-margin one (each is scaled to unit
    /// norm per minibatch: their raw scales differ by orders of magnitude). 1: the two count
    /// alike. On the NGSIM test split (`w` B+M+J+I, both stages, 2026-12-18) L2 at 3 s was
    /// 2.01 m at 0.1, 1.67 at 0.5, 1.52 at 1 and 1.50 at 2 (validation 1.77 at 1, 1.74 at 2).
    pub imitation_weight: f64,
    pub batch: usize,
    /// Step size of the exponentiated-gradient update (on RMS-normalised gradients).
    pub rate: f64,
    /// L2 regulariser on the weights (their gradient `l2 · w`).
    pub l2: f64,
    /// Shuffles the demonstrations each epoch.
    pub seed: u64,
    pub hinge: Hinge,
    pub unrolled: Unrolled,
    /// The planner each epoch is validated with, and so the one the served epoch is chosen
    /// for. `None` (and weight files written before it was there): by the objective, the
    /// behaviour planner for max-margin and both stages for joint training.
    #[serde(default)]
    pub select: Option<Stages>,
    /// The weight file training started from, expanded to the variant's layout (`None`: the
    /// hand-set weights). Recorded, not read: the caller hands `train` its start.
    #[serde(default)]
    pub init: Option<String>,
    /// Lower bounds on sub-costs' weights, held from the start and after every step, for every
    /// behaviour and time bucket of the layout (`--floor NAME=MIN`).
    #[serde(default)]
    pub floors: Vec<Floor>,
}

/// A lower bound on one sub-cost's weights. Demonstrations of dense traffic, where humans keep
/// well inside the planner's safety distance to the next lane's cars, drive its weight 500×
/// below hand-set, and the learned planner then tucks in behind a car that cuts in closer than
/// a careful driver would: a floor keeps what the data cannot teach. The exponentiated-gradient
/// step followed by `max(min, ·)` is the step projected onto the bound.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "FloorRecord", into = "FloorRecord")]
pub struct Floor {
    pub sub_cost: SubCost,
    pub min: f64,
}

/// [`Floor`] as a weight file records it: the sub-cost by its name.
#[derive(serde::Serialize, serde::Deserialize)]
struct FloorRecord {
    sub_cost: String,
    min: f64,
}

impl From<Floor> for FloorRecord {
    fn from(f: Floor) -> Self {
        FloorRecord { sub_cost: f.sub_cost.name().into(), min: f.min }
    }
}

impl TryFrom<FloorRecord> for Floor {
    type Error = String;
    fn try_from(r: FloorRecord) -> Result<Self, String> {
        let k = SubCost::from_name(&r.sub_cost).ok_or_else(|| format!("no sub-cost is named `{}`", r.sub_cost))?;
        Floor::new(k, r.min)
    }
}

impl Floor {
    /// A floor of `min` (finite and positive: weights are) on `sub_cost`.
    pub fn new(sub_cost: SubCost, min: f64) -> Result<Self, String> {
        if min.is_finite() && min > 0.0 {
            Ok(Floor { sub_cost, min })
        } else {
            Err(format!("floor of `{}`: {min} is not a positive number", sub_cost.name()))
        }
    }

    /// `NAME=MIN`, as `--floor` takes it.
    pub fn parse(arg: &str) -> Result<Self, String> {
        let (name, min) = arg.split_once('=').ok_or_else(|| format!("`{arg}`: expected NAME=MIN"))?;
        let k = SubCost::from_name(name.trim())
            .ok_or_else(|| format!("`{name}` is no sub-cost (`planner sub-costs` lists them by name)"))?;
        let min: f64 = min.trim().parse().map_err(|e| format!("`{arg}`: {min} is not a number ({e})"))?;
        Floor::new(k, min)
    }
}

/// `w` with every parameter raised to its floor (the version kept).
pub fn with_floors(w: &Weights, floors: &[Floor]) -> Weights {
    let mins = parameter_floors(w.layout(), floors);
    let params: Vec<f64> = w.parameters().iter().zip(&mins).map(|(p, m)| p.max(*m)).collect();
    match Weights::from_parameters(w.layout(), &params) {
        Ok(mut raised) => {
            raised.version = w.version;
            raised
        }
        // Raising finite non-negative parameters to finite positive floors keeps them valid.
        Err(_) => w.clone(),
    }
}

/// Each parameter's lower bound under `floors` in `layout` (0: none; the highest where two
/// floors name one sub-cost).
pub fn parameter_floors(layout: WeightLayout, floors: &[Floor]) -> Vec<f64> {
    let mut mins = vec![0.0f64; layout.parameter_count()];
    for f in floors {
        for b in 0..NUM_BEHAVIOURS {
            for t in 0..NUM_TIME_BUCKETS {
                let m = &mut mins[layout.parameter_index(b, f.sub_cost.index(), t)];
                *m = (*m).max(f.min);
            }
        }
    }
    mins
}

impl Settings {
    /// The planner each epoch is validated with (see [`Settings::select`]).
    pub fn validated_with(&self) -> Stages {
        self.select.unwrap_or(match self.objective {
            Objective::MaxMargin => Stages::Behaviour,
            Objective::Joint => Stages::Joint,
        })
    }
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            objective: Objective::MaxMargin,
            epochs: 10,
            pretrain_epochs: 3,
            imitation_weight: 1.0,
            batch: 32,
            rate: 0.05,
            l2: 1e-4,
            seed: 1,
            hinge: Hinge::default(),
            unrolled: Unrolled::default(),
            select: None,
            init: None,
            floors: Vec::new(),
        }
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Epoch {
    pub epoch: usize,
    /// Mean hinge.
    pub loss: f64,
    /// Mean imitation loss, m² (0 while max-margin alone).
    pub imitation_loss: f64,
    pub used: usize,
    pub skipped: usize,
    pub seconds: f64,
    pub examples_per_s: f64,
    pub validation: Summary,
}

/// Which planner is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
pub enum Stages {
    /// The behaviour planner's `τ*`.
    Behaviour,
    /// Both stages: the trajectory planner's answer.
    Joint,
}

/// The plan under `w` for every demonstration, and its metrics (those it cannot plan are left
/// out and counted).
pub fn evaluate(
    planner: &Planner,
    demos: &[Demonstration],
    w: &Weights,
    stages: Stages,
    method: &str,
) -> (Summary, usize) {
    let ms = evaluate_each(planner, demos, w, stages);
    let failed = ms.iter().filter(|m| m.is_none()).count();
    let ms: Vec<metrics::Metrics> = ms.into_iter().flatten().collect();
    (metrics::summarise(method, &ms), failed)
}

/// Each demonstration's metrics under `w` (None: it could not be planned), in order.
pub fn evaluate_each(
    planner: &Planner,
    demos: &[Demonstration],
    w: &Weights,
    stages: Stages,
) -> Vec<Option<metrics::Metrics>> {
    plan_each(planner, demos, w, stages)
        .into_iter()
        .zip(demos)
        .map(|(p, d)| {
            let (traj, b) = p?;
            let ep = &d.episode;
            Some(metrics::of(&traj, b, ep, ep.human.as_deref()?, ep.human_behaviour))
        })
        .collect()
}

/// Each demonstration's plan under `w` (states 0.1 s apart, state 0 now) and its behaviour, in
/// order; None where it could not be planned or has no recorded human to be judged against.
pub fn plan_each(
    planner: &Planner,
    demos: &[Demonstration],
    w: &Weights,
    stages: Stages,
) -> Vec<Option<(Vec<EgoState>, Behaviour)>> {
    let refine = planner::RefineConfig::default();
    demos
        .par_iter()
        .map(|d| {
            let ep = &d.episode;
            ep.human.as_ref()?;
            match stages {
                Stages::Behaviour => {
                    let plan = planner.plan(&ep.snapshot, w).ok()?;
                    Some((plan.trajectory, plan.id.behaviour))
                }
                Stages::Joint => {
                    let j = planner.plan_joint(&ep.snapshot, w, &refine).ok()?;
                    Some((j.trajectory.trajectory, j.behaviour.id.behaviour))
                }
            }
        })
        .collect()
}

/// One exponentiated-gradient step on RMS-normalised gradients: `p ← p · exp(−rate · g / √r)`
/// with `g` the data gradient plus `l2 · p`.
///
/// The regulariser acts only on parameters the minibatch gives a data gradient (the lazy L2 of
/// sparse features). Applied to all, it was the whole gradient of every parameter the data never
/// touch, and the RMS normalisation turns any gradient, however small, into a full-rate step:
/// each minibatch shrank those weights by `exp(−rate)`, so pedestrian, cyclist, signal and
/// stop-line weights (never active on NGSIM) ended 20–2 600× below their hand-set values, and the
/// rarely active vehicle-overlap weights 20–900× below. A parameter without evidence now keeps
/// its value, and its running RMS is left as it was.
///
/// Then each parameter is held at or above its floor (`mins`, from [`parameter_floors`]).
fn step(params: &mut [f64], data: &[f64], rms: &mut [f64], mins: &[f64], s: &Settings) {
    for (((p, &gd), r), &min) in params.iter_mut().zip(data).zip(rms.iter_mut()).zip(mins) {
        if gd == 0.0 {
            continue;
        }
        let gi = gd + s.l2 * *p;
        *r = 0.9 * *r + 0.1 * gi * gi;
        *p = (*p * (-s.rate * gi / (r.sqrt() + 1e-12)).exp()).max(min);
    }
}

/// `order` cut into `⌊n / size⌋` minibatches whose sizes differ by at most one (one batch if
/// there are fewer than `size`). Plain chunks leave a last batch of the remainder (7 of 1 223
/// in 32s) whose RMS-normalised step is as large as a full batch's from the gradient of a
/// handful of demonstrations, and it is the last step before the epoch's weights are validated
/// and kept: `w_b` and `w_b^t` chose another behaviour than the human in 23–40 % of the
/// validation episodes after epoch 6, against 6–15 % after epoch 5.
fn batches(order: &[usize], size: usize) -> Vec<&[usize]> {
    let n = order.len();
    let count = (n / size.max(1)).max(1);
    (0..count).map(|i| &order[i * n / count..(i + 1) * n / count]).collect()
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

/// Where an interrupted run stopped: the epoch its weights were written after and the
/// optimiser's running RMS then.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Resume {
    pub epoch: usize,
    pub rms: Vec<f64>,
}

/// What a training run reports as it goes: each minibatch (for a progress bar) and each epoch
/// (to print, checkpoint or push). [`each_epoch`] makes one of a closure, [`Quiet`] reports
/// nothing.
pub trait Observer {
    /// After each minibatch: demonstrations done of `total` in `epoch`, mean hinge so far.
    fn batch(&mut self, _epoch: usize, _done: usize, _total: usize, _mean_hinge: f64) {}
    fn epoch(&mut self, _e: &Epoch, _w: &Weights, _r: &Resume) {}
}

/// An observer that reports nothing.
pub struct Quiet;

impl Observer for Quiet {}

/// An observer of epochs alone.
pub struct EachEpoch<F>(F);

/// `f(epoch, weights, optimiser state)` after each epoch.
pub fn each_epoch<F: FnMut(&Epoch, &Weights, &Resume)>(f: F) -> EachEpoch<F> {
    EachEpoch(f)
}

impl<F: FnMut(&Epoch, &Weights, &Resume)> Observer for EachEpoch<F> {
    fn epoch(&mut self, e: &Epoch, w: &Weights, r: &Resume) {
        (self.0)(e, w, r)
    }
}

/// Trains from `w0` for `s.epochs` epochs, or, from a checkpoint (`w0` written after
/// `resume.epoch`), for the epochs after it: the shuffles are per epoch and the optimiser's
/// state is restored, so a resumed run ends with the uninterrupted run's weights, bit for bit.
/// `obs` sees each minibatch and each epoch's figures, weights and optimiser state.
pub fn train(
    planner: &Planner,
    train: &[Demonstration],
    validation: &[Demonstration],
    w0: &Weights,
    resume: Option<&Resume>,
    s: &Settings,
    mut obs: impl Observer,
) -> Weights {
    let mut w = w0.clone();
    let layout = w.layout();
    let mut params = w.parameters().to_vec();
    let mins = parameter_floors(layout, &s.floors);
    let (first, mut rms) = match resume {
        Some(r) if r.rms.len() == params.len() => (r.epoch + 1, r.rms.clone()),
        _ => {
            // A zero weight would stay zero under multiplicative steps; a start below a floor
            // is raised to it.
            for (p, &min) in params.iter_mut().zip(&mins) {
                *p = p.max(1e-3).max(min);
            }
            (1, vec![0.0; params.len()])
        }
    };
    for epoch in first..=s.epochs {
        let t0 = Instant::now();
        let order = shuffled(train.len(), s.seed.wrapping_add(epoch as u64));
        let joint = s.objective == Objective::Joint && epoch > s.pretrain_epochs;
        let (mut loss, mut im_loss, mut used, mut skipped) = (0.0, 0.0, 0usize, 0usize);
        for batch in batches(&order, s.batch) {
            let current = Weights::from_parameters(layout, &params).unwrap_or_else(|_| w.clone());
            type Both = (maxmargin::Term, Option<maxmargin::Term>);
            let terms: Vec<Option<Both>> = batch
                .par_iter()
                .map(|&i| {
                    let d = &train[i];
                    let prepared = planner.prepare_with(&d.episode.snapshot, planner::ObstacleScope::All).ok()?;
                    let mut c = maxmargin::cost_prepared(&prepared, d, &s.hinge).ok()?;
                    if s.hinge.refined_violator {
                        maxmargin::add_refined(&mut c, &prepared, d, &current, &s.hinge);
                    }
                    let mm = maxmargin::term(&c, &current, &s.hinge);
                    let im = if joint {
                        imitation::setup_from(prepared, d).ok().and_then(|st| st.term(&current, &s.unrolled))
                    } else {
                        None
                    };
                    Some((mm, im))
                })
                .collect();
            let mut g_mm = vec![0.0; params.len()];
            let mut g_im = vec![0.0; params.len()];
            let (mut n, mut n_im) = (0usize, 0usize);
            for t in terms.iter() {
                match t {
                    Some((mm, im)) => {
                        loss += mm.loss;
                        n += 1;
                        for (a, b) in g_mm.iter_mut().zip(&mm.grad) {
                            *a += b;
                        }
                        if let Some(im) = im {
                            im_loss += im.loss;
                            n_im += 1;
                            for (a, b) in g_im.iter_mut().zip(&im.grad) {
                                *a += b;
                            }
                        }
                    }
                    None => skipped += 1,
                }
            }
            used += n;
            obs.batch(epoch, used + skipped, train.len(), loss / used.max(1) as f64);
            if n == 0 {
                continue;
            }
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let (a, b) = (norm(&g_mm), norm(&g_im));
            let g: Vec<f64> = if n_im > 0 && b > 0.0 {
                let scale = if a > 0.0 { a / n as f64 } else { 1.0 };
                g_mm.iter().zip(&g_im).map(|(m, i)| m / n as f64 + s.imitation_weight * scale * i / b).collect()
            } else {
                g_mm.iter().map(|m| m / n as f64).collect()
            };
            step(&mut params, &g, &mut rms, &mins, s);
        }
        if let Ok(mut next) = Weights::from_parameters(layout, &params) {
            next.version = w0.version + (epoch + 1 - first) as u64;
            w = next;
        }
        let seconds = t0.elapsed().as_secs_f64();
        let (validation, _) = evaluate(planner, validation, &w, s.validated_with(), "validation");
        let e = Epoch {
            epoch,
            loss: loss / used.max(1) as f64,
            imitation_loss: im_loss / used.max(1) as f64,
            used,
            skipped,
            seconds,
            examples_per_s: (used + skipped) as f64 / seconds,
            validation,
        };
        obs.epoch(&e, &w, &Resume { epoch, rms: rms.clone() });
    }
    w
}

#[cfg(test)]
mod tests {
    use super::{Floor, Settings, batches, parameter_floors, step, with_floors};
    use ipc_types::{NUM_BEHAVIOURS, NUM_SUB_COSTS, NUM_TIME_BUCKETS, SubCost};
    use planner::{WeightLayout, Weights};

    #[test]
    fn a_floor_holds_a_weight_the_data_push_down_and_leaves_the_rest_as_without_it() {
        let s = Settings::default();
        let data = [0.3, 0.3, -0.2];
        let run = |mins: &[f64; 3]| {
            let (mut p, mut rms) = ([20.0, 20.0, 1.0], [0.0; 3]);
            for _ in 0..200 {
                step(&mut p, &data, &mut rms, mins, &s);
            }
            p
        };
        let free = run(&[0.0; 3]);
        let held = run(&[5.0, 0.0, 0.5]);
        // Without it the weight falls well below 5 (else this test would show nothing) ...
        assert!(free[0] < 1.0, "{free:?}");
        // ... with it the weight sits on the floor, and the others go as they would anyway
        // (parameter 2 rises above its floor: a floor is no pull).
        assert_eq!(held[0], 5.0);
        assert_eq!(held[1], free[1]);
        assert_eq!(held[2], free[2]);
        assert!(free[2] > 0.5);
    }

    #[test]
    fn a_floor_covers_every_behaviour_and_time_bucket_of_its_sub_cost_in_every_layout() {
        let floors = [
            Floor::new(SubCost::DistanceVehicle, 2.0).unwrap(),
            Floor::new(SubCost::Headway, 0.5).unwrap(),
            Floor::new(SubCost::Headway, 0.7).unwrap(),
        ];
        for layout in [WeightLayout::Global, WeightLayout::PerBehaviour, WeightLayout::PerBehaviourTime] {
            let mins = parameter_floors(layout, &floors);
            assert_eq!(mins.len(), layout.parameter_count());
            // Recounted from the layout's own shape, not from parameter_index.
            let per = match layout {
                WeightLayout::Global => 1,
                WeightLayout::PerBehaviour => NUM_BEHAVIOURS,
                WeightLayout::PerBehaviourTime => NUM_BEHAVIOURS * NUM_TIME_BUCKETS,
            };
            assert_eq!(mins.iter().filter(|&&m| m == 2.0).count(), per, "{layout:?}");
            assert_eq!(mins.iter().filter(|&&m| m == 0.7).count(), per, "{layout:?}: the higher of two floors");
            assert_eq!(mins.iter().filter(|&&m| m == 0.0).count(), layout.parameter_count() - 2 * per);
            // The weights the planner reads: every entry of both sub-costs, raised.
            let low = Weights::from_parameters(layout, &vec![0.01; layout.parameter_count()]).unwrap();
            let w = with_floors(&low, &floors);
            for b in 0..NUM_BEHAVIOURS {
                for t in 0..NUM_TIME_BUCKETS {
                    for k in 0..NUM_SUB_COSTS {
                        let want = match SubCost::from_index(k) {
                            Some(SubCost::DistanceVehicle) => 2.0,
                            Some(SubCost::Headway) => 0.7,
                            _ => 0.01,
                        };
                        assert_eq!(w.get(b, k, t), want, "{layout:?} b {b} k {k} t {t}");
                    }
                }
            }
        }
    }

    #[test]
    fn floors_are_given_and_recorded_by_sub_cost_name() {
        let f = Floor::parse("distance_vehicle=2.5").unwrap();
        assert_eq!(f, Floor { sub_cost: SubCost::DistanceVehicle, min: 2.5 });
        let json = serde_json::to_string(&f).unwrap();
        assert_eq!(json, r#"{"sub_cost":"distance_vehicle","min":2.5}"#);
        assert_eq!(serde_json::from_str::<Floor>(&json).unwrap(), f);
        for bad in ["distance_vehicle", "no_such=1", "headway=0", "headway=-1", "headway=nan", "headway=x"] {
            assert!(Floor::parse(bad).is_err(), "{bad}");
        }
        assert!(serde_json::from_str::<Floor>(r#"{"sub_cost":"no_such","min":1}"#).is_err());
        assert!(serde_json::from_str::<Floor>(r#"{"sub_cost":"headway","min":-1}"#).is_err());
    }

    #[test]
    fn a_step_moves_only_the_parameters_the_data_touch_and_regularises_those() {
        let s = Settings { rate: 0.05, l2: 1e-2, ..Settings::default() };
        let start = [10_000.0, 3.0, 0.5];
        let mut p = start;
        let mut rms = [0.0, 0.0, 0.25];
        // Parameter 0 has no data gradient (a pedestrian weight on a motorway); 1 is pushed down,
        // 2 up.
        let data = [0.0, 0.2, -0.4];
        for _ in 0..50 {
            step(&mut p, &data, &mut rms, &[0.0; 3], &s);
        }
        assert_eq!(p[0], start[0], "no evidence, no decay");
        assert_eq!(rms[0], 0.0, "nor a running RMS");
        // Recomputed by hand: the same recursion, written out for parameter 1.
        let (mut q, mut r) = (3.0f64, 0.0f64);
        for _ in 0..50 {
            let g = 0.2 + 1e-2 * q;
            r = 0.9 * r + 0.1 * g * g;
            q *= (-0.05 * g / (r.sqrt() + 1e-12)).exp();
        }
        assert_eq!(p[1], q);
        assert!(p[1] < start[1] && p[2] > start[2], "{p:?}");
    }

    #[test]
    fn batches_cover_the_order_once_in_sizes_that_differ_by_at_most_one() {
        for (n, size) in [(1221, 32), (64, 32), (65, 32), (95, 32), (5, 32), (0, 32), (7, 1), (10, 0)] {
            // Not 0..n: a cut that returned indices instead of the order's entries would pass.
            let order: Vec<usize> = (0..n).rev().collect();
            let b = batches(&order, size);
            let joined: Vec<usize> = b.iter().flat_map(|x| x.iter().copied()).collect();
            assert_eq!(joined, order, "n {n} size {size}: the batches are the order, cut");
            assert_eq!(b.len(), (n / size.max(1)).max(1), "n {n} size {size}");
            let (lo, hi) = (b.iter().map(|x| x.len()).min(), b.iter().map(|x| x.len()).max());
            assert!(hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "n {n} size {size}: {lo:?}..{hi:?}");
            if n >= size.max(1) {
                assert!(lo.is_some_and(|l| l >= size.max(1)), "n {n} size {size}: no batch below the size");
            }
        }
    }
}
