//! Recovery: demonstrations made by the planner itself with hidden weights `w*` on the
//! synthetic suite; learning from the hand-set weights brings the plans near the
//! demonstrations and the weights towards `w*`.

use ipc_types::SubCost;
use learner::data::{Demonstration, Split};
use learner::train::{self, Objective, Settings, Stages};
use planner::{Planner, Weights};

fn hidden() -> Weights {
    let mut p = Weights::hand_set().parameters().to_vec();
    // A driver who cares more about progress and less about comfort and the lane centre.
    for (k, f) in [
        (SubCost::Progress, 4.0),
        (SubCost::SpeedLimit, 0.25),
        (SubCost::Jerk, 0.2),
        (SubCost::LateralAcceleration, 0.3),
        (SubCost::DrivingPath, 0.3),
        (SubCost::Headway, 2.0),
    ] {
        p[k.index()] *= f;
    }
    Weights::from_parameters(planner::WeightLayout::Global, &p).unwrap()
}

fn demonstrations(planner: &Planner, w: &Weights, seeds: std::ops::Range<u64>) -> Vec<Demonstration> {
    seeds
        .flat_map(scenarios::synthetic::suite)
        .filter_map(|mut episode| {
            let plan = planner.plan(&episode.snapshot, w).ok()?;
            episode.human = Some(plan.trajectory);
            episode.human_behaviour = Some(plan.id.behaviour);
            Some(Demonstration { episode, split: Split::Train, vehicle: 0, step: 0 })
        })
        .collect()
}

/// Cosine of the log-weights' deviations from the hand-set ones (raw weights span six orders
/// of magnitude, so their cosine is the overlap weights' alone): 1 when the learned change is
/// the hidden one's direction.
fn cosine(w: &Weights, hidden: &Weights) -> f64 {
    let base = Weights::hand_set();
    let d = |x: &Weights| -> Vec<f64> {
        x.parameters().iter().zip(base.parameters()).map(|(a, b)| (a.max(1e-3) / b.max(1e-3)).ln()).collect()
    };
    let (a, b) = (d(w), d(hidden));
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let n = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    dot / (n(&a) * n(&b)).max(1e-12)
}

#[test]
fn learning_recovers_hidden_weights_from_the_planners_own_demonstrations() {
    let planner = Planner::new(learner::planner_config()).unwrap();
    let w_star = hidden();
    let train_set = demonstrations(&planner, &w_star, 0..4);
    let held_out = demonstrations(&planner, &w_star, 10..12);
    let w0 = Weights::hand_set();
    let (before, _) = train::evaluate(&planner, &held_out, &w0, Stages::Behaviour, "hand-set");
    let (exact, _) = train::evaluate(&planner, &held_out, &w_star, Stages::Behaviour, "hidden");
    assert!(exact.l2_3s < 1e-9, "the hidden weights reproduce their own demonstrations: {}", exact.l2_3s);
    let s = Settings { objective: Objective::MaxMargin, epochs: 8, batch: 8, rate: 0.1, ..Settings::default() };
    let w = train::train(
        &planner,
        &train_set,
        &held_out,
        &w0,
        None,
        &s,
        train::each_epoch(|e, _, _| {
            eprintln!("epoch {}: hinge {:.3}, held-out L2 at 3 s {:.3} m", e.epoch, e.loss, e.validation.l2_3s);
        }),
    );
    let (after, _) = train::evaluate(&planner, &held_out, &w, Stages::Behaviour, "learned");
    let (c0, c1) = (cosine(&w0, &w_star), cosine(&w, &w_star));
    eprintln!(
        "{} training, {} held-out demonstrations: L2 at 3 s {:.3} → {:.3} m; cosine to w* {c0:.3} → {c1:.3}",
        train_set.len(),
        held_out.len(),
        before.l2_3s,
        after.l2_3s
    );
    assert!(before.l2_3s > 0.5, "the hidden weights must plan differently: {:.3} m", before.l2_3s);
    assert!(after.l2_3s <= 0.5 * before.l2_3s, "L2 {:.3} → {:.3} m", before.l2_3s, after.l2_3s);
    assert!(c1 > c0 + 0.1, "cosine to w* {c0:.3} → {c1:.3}");
}

/// An interrupted run resumed from its checkpoint file ends with the uninterrupted run's
/// weights, bit for bit (the file carries the optimiser's state; its checksum is checked).
#[test]
fn a_resumed_run_ends_where_the_uninterrupted_one_does() {
    let planner = Planner::new(learner::planner_config()).unwrap();
    let demos = demonstrations(&planner, &hidden(), 0..2);
    let s = Settings { objective: Objective::MaxMargin, epochs: 3, batch: 8, rate: 0.1, ..Settings::default() };
    let w0 = Weights::hand_set();
    let whole = train::train(&planner, &demos, &[], &w0, None, &s, train::Quiet);
    let mut file = None;
    let two = Settings { epochs: 2, ..s.clone() };
    let mut history = Vec::new();
    train::train(
        &planner,
        &demos,
        &[],
        &w0,
        None,
        &two,
        train::each_epoch(|e, w, r| {
            history.push(e.clone());
            file = Some(learner::file::to_json(w, None, &two, &history, r, &["synthetic".into()], demos.len()));
        }),
    );
    let text = file.unwrap();
    let c = learner::file::checkpoint(&text).unwrap();
    assert_eq!(c.resume.epoch, 2);
    assert_eq!(c.history.iter().map(|e| e.epoch).collect::<Vec<_>>(), [1, 2]);
    let resumed = train::train(&planner, &demos, &[], &c.weights, Some(&c.resume), &s, train::Quiet);
    assert_eq!(resumed.parameters(), whole.parameters());
    assert_eq!(resumed.version, whole.version);
    assert_ne!(whole.parameters(), w0.parameters());
    // A changed number is caught by the checksum.
    let tampered = text.replacen("\"progress\": ", "\"progress\": 1", 1);
    assert!(matches!(learner::file::checkpoint(&tampered), Err(learner::file::CheckpointError::Checksum)));
}
