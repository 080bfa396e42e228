//! `planner-learner follow`: the learner process of the product. It tails the service's
//! episode log, turns drives into demonstrations as their futures arrive, takes training steps
//! from the service's current weights, and pushes a new version only when it is no worse on a
//! fixed validation set (every gate decision logged with both figures).
//!
//! Restarts: its checkpoint (written atomically after each round) holds the demonstrations
//! already trained on and the log position reached; a restarted learner re-reads the log from
//! its oldest segment (a drive may span segments, and only ego states are kept for it) and
//! skips what it has used. A service that goes away is reconnected to, each round, until it is
//! back; the demonstrations waiting meanwhile are kept.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use client::WeightsClient;
use planner::{Planner, Weights};
use service::log::{LogReader, Position};

use crate::data::{self, Demonstration};
use crate::logs::Builder;
use crate::train::{self, Settings, Stages};

/// How `follow` runs.
#[derive(Debug, Clone)]
pub struct Options {
    pub logs: PathBuf,
    pub service: String,
    pub checkpoint: PathBuf,
    /// Demonstrations to wait for before a round of training.
    pub min_batch: usize,
    /// Time between looks at the log.
    pub poll: Duration,
    /// Stop after this many rounds (0: run until signalled).
    pub rounds: usize,
    pub train: Settings,
}

/// A gate decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Gate {
    pub current_version: u64,
    pub current_l2_3s: f64,
    pub candidate_l2_3s: f64,
    pub accepted: bool,
}

/// Whether `candidate` may replace `current`: no worse on mean L2 at 3 s over `validation`, and
/// no more overlaps at 3 s, judged on the plans of both stages: the service answers with the
/// refined plan, and weights whose `τ*` comes nearer the human can still refine further from it
/// (`w` B+M: 1.46 m at 3 s by `τ*`, 1.58 refined, on the test split).
pub fn gate(planner: &Planner, validation: &[Demonstration], current: &Weights, candidate: &Weights) -> Gate {
    let (a, _) = train::evaluate(planner, validation, current, Stages::Joint, "current");
    let (b, _) = train::evaluate(planner, validation, candidate, Stages::Joint, "candidate");
    Gate {
        current_version: current.version,
        current_l2_3s: a.l2_3s,
        candidate_l2_3s: b.l2_3s,
        accepted: b.l2_3s <= a.l2_3s && b.overlap_3s <= a.overlap_3s,
    }
}

#[derive(serde::Serialize, serde::Deserialize, Default)]
struct State {
    used: BTreeSet<String>,
    segment: u64,
    offset: u64,
    rounds: usize,
    pushed: Vec<u64>,
}

fn load_state(path: &Path) -> State {
    match std::fs::read_to_string(path) {
        Ok(text) => match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("{}: unreadable checkpoint ({e}); starting afresh", path.display());
                State::default()
            }
        },
        Err(_) => State::default(),
    }
}

fn save_state(path: &Path, s: &State) -> std::io::Result<()> {
    let text = serde_json::to_string(s).map_err(std::io::Error::other)?;
    crate::file::write_atomic(path, &text)
}

