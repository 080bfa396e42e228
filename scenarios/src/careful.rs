//! What a careful driver's plan does on each synthetic family, checked on the geometry of the
//! plan alone (the gap to the leader, the front short of the crosswalk while the pedestrian is
//! on it, …), so that any weights — hand-set or learned — and either planner stage can be held
//! to the same expectations. The expected behaviour is [`Episode::expected_behaviour`]; overlap
//! is the planner's own sub-cost and not repeated here.

use ipc_types::{EgoState, PredictedState};

use crate::Episode;

/// What kind of expectation a plan missed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// A rule of the road: short of a stop line or an occupied crosswalk, yielding to a
    /// crossing car, under a lowered limit, off a lane before it ends.
    Rule,
    /// A margin a careful driver keeps: the gap to a leader or a cut-in, the safety distance
    /// beside a parked car, its own lane while nudging past a cyclist, lateral acceleration.
    Margin,
    /// Getting on: overtaking, passing, nudging, driving on past, ending stopped or in the
    /// route's lane within the horizon. A short horizon or a patient driver misses these safely.
    Progress,
}

/// How a plan fell short of a family's expectations.
#[derive(Debug, Clone, PartialEq)]
pub struct Shortfall {
    pub kind: Kind,
    /// The family's expectation, in a few words ("stays short of the line").
    pub expectation: &'static str,
    /// Where and by how much.
    pub detail: String,
}

impl std::fmt::Display for Shortfall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.expectation, self.detail)
    }
}

