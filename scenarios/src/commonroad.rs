//! CommonRoad 2018b XML → episodes.
//!
//! Lanelets are joined along `successor` links into lane chains; `adjacentLeft/Right` (same
//! driving direction) make them neighbours. Every dynamic obstacle with at least 3 s of recorded
//! future becomes the SDV of one episode, at its first recorded step: the other vehicles present
//! then become obstacles whose single prediction mode is their recorded future (an oracle
//! prediction), and its own future becomes the human trajectory. Every track's positions are
//! smoothed and its speed, acceleration, curvature and curvature rate estimated from them
//! ([`crate::smooth`]): the recordings' own speeds are differenced noise and they store no
//! curvature at all.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;
use std::sync::Arc;

use ipc_types::{
    Behaviour, EgoState, Lane, MAX_LANE_POINTS, MAX_LANES, MAX_OBSTACLES, MAX_PREDICTION_STEPS, NO_LANE, Obstacle,
    ObstacleClass, Point2, PredictedState, PredictionMode, Snapshot, SpeedZone,
};
use serde::Deserialize;

use crate::smooth::{self, Smoothed};
use crate::{Episode, RecordedFile, RecordedTrack, RecordedTraffic};

/// US-101 is posted at 65 mph.
pub const US101_SPEED_LIMIT: f64 = 65.0 * 0.44704;
/// Steps of recorded future a vehicle needs to become an episode (3 s).
pub const MIN_FUTURE_STEPS: usize = 30;
/// Lane centres start this far behind the SDV.
const LANE_BEHIND: f64 = 30.0;
/// The step `load` takes each vehicle at: a full smoothing window behind it, so its state is
/// estimated from both sides ([`crate::smooth::HALF_WINDOW`]).
pub const START: usize = smooth::HALF_WINDOW;

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("reading {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("parsing CommonRoad XML: {0}")]
    Xml(#[from] quick_xml::DeError),
    #[error("the scenario has no lanelets")]
    NoLanelets,
}

#[derive(Deserialize)]
struct XRoot {
    #[serde(rename = "lanelet", default)]
    lanelets: Vec<XLanelet>,
    #[serde(rename = "obstacle", default)]
    obstacles: Vec<XObstacle>,
}

#[derive(Deserialize)]
struct XLanelet {
    #[serde(rename = "@id")]
    id: i64,
    #[serde(rename = "leftBound")]
    left: XBound,
    #[serde(rename = "rightBound")]
    right: XBound,
    #[serde(default)]
    successor: Vec<XRef>,
    #[serde(default)]
    predecessor: Vec<XRef>,
    #[serde(rename = "adjacentLeft")]
    adjacent_left: Option<XAdj>,
    #[serde(rename = "adjacentRight")]
    adjacent_right: Option<XAdj>,
}

#[derive(Deserialize)]
struct XBound {
    #[serde(rename = "point", default)]
    points: Vec<XPoint>,
    #[serde(rename = "lineMarking")]
    line_marking: Option<String>,
}

#[derive(Deserialize, Clone, Copy)]
struct XPoint {
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct XRef {
    #[serde(rename = "@ref")]
    r: i64,
}

#[derive(Deserialize)]
struct XAdj {
    #[serde(rename = "@ref")]
    r: i64,
    #[serde(rename = "@drivingDir")]
    dir: Option<String>,
}

#[derive(Deserialize)]
struct XObstacle {
    #[serde(rename = "@id")]
    id: i64,
    role: Option<String>,
    #[serde(rename = "type")]
    kind: Option<String>,
    shape: XShape,
    #[serde(rename = "initialState")]
    initial: XState,
    trajectory: Option<XTrajectory>,
}

#[derive(Deserialize)]
struct XShape {
    rectangle: Option<XRect>,
}

#[derive(Deserialize)]
struct XRect {
    length: f64,
    width: f64,
}

#[derive(Deserialize)]
struct XState {
    position: XPosition,
    orientation: XExact,
    time: XExact,
    velocity: XExact,
    acceleration: Option<XExact>,
}

#[derive(Deserialize)]
struct XPosition {
    point: Option<XPoint>,
}

#[derive(Deserialize)]
struct XExact {
    exact: Option<f64>,
}

#[derive(Deserialize)]
struct XTrajectory {
    #[serde(rename = "state", default)]
    states: Vec<XState>,
}

/// A recorded state, smoothed, with its curvature, curvature rate and acceleration estimated
/// ([`crate::smooth`]).
type Recorded = Smoothed;

/// A recorded vehicle: states at consecutive steps from `t0`.
struct Track {
    id: u32,
    class: ObstacleClass,
    length: f64,
    width: f64,
    t0: i64,
    states: Vec<Recorded>,
}

impl Track {
    fn at(&self, t: i64) -> Option<&Recorded> {
        usize::try_from(t - self.t0).ok().and_then(|i| self.states.get(i))
    }
}

struct Chain {
    centre: Vec<Point2>,
    width: f64,
    lanelets: Vec<i64>,
    left_permitted: bool,
    right_permitted: bool,
}

/// A parsed recording: its lanes and every vehicle's track, from which the episode of any
/// vehicle at any of its recorded steps can be built ([`Recording::episode`]).
pub struct Recording {
    name: String,
    lanelets: Vec<XLanelet>,
    chains: Vec<Chain>,
    tracks: Vec<Track>,
    /// The same tracks as recorded, in the same order, for judging plans
    /// ([`crate::RecordedTraffic`]).
    recorded: Arc<RecordedFile>,
}

/// How far smoothing moved the recorded positions ([`Recording::smoothing_residuals`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residuals {
    pub states: usize,
    /// Root mean square distance, m.
    pub rms: f64,
    pub p99: f64,
    pub max: f64,
}

impl Residuals {
    /// Of a set of distances.
    pub fn of(mut d: Vec<f64>) -> Self {
        d.sort_by(f64::total_cmp);
        let n = d.len();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / n.max(1) as f64).sqrt();
        let p99 = d.get((n * 99 / 100).min(n.saturating_sub(1))).copied().unwrap_or(0.0);
        Residuals { states: n, rms, p99, max: d.last().copied().unwrap_or(0.0) }
    }
}

