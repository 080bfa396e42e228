//! `Snapshot::validate`: one typed error for each way a snapshot can be malformed.

use crate::Bounded;
use crate::snapshot::*;

/// Shortest centre-line segment accepted, m: shorter ones are repeated points.
pub const MIN_SEGMENT_LENGTH: f64 = 1e-3;
/// Tolerance on the sum of an obstacle's mode probabilities.
pub const PROBABILITY_SUM_TOLERANCE: f64 = 1e-3;

/// Physical bounds: a finite value beyond them is refused as out of range rather than planned
/// with (a lane of 10¹² m would be resampled into more knots than memory holds; a speed of 10³⁰⁰
/// m/s overflows every profile). They are generous for any road.
///
/// Positions, arc lengths and distances: within ±1000 km of the map frame's origin.
pub const MAX_COORDINATE: f64 = 1e6;
/// Length of a lane's centre line, m.
pub const MAX_LANE_LENGTH: f64 = 10_000.0;
/// Speeds (the SDV's, obstacles', limits), m/s.
pub const MAX_SPEED: f64 = 100.0;
/// The SDV's acceleration, m/s², in magnitude.
pub const MAX_ACCELERATION: f64 = 50.0;
/// The SDV's curvature, 1/m, and curvature rate, 1/(m·s), in magnitude.
pub const MAX_CURVATURE: f64 = 10.0;
pub const MAX_CURVATURE_RATE: f64 = 100.0;
/// Headings, rad, in magnitude (any angle, wound a few times at most).
pub const MAX_HEADING: f64 = 100.0;
/// Lengths and widths of the SDV, obstacles and lanes, m.
pub const MAX_SIZE: f64 = 50.0;
/// A signal's time to change, s.
pub const MAX_TIME_TO_CHANGE: f64 = 1e6;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SnapshotError {
    #[error("layout version {got}, expected {expected}")]
    LayoutVersion { got: u32, expected: u32 },
    #[error("{field} is not finite")]
    NonFinite { field: String },
    #[error("{field}: count {count} exceeds capacity {capacity}")]
    OverCapacity { field: String, count: usize, capacity: usize },
    #[error("the snapshot has no lanes")]
    NoLanes,
    #[error("lane {lane} has {points} centre points; at least 2 are needed")]
    EmptyLane { lane: usize, points: usize },
    #[error("lane {lane} has zero length")]
    ZeroLengthLane { lane: usize },
    #[error("lane {lane}: centre polyline is not monotone at point {point} (repeated point or reversal)")]
    NonMonotoneLane { lane: usize, point: usize },
    #[error("{field}: unknown code {value}")]
    UnknownCode { field: String, value: u8 },
    #[error("{field} = {value} is out of range ({expected})")]
    OutOfRange { field: String, value: f64, expected: &'static str },
    #[error("{field} refers to lane {lane}, which does not exist")]
    BadLaneRef { field: String, lane: u8 },
    #[error("stop line {stop_line} refers to signal {signal}, which does not exist")]
    BadSignalRef { stop_line: usize, signal: u8 },
    #[error("obstacle {obstacle} has no prediction modes")]
    NoModes { obstacle: usize },
    #[error("obstacle {obstacle} mode {mode} has no states")]
    EmptyPrediction { obstacle: usize, mode: usize },
    #[error("obstacle {obstacle}: mode probabilities sum to {sum}, not 1")]
    ProbabilitySum { obstacle: usize, sum: f64 },
    #[error("crosswalk {crosswalk} has no area")]
    DegenerateCrosswalk { crosswalk: usize },
}

type Result<T = ()> = core::result::Result<T, SnapshotError>;

fn finite(field: impl FnOnce() -> String, v: f64) -> Result {
    if v.is_finite() { Ok(()) } else { Err(SnapshotError::NonFinite { field: field() }) }
}

/// Finite and within `±bound`.
fn bounded(field: impl Fn() -> String, v: f64, bound: f64, expected: &'static str) -> Result {
    finite(&field, v)?;
    if v.abs() <= bound { Ok(()) } else { Err(SnapshotError::OutOfRange { field: field(), value: v, expected }) }
}

fn coordinate(field: impl Fn() -> String, v: f64) -> Result {
    bounded(field, v, MAX_COORDINATE, "within ±1e6 m")
}

fn speed(field: impl Fn() -> String, v: f64) -> Result {
    bounded(field, v, MAX_SPEED, "within ±100 m/s")
}

fn heading(field: impl Fn() -> String, v: f64) -> Result {
    bounded(field, v, MAX_HEADING, "within ±100 rad")
}

fn size(field: impl Fn() -> String, v: f64) -> Result {
    bounded(&field, v, MAX_SIZE, "at most 50 m")?;
    positive(field, v)
}

fn positive(field: impl FnOnce() -> String, v: f64) -> Result {
    if v > 0.0 { Ok(()) } else { Err(SnapshotError::OutOfRange { field: field(), value: v, expected: "> 0" }) }
}

fn flag(field: impl FnOnce() -> String, v: u8) -> Result {
    if v <= 1 { Ok(()) } else { Err(SnapshotError::UnknownCode { field: field(), value: v }) }
}

fn capacity<T, const N: usize>(field: impl FnOnce() -> String, b: &Bounded<T, N>) -> Result {
    if b.raw_len() <= N {
        Ok(())
    } else {
        Err(SnapshotError::OverCapacity { field: field(), count: b.raw_len(), capacity: N })
    }
}

fn lane_ref(field: impl FnOnce() -> String, lane: u8, lanes: usize, allow_none: bool) -> Result {
    if (allow_none && lane == NO_LANE) || (lane as usize) < lanes {
        Ok(())
    } else {
        Err(SnapshotError::BadLaneRef { field: field(), lane })
    }
}

impl Snapshot {
    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result {
        if self.layout_version != LAYOUT_VERSION {
            return Err(SnapshotError::LayoutVersion { got: self.layout_version, expected: LAYOUT_VERSION });
        }
        let e = &self.ego;
        for (name, v) in [
            ("x", e.x),
            ("y", e.y),
            ("theta", e.theta),
            ("kappa", e.kappa),
            ("v", e.v),
            ("a", e.a),
            ("kappa_dot", e.kappa_dot),
        ] {
            finite(|| format!("ego.{name}"), v)?;
        }
        coordinate(|| "ego.x".into(), e.x)?;
        coordinate(|| "ego.y".into(), e.y)?;
        heading(|| "ego.theta".into(), e.theta)?;
        bounded(|| "ego.kappa".into(), e.kappa, MAX_CURVATURE, "within ±10 1/m")?;
        speed(|| "ego.v".into(), e.v)?;
        bounded(|| "ego.a".into(), e.a, MAX_ACCELERATION, "within ±50 m/s²")?;
        bounded(|| "ego.kappa_dot".into(), e.kappa_dot, MAX_CURVATURE_RATE, "within ±100 1/(m·s)")?;
        size(|| "ego_length".into(), self.ego_length)?;
        size(|| "ego_width".into(), self.ego_width)?;
        if e.v < 0.0 {
            return Err(SnapshotError::OutOfRange { field: "ego.v".into(), value: e.v, expected: ">= 0" });
        }

        capacity(|| "lanes".into(), &self.lanes)?;
        capacity(|| "obstacles".into(), &self.obstacles)?;
        capacity(|| "stop_lines".into(), &self.stop_lines)?;
        capacity(|| "signals".into(), &self.signals)?;
        capacity(|| "crosswalks".into(), &self.crosswalks)?;

        let n_lanes = self.lanes.len();
        if n_lanes == 0 {
            return Err(SnapshotError::NoLanes);
        }
        lane_ref(|| "ego_lane".into(), self.ego_lane, n_lanes, false)?;
        for (i, lane) in self.lanes.as_slice().iter().enumerate() {
            validate_lane(i, lane, n_lanes)?;
        }
        for (i, ob) in self.obstacles.as_slice().iter().enumerate() {
            validate_obstacle(i, ob)?;
        }
        let n_signals = self.signals.len();
        for (i, sl) in self.stop_lines.as_slice().iter().enumerate() {
            coordinate(|| format!("stop_lines[{i}].s"), sl.s)?;
            lane_ref(|| format!("stop_lines[{i}].lane"), sl.lane, n_lanes, false)?;
            if sl.signal != NO_SIGNAL && sl.signal as usize >= n_signals {
                return Err(SnapshotError::BadSignalRef { stop_line: i, signal: sl.signal });
            }
            flag(|| format!("stop_lines[{i}].cleared"), sl.cleared)?;
        }
        for (i, sig) in self.signals.as_slice().iter().enumerate() {
            if sig.state().is_err() {
                return Err(SnapshotError::UnknownCode { field: format!("signals[{i}].state"), value: sig.state });
            }
            bounded(
                || format!("signals[{i}].time_to_change"),
                sig.time_to_change,
                MAX_TIME_TO_CHANGE,
                "within ±1e6 s",
            )?;
        }
        for (i, cw) in self.crosswalks.as_slice().iter().enumerate() {
            for (j, p) in cw.corners.iter().enumerate() {
                coordinate(|| format!("crosswalks[{i}].corners[{j}].x"), p.x)?;
                coordinate(|| format!("crosswalks[{i}].corners[{j}].y"), p.y)?;
            }
            let c = &cw.corners;
            let mut area2 = 0.0;
            for j in 0..4 {
                let (a, b) = (c[j], c[(j + 1) % 4]);
                area2 += a.x * b.y - b.x * a.y;
            }
            if area2.abs() < 1e-6 {
                return Err(SnapshotError::DegenerateCrosswalk { crosswalk: i });
            }
        }
        Ok(())
    }
}

fn validate_lane(i: usize, lane: &Lane, n_lanes: usize) -> Result {
    capacity(|| format!("lanes[{i}].centre"), &lane.centre)?;
    capacity(|| format!("lanes[{i}].speed_zones"), &lane.speed_zones)?;
    let pts = lane.centre.as_slice();
    for (j, p) in pts.iter().enumerate() {
        coordinate(|| format!("lanes[{i}].centre[{j}].x"), p.x)?;
        coordinate(|| format!("lanes[{i}].centre[{j}].y"), p.y)?;
    }
    if pts.len() < 2 {
        return Err(SnapshotError::EmptyLane { lane: i, points: pts.len() });
    }
    let length: f64 = pts.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
    if length < MIN_SEGMENT_LENGTH {
        return Err(SnapshotError::ZeroLengthLane { lane: i });
    }
    if length > MAX_LANE_LENGTH {
        return Err(SnapshotError::OutOfRange {
            field: format!("lanes[{i}] length"),
            value: length,
            expected: "at most 10 km",
        });
    }
    let mut prev: Option<(f64, f64)> = None;
    for (j, w) in pts.windows(2).enumerate() {
        let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
        if dx.hypot(dy) < MIN_SEGMENT_LENGTH {
            return Err(SnapshotError::NonMonotoneLane { lane: i, point: j + 1 });
        }
        if let Some((px, py)) = prev {
            // A turn of 90° or more between two segments is a reversal, not a road.
            if px * dx + py * dy <= 0.0 {
                return Err(SnapshotError::NonMonotoneLane { lane: i, point: j + 1 });
            }
        }
        prev = Some((dx, dy));
    }
    size(|| format!("lanes[{i}].width"), lane.width)?;
    coordinate(|| format!("lanes[{i}].distance_to_end"), lane.distance_to_end)?;
    let zones = lane.speed_zones.as_slice();
    if zones.is_empty() {
        return Err(SnapshotError::OutOfRange {
            field: format!("lanes[{i}].speed_zones"),
            value: 0.0,
            expected: "at least one zone",
        });
    }
    let mut last_s = f64::NEG_INFINITY;
    for (j, z) in zones.iter().enumerate() {
        coordinate(|| format!("lanes[{i}].speed_zones[{j}].s_start"), z.s_start)?;
        speed(|| format!("lanes[{i}].speed_zones[{j}].limit"), z.limit)?;
        positive(|| format!("lanes[{i}].speed_zones[{j}].limit"), z.limit)?;
        if z.s_start < last_s {
            return Err(SnapshotError::OutOfRange {
                field: format!("lanes[{i}].speed_zones[{j}].s_start"),
                value: z.s_start,
                expected: "sorted by s_start",
            });
        }
        last_s = z.s_start;
    }
    lane_ref(|| format!("lanes[{i}].left"), lane.left, n_lanes, true)?;
    lane_ref(|| format!("lanes[{i}].right"), lane.right, n_lanes, true)?;
    flag(|| format!("lanes[{i}].change_left_permitted"), lane.change_left_permitted)?;
    flag(|| format!("lanes[{i}].change_right_permitted"), lane.change_right_permitted)?;
    flag(|| format!("lanes[{i}].on_route"), lane.on_route)?;
    flag(|| format!("lanes[{i}].ends"), lane.ends)?;
    Ok(())
}

fn validate_obstacle(i: usize, ob: &Obstacle) -> Result {
    if ob.class().is_err() {
        return Err(SnapshotError::UnknownCode { field: format!("obstacles[{i}].class"), value: ob.class });
    }
    size(|| format!("obstacles[{i}].length"), ob.length)?;
    size(|| format!("obstacles[{i}].width"), ob.width)?;
    capacity(|| format!("obstacles[{i}].modes"), &ob.modes)?;
    if ob.modes.is_empty() {
        return Err(SnapshotError::NoModes { obstacle: i });
    }
    let mut sum = 0.0;
    for (m, mode) in ob.modes.as_slice().iter().enumerate() {
        finite(|| format!("obstacles[{i}].modes[{m}].probability"), mode.probability)?;
        if !(0.0..=1.0).contains(&mode.probability) {
            return Err(SnapshotError::OutOfRange {
                field: format!("obstacles[{i}].modes[{m}].probability"),
                value: mode.probability,
                expected: "in [0, 1]",
            });
        }
        sum += mode.probability;
        capacity(|| format!("obstacles[{i}].modes[{m}].states"), &mode.states)?;
        if mode.states.is_empty() {
            return Err(SnapshotError::EmptyPrediction { obstacle: i, mode: m });
        }
        for (k, s) in mode.states.as_slice().iter().enumerate() {
            let field = |name: &str| format!("obstacles[{i}].modes[{m}].states[{k}].{name}");
            coordinate(|| field("x"), s.x)?;
            coordinate(|| field("y"), s.y)?;
            heading(|| field("theta"), s.theta)?;
            speed(|| field("v"), s.v)?;
        }
    }
    if (sum - 1.0).abs() > PROBABILITY_SUM_TOLERANCE {
        return Err(SnapshotError::ProbabilitySum { obstacle: i, sum });
    }
    Ok(())
}
