//! Episodes: a world snapshot plus, where known, the human's future trajectory and behaviour.
//!
//! Two sources: [`synthetic`], a built-in suite of named scenario families deterministic from a
//! seed, and [`commonroad`], an importer for CommonRoad XML (the NGSIM US-101 recordings shipped
//! in `data/ngsim/`).

pub mod careful;
pub mod commonroad;
pub mod road;
pub mod smooth;
pub mod synthetic;

use std::path::PathBuf;
use std::sync::Arc;

use ipc_types::{Behaviour, EgoState, Snapshot};

#[derive(Debug, Clone)]
pub struct Episode {
    pub name: String,
    pub family: String,
    pub snapshot: Box<Snapshot>,
    /// The human's recorded states at 0.1 s from the snapshot (state 0 = now).
    pub human: Option<Vec<EgoState>>,
    /// The behaviour the human took over the recorded future.
    pub human_behaviour: Option<Behaviour>,
    /// What a careful driver does here (synthetic families only).
    pub expected_behaviour: Option<Behaviour>,
    /// The road users as recorded, where the episode comes from a recording: what a plan is
    /// judged against. The snapshot's obstacles are the planner's input, smoothed and cut to the
    /// nearest [`ipc_types::MAX_OBSTACLES`] present now; the recording keeps every vehicle of the
    /// file at its recorded positions, those that appear later too.
    pub recorded: Option<RecordedTraffic>,
}

/// One vehicle as the file records it: an oriented rectangle at consecutive steps from `t0`.
#[derive(Debug, Clone)]
pub struct RecordedTrack {
    pub id: u32,
    pub length: f64,
    pub width: f64,
    /// The file's time step of `poses[0]`.
    pub t0: i64,
    /// `[x, y, θ]` of the rectangle's centre, as recorded (not smoothed).
    pub poses: Vec<[f64; 3]>,
}

impl RecordedTrack {
    /// The recorded pose at the file's time step `t`.
    pub fn at(&self, t: i64) -> Option<[f64; 3]> {
        usize::try_from(t - self.t0).ok().and_then(|i| self.poses.get(i)).copied()
    }
}

/// Every vehicle of one file as recorded, indexed by time step so that the road users present at
/// a step are found without scanning the whole file (a US-101 file holds hundreds of tracks, a
/// step a few dozen of them). Shared by all episodes of the file.
#[derive(Debug, Clone, Default)]
pub struct RecordedFile {
    tracks: Vec<RecordedTrack>,
    /// The file's first time step.
    t_first: i64,
    /// `present[starts[i]..starts[i + 1]]`: the tracks recorded at step `t_first + i`.
    starts: Vec<usize>,
    present: Vec<u32>,
}

impl RecordedFile {
    pub fn new(tracks: Vec<RecordedTrack>) -> Self {
        let span = |t: &RecordedTrack| (t.t0, t.t0 + t.poses.len() as i64);
        let t_first = tracks.iter().map(|t| span(t).0).min().unwrap_or(0);
        let t_end = tracks.iter().map(|t| span(t).1).max().unwrap_or(0).max(t_first);
        let steps = usize::try_from(t_end - t_first).unwrap_or(0);
        let mut per_step = vec![Vec::new(); steps];
        for (i, t) in tracks.iter().enumerate() {
            let (a, b) = span(t);
            for list in &mut per_step[(a - t_first) as usize..(b - t_first) as usize] {
                list.push(i as u32);
            }
        }
        let mut starts = Vec::with_capacity(steps + 1);
        starts.push(0);
        let mut present = Vec::new();
        for list in per_step {
            present.extend(list);
            starts.push(present.len());
        }
        RecordedFile { tracks, t_first, starts, present }
    }

    pub fn tracks(&self) -> &[RecordedTrack] {
        &self.tracks
    }

    /// The tracks recorded at the file's time step `t`, in file order.
    pub fn at(&self, t: i64) -> impl Iterator<Item = &RecordedTrack> + '_ {
        let i = usize::try_from(t - self.t_first).ok().filter(|&i| i + 1 < self.starts.len());
        let ids = i.map_or(&[][..], |i| &self.present[self.starts[i]..self.starts[i + 1]]);
        ids.iter().map(|&k| &self.tracks[k as usize])
    }
}

