//! Building blocks for synthetic worlds: a road with parallel lanes along a straight line or an
//! arc, and obstacles that follow it.

use ipc_types::{
    Bounded, Lane, MAX_PREDICTION_STEPS, NO_LANE, Obstacle, ObstacleClass, PREDICTION_DT, Point2, PredictedState,
    PredictionMode, SpeedZone,
};

/// The road's reference line: lane `k` is at lateral offset `k·width` from lane 0, positive left.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    Straight,
    /// Turning left with this radius, m.
    Arc(f64),
}

#[derive(Debug, Clone, Copy)]
pub struct Road {
    pub shape: Shape,
    pub length: f64,
    pub lanes: usize,
    pub width: f64,
    /// Arc length of the lanes' start behind the SDV (the SDV is at s = `behind`).
    pub behind: f64,
}

impl Road {
    /// Cartesian pose of Frenet `(s, d)` relative to lane 0's centre line.
    pub fn pose(&self, s: f64, d: f64) -> (f64, f64, f64) {
        match self.shape {
            Shape::Straight => (s, d, 0.0),
            Shape::Arc(r) => {
                let th = s / r;
                let (x, y) = (r * th.sin(), r * (1.0 - th.cos()));
                (x - d * th.sin(), y + d * th.cos(), th)
            }
        }
    }

    /// Lane `k`'s centre from `s = −behind` for `length` metres (arc length of lane 0).
    pub fn lane(&self, k: usize, limit: f64) -> Lane {
        let d = k as f64 * self.width;
        let mut lane = Lane { width: self.width, ..Lane::default() };
        let n = (MAX_LANE_POINTS_USED - 1).min((self.length / 2.0) as usize);
        for i in 0..=n {
            let s = -self.behind + self.length * i as f64 / n as f64;
            let (x, y, _) = self.pose(s, d);
            let _ = lane.centre.push(Point2 { x, y });
        }
        let _ = lane.speed_zones.push(SpeedZone { s_start: 0.0, limit });
        lane.left = if k + 1 < self.lanes { (k + 1) as u8 } else { NO_LANE };
        lane.right = if k > 0 { (k - 1) as u8 } else { NO_LANE };
        lane.change_left_permitted = u8::from(k + 1 < self.lanes);
        lane.change_right_permitted = u8::from(k > 0);
        lane.on_route = 1;
        lane
    }

    /// The lane's own arc length at lane-0 arc length `s` (they differ on an arc).
    pub fn lane_s(&self, k: usize, s: f64) -> f64 {
        let d = k as f64 * self.width;
        match self.shape {
            Shape::Straight => s + self.behind,
            Shape::Arc(r) => (s + self.behind) * (r - d) / r,
        }
    }
}

const MAX_LANE_POINTS_USED: usize = 201;

/// A motion along the road: time → (lane-0 arc length, lateral offset, speed).
pub type Motion<'a> = &'a dyn Fn(f64) -> (f64, f64, f64);

/// An obstacle whose prediction modes are `(probability, motion)` along the road, sampled at 0.1 s.
pub fn follower(
    road: &Road,
    id: u32,
    class: ObstacleClass,
    (length, width): (f64, f64),
    modes: &[(f64, Motion)],
) -> Obstacle {
    let mut ob = Obstacle { id, class: class.code(), length, width, ..Obstacle::default() };
    for (p, f) in modes {
        let mut mode = PredictionMode { probability: *p, states: Bounded::default() };
        let mut last = None;
        for k in 0..MAX_PREDICTION_STEPS {
            let t = k as f64 * PREDICTION_DT;
            let (s, d, v) = f(t);
            let (x, y, th) = road.pose(s, d);
            // Heading from the motion, so lateral moves show up in it.
            let (s2, d2, _) = f(t + 0.05);
            let (x2, y2, _) = road.pose(s2, d2);
            let theta = if (x2 - x).hypot(y2 - y) > 1e-6 { (y2 - y).atan2(x2 - x) } else { last.unwrap_or(th) };
            last = Some(theta);
            let _ = mode.states.push(PredictedState { x, y, theta, v });
        }
        let _ = ob.modes.push(mode);
    }
    ob
}

/// A road user walking or driving in a straight line at constant velocity from `(x, y)`.
pub fn straight_mover(
    id: u32,
    class: ObstacleClass,
    (length, width): (f64, f64),
    (x, y): (f64, f64),
    heading: f64,
    v: f64,
) -> Obstacle {
    let mut ob = Obstacle { id, class: class.code(), length, width, ..Obstacle::default() };
    let mut mode = PredictionMode { probability: 1.0, states: Bounded::default() };
    for k in 0..MAX_PREDICTION_STEPS {
        let t = k as f64 * PREDICTION_DT;
        let _ = mode.states.push(PredictedState {
            x: x + v * t * heading.cos(),
            y: y + v * t * heading.sin(),
            theta: heading,
            v,
        });
    }
    let _ = ob.modes.push(mode);
    ob
}
