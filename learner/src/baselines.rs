//! Baselines evaluated with the same metrics on the same episodes (paper Section VI):
//!
//! * **Oracle ACC**: drives along the centre of the lane the human *ends in* (known only to
//!   an oracle), reaching it from the current offset with a quintic over [`LANE_CHANGE_S`], at
//!   the speed IDM gives behind the nearest vehicle ahead in that lane (its recorded future).
//!   IDM's parameters are fitted on the train split by a grid search on L2 at 3 s.
//! * Constant velocity and the candidate set's reach: in [`crate::metrics`] and
//!   [`crate::reach`]; PT: the planner restricted to its lane's path ([`path_only`]).

use ipc_types::{EgoState, Snapshot};
use planner::path::ReferencePath;
use rayon::prelude::*;

use crate::data::Demonstration;

const STEP_S: f64 = 0.1;
/// Steps planned (3 s: the metrics' reach).
const STEPS: usize = 30;
/// Time an oracle lane change takes, s.
pub const LANE_CHANGE_S: f64 = 4.0;

/// Intelligent Driver Model parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Idm {
    /// Desired speed as a multiple of the current speed (the limits of congested US-101 say
    /// little about what its drivers want).
    pub desired_factor: f64,
    /// Desired time headway, s.
    pub headway: f64,
    /// Maximum acceleration, m/s².
    pub a_max: f64,
    /// Comfortable deceleration, m/s².
    pub b: f64,
    /// Standstill gap, m.
    pub s0: f64,
}

impl Idm {
    fn accel(&self, v: f64, v0: f64, lead: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / v0.max(0.1)).powi(4);
        let interaction = lead.map_or(0.0, |(gap, dv)| {
            let s_star = self.s0 + (v * self.headway + v * dv / (2.0 * (self.a_max * self.b).sqrt())).max(0.0);
            (s_star / gap.max(0.1)).powi(2)
        });
        self.a_max * (free - interaction)
    }
}

/// The lane (index into `snap.lanes`) a position is in: the one whose centre is nearest.
fn lane_of(snap: &Snapshot, paths: &[Option<ReferencePath>], x: f64, y: f64) -> Option<usize> {
    paths
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.as_ref().map(|p| (i, p.project(x, y, None).1.abs())))
        .filter(|(i, d)| *d <= snap.lanes.as_slice()[*i].width)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// Oracle ACC's 3 s for a demonstration (None: no lane found).
