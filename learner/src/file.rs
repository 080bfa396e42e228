//! Learned weight files: the planner's weight file (`layout`, `version`, `weights`: what
//! `planner --weights`, `planner-service --weights` and `planner-client push` read, which
//! ignore the rest) plus a `learned` record — the data it came from, the settings, the epoch
//! and its validation figures — and a `checksum` (CRC32 of the weight file's own text and of
//! the latest weights), which a resumed run checks.
//!
//! The planner's weights are the selected epoch's (the best on the validation split so far);
//! `learned.latest` holds the last epoch's, which a resumed run continues from, when they
//! differ.

use std::path::Path;

use planner::Weights;
use serde_json::{Value, json};

use crate::train::{Epoch, Objective, Resume, Settings, Stages};

/// Why a file is not a usable checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("not a weight file: {0}")]
    Weights(#[from] planner::weights_file::WeightsFileError),
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("no `learned` record: not written by planner-learner")]
    NotLearned,
    #[error("checksum mismatch: the file was changed or is torn")]
    Checksum,
}

/// A checkpoint read back.
pub struct Checkpoint {
    pub weights: Weights,
    pub resume: Resume,
    pub objective: Objective,
    /// The planner its epochs were validated with.
    pub validated_with: Stages,
    /// Every epoch's figures so far (for the training curve).
    pub history: Vec<Epoch>,
    /// The selected epoch and its weights (the file's planner weights), if one was recorded.
    pub selected: Option<(usize, Weights)>,
}

fn checksum(weights_json: &str, latest_json: &str) -> String {
    let mut h = crc32fast::Hasher::new();
    h.update(weights_json.as_bytes());
    h.update(latest_json.as_bytes());
    format!("{:08x}", h.finalize())
}

/// The file after the last epoch of `history`: `latest` its weights (with the optimiser's
/// state `r`, to resume from), `selected` the epoch whose weights the file serves (`latest`'s
/// when `None`).
pub fn to_json(
    latest: &Weights,
    selected: Option<(usize, &Weights)>,
    s: &Settings,
    history: &[Epoch],
    r: &Resume,
    sources: &[String],
    train_examples: usize,
) -> String {
    let (epoch, served) = selected.unwrap_or((r.epoch, latest));
    let base = served.to_json();
    let latest_json = if epoch == r.epoch { String::new() } else { latest.to_json() };
    let mut doc: Value = serde_json::from_str(&base).unwrap_or(Value::Null);
    if let Value::Object(m) = &mut doc {
        let mut learned = json!({
            "by": "planner-learner",
            "data": sources,
            "train_examples": train_examples,
            "settings": s,
            "epoch": r.epoch,
            "selected_epoch": epoch,
            "validation": history.iter().find(|e| e.epoch == epoch).map(|e| &e.validation),
            "history": history,
            "optimiser_rms": r.rms,
        });
        if !latest_json.is_empty()
            && let (Value::Object(l), Ok(v)) = (&mut learned, serde_json::from_str::<Value>(&latest_json))
        {
            l.insert("latest".into(), v);
        }
        m.insert("learned".into(), learned);
        m.insert("checksum".into(), Value::from(checksum(&base, &latest_json)));
    }
    serde_json::to_string_pretty(&doc).unwrap_or(base)
}

/// Reads a checkpoint, checking its checksum.
pub fn checkpoint(text: &str) -> Result<Checkpoint, CheckpointError> {
    let served = Weights::from_json(text)?;
    let doc: Value = serde_json::from_str(text)?;
    let learned = doc.get("learned").ok_or(CheckpointError::NotLearned)?;
    let latest = match learned.get("latest") {
        Some(v) => Some(Weights::from_json(&v.to_string())?),
        None => None,
    };
    let latest_json = latest.as_ref().map(Weights::to_json).unwrap_or_default();
    if doc.get("checksum").and_then(Value::as_str) != Some(checksum(&served.to_json(), &latest_json).as_str()) {
        return Err(CheckpointError::Checksum);
    }
    let epoch = learned.get("epoch").and_then(Value::as_u64).ok_or(CheckpointError::NotLearned)? as usize;
    let selected = learned.get("selected_epoch").and_then(Value::as_u64).map(|e| (e as usize, served.clone()));
    let weights = latest.unwrap_or(served);
    let s: Settings = serde_json::from_value(learned.get("settings").cloned().unwrap_or(Value::Null))?;
    let rms: Vec<f64> = serde_json::from_value(learned.get("optimiser_rms").cloned().unwrap_or(Value::Null))?;
    let history: Vec<Epoch> = serde_json::from_value(learned.get("history").cloned().unwrap_or(Value::Null))?;
    Ok(Checkpoint {
        weights,
        resume: Resume { epoch, rms },
        objective: s.objective,
        validated_with: s.validated_with(),
        history,
        selected,
    })
}

