//! Speed family: cost-to-go for upcoming limits (III-F), the speed limit (III-G) and progress (III-H).

use ipc_types::SubCost::*;

use super::{Sink, Step, viol2};
use crate::config::CostParams;
use crate::world::{BehaviourWorld, LaneView};

/// How much more a m/s of reversing costs than a m/s over the limit: the stages plan forward
/// motion, and the trajectory stage must not creep backwards at a stop.
pub const REVERSING: f64 = 1e4;

/// Speed limit and cost-to-go in `lane`, the lane the SDV occupies at this step.
#[inline(always)]
pub fn add(step: &Step, lane: &LaneView, w: &BehaviourWorld, p: &CostParams, acc: &mut impl Sink) {
    let front = step.s + w.ego_half_length;
    let mut limit_here = lane.zones.first().map_or(f64::INFINITY, |z| z.1);
    let mut worst: f64 = 0.0;
    for &(s0, limit) in &lane.zones {
        if step.s >= s0 {
            limit_here = limit;
        }
        let gap = s0 - front;
        if gap > 0.0 && limit < step.v {
            let needed = (step.v * step.v - limit * limit) / (2.0 * gap);
            worst = worst.max(needed - p.cost_to_go_deceleration);
        }
    }
    acc.add(SpeedLimit, viol2(step.v - limit_here) + REVERSING * viol2(-step.v));
    acc.add(CostToGo, viol2(worst));
}

/// Progress along the path over the step, negated; as a rate so that `× dt` gives metres.
#[inline(always)]
pub fn progress(s: f64, s_prev: f64, dt: f64) -> f64 {
    -(s - s_prev) / dt
}
