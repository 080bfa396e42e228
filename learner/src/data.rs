//! Demonstrations: episodes of recorded human driving, the split they belong to, and what the
//! learner compares against (the human's states over the learning horizon).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use scenarios::Episode;
use scenarios::commonroad::{self, Recording};

/// Seconds between the start times of one vehicle's episodes.
pub const EVERY_S: f64 = 1.0;
/// Recorded future an episode needs to be evaluated (metrics go to 3 s).
pub const MIN_FUTURE_S: f64 = 3.0;
/// The learning horizon, s: long enough for a lane change to complete and for the cost-to-go
/// of most manoeuvres to show, short enough that most recorded windows (6.7–8.1 s) still give
/// several start times per vehicle with that much recorded future.
pub const HORIZON_S: f64 = 5.0;
const STEP_S: f64 = 0.1;

/// Which side of the split a file is on.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
pub enum Split {
    Train,
    Validation,
    Test,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

/// The fixed split by overlap group (files that share any vehicle form one group, and a group
/// is never on two sides). G1 holds 18 of the 25 files; the other groups are single maps.
/// Test: G6 (map 2: 40 vehicles, 10.5 s, 10 lane changes, the largest other group). Validation:
/// G4 (map 11) and G11 (map 8). Train: G1 and the 3-second maps (G7–G10), which give few
/// episodes of their own.
pub fn split_of_group(group: &str) -> Split {
    match group {
        "G6" => Split::Test,
        "G4" | "G11" => Split::Validation,
        _ => Split::Train,
    }
}

/// `MANIFEST.csv` of a data directory: file stem → overlap group.
pub fn groups(dir: &Path) -> Result<BTreeMap<String, String>, String> {
    let path = dir.join("MANIFEST.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col =
        |name: &str| header.iter().position(|h| *h == name).ok_or(format!("{}: no `{name}` column", path.display()));
    let (file, group) = (col("file")?, col("overlap_group")?);
    let mut out = BTreeMap::new();
    for l in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = l.split(',').collect();
        let (Some(name), Some(g)) = (f.get(file), f.get(group)) else {
            return Err(format!("{}: short line `{l}`", path.display()));
        };
        out.insert(name.trim_end_matches(".gz").trim_end_matches(".xml").to_string(), g.to_string());
    }
    Ok(out)
}

/// One demonstration: an episode (the SDV where the human was, the others with their recorded
/// futures) and the human's own recorded states from then on.
#[derive(Debug, Clone)]
pub struct Demonstration {
    pub episode: Episode,
    pub split: Split,
    /// The vehicle and its recorded step.
    pub vehicle: u32,
    pub step: usize,
}

impl Demonstration {
    /// Seconds of the human's recorded future (state 0 is now).
    pub fn future_s(&self) -> f64 {
        self.episode.human.as_ref().map_or(0.0, |h| (h.len().saturating_sub(1)) as f64 * STEP_S)
    }
}

/// Every demonstration of a recording: each vehicle at start times [`EVERY_S`] apart, from
/// its step [`commonroad::START`] (a full smoothing window behind it, so its state is estimated
/// from both sides) while it has at least `min_future_s` of recorded future.
pub fn demonstrations(rec: &Recording, split: Split, min_future_s: f64) -> Vec<Demonstration> {
    let every = (EVERY_S / STEP_S).round() as usize;
    let need = (min_future_s / STEP_S).round() as usize;
    let mut out = Vec::new();
    for (vehicle, len) in rec.vehicles() {
        let mut step = commonroad::START;
        while step + need < len {
            if let Some(episode) = rec.episode(vehicle, step) {
                out.push(Demonstration { episode, split, vehicle, step });
            }
            step += every;
        }
    }
    out
}

/// The CommonRoad files of a directory (`.xml` and `.xml.gz`), sorted.
pub fn files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let s = p.to_string_lossy();
            s.ends_with(".xml") || s.ends_with(".xml.gz")
        })
        .collect();
    v.sort();
    Ok(v)
}

fn stem(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().replace(".xml.gz", "").replace(".xml", "")).unwrap_or_default()
}

/// Every demonstration of the CommonRoad files in `dir` with their split (from the directory's
/// `MANIFEST.csv`, or `default` for every file when there is none: a directory of other
/// recordings to evaluate on), reading only the files of split `only` when given.
pub fn load_recordings(
    dir: &Path,
    default: Split,
    min_future_s: f64,
    only: Option<Split>,
) -> Result<Vec<Demonstration>, String> {
    let groups = groups(dir).ok();
    let mut out = Vec::new();
    for f in files(dir)? {
        let split = groups.as_ref().and_then(|g| g.get(&stem(&f))).map_or(default, |g| split_of_group(g));
        if only.is_some_and(|s| s != split) {
            continue;
        }
        let rec = Recording::load(&f).map_err(|e| format!("{}: {e}", f.display()))?;
        out.extend(demonstrations(&rec, split, min_future_s));
    }
    Ok(out)
}
