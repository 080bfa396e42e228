//! The world snapshot: what the planner is asked to plan in.
//!
//! Everything is `repr(C)` plain data with fixed capacities so that a publisher can write it
//! straight into shared memory. Enumerations are stored as raw `u8` codes: a byte from another
//! process may hold any value, so the typed accessors return a `Result` and `validate()` checks them.

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::Bounded;
use crate::bounded::{CopyUsed, wire_item};

/// Version of the wire layout of [`Snapshot`], [`Plan`](crate::Plan) and
/// [`WeightsMessage`](crate::WeightsMessage): the first field of each. A reader refuses a message
/// of another version ([`SnapshotError::LayoutVersion`](crate::SnapshotError)) rather than
/// misreading its bytes; any change of a field, capacity or order bumps it.
pub const LAYOUT_VERSION: u32 = 2;

/// Lanes per snapshot.
pub const MAX_LANES: usize = 8;
/// Centre-line points per lane (a lane is a whole chain of lane segments, resampled if longer).
pub const MAX_LANE_POINTS: usize = 256;
/// Speed-limit zones per lane.
pub const MAX_SPEED_ZONES: usize = 4;
/// Obstacles per snapshot.
pub const MAX_OBSTACLES: usize = 32;
/// Predicted trajectories (modes) per obstacle.
pub const MAX_MODES: usize = 3;
/// Predicted states per mode, at [`PREDICTION_DT`]: 10 s plus the current state.
pub const MAX_PREDICTION_STEPS: usize = 101;
/// Stop lines per snapshot.
pub const MAX_STOP_LINES: usize = 8;
/// Traffic signals per snapshot.
pub const MAX_SIGNALS: usize = 8;
/// Crosswalks per snapshot.
pub const MAX_CROSSWALKS: usize = 4;
/// Time between predicted states, seconds.
pub const PREDICTION_DT: f64 = 0.1;
/// Lane index meaning "no lane" (no neighbour).
pub const NO_LANE: u8 = u8::MAX;
/// Signal index meaning "no signal" (a stop sign).
pub const NO_SIGNAL: u8 = u8::MAX;

/// A value that a raw `u8` code did not name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {value}")]
pub struct UnknownCode {
    pub what: &'static str,
    pub value: u8,
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident, $what:literal { $($variant:ident = $v:literal),* $(,)? }) => {
        $(#[$m])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum $name { $($variant = $v),* }
        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),*];
            pub fn from_code(value: u8) -> Result<Self, UnknownCode> {
                match value {
                    $($v => Ok($name::$variant),)*
                    _ => Err(UnknownCode { what: $what, value }),
                }
            }
            pub const fn code(self) -> u8 { self as u8 }
        }
    };
}

wire_enum!(
    /// What kind of road user an obstacle is.
    ObstacleClass, "obstacle class" { Vehicle = 0, Pedestrian = 1, Cyclist = 2, Unknown = 3 }
);
wire_enum!(
    /// State of a traffic signal.
    SignalState, "signal state" { Red = 0, Amber = 1, Green = 2, Unknown = 3 }
);
wire_enum!(
    /// The high-level behaviours the behaviour planner chooses among.
    Behaviour, "behaviour" { KeepLane = 0, ChangeLeft = 1, ChangeRight = 2 }
);

impl Behaviour {
    pub const fn name(self) -> &'static str {
        match self {
            Behaviour::KeepLane => "keep_lane",
            Behaviour::ChangeLeft => "change_left",
            Behaviour::ChangeRight => "change_right",
        }
    }
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// SDV state `[x, y, θ, κ, v, a, κ̇]` of the footprint centre, SI units, heading counter-clockwise from +x.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct EgoState {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub kappa: f64,
    pub v: f64,
    pub a: f64,
    pub kappa_dot: f64,
}

