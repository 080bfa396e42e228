//! Demonstrations from the service's episode log: the requests of one stream (a vehicle driven
//! through the service in shadow mode by `planner-client replay`, each request's ego state the
//! recorded human's then) are a drive; the snapshot of a request and the ego states of the
//! stream's following requests are a demonstration, its human trajectory the later ego states.
//!
//! Only the ego state of every request is kept, and the whole snapshot only of the requests a
//! demonstration starts at (a log of a whole split is tens of gigabytes of snapshots in memory
//! otherwise). Start times follow the XML importer's: from the stream's step
//! [`scenarios::commonroad::START`], every [`crate::data::EVERY_S`].

use std::collections::BTreeMap;
use std::path::Path;

use ipc_types::{Behaviour, EgoState, MAX_PREDICTION_STEPS, Snapshot};
use planner::path::ReferencePath;
use scenarios::Episode;
use service::log::{LogReader, Position, Record};

use crate::data::{Demonstration, EVERY_S, Split};

const STEP_S: f64 = 0.1;

#[derive(Default)]
struct Stream {
    first: u64,
    last: u64,
    /// Ego states from `first`, one per step (a gap ends the stream's usable part).
    egos: Vec<EgoState>,
    /// Snapshots where demonstrations start, by step.
    starts: BTreeMap<u64, Box<Snapshot>>,
    gap: bool,
}

/// Builds demonstrations from log records as they come (whole drives or a growing log).
#[derive(Default)]
pub struct Builder {
    streams: BTreeMap<u64, Stream>,
    /// Records ignored: a step not after the stream's last (a drive sent again).
    pub ignored: u64,
}

impl Builder {
    /// Takes one record in.
    pub fn push(&mut self, r: &Record) {
        let seq = r.snapshot.sequence;
        let st = self.streams.entry(r.header.stream).or_insert_with(|| Stream {
            first: seq,
            last: seq,
            ..Default::default()
        });
        if !st.egos.is_empty() && seq <= st.last {
            self.ignored += 1;
            return;
        }
        if !st.egos.is_empty() && seq != st.last + 1 {
            st.gap = true;
        }
        st.last = seq;
        if st.gap {
            return;
        }
        st.egos.push(r.snapshot.ego);
        let every = (EVERY_S / STEP_S).round() as u64;
        let k = seq - st.first;
        let start = scenarios::commonroad::START as u64;
        if k >= start && (k - start).is_multiple_of(every) {
            st.starts.insert(seq, r.snapshot.clone());
        }
    }

    /// The demonstrations whose `min_future_s` of human future has arrived (each once).
    pub fn ready(&mut self, min_future_s: f64) -> Vec<Demonstration> {
        let need = (min_future_s / STEP_S).round() as u64;
        let mut out = Vec::new();
        for (&stream, st) in &mut self.streams {
            let have_to = st.first + st.egos.len() as u64; // exclusive
            let done: Vec<u64> = st.starts.keys().copied().filter(|&s| s + need < have_to).collect();
            for s in done {
                let Some(snap) = st.starts.remove(&s) else { continue };
                let from = (s - st.first) as usize;
                let human: Vec<EgoState> = st.egos[from..].iter().take(MAX_PREDICTION_STEPS).copied().collect();
                let human_behaviour = behaviour(&snap, &human);
                let episode = Episode {
                    name: format!("log/stream-{stream:x}@{s}"),
                    family: "log".into(),
                    snapshot: snap,
                    human: Some(human),
                    human_behaviour,
                    expected_behaviour: None,
                    recorded: None,
                };
                out.push(Demonstration { episode, split: Split::Train, vehicle: stream as u32, step: s as usize });
            }
        }
        out
    }

    /// Streams seen.
    pub fn streams(&self) -> usize {
        self.streams.len()
    }
}