pub fn acc(d: &Demonstration, idm: &Idm) -> Option<Vec<EgoState>> {
    let ep = &d.episode;
    let snap = &ep.snapshot;
    let human = ep.human.as_deref()?;
    let end = human.get(STEPS).or(human.last())?;
    let paths: Vec<Option<ReferencePath>> = snap
        .lanes
        .as_slice()
        .iter()
        .map(|l| ReferencePath::from_polyline(l.centre.as_slice(), 1.0, 2.0).ok())
        .collect();
    let lane = lane_of(snap, &paths, end.x, end.y)?;
    let path = paths[lane].as_ref()?;
    let ego = snap.ego;
    let (mut s, d0) = path.project(ego.x, ego.y, None);
    let half = snap.lanes.as_slice()[lane].width / 2.0;
    // The vehicle ahead in that lane now: its id, followed through its recorded future.
    let ahead = snap
        .obstacles
        .as_slice()
        .iter()
        .filter_map(|o| {
            let m = o.modes.as_slice().first()?;
            let p = m.state_at(0)?;
            let (so, dd) = path.project(p.x, p.y, Some(s));
            (so > s && dd.abs() < half + 0.5).then_some((so - s, o, m))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let v0 = ego.v.max(1.0) * idm.desired_factor;
    let mut v = ego.v.max(0.0);
    let mut out = Vec::with_capacity(STEPS + 1);
    let mut prev = (ego.x, ego.y);
    out.push(ego);
    let mut a = 0.0;
    for k in 1..=STEPS {
        let lead = ahead.and_then(|(_, o, m)| {
            let p = m.state_at(k - 1)?;
            let (so, _) = path.project(p.x, p.y, Some(s));
            Some((so - s - (o.length + snap.ego_length) / 2.0, v - p.v))
        });
        a = idm.accel(v, v0, lead).clamp(-8.0, 3.0);
        let v_next = (v + a * STEP_S).max(0.0);
        s += 0.5 * (v + v_next) * STEP_S;
        v = v_next;
        let t = (k as f64 * STEP_S / LANE_CHANGE_S).min(1.0);
        let blend = 1.0 - t * t * t * (10.0 - 15.0 * t + 6.0 * t * t);
        let (x, y) = path.to_cartesian(s, d0 * blend);
        let theta = if (x - prev.0).hypot(y - prev.1) > 1e-6 { (y - prev.1).atan2(x - prev.0) } else { ego.theta };
        prev = (x, y);
        out.push(EgoState { x, y, theta, kappa: 0.0, v, a, kappa_dot: 0.0 });
    }
    let _ = a;
    Some(out)
}

fn mean_l2_3s(demos: &[Demonstration], idm: &Idm) -> f64 {
    let errs: Vec<f64> = demos
        .par_iter()
        .filter_map(|d| {
            let h = d.episode.human.as_deref()?;
            let t = acc(d, idm)?;
            let (p, q) = (t.get(STEPS)?, h.get(STEPS).or(h.last())?);
            Some((p.x - q.x).hypot(p.y - q.y))
        })
        .collect();
    errs.iter().sum::<f64>() / errs.len().max(1) as f64
}

/// IDM's parameters fitted on `train` by grid search on mean L2 at 3 s.
pub fn fit_idm(train: &[Demonstration]) -> (Idm, f64) {
    let mut best = (Idm { desired_factor: 1.0, headway: 1.5, a_max: 1.0, b: 2.0, s0: 2.0 }, f64::INFINITY);
    for desired_factor in [1.0, 1.25, 1.5, 2.0, 3.0] {
        for headway in [0.2, 0.4, 0.6, 1.0, 1.5] {
            for a_max in [0.3, 0.7, 1.2, 2.0] {
                for b in [1.0, 2.0, 3.5] {
                    let idm = Idm { desired_factor, headway, a_max, b, s0: 2.0 };
                    let e = mean_l2_3s(train, &idm);
                    if e < best.1 {
                        best = (idm, e);
                    }
                }
            }
        }
    }
    best
}

/// A copy of a demonstration's snapshot in which the SDV may not change lanes: the planner then
/// reasons along its lane's path alone, every obstacle of every lane still costed against it
/// (the PT baseline: one longitudinal path, not the paper's exact PT planner).
pub fn path_only(snap: &Snapshot) -> Box<Snapshot> {
    // Copied heap to heap: a 350 KB snapshot is not built on the stack.
    let mut s = Snapshot::new_boxed();
    *s = *snap;
    let ego = s.ego_lane as usize;
    if let Some(l) = s.lanes.as_mut_slice().get_mut(ego) {
        l.change_left_permitted = 0;
        l.change_right_permitted = 0;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Free road: IDM approaches the desired speed; behind a stopped car it stops short of it.
    #[test]
    fn idm_accelerates_on_a_free_road_and_stops_behind_a_stopped_car() {
        let idm = Idm { desired_factor: 1.0, headway: 1.5, a_max: 1.0, b: 2.0, s0: 2.0 };
        assert!(idm.accel(10.0, 20.0, None) > 0.9);
        assert!(idm.accel(20.0, 20.0, None).abs() < 1e-12);
        let (mut v, mut gap) = (15.0f64, 60.0f64);
        for _ in 0..600 {
            let a = idm.accel(v, 20.0, Some((gap, v))).clamp(-8.0, 3.0);
            let vn = (v + a * 0.1).max(0.0);
            gap -= 0.5 * (v + vn) * 0.1;
            v = vn;
        }
        assert!(v < 0.05 && gap > 1.0 && gap < 3.0, "v {v}, gap {gap}");
    }
}
