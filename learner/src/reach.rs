//! What the candidate set can represent: per demonstration, the sampled candidate nearest to the
//! human (L2 at 3 s) — the best any weights can reach with the behaviour stage alone — and
//! whether, where the human is clear of the recorded traffic, some candidate is clear too.

use ipc_types::{Behaviour, EgoState};
use planner::{ObstacleScope, Planner, TENSOR_LEN};
use rayon::prelude::*;

use crate::candidates::{all_ids, overlaps};
use crate::data::Demonstration;
use crate::metrics::{self, Metrics};

/// One demonstration's reach.
pub struct Reach {
    /// The nearest feasible candidate's metrics (None: no feasible candidate).
    pub nearest: Option<Metrics>,
    /// Whether the human's own recorded trajectory overlaps the recorded traffic within 3 s.
    pub human_overlaps: bool,
    /// Whether some feasible candidate is clear of the traffic over the horizon, by the
    /// planner's own overlap sub-costs (its rectangle against the obstacles' over the horizon).
    pub clear_candidate: bool,
    /// Where the human is clear and no candidate is by the planner's sub-costs: whether some
    /// feasible candidate is clear within 3 s by the measure the human is judged by (oriented
    /// rectangles against the recorded traffic, `metrics::of`). `None` where not looked for.
    pub clear_within_3s: Option<bool>,
}

fn l2_3s(a: &[EgoState], b: &[EgoState]) -> f64 {
    let k = 30;
    match (a.get(k).or(a.last()), b.get(k).or(b.last())) {
        (Some(p), Some(q)) => (p.x - q.x).hypot(p.y - q.y),
        _ => f64::INFINITY,
    }
}

/// The reach of one demonstration (None: it cannot be prepared or has no human).
pub fn of(planner: &Planner, d: &Demonstration) -> Option<Reach> {
    let ep = &d.episode;
    let human = ep.human.as_deref()?;
    let prepared = planner.prepare_with(&ep.snapshot, ObstacleScope::All).ok()?;
    let human_overlaps =
        metrics::of(human, ep.human_behaviour.unwrap_or(Behaviour::KeepLane), ep, human, None).overlap[2];
    let mut best: Option<(f64, Behaviour, Vec<EgoState>)> = None;
    let mut clear_candidate = false;
    let mut t = Box::new([0.0; TENSOR_LEN]);
    let mut traj = Vec::new();
    for id in all_ids(&prepared) {
        traj.clear();
        if !prepared.evaluate_id(id, &mut t, Some(&mut traj)) {
            continue;
        }
        clear_candidate |= !overlaps(&t);
        let e = l2_3s(&traj, human);
        if best.as_ref().is_none_or(|b| e < b.0) {
            best = Some((e, id.behaviour, traj.clone()));
        }
    }
    let nearest = best.map(|(_, b, tr)| metrics::of(&tr, b, ep, human, ep.human_behaviour));
    // Only where it is in question: the rectangle check over every candidate costs far more.
    let clear_within_3s = (!human_overlaps && !clear_candidate).then(|| {
        all_ids(&prepared).into_iter().any(|id| {
            traj.clear();
            prepared.evaluate_id(id, &mut t, Some(&mut traj))
                && !metrics::of(&traj, id.behaviour, ep, human, None).overlap[2]
        })
    });
    Some(Reach { nearest, human_overlaps, clear_candidate, clear_within_3s })
}

/// Every demonstration's reach, in order.
pub fn all(planner: &Planner, demos: &[Demonstration]) -> Vec<Option<Reach>> {
    demos.par_iter().map(|d| of(planner, d)).collect()
}
