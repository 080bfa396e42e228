//! Learned weight files: the planner's weight file (`layout`, `version`, `weights`: what
//! `planner --weights`, `planner-service --weights` and `planner-client push` read, which
//! ignore the rest) plus a `learned` record — the data it came from, the settings, the epoch
//! and its validation figures — and a `checksum` (CRC32 of the weight file's own text), which
//! a resumed run checks.

use std::path::Path;

use planner::Weights;
use serde_json::{Value, json};

use crate::train::{Epoch, Objective, Resume, Settings};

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
    /// Every epoch's figures so far (for the training curve).
    pub history: Vec<Epoch>,
}

fn checksum(weights_json: &str) -> String {
    format!("{:08x}", crc32fast::hash(weights_json.as_bytes()))
}

/// The file for `w` after the last epoch of `history` (with the optimiser's state `r`, to
/// resume from).
pub fn to_json(
    w: &Weights,
    s: &Settings,
    history: &[Epoch],
    r: &Resume,
    sources: &[String],
    train_examples: usize,
) -> String {
    let base = w.to_json();
    let mut doc: Value = serde_json::from_str(&base).unwrap_or(Value::Null);
    if let Value::Object(m) = &mut doc {
        m.insert(
            "learned".into(),
            json!({
                "by": "planner-learner",
                "data": sources,
                "train_examples": train_examples,
                "settings": s,
                "epoch": r.epoch,
                "validation": history.last().map(|e| &e.validation),
                "history": history,
                "optimiser_rms": r.rms,
            }),
        );
        m.insert("checksum".into(), Value::from(checksum(&base)));
    }
    serde_json::to_string_pretty(&doc).unwrap_or(base)
}

/// Reads a checkpoint, checking its checksum.
pub fn checkpoint(text: &str) -> Result<Checkpoint, CheckpointError> {
    let weights = Weights::from_json(text)?;
    let doc: Value = serde_json::from_str(text)?;
    let learned = doc.get("learned").ok_or(CheckpointError::NotLearned)?;
    if doc.get("checksum").and_then(Value::as_str) != Some(checksum(&weights.to_json()).as_str()) {
        return Err(CheckpointError::Checksum);
    }
    let epoch = learned.get("epoch").and_then(Value::as_u64).ok_or(CheckpointError::NotLearned)? as usize;
    let s: Settings = serde_json::from_value(learned.get("settings").cloned().unwrap_or(Value::Null))?;
    let rms: Vec<f64> = serde_json::from_value(learned.get("optimiser_rms").cloned().unwrap_or(Value::Null))?;
    let history: Vec<Epoch> = serde_json::from_value(learned.get("history").cloned().unwrap_or(Value::Null))?;
    Ok(Checkpoint { weights, resume: Resume { epoch, rms }, objective: s.objective, history })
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
