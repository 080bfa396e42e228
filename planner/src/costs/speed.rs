//! Speed family: cost-to-go for upcoming limits (III-F), the speed limit (III-G) and progress (III-H).

use ipc_types::SubCost::*;

use super::{Sink, Step, viol2};
use crate::config::CostParams;
use crate::world::BehaviourWorld;

/// Speed limit and cost-to-go, which depend on the occupied lane.
#[inline(always)]
pub fn add(step: &Step, w: &BehaviourWorld, p: &CostParams, acc: &mut impl Sink) {
    let lane = w.occupied(step.d);
    acc.add(SpeedLimit, viol2(step.v - lane.limit_at(step.s)));
    let front = step.s + w.ego_half_length;
    let mut worst: f64 = 0.0;
    for &(s0, limit) in &lane.zones {
        let gap = s0 - front;
        if gap > 0.0 && limit < step.v {
            let needed = (step.v * step.v - limit * limit) / (2.0 * gap);
            worst = worst.max(needed - p.cost_to_go_deceleration);
        }
    }
    acc.add(CostToGo, viol2(worst));
}

/// Progress along the path over the step, negated; as a rate so that `× dt` gives metres.
#[inline(always)]
pub fn progress(s: f64, s_prev: f64, dt: f64) -> f64 {
    -(s - s_prev) / dt
}