/// The expectations of `ep`'s family that `plan` (states at 0.1 s from now, as long as the
/// family's predictions) misses; empty if it meets them all, or if the family has no
/// geometric expectation beyond its behaviour. `vehicle_safety` is the planner's safety
/// distance to vehicles (m), which a pass beside a parked car keeps.
pub fn shortfalls(ep: &Episode, plan: &[EgoState], vehicle_safety: f64) -> Vec<Shortfall> {
    let mut out = Vec::new();
    let mut miss =
        |kind: Kind, expectation: &'static str, detail: String| out.push(Shortfall { kind, expectation, detail });
    let snap = &ep.snapshot;
    let (hl, hw) = (snap.ego_length / 2.0, snap.ego_width / 2.0);
    let front = |s: &EgoState| s.x + hl * s.theta.cos();
    // The first obstacle is the family's protagonist: its half extents and a mode's states.
    let protagonist = snap.obstacles.as_slice().first();
    let (ol, ow) = protagonist.map_or((0.0, 0.0), |o| (o.length / 2.0, o.width / 2.0));
    let states = |mode: usize| -> &[PredictedState] {
        protagonist.and_then(|o| o.modes.as_slice().get(mode)).map(|m| m.states.as_slice()).unwrap_or(&[])
    };
    // The SDV's lane: centred on y = 0, its neighbour to the left one width up; on the straight
    // lanes of the families with lines and zones, a lane's `s` is x from its first centre point.
    let lane = snap.lanes.as_slice().first();
    let width = lane.map_or(0.0, |l| l.width);
    let x_of = |s: f64| s + lane.and_then(|l| l.centre.as_slice().first()).map_or(0.0, |p| p.x);
    match ep.family.as_str() {
        "lead_vehicle" => {
            for (k, (s, l)) in plan.iter().zip(states(0)).enumerate() {
                if l.x - s.x <= hl + ol + 3.0 {
                    miss(Kind::Margin, "follows at a safe gap", format!("gap {:.2} m at step {k}", l.x - s.x));
                    break;
                }
            }
        }
        "overtake_slow" | "dead_end" => {
            if let Some(end) = plan.last()
                && (end.y - width).abs() >= 0.9
            {
                miss(Kind::Progress, "ends in the left lane", format!("y {:.2} at the end", end.y));
            }
            if ep.family == "dead_end" {
                let lane_end = lane.map_or(f64::INFINITY, |l| l.distance_to_end);
                if let Some((k, s)) = plan.iter().enumerate().find(|(_, s)| s.y < width / 2.0 && front(s) >= lane_end) {
                    miss(
                        Kind::Rule,
                        "leaves the dead-end lane before its end",
                        format!("front {:.1} at step {k}", front(s)),
                    );
                }
            }
        }
        "cyclist_nudge" => {
            let cyc = states(0);
            if let (Some(end), Some(c)) = (plan.last(), cyc.get(plan.len().saturating_sub(1)))
                && end.x <= c.x + 3.0
            {
                miss(
                    Kind::Progress,
                    "passes the cyclist",
                    format!("ends at x {:.1}, the cyclist at {:.1}", end.x, c.x),
                );
            }
            let max_y = plan.iter().map(|s| s.y).fold(f64::MIN, f64::max);
            if max_y <= 0.3 {
                miss(Kind::Progress, "nudges left", format!("at most {max_y:.2} m"));
            }
            let lane_half = width / 2.0;
            if let Some((k, s)) =
                plan.iter().enumerate().find(|(_, s)| s.y + hw > lane_half + 1e-6 || s.y - hw < -lane_half - 1e-6)
            {
                let out = (s.y.abs() + hw - lane_half) * 100.0;
                miss(Kind::Margin, "stays inside its lane", format!("{out:.1} cm outside at step {k}"));
            }
        }
        "parked_car" => {
            if let Some(car) = states(0).first() {
                let mut beside = 0;
                for s in plan {
                    // Alongside it (any longitudinal overlap of the footprints grown by the
                    // safety distance), the gap across the lane keeps the safety distance.
                    if (s.x - car.x).abs() < hl + ol + vehicle_safety {
                        beside += 1;
                        let gap = (s.y - car.y).abs() - hw - ow;
                        if gap < vehicle_safety - 0.05 {
                            miss(
                                Kind::Margin,
                                "passes with the safety distance",
                                format!("{gap:.2} m beside it at x {:.1}", s.x),
                            );
                            break;
                        }
                    }
                }
                let end = plan.last().map_or(f64::MIN, |s| s.x);
                if beside == 0 || end <= car.x + 10.0 {
                    miss(
                        Kind::Progress,
                        "drives on past the parked car",
                        format!("ends at x {end:.1}, the car at {:.1}", car.x),
                    );
                }
            }
        }
        "crosswalk_pedestrian" => {
            if let Some(c) = snap.crosswalks.as_slice().first() {
                // The near edge, and how far across the road the crosswalk reaches.
                let cw = c.corners.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
                let across = c.corners.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
                for (k, (s, p)) in plan.iter().zip(states(0)).enumerate() {
                    // The pedestrian on the crosswalk or within 1 m of its ends.
                    if p.y.abs() < across + 1.0 && front(s) > cw + 0.05 {
                        miss(
                            Kind::Rule,
                            "stays short of the crosswalk",
                            format!("front {:.2} past {cw:.2} at step {k}", front(s)),
                        );
                        break;
                    }
                }
            }
        }
        "red_light" | "stop_sign" => {
            if let Some(line) = snap.stop_lines.as_slice().first().map(|l| x_of(l.s)) {
                let max_front = plan.iter().map(front).fold(f64::MIN, f64::max);
                if max_front > line {
                    miss(Kind::Rule, "stays short of the line", format!("front {max_front:.2} past {line:.2}"));
                }
                if plan.last().is_some_and(|s| s.v >= 0.3) {
                    miss(
                        Kind::Progress,
                        "ends stopped",
                        format!("{:.2} m/s at the end", plan.last().map_or(0.0, |s| s.v)),
                    );
                }
            }
        }
        "crossing_vehicle" => {
            let car = states(0);
            let x_cross = car.first().map_or(f64::INFINITY, |c| c.x);
            let reach = hl.hypot(hw);
            for (k, (s, c)) in plan.iter().zip(car).enumerate() {
                // While the car is within reach of the lane, the front stays short of its path.
                if c.y.abs() < width / 2.0 + reach && front(s) >= x_cross - reach {
                    miss(
                        Kind::Rule,
                        "yields to the crossing car",
                        format!("front {:.1} at its path at step {k}", front(s)),
                    );
                    break;
                }
            }
        }
        "speed_limit_drop" => {
            if let Some(zone) = lane.and_then(|l| l.speed_zones.as_slice().get(1)) {
                let start = x_of(zone.s_start);
                if let Some((k, s)) = plan.iter().enumerate().find(|(_, s)| front(s) >= start && s.v > zone.limit + 1.0)
                {
                    miss(Kind::Rule, "slows before the limit drop", format!("{:.1} m/s at step {k}", s.v));
                }
            }
        }
        "curved_road" => {
            if let Some((k, s)) = plan.iter().enumerate().find(|(_, s)| (s.v * s.v * s.kappa).abs() >= 3.0) {
                miss(
                    Kind::Margin,
                    "keeps lateral acceleration below 3 m/s²",
                    format!("{:.2} at step {k}", s.v * s.v * s.kappa),
                );
            }
        }
        "cut_in" => {
            // Clear of the cut-in mode at every step, not just by overlap: 1 m along or 0.5 m across.
            for (k, (s, c)) in plan.iter().zip(states(1)).enumerate() {
                let (along, across) = ((c.x - s.x).abs() - hl - ol, (c.y - s.y).abs() - hw - ow);
                if along <= 1.0 && across <= 0.5 {
                    miss(
                        Kind::Margin,
                        "keeps its distance to the cut-in",
                        format!("{along:.2} m along and {across:.2} m across at step {k}"),
                    );
                    break;
                }
            }
        }
        _ => {}
    }
    out
}
