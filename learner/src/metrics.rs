//! The paper's metrics of one plan against the human and the recorded traffic, and their means
//! and medians over a set of episodes.

use ipc_types::{Behaviour, EgoState};
use planner::costs::Pose;
use planner::costs::obstacle::{Rect, rects_overlap};
use scenarios::Episode;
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

/// The step (0.1 s apart) at `t` seconds.
pub fn steps(t: f64) -> usize {
    (t / STEP_S).round() as usize
}

/// An oriented rectangle centred at `(x, y)`, judged by the planner's own exact test
/// ([`rects_overlap`]).
fn rect(x: f64, y: f64, theta: f64, length: f64, width: f64) -> Rect {
    let (sin, cos) = theta.sin_cos();
    Rect { pose: Pose { x, y, cos, sin }, half_length: length / 2.0, half_width: width / 2.0 }
}

/// Whether the SDV's footprint at `s`, `k` steps from now, overlaps another road user's: as the
/// file records them where the episode comes from one (every vehicle of it, at its recorded,
/// unsmoothed pose), else the snapshot's obstacles along their first prediction mode.
fn overlaps_at(ep: &Episode, k: usize, s: &EgoState) -> bool {
    let snap = &ep.snapshot;
    let me = rect(s.x, s.y, s.theta, snap.ego_length, snap.ego_width);
    // Two rectangles whose centres are further apart than their half diagonals cannot touch.
    let reach = |l: f64, w: f64| 0.5 * l.hypot(w);
    let mine = reach(snap.ego_length, snap.ego_width);
    let hits = |x: f64, y: f64, theta: f64, l: f64, w: f64| {
        (x - s.x).hypot(y - s.y) <= mine + reach(l, w) && rects_overlap(&me, &rect(x, y, theta, l, w))
    };
    match &ep.recorded {
        Some(r) => r.at(k).any(|([x, y, theta], l, w)| hits(x, y, theta, l, w)),
        None => snap.obstacles.as_slice().iter().any(|o| {
            o.modes
                .as_slice()
                .first()
                .and_then(|m| m.state_at(k))
                .is_some_and(|p| hits(p.x, p.y, p.theta, o.length, o.width))
        }),
    }
}

/// The metrics of `plan` (states 0.1 s apart, state 0 now) with behaviour `behaviour` in `ep`.
pub fn of(
    plan: &[EgoState],
    behaviour: Behaviour,
    ep: &Episode,
    human: &[EgoState],
    human_b: Option<Behaviour>,
) -> Metrics {
    let snap = &ep.snapshot;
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
        hit = hit || overlaps_at(ep, k, s);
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

    /// A plan is judged against the recording where there is one: a vehicle the snapshot never
    /// held (it appears later) counts, read at the episode's time step plus the plan's step, and
    /// the SDV's own track does not; without a recording the snapshot's obstacles count.
    #[test]
    fn overlap_is_judged_against_the_recording_where_there_is_one() {
        use std::sync::Arc;

        use ipc_types::{Obstacle, PredictedState, PredictionMode};
        use scenarios::{RecordedFile, RecordedTrack, RecordedTraffic};

        let mut ep = scenarios::synthetic::family("lead_vehicle", 1).expect("a built-in family");
        // 10 m/s along +x from the origin, 4 × 2 m: at step k the SDV spans x = k − 2 … k + 2.
        ep.snapshot.ego = EgoState { x: 0.0, y: 0.0, theta: 0.0, v: 10.0, a: 0.0, kappa: 0.0, ..ep.snapshot.ego };
        let (l, w) = (4.0, 2.0);
        (ep.snapshot.ego_length, ep.snapshot.ego_width) = (l, w);
        ep.snapshot.obstacles.clear();
        let plan = constant_velocity(&ep.snapshot.ego, 30);
        assert!((plan[30].x - 30.0).abs() < 1e-9 && plan[30].y.abs() < 1e-9, "the plan this test assumes");
        let human = plan.clone();
        let verdict = |ep: &Episode| of(&plan, Behaviour::KeepLane, ep, &human, None).overlap;
        let track = |id: u32, t0: i64, poses: Vec<[f64; 3]>| RecordedTrack { id, length: l, width: w, t0, poses };
        let with = |ep: &Episode, tracks: &[&RecordedTrack], time_step: i64| {
            let mut e = ep.clone();
            let file = Arc::new(RecordedFile::new(tracks.iter().map(|&t| t.clone()).collect()));
            e.recorded = Some(RecordedTraffic { file, ego: 1, time_step });
            e
        };
        // The SDV's own track, exactly where the plan is, and a car 60 m ahead at its speed.
        let me = track(1, 100, (0..=30).map(|k| [k as f64, 0.0, 0.0]).collect());
        let far = track(2, 100, (0..=30).map(|k| [60.0 + k as f64, 0.0, 0.0]).collect());
        assert_eq!(verdict(&with(&ep, &[&me, &far], 100)), [false; 3]);
        // A car standing at x = 25.5 (from x = 23.5): the SDV's front passes 23.5 at k = 22.
        let stopped = track(3, 100, vec![[25.5, 0.0, 0.0]; 40]);
        assert_eq!(verdict(&with(&ep, &[&me, &far, &stopped], 100)), [false, false, true]);
        // A car standing at x = 8 (6 … 10), recorded from the file's step 105 on: the SDV is on
        // it at k = 5 … 11, so an episode at step 100 meets it within 1 s, one at step 90 (the
        // car appears at k = 15, behind the SDV) never.
        let appears = track(3, 105, vec![[8.0, 0.0, 0.0]; 40]);
        assert_eq!(verdict(&with(&ep, &[&me, &appears], 100)), [true; 3]);
        assert_eq!(verdict(&with(&ep, &[&me, &appears], 90)), [false; 3]);

        // Without a recording the snapshot's obstacles decide: the stopped car as an obstacle.
        assert_eq!(verdict(&ep), [false; 3]);
        let mut mode = PredictionMode { probability: 1.0, ..PredictionMode::default() };
        for _ in 0..40 {
            let _ = mode.states.push(PredictedState { x: 25.5, y: 0.0, theta: 0.0, v: 0.0 });
        }
        let mut ob = Obstacle { id: 3, length: l, width: w, ..Obstacle::default() };
        let _ = ob.modes.push(mode);
        let _ = ep.snapshot.obstacles.push(ob);
        assert_eq!(verdict(&ep), [false, false, true]);
        // And where there is a recording, the snapshot's obstacles do not count.
        assert_eq!(verdict(&with(&ep, &[&me, &far], 100)), [false; 3]);
    }
}