/// The traffic of an episode as recorded: every track of its file but the SDV's own, read at the
/// episode's time step plus `k` (0.1 s steps).
#[derive(Debug, Clone)]
pub struct RecordedTraffic {
    pub file: Arc<RecordedFile>,
    /// The SDV's own track, left out.
    pub ego: u32,
    /// The file's time step of the snapshot.
    pub time_step: i64,
}

impl RecordedTraffic {
    /// Every other road user at `k` steps from now: `(pose, length, width)`.
    pub fn at(&self, k: usize) -> impl Iterator<Item = ([f64; 3], f64, f64)> + '_ {
        let t = self.time_step + k as i64;
        self.file.at(t).filter(move |tr| tr.id != self.ego).filter_map(move |tr| Some((tr.at(t)?, tr.length, tr.width)))
    }
}

/// The episode a user names: a built-in family (with `seed`), or a CommonRoad file and, in it,
/// `episode` — an index, or the vehicle as episodes name it (`vehicle-476`). The error says what
/// was wrong, for a command line.
pub fn find(scenario: &str, seed: u64, episode: &str) -> Result<Episode, String> {
    if let Some(ep) = synthetic::family(scenario, seed) {
        return Ok(ep);
    }
    let path = std::path::Path::new(scenario);
    if !path.exists() {
        return Err(format!(
            "`{scenario}` is neither a built-in family ({}) nor a file",
            synthetic::FAMILIES.join(", ")
        ));
    }
    if let Some(rest) = episode.strip_prefix("vehicle-") {
        // `vehicle-ID` (at the step `load` takes it, `commonroad::START`) or `vehicle-ID@STEP`.
        let (id, step) = rest.split_once('@').map_or((rest, None), |(i, s)| (i, Some(s)));
        let bad = || format!("--episode {episode}: `vehicle-ID` or `vehicle-ID@STEP`");
        let id: u32 = id.parse().map_err(|_| bad())?;
        let step = match step {
            Some(s) => s.parse::<usize>().map_err(|_| bad())?,
            None => commonroad::START,
        };
        let rec = commonroad::Recording::load(path).map_err(|e| e.to_string())?;
        return rec.episode(id, step).ok_or_else(|| format!("{scenario} has no episode for {episode}"));
    }
    let eps = commonroad::load(path).map_err(|e| e.to_string())?;
    let n = eps.len();
    match episode.parse::<usize>() {
        Ok(i) => {
            eps.into_iter().nth(i).ok_or_else(|| format!("{scenario} has {n} episodes; --episode {i} is out of range"))
        }
        Err(_) => Err(format!("--episode {episode}: an index below {n} or `vehicle-ID`")),
    }
}

/// The NGSIM files shipped with the repository.
pub fn ngsim_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join("ngsim")
}

/// Sorted `.xml.gz` files of [`ngsim_dir`].
pub fn ngsim_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(ngsim_dir())
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.to_string_lossy().ends_with(".xml.gz")).collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// SplitMix64: a tiny, well-known deterministic generator, so that a seed means the same
/// scenario on every platform and version.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The index finds at each step exactly the tracks a scan of every track finds, gaps between
    /// tracks and steps outside the file included.
    #[test]
    fn the_step_index_finds_what_a_scan_finds() {
        let track = |id: u32, t0: i64, n: usize| RecordedTrack {
            id,
            length: 4.0,
            width: 2.0,
            t0,
            poses: (0..n).map(|k| [k as f64, id as f64, 0.0]).collect(),
        };
        let tracks = vec![track(7, 10, 5), track(3, 12, 1), track(9, 20, 4), track(4, 8, 0), track(5, 11, 9)];
        let file = RecordedFile::new(tracks.clone());
        let mut seen = 0;
        for t in 0..30 {
            let by_index: Vec<(u32, [f64; 3])> =
                file.at(t).map(|tr| (tr.id, tr.at(t).unwrap_or([f64::NAN; 3]))).collect();
            let by_scan: Vec<(u32, [f64; 3])> = tracks.iter().filter_map(|tr| Some((tr.id, tr.at(t)?))).collect();
            assert_eq!(by_index, by_scan, "step {t}");
            seen += by_scan.len();
        }
        assert_eq!(seen, 5 + 1 + 4 + 9, "every recorded pose is found once");
        assert_eq!(RecordedFile::new(Vec::new()).at(0).count(), 0);
    }
}