impl Recording {
    /// The distance between each smoothed position and the recorded one, every state of every
    /// track: what smoothing changed (for the docs and the tests).
    pub fn smoothing_residuals(&self) -> Vec<f64> {
        let raw = self.recorded.tracks();
        let moved = |(t, r): (&Track, &RecordedTrack)| {
            t.states.iter().zip(&r.poses).map(|(s, p)| (s.x - p[0]).hypot(s.y - p[1])).collect::<Vec<_>>()
        };
        self.tracks.iter().zip(raw).flat_map(moved).collect()
    }

    /// Reads a `.xml` or `.xml.gz` file.
    pub fn load(path: &Path) -> Result<Self, ImportError> {
        let (text, stem) = read(path)?;
        Self::parse(&text, &stem)
    }

    /// Parses CommonRoad XML text.
    pub fn parse(xml: &str, name: &str) -> Result<Self, ImportError> {
        let root: XRoot = quick_xml::de::from_str(xml)?;
        if root.lanelets.is_empty() {
            return Err(ImportError::NoLanelets);
        }
        let chains = build_chains(&root.lanelets);
        let (tracks, raw): (Vec<Track>, Vec<RecordedTrack>) = root.obstacles.iter().filter_map(track).unzip();
        let recorded = Arc::new(RecordedFile::new(raw));
        Ok(Recording { name: name.to_string(), lanelets: root.lanelets, chains, tracks, recorded })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Every vehicle's id and how many consecutive steps of it are recorded.
    pub fn vehicles(&self) -> Vec<(u32, usize)> {
        self.tracks.iter().map(|t| (t.id, t.states.len())).collect()
    }

    /// The episode of `vehicle` at its recorded step `step` (0 is its first): the SDV in its
    /// recorded state then, the other vehicles present with their recorded futures, and its own
    /// recorded future (whatever is left of it) as the human's. `None` if there is no such step,
    /// or the SDV is on no lane.
    pub fn episode(&self, vehicle: u32, step: usize) -> Option<Episode> {
        let ego = self.tracks.iter().find(|t| t.id == vehicle)?;
        (step < ego.states.len()).then_some(())?;
        episode_at(ego, step, self)
    }
}

fn read(path: &Path) -> Result<(String, String), ImportError> {
    let io = |source| ImportError::Io { path: path.display().to_string(), source };
    let bytes = std::fs::read(path).map_err(io)?;
    let text = if path.extension().is_some_and(|e| e == "gz") {
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..]).read_to_string(&mut s).map_err(io)?;
        s
    } else {
        String::from_utf8_lossy(&bytes).into_owned()
    };
    let stem =
        path.file_name().map(|n| n.to_string_lossy().replace(".xml.gz", "").replace(".xml", "")).unwrap_or_default();
    Ok((text, stem))
}