/// The human's behaviour from the lane it ends in (nearest lane centre of the snapshot's).
fn behaviour(snap: &Snapshot, human: &[EgoState]) -> Option<Behaviour> {
    let end = human.last()?;
    let lanes = snap.lanes.as_slice();
    let (lane, _) = lanes
        .iter()
        .enumerate()
        .filter_map(|(i, l)| {
            let p = ReferencePath::from_polyline(l.centre.as_slice(), 1.0, 2.0).ok()?;
            let d = p.project(end.x, end.y, None).1.abs();
            (d <= l.width / 2.0 + 0.5).then_some((i, d))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let ego = lanes.get(snap.ego_lane as usize)?;
    if lane == snap.ego_lane as usize {
        Some(Behaviour::KeepLane)
    } else if ego.left_lane() == Some(lane) {
        Some(Behaviour::ChangeLeft)
    } else if ego.right_lane() == Some(lane) {
        Some(Behaviour::ChangeRight)
    } else {
        None
    }
}

/// Whether `dir` holds an episode log (segment files).
pub fn is_log(dir: &Path) -> bool {
    service::log::segments(dir).is_ok_and(|s| !s.is_empty())
}

/// Every demonstration of a whole log directory, and where reading stopped (a torn tail is
/// reported, not an error).
pub fn load(dir: &Path, min_future_s: f64) -> Result<(Vec<Demonstration>, Position), String> {
    let mut reader = LogReader::new(dir, Position::default());
    let mut b = Builder::default();
    while let Some(r) = reader.next_record().map_err(|e| format!("{}: {e}", dir.display()))? {
        b.push(&r);
    }
    for t in &reader.tails {
        eprintln!("{}: stopped at a torn or corrupt record ({}): {}", t.path.display(), t.at.offset, t.reason);
    }
    Ok((b.ready(min_future_s), reader.position()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenarios::commonroad::Recording;
    use service::log::RecordHeader;

    /// A vehicle replayed step by step (as `planner-client replay` does) gives the same
    /// demonstrations as the recording itself: the same snapshots, the same human futures, the
    /// same behaviour; a drive sent again is ignored, not doubled.
    #[test]
    fn a_replayed_drive_gives_the_recordings_demonstrations() {
        let rec = Recording::load(&scenarios::ngsim_files()[0]).unwrap();
        let xml = crate::data::demonstrations(&rec, Split::Train, 3.0);
        let mut b = Builder::default();
        // Three vehicles with demonstrations, and one too short to have any.
        let with: Vec<u32> = xml.iter().map(|d| d.vehicle).collect();
        let short = rec.vehicles().into_iter().find(|v| !with.contains(&v.0));
        let mut vehicles: Vec<(u32, usize)> =
            rec.vehicles().into_iter().filter(|v| with.contains(&v.0)).take(3).collect();
        vehicles.extend(short);
        for pass in 0..2 {
            for &(v, steps) in &vehicles {
                for step in 0..steps {
                    let Some(ep) = rec.episode(v, step) else { continue };
                    let header = RecordHeader { stream: u64::from(v), ..RecordHeader::default() };
                    b.push(&Record { header, snapshot: ep.snapshot, plan: ipc_types::Plan::new_boxed() });
                }
            }
            if pass == 0 {
                assert_eq!(b.ignored, 0);
            }
        }
        assert!(b.ignored > 0);
        let logged = b.ready(3.0);
        let expected: Vec<&Demonstration> = xml.iter().filter(|d| vehicles.iter().any(|v| v.0 == d.vehicle)).collect();
        assert!(expected.len() >= 3, "{} demonstrations", expected.len());
        assert_eq!(logged.len(), expected.len());
        for e in expected {
            let l = logged.iter().find(|l| l.vehicle == e.vehicle && l.step == e.step).unwrap();
            assert_eq!(*l.episode.snapshot, *e.episode.snapshot, "{}", e.episode.name);
            assert_eq!(l.episode.human, e.episode.human, "{}", e.episode.name);
            assert_eq!(l.episode.human_behaviour, e.episode.human_behaviour, "{}", e.episode.name);
        }
        assert!(b.ready(3.0).is_empty(), "each demonstration once");
    }
}
