//! The paper's metrics of one plan against the human and the recorded traffic, and their means
//! and medians over a set of episodes.

use ipc_types::{Behaviour, EgoState, Snapshot};
use planner::costs::Pose;
use planner::costs::obstacle::{Rect, rects_overlap};
use serde::Serialize;

const STEP_S: f64 = 0.1;
/// Where the metrics are read, s.
pub const AT_S: [f64; 3] = [1.0, 2.0, 3.0];

/// The metrics of one plan.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    /// Distance to the human's position at 1, 2 and 3 s, m.
    pub l2: [f64; 3],
    /// Mean |jerk| over 3 s, m/s³.
    pub jerk: f64,
    /// Mean |lateral acceleration| over 3 s, m/s².
    pub lateral_acceleration: f64,
    /// Mean speed above the limit over 3 s, km/h.
    pub speed_violation_kmh: f64,
    /// Distance travelled in 3 s, m.
    pub progress: f64,
    /// Whether the plan's behaviour differs from the human's (None when the human's is unknown).
    pub behaviour_differs: Option<bool>,
    /// Whether the plan's footprint overlaps another road user's recorded one by 1, 2, 3 s.
    pub overlap: [bool; 3],
}

fn steps(t: f64) -> usize {
    (t / STEP_S).round() as usize
}

/// An oriented rectangle centred at `(x, y)`, judged by the planner's own exact test
/// ([`rects_overlap`]).
fn rect(x: f64, y: f64, theta: f64, length: f64, width: f64) -> Rect {
    let (sin, cos) = theta.sin_cos();
    Rect { pose: Pose { x, y, cos, sin }, half_length: length / 2.0, half_width: width / 2.0 }
}

/// The metrics of `plan` (states 0.1 s apart, state 0 now) with behaviour `behaviour`.
pub fn of(
    plan: &[EgoState],
    behaviour: Behaviour,
    snap: &Snapshot,
    human: &[EgoState],
    human_b: Option<Behaviour>,
) -> Metrics {
    let at = |traj: &[EgoState], k: usize| traj.get(k).or(traj.last()).copied();
    let l2 = AT_S.map(|t| match (at(plan, steps(t)), at(human, steps(t))) {
        (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y),
        _ => f64::NAN,
    });
    let n = steps(3.0).min(plan.len().saturating_sub(1)).max(1);
    let window = &plan[..=n.min(plan.len() - 1)];
    let jerk = window.windows(2).map(|w| ((w[1].a - w[0].a) / STEP_S).abs()).sum::<f64>() / n as f64;
    let lat = window.iter().skip(1).map(|s| (s.v * s.v * s.kappa).abs()).sum::<f64>() / n as f64;
    let limit = snap.lanes.as_slice().get(snap.ego_lane as usize).map_or(f64::INFINITY, |l| l.speed_limit_at(0.0));
    let speed = window.iter().skip(1).map(|s| (s.v - limit).max(0.0) * 3.6).sum::<f64>() / n as f64;
    let progress = window.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
    let mut overlap = [false; 3];
    let mut hit = false;
    for (k, s) in plan.iter().enumerate().take(steps(3.0) + 1) {
        if !hit {
            let me = rect(s.x, s.y, s.theta, snap.ego_length, snap.ego_width);
            hit = snap.obstacles.as_slice().iter().any(|o| {
                o.modes
                    .as_slice()
                    .first()
                    .and_then(|m| m.state_at(k))
                    .is_some_and(|p| rects_overlap(&me, &rect(p.x, p.y, p.theta, o.length, o.width)))
            });
        }
        for (i, t) in AT_S.iter().enumerate() {
            if k <= steps(*t) && hit {
                overlap[i] = true;
            }
        }
    }
    Metrics {
        l2,
        jerk,
        lateral_acceleration: lat,
        speed_violation_kmh: speed,
        progress,
        behaviour_differs: human_b.map(|h| h != behaviour),
        overlap,
    }
}

/// Means (and medians of L2) over episodes.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct Summary {
    pub method: String,
    pub episodes: usize,
    pub l2_1s: f64,
    pub l2_2s: f64,
    pub l2_3s: f64,
    pub l2_3s_median: f64,
    pub jerk: f64,
    pub lateral_acceleration: f64,
    pub speed_violation_kmh: f64,
    pub progress: f64,
    /// % of episodes (with a known human behaviour) whose behaviour differs.
    pub behaviour_differs: f64,
    /// % of episodes with an overlap by 1, 2, 3 s.
    pub overlap_1s: f64,
    pub overlap_2s: f64,
    pub overlap_3s: f64,
}

pub fn summarise(method: &str, ms: &[Metrics]) -> Summary {
    let n = ms.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Metrics) -> f64| ms.iter().map(f).sum::<f64>() / n;
    let mut l2_3: Vec<f64> = ms.iter().map(|m| m.l2[2]).collect();
    l2_3.sort_by(f64::total_cmp);
    let known: Vec<bool> = ms.iter().filter_map(|m| m.behaviour_differs).collect();
    let pct = |f: &dyn Fn(&Metrics) -> bool| 100.0 * ms.iter().filter(|m| f(m)).count() as f64 / n;
    Summary {
        method: method.to_string(),
        episodes: ms.len(),
        l2_1s: mean(&|m| m.l2[0]),
        l2_2s: mean(&|m| m.l2[1]),
        l2_3s: mean(&|m| m.l2[2]),
        // 0 like the means when there are no episodes (`episodes` says so; JSON has no NaN).
        l2_3s_median: l2_3.get(l2_3.len() / 2).copied().unwrap_or(0.0),
        jerk: mean(&|m| m.jerk),
        lateral_acceleration: mean(&|m| m.lateral_acceleration),
        speed_violation_kmh: mean(&|m| m.speed_violation_kmh),
        progress: mean(&|m| m.progress),
        behaviour_differs: 100.0 * known.iter().filter(|&&d| d).count() as f64 / known.len().max(1) as f64,
        overlap_1s: pct(&|m| m.overlap[0]),
        overlap_2s: pct(&|m| m.overlap[1]),
        overlap_3s: pct(&|m| m.overlap[2]),
    }
}

/// Constant velocity: straight along the current heading at the current speed.
pub fn constant_velocity(ego: &EgoState, steps: usize) -> Vec<EgoState> {
    let (s, c) = ego.theta.sin_cos();
    (0..=steps)
        .map(|k| {
            let d = ego.v * k as f64 * STEP_S;
            EgoState { x: ego.x + d * c, y: ego.y + d * s, a: 0.0, kappa: 0.0, kappa_dot: 0.0, ..*ego }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangles_overlap_only_when_they_do() {
        let a = rect(0.0, 0.0, 0.0, 4.0, 2.0);
        assert!(rects_overlap(&a, &rect(3.9, 0.0, 0.0, 4.0, 2.0)));
        assert!(!rects_overlap(&a, &rect(4.1, 0.0, 0.0, 4.0, 2.0)));
        assert!(!rects_overlap(&a, &rect(0.0, 2.1, 0.0, 4.0, 2.0)));
        // A thin 4 m bar at 45° centred at (c, 0) reaches the box's corner (2, −1) iff c ≤ 3.
        assert!(rects_overlap(&a, &rect(2.95, 0.0, std::f64::consts::FRAC_PI_4, 4.0, 0.01)));
        assert!(!rects_overlap(&a, &rect(3.05, 0.0, std::f64::consts::FRAC_PI_4, 4.0, 0.01)));
    }
}