/// Loads a `.xml` or `.xml.gz` file: one episode per vehicle with at least 3 s of recorded
/// future, at its first recorded step.
pub fn load(path: &Path) -> Result<Vec<Episode>, ImportError> {
    let (text, stem) = read(path)?;
    parse(&text, &stem)
}

/// Parses CommonRoad XML text into one episode per vehicle with enough recorded future.
pub fn parse(xml: &str, name: &str) -> Result<Vec<Episode>, ImportError> {
    let rec = Recording::parse(xml, name)?;
    let mut out = Vec::new();
    for ego in &rec.tracks {
        if ego.states.len() < START + MIN_FUTURE_STEPS + 1 {
            continue;
        }
        if let Some(ep) = episode_at(ego, START, &rec) {
            out.push(ep);
        }
    }
    Ok(out)
}

/// A vehicle's smoothed track and, beside it, its poses as recorded.
fn track(o: &XObstacle) -> Option<(Track, RecordedTrack)> {
    if o.role.as_deref().is_some_and(|r| r != "dynamic") {
        return None;
    }
    let rect = o.shape.rectangle.as_ref()?;
    let class = match o.kind.as_deref() {
        Some("car" | "truck" | "bus" | "priorityVehicle") => ObstacleClass::Vehicle,
        Some("pedestrian") => ObstacleClass::Pedestrian,
        Some("bicycle" | "motorcycle") => ObstacleClass::Cyclist,
        _ => ObstacleClass::Unknown,
    };
    // Position and heading as recorded (speed and acceleration are estimated from the
    // positions, as are curvature and its rate, which CommonRoad does not store).
    let conv = |s: &XState| -> Option<(i64, [f64; 3])> {
        let p = s.position.point?;
        let vals = [p.x, p.y, s.orientation.exact?];
        vals.iter().all(|v| v.is_finite()).then_some((s.time.exact? as i64, vals))
    };
    let (t0, first) = conv(&o.initial)?;
    let mut raw = vec![first];
    for s in o.trajectory.iter().flat_map(|t| &t.states) {
        let Some((t, v)) = conv(s) else { break };
        // Keep only the consecutive run from t0: a gap ends the track.
        if t != t0 + raw.len() as i64 {
            break;
        }
        raw.push(v);
    }
    let column = |k: usize| raw.iter().map(|r| r[k]).collect::<Vec<f64>>();
    let states = smooth::smooth(&column(0), &column(1), &column(2), STEP);
    let id = u32::try_from(o.id).unwrap_or(0);
    let (length, width) = (rect.length, rect.width);
    Some((Track { id, class, length, width, t0, states }, RecordedTrack { id, length, width, t0, poses: raw }))
}

fn build_chains(lanelets: &[XLanelet]) -> Vec<Chain> {
    let by_id: HashMap<i64, &XLanelet> = lanelets.iter().map(|l| (l.id, l)).collect();
    let mut chains = Vec::new();
    for l in lanelets {
        // Start a chain at each lanelet without a predecessor in this file.
        if l.predecessor.iter().any(|p| by_id.contains_key(&p.r)) {
            continue;
        }
        let mut ids = vec![l.id];
        let mut cur = l;
        while let Some(next) = cur.successor.iter().find_map(|s| by_id.get(&s.r)) {
            if ids.contains(&next.id) {
                break;
            }
            ids.push(next.id);
            cur = next;
        }
        let mut centre: Vec<Point2> = Vec::new();
        let mut widths = Vec::new();
        let mut left_permitted = true;
        let mut right_permitted = true;
        for id in &ids {
            let ll = by_id[id];
            let (lp, rp) = (&ll.left.points, &ll.right.points);
            let n = lp.len().max(rp.len()).max(2);
            for k in 0..n {
                let f = k as f64 / (n - 1) as f64;
                let (a, b) = (sample(lp, f), sample(rp, f));
                let c = Point2 { x: (a.x + b.x) / 2.0, y: (a.y + b.y) / 2.0 };
                widths.push((a.x - b.x).hypot(a.y - b.y));
                if centre.last().is_none_or(|p| (p.x - c.x).hypot(p.y - c.y) > 0.05) {
                    centre.push(c);
                }
            }
            left_permitted &= ll.left.line_marking.as_deref() != Some("solid");
            right_permitted &= ll.right.line_marking.as_deref() != Some("solid");
        }
        let width = if widths.is_empty() { 3.5 } else { widths.iter().sum::<f64>() / widths.len() as f64 };
        chains.push(Chain { centre, width, lanelets: ids, left_permitted, right_permitted });
    }
    chains
}