impl EgoState {
    pub fn as_array(&self) -> [f64; 7] {
        [self.x, self.y, self.theta, self.kappa, self.v, self.a, self.kappa_dot]
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

/// From arc length `s_start` along the lane centre onwards, the limit is `limit` m/s.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct SpeedZone {
    pub s_start: f64,
    pub limit: f64,
}

/// One lane: a chain of lane segments flattened into a centre polyline in driving direction.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Lane {
    pub centre: Bounded<Point2, MAX_LANE_POINTS>,
    /// Lane width, m (boundaries are at ±width/2 from the centre).
    pub width: f64,
    /// Zones sorted by `s_start`; the first starts at 0.
    pub speed_zones: Bounded<SpeedZone, MAX_SPEED_ZONES>,
    /// Distance from the SDV's projection on this lane to where the lane ends, m; read only when `ends` = 1.
    pub distance_to_end: f64,
    /// Index of the left neighbour lane, or [`NO_LANE`].
    pub left: u8,
    /// Index of the right neighbour lane, or [`NO_LANE`].
    pub right: u8,
    /// 1 if a change into the left neighbour is permitted (dashed marking), else 0.
    pub change_left_permitted: u8,
    /// 1 if a change into the right neighbour is permitted, else 0.
    pub change_right_permitted: u8,
    /// 1 if the lane is on the route, else 0.
    pub on_route: u8,
    /// Lane changes needed from here to reach the route: positive to the left, negative to the right.
    pub route_changes: i8,
    /// 1 if the lane ends (dead end, merge) at `distance_to_end`, 0 if it continues past the horizon.
    pub ends: u8,
    pub _pad: u8,
}

impl Lane {
    pub fn speed_limit_at(&self, s: f64) -> f64 {
        let mut limit = self.speed_zones.as_slice().first().map_or(0.0, |z| z.limit);
        for z in self.speed_zones.as_slice() {
            if s >= z.s_start {
                limit = z.limit;
            }
        }
        limit
    }
    pub fn left_lane(&self) -> Option<usize> {
        (self.left != NO_LANE).then_some(self.left as usize)
    }
    pub fn right_lane(&self) -> Option<usize> {
        (self.right != NO_LANE).then_some(self.right as usize)
    }
}

/// A predicted obstacle state at one prediction step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct PredictedState {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
}

/// One predicted future of an obstacle, states at [`PREDICTION_DT`] from now (state 0 = now).
///
/// A prediction may be shorter than the planning horizon (trackers often predict a few seconds):
/// past its last state the obstacle goes on at that state's speed along its heading
/// ([`PredictionMode::state_at`]) rather than vanishing; it must have at least one state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct PredictionMode {
    pub probability: f64,
    pub states: Bounded<PredictedState, MAX_PREDICTION_STEPS>,
}

impl PredictionMode {
    /// The predicted state at step `k` (`k` × [`PREDICTION_DT`] from now): the `k`-th state, or
    /// past the last one, the last one moved on at its speed along its heading. `None` only for
    /// a mode without states (which `validate()` refuses).
    pub fn state_at(&self, k: usize) -> Option<PredictedState> {
        let states = self.states.as_slice();
        let last = *states.last()?;
        if let Some(s) = states.get(k) {
            return Some(*s);
        }
        let t = (k - (states.len() - 1)) as f64 * PREDICTION_DT;
        let (sin, cos) = last.theta.sin_cos();
        Some(PredictedState { x: last.x + last.v * t * cos, y: last.y + last.v * t * sin, ..last })
    }
}

/// A road user with an oriented-rectangle footprint and up to [`MAX_MODES`] predictions whose probabilities sum to 1.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Obstacle {
    pub id: u32,
    /// [`ObstacleClass`] code.
    pub class: u8,
    pub _pad: [u8; 3],
    pub length: f64,
    pub width: f64,
    pub modes: Bounded<PredictionMode, MAX_MODES>,
}

impl Obstacle {
    pub fn class(&self) -> Result<ObstacleClass, UnknownCode> {
        ObstacleClass::from_code(self.class)
    }
}

/// A line across `lane` at arc length `s` along its centre.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct StopLine {
    pub s: f64,
    pub lane: u8,
    /// Index into `signals`, or [`NO_SIGNAL`] for a stop sign.
    pub signal: u8,
    /// For a stop sign: 1 once the SDV has come to a stop at it (it may then go), else 0.
    pub cleared: u8,
    pub _pad: [u8; 5],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct TrafficSignal {
    pub id: u32,
    /// [`SignalState`] code.
    pub state: u8,
    pub _pad: [u8; 3],
    /// Seconds until the state changes, or negative if unknown (the state is then held over the horizon).
    pub time_to_change: f64,
}

impl TrafficSignal {
    pub fn state(&self) -> Result<SignalState, UnknownCode> {
        SignalState::from_code(self.state)
    }
}

/// A crosswalk as a convex quadrilateral.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Crosswalk {
    pub corners: [Point2; 4],
}