/// Runs until `stop` is set (or `o.rounds` rounds were trained).
pub fn run(o: &Options, validation: &[Demonstration], stop: &Arc<AtomicBool>) -> Result<Vec<Gate>, String> {
    let planner = Planner::new(crate::planner_config()).map_err(|e| e.to_string())?;
    let mut state = load_state(&o.checkpoint);
    if !state.used.is_empty() {
        tracing::info!("resuming: {} demonstrations used, {} rounds", state.used.len(), state.rounds);
    }
    let mut reader = LogReader::new(&o.logs, Position::default());
    let mut builder = Builder::default();
    let mut pending: Vec<Demonstration> = Vec::new();
    let mut weights: Option<WeightsClient> = None;
    let mut gates = Vec::new();
    let mut tails_seen = 0;
    while !stop.load(Ordering::Relaxed) {
        loop {
            match reader.next_record() {
                Ok(Some(r)) => builder.push(&r),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("reading {}: {e}", o.logs.display());
                    break;
                }
            }
        }
        for t in &reader.tails[tails_seen..] {
            tracing::info!("log: waiting at {} offset {}: {}", t.path.display(), t.at.offset, t.reason);
        }
        tails_seen = reader.tails.len();
        pending.extend(builder.ready(data::HORIZON_S).into_iter().filter(|d| !state.used.contains(&d.episode.name)));
        if pending.len() < o.min_batch.max(1) {
            std::thread::sleep(o.poll);
            continue;
        }
        if weights.is_none() {
            weights = WeightsClient::connect(&o.service).ok();
        }
        let current = match weights.as_ref().map(|c| c.current()) {
            Some(Ok(c)) => c.weights,
            Some(Err(e)) => {
                tracing::warn!("service `{}`: {e}; reconnecting", o.service);
                weights = None;
                std::thread::sleep(o.poll);
                continue;
            }
            None => {
                tracing::info!("service `{}` not there; {} demonstrations waiting", o.service, pending.len());
                std::thread::sleep(o.poll);
                continue;
            }
        };
        let batch = std::mem::take(&mut pending);
        let s = Settings { epochs: 1, ..o.train.clone() };
        let candidate = train::train(&planner, &batch, &[], &current, None, &s, train::Quiet);
        let g = gate(&planner, validation, &current, &candidate);
        let names: Vec<String> = batch.iter().map(|d| d.episode.name.clone()).collect();
        if g.accepted {
            match weights.as_ref().map(|c| c.push(&candidate)) {
                Some(Ok(v)) => {
                    tracing::info!(
                        "gate: accepted ({} demonstrations): validation L2 at 3 s {:.3} m (v{}) → {:.3} m; pushed, the service took v{v}",
                        batch.len(),
                        g.current_l2_3s,
                        g.current_version,
                        g.candidate_l2_3s
                    );
                    state.pushed.push(v);
                }
                Some(Err(e)) => {
                    tracing::warn!("gate: accepted, but the push failed: {e}; the demonstrations are kept");
                    weights = None;
                    pending = batch;
                    continue;
                }
                None => {
                    pending = batch;
                    continue;
                }
            }
        } else {
            tracing::info!(
                "gate: refused ({} demonstrations): validation L2 at 3 s {:.3} m (v{}) → {:.3} m; not pushed",
                batch.len(),
                g.current_l2_3s,
                g.current_version,
                g.candidate_l2_3s
            );
        }
        gates.push(g);
        state.used.extend(names);
        state.rounds += 1;
        let p = reader.position();
        (state.segment, state.offset) = (p.segment, p.offset);
        if let Err(e) = save_state(&o.checkpoint, &state) {
            tracing::warn!("{}: {e}", o.checkpoint.display());
        }
        if o.rounds > 0 && gates.len() >= o.rounds {
            break;
        }
    }
    Ok(gates)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::SubCost;

    fn mean_l2_3s(planner: &Planner, demos: &[Demonstration], w: &Weights) -> f64 {
        let e: Vec<f64> = demos
            .iter()
            .filter_map(|d| {
                // Both stages, as the service plans.
                let p = planner.plan_joint(&d.episode.snapshot, w, &planner::RefineConfig::default()).ok()?;
                let (a, b) = (p.trajectory.trajectory.get(30)?, d.episode.human.as_ref()?.get(30)?);
                Some((a.x - b.x).hypot(a.y - b.y))
            })
            .collect();
        e.iter().sum::<f64>() / e.len() as f64
    }

    /// The gate takes weights no worse than the current ones (the same weights: equal), and
    /// refuses weights that make the planner crawl; its figures are the plans' own L2.
    #[test]
    fn the_gate_refuses_worse_weights_and_takes_no_worse_ones() {
        let dir = scenarios::ngsim_dir();
        let validation: Vec<Demonstration> = crate::sources::load_dir_only(
            &dir,
            data::Split::Validation,
            data::MIN_FUTURE_S,
            Some(data::Split::Validation),
        )
        .unwrap()
        .into_iter()
        .step_by(4)
        .collect();
        assert!(validation.len() >= 20);
        let planner = Planner::new(crate::planner_config()).unwrap();
        let current = Weights::hand_set();
        let mut p = current.parameters().to_vec();
        p[SubCost::Progress.index()] = 1e-3;
        p[SubCost::Acceleration.index()] *= 0.01;
        p[SubCost::Headway.index()] *= 100.0;
        let crawl = Weights::from_parameters(current.layout(), &p).unwrap();
        let same = gate(&planner, &validation, &current, &current);
        assert!(same.accepted && same.current_l2_3s == same.candidate_l2_3s);
        let worse = gate(&planner, &validation, &current, &crawl);
        let (a, b) = (mean_l2_3s(&planner, &validation, &current), mean_l2_3s(&planner, &validation, &crawl));
        assert!(
            (worse.current_l2_3s - a).abs() < 1e-9 && (worse.candidate_l2_3s - b).abs() < 1e-9,
            "{worse:?} vs {a} {b}"
        );
        assert!(b > a, "the crawling weights are worse: {a:.2} → {b:.2} m");
        assert!(!worse.accepted, "{worse:?}");
    }
}