/// A point at fraction `f` of a polyline's length.
fn sample(p: &[XPoint], f: f64) -> XPoint {
    if p.len() < 2 {
        return p.first().copied().unwrap_or(XPoint { x: 0.0, y: 0.0 });
    }
    let total: f64 = p.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
    let mut target = f * total;
    for w in p.windows(2) {
        let len = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        if len <= 0.0 {
            continue; // a repeated point
        }
        if target <= len {
            let u = target / len;
            return XPoint { x: w[0].x + u * (w[1].x - w[0].x), y: w[0].y + u * (w[1].y - w[0].y) };
        }
        target -= len;
    }
    p[p.len() - 1]
}

/// Nearest-point projection on a polyline: (arc length, signed lateral offset, left positive).
fn project(poly: &[Point2], x: f64, y: f64) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    let mut acc = 0.0;
    for w in poly.windows(2) {
        let (ex, ey) = (w[1].x - w[0].x, w[1].y - w[0].y);
        let len2 = ex * ex + ey * ey;
        let len = len2.sqrt();
        if len2 <= 0.0 {
            continue;
        }
        let u = (((x - w[0].x) * ex + (y - w[0].y) * ey) / len2).clamp(0.0, 1.0);
        let (px, py) = (w[0].x + u * ex, w[0].y + u * ey);
        let dist = (x - px).hypot(y - py);
        if dist < best.0 {
            let side = ex * (y - w[0].y) - ey * (x - w[0].x);
            best = (dist, acc + u * len, dist.copysign(side));
        }
        acc += len;
    }
    (best.1, best.2)
}

fn length(poly: &[Point2]) -> f64 {
    poly.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum()
}

/// The chain whose centre is nearest to `(x, y)`, within its half width plus a metre.
fn lane_of(chains: &[Chain], x: f64, y: f64) -> Option<usize> {
    chains
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (s, d) = project(&c.centre, x, y);
            let inside = s > 0.0 && s < length(&c.centre);
            (i, d.abs(), inside, c.width)
        })
        .filter(|&(_, d, inside, w)| inside && d <= w / 2.0 + 1.0)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, ..)| i)
}

/// The part of a polyline from arc length `from`, resampled to fit the lane capacity.
fn trimmed(poly: &[Point2], from: f64) -> Vec<Point2> {
    let total = length(poly);
    let from = from.clamp(0.0, total);
    let span = total - from;
    let n = ((span / 1.0) as usize).clamp(1, MAX_LANE_POINTS - 1);
    let pts: Vec<XPoint> = poly.iter().map(|p| XPoint { x: p.x, y: p.y }).collect();
    (0..=n)
        .map(|k| {
            let p = sample(&pts, (from + span * k as f64 / n as f64) / total);
            Point2 { x: p.x, y: p.y }
        })
        .collect()
}

/// The recordings' step, s.
const STEP: f64 = 0.1;