/// Everything the planner needs for one planning cycle. Several hundred KiB: make one with
/// [`Snapshot::new_boxed`] (it has no `Default`, which would build it on the stack and leave
/// its layout version 0).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Snapshot {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    pub _pad0: u32,
    /// Echoed in the plan, so a client can match plans to snapshots.
    pub sequence: u64,
    pub timestamp_ns: u64,
    pub ego: EgoState,
    pub ego_length: f64,
    pub ego_width: f64,
    /// Index of the lane the SDV is in.
    pub ego_lane: u8,
    pub _pad: [u8; 7],
    pub lanes: Bounded<Lane, MAX_LANES>,
    pub obstacles: Bounded<Obstacle, MAX_OBSTACLES>,
    pub stop_lines: Bounded<StopLine, MAX_STOP_LINES>,
    pub signals: Bounded<TrafficSignal, MAX_SIGNALS>,
    pub crosswalks: Bounded<Crosswalk, MAX_CROSSWALKS>,
}

impl Snapshot {
    /// An empty snapshot of this [`LAYOUT_VERSION`] on the heap (it is several hundred KiB:
    /// keep it off the stack).
    pub fn new_boxed() -> Box<Snapshot> {
        let mut s: Box<Snapshot> = bytemuck::zeroed_box();
        s.layout_version = LAYOUT_VERSION;
        s
    }

    /// Decodes a serde-encoded snapshot (postcard, JSON, ...) directly into heap storage.
    pub fn decode_boxed<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<Box<Snapshot>, D::Error> {
        let mut s = Snapshot::new_boxed();
        Snapshot::deserialize_in_place(deserializer, &mut s)?;
        Ok(s)
    }
}

wire_item!(
    Point2,
    SpeedZone,
    Lane,
    PredictedState,
    PredictionMode,
    Obstacle,
    StopLine,
    TrafficSignal,
    Crosswalk,
    EgoState
);

// Field by field, destructured: a field added to a type is a compile error here, not a field
// silently left out of the log.
crate::bounded::copy_whole!(Point2, SpeedZone, PredictedState, StopLine, TrafficSignal, Crosswalk);

impl CopyUsed for Lane {
    fn copy_used_to(&self, out: &mut Self) {
        let Lane {
            centre,
            width,
            speed_zones,
            distance_to_end,
            left,
            right,
            change_left_permitted,
            change_right_permitted,
            on_route,
            route_changes,
            ends,
            _pad,
        } = self;
        centre.copy_used_to(&mut out.centre);
        speed_zones.copy_used_to(&mut out.speed_zones);
        (out.width, out.distance_to_end) = (*width, *distance_to_end);
        (out.left, out.right, out.change_left_permitted, out.change_right_permitted) =
            (*left, *right, *change_left_permitted, *change_right_permitted);
        (out.on_route, out.route_changes, out.ends, out._pad) = (*on_route, *route_changes, *ends, *_pad);
    }
}

impl CopyUsed for PredictionMode {
    fn copy_used_to(&self, out: &mut Self) {
        out.probability = self.probability;
        self.states.copy_used_to(&mut out.states);
    }
}

impl CopyUsed for Obstacle {
    fn copy_used_to(&self, out: &mut Self) {
        let Obstacle { id, class, _pad, length, width, modes } = self;
        (out.id, out.class, out._pad, out.length, out.width) = (*id, *class, *_pad, *length, *width);
        modes.copy_used_to(&mut out.modes);
    }
}

impl CopyUsed for Snapshot {
    /// Header fields and the items in use: a few KiB for a typical scene instead of the whole
    /// ~340 KiB (what the service copies into its log per request).
    fn copy_used_to(&self, out: &mut Self) {
        let Snapshot {
            layout_version,
            _pad0,
            sequence,
            timestamp_ns,
            ego,
            ego_length,
            ego_width,
            ego_lane,
            _pad,
            lanes,
            obstacles,
            stop_lines,
            signals,
            crosswalks,
        } = self;
        (out.layout_version, out._pad0, out.sequence, out.timestamp_ns) =
            (*layout_version, *_pad0, *sequence, *timestamp_ns);
        (out.ego, out.ego_length, out.ego_width, out.ego_lane, out._pad) =
            (*ego, *ego_length, *ego_width, *ego_lane, *_pad);
        lanes.copy_used_to(&mut out.lanes);
        obstacles.copy_used_to(&mut out.obstacles);
        stop_lines.copy_used_to(&mut out.stop_lines);
        signals.copy_used_to(&mut out.signals);
        crosswalks.copy_used_to(&mut out.crosswalks);
    }
}