/// Writes `text` to `path` so that a reader sees the old file or the new one, never half.
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    let tmp = path.with_extension("json.tmp");
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file that serves an earlier epoch's weights gives the planner those, gives a resumed
    /// run the latest ones, and its checksum covers both.
    #[test]
    fn a_file_serves_the_selected_epoch_and_resumes_from_the_latest() {
        let selected = Weights::hand_set();
        let mut p = selected.parameters().to_vec();
        p[3] *= 2.0;
        let mut latest = Weights::from_parameters(selected.layout(), &p).unwrap();
        latest.version = 7;
        let r = Resume { epoch: 3, rms: vec![0.5; p.len()] };
        let text = to_json(&latest, Some((1, &selected)), &Settings::default(), &[], &r, &[], 0);
        assert_eq!(Weights::from_json(&text).unwrap().parameters(), selected.parameters());
        let c = checkpoint(&text).unwrap();
        assert_eq!(c.weights.parameters(), latest.parameters());
        assert_eq!(c.weights.version, 7);
        let (epoch, served) = c.selected.unwrap();
        assert_eq!((epoch, served.parameters()), (1, selected.parameters()));
        // The latest weights are under the checksum too.
        let v: Value = serde_json::from_str(&text).unwrap();
        let mut t = v.clone();
        t["learned"]["latest"]["weights"]["progress"] = Value::from(123.0);
        let tampered = serde_json::to_string(&t).unwrap();
        assert!(matches!(checkpoint(&tampered), Err(CheckpointError::Checksum)));
        // Without a selection the file is the latest's, as before.
        let plain = to_json(&latest, None, &Settings::default(), &[], &r, &[], 0);
        assert_eq!(checkpoint(&plain).unwrap().weights.parameters(), latest.parameters());
        assert!(serde_json::from_str::<Value>(&plain).unwrap()["learned"].get("latest").is_none());
    }

    /// The planner a run's epochs were validated with survives the file, so that a resumed
    /// run is refused when it would validate with another; files written before the setting
    /// existed read as validated by their objective.
    #[test]
    fn the_validating_planner_is_kept_and_old_files_read_by_their_objective() {
        let w = Weights::hand_set();
        let r = Resume { epoch: 0, rms: vec![0.0; w.parameters().len()] };
        for (objective, select, want) in [
            (Objective::MaxMargin, None, Stages::Behaviour),
            (Objective::MaxMargin, Some(Stages::Joint), Stages::Joint),
            (Objective::Joint, None, Stages::Joint),
            (Objective::Joint, Some(Stages::Behaviour), Stages::Behaviour),
        ] {
            let s = Settings { objective, select, ..Settings::default() };
            let c = checkpoint(&to_json(&w, None, &s, &[], &r, &[], 0)).unwrap();
            assert_eq!((c.objective, c.validated_with), (objective, want), "{objective:?} {select:?}");
        }
        // A file from before the setting: no `select` key at all.
        for (objective, want) in [(Objective::MaxMargin, Stages::Behaviour), (Objective::Joint, Stages::Joint)] {
            let s = Settings { objective, select: Some(Stages::Joint), ..Settings::default() };
            let mut v: Value = serde_json::from_str(&to_json(&w, None, &s, &[], &r, &[], 0)).unwrap();
            let settings = v["learned"]["settings"].as_object_mut().unwrap();
            assert!(settings.remove("select").is_some());
            assert_eq!(checkpoint(&v.to_string()).unwrap().validated_with, want, "{objective:?}");
        }
    }
}