/// The episode of `ego` at its recorded step `start`.
fn episode_at(ego: &Track, start: usize, rec: &Recording) -> Option<Episode> {
    let name = &rec.name;
    let (tracks, chains, lanelets) = (&rec.tracks[..], &rec.chains[..], &rec.lanelets[..]);
    let me = *ego.states.get(start)?;
    let (x, y, theta) = (me.x, me.y, me.theta);
    let t_now = ego.t0 + start as i64;
    let lane_idx = lane_of(chains, x, y)?;
    // Keep at most MAX_LANES chains: the ego's and the nearest others.
    let mut order: Vec<usize> = (0..chains.len()).collect();
    order.sort_by(|&i, &j| {
        let di = project(&chains[i].centre, x, y).1.abs();
        let dj = project(&chains[j].centre, x, y).1.abs();
        di.total_cmp(&dj)
    });
    order.truncate(MAX_LANES);
    let index_of = |chain: usize| order.iter().position(|&c| c == chain);
    let heading = (theta.cos(), theta.sin());
    let reach =
        |c: &Chain| c.centre.last().map_or(f64::NEG_INFINITY, |p| (p.x - x) * heading.0 + (p.y - y) * heading.1);
    let farthest = order.iter().map(|&c| reach(&chains[c])).fold(f64::NEG_INFINITY, f64::max);
    let by_id: HashMap<i64, &XLanelet> = lanelets.iter().map(|l| (l.id, l)).collect();
    let neighbour = |c: &Chain, left: bool| -> Option<usize> {
        c.lanelets.iter().find_map(|id| {
            let l = by_id.get(id)?;
            let adj = if left { l.adjacent_left.as_ref() } else { l.adjacent_right.as_ref() }?;
            if adj.dir.as_deref().is_some_and(|d| d != "same") {
                return None;
            }
            let target = chains.iter().position(|ch| ch.lanelets.contains(&adj.r))?;
            index_of(target)
        })
    };

    let mut snap = Snapshot::new_boxed();
    for &ci in &order {
        let c = &chains[ci];
        let (s_ego, _) = project(&c.centre, x, y);
        let centre = trimmed(&c.centre, s_ego - LANE_BEHIND);
        let mut lane = Lane { width: c.width, ..Lane::default() };
        for p in &centre {
            let _ = lane.centre.push(*p);
        }
        let _ = lane.speed_zones.push(SpeedZone { s_start: 0.0, limit: US101_SPEED_LIMIT });
        lane.left = neighbour(c, true).map_or(NO_LANE, |i| i as u8);
        lane.right = neighbour(c, false).map_or(NO_LANE, |i| i as u8);
        lane.change_left_permitted = u8::from(c.left_permitted && lane.left != NO_LANE);
        lane.change_right_permitted = u8::from(c.right_permitted && lane.right != NO_LANE);
        lane.on_route = 1;
        // A chain that stops well short of the others ends (a merge); the map's edge is not an end.
        if reach(c) < farthest - 30.0 {
            lane.ends = 1;
            lane.distance_to_end = (length(&c.centre) - s_ego).max(0.0);
        }
        let _ = snap.lanes.push(lane);
    }
    snap.ego_lane = index_of(lane_idx)? as u8;
    snap.ego = me;
    snap.ego_length = ego.length;
    snap.ego_width = ego.width;
    snap.sequence = t_now as u64;

    let mut others: Vec<(f64, &Track)> = tracks
        .iter()
        .filter(|t| t.id != ego.id)
        .filter_map(|t| t.at(t_now).map(|s| ((s.x - x).hypot(s.y - y), t)))
        .collect();
    others.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.id.cmp(&b.1.id)));
    for (_, t) in others.into_iter().take(MAX_OBSTACLES) {
        let mut mode = PredictionMode { probability: 1.0, ..PredictionMode::default() };
        for k in 0..MAX_PREDICTION_STEPS as i64 {
            let Some(o) = t.at(t_now + k) else { break };
            let _ = mode.states.push(PredictedState { x: o.x, y: o.y, theta: o.theta, v: o.v });
        }
        let mut ob =
            Obstacle { id: t.id, class: t.class.code(), length: t.length, width: t.width, ..Obstacle::default() };
        let _ = ob.modes.push(mode);
        let _ = snap.obstacles.push(ob);
    }

    let human: Vec<EgoState> = ego.states[start..].iter().take(MAX_PREDICTION_STEPS).copied().collect();
    let behaviour = human.last().and_then(|h| {
        let end = lane_of(chains, h.x, h.y)?;
        let end = index_of(end)?;
        let lane = &snap.lanes.as_slice()[snap.ego_lane as usize];
        Some(if end == snap.ego_lane as usize {
            Behaviour::KeepLane
        } else if lane.left_lane() == Some(end) {
            Behaviour::ChangeLeft
        } else if lane.right_lane() == Some(end) {
            Behaviour::ChangeRight
        } else {
            return None;
        })
    });
    Some(Episode {
        name: if start == 0 {
            format!("{name}/vehicle-{}", ego.id)
        } else {
            format!("{name}/vehicle-{}@{start}", ego.id)
        },
        family: "ngsim".into(),
        snapshot: snap,
        human: Some(human),
        human_behaviour: behaviour,
        expected_behaviour: None,
        recorded: Some(RecordedTraffic { file: Arc::clone(&rec.recorded), ego: ego.id, time_step: t_now }),
    })
}
