//! Route family (paper III-E): lane changes still needed to reach the route, and the distance
//! left before the occupied lane ends.

use ipc_types::SubCost::*;

use super::{Sink, Step, viol2};
use crate::config::CostParams;
use crate::world::{BehaviourWorld, LaneView};

/// `lane` is the lane the SDV occupies at this step ([`BehaviourWorld::occupied`]).
#[inline(always)]
pub fn add(step: &Step, lane: &LaneView, w: &BehaviourWorld, p: &CostParams, acc: &mut impl Sink) {
    acc.add(RouteLaneChanges, lane.route_changes);
    if let Some(end) = lane.end_s {
        let remaining = end - (step.s + w.ego_half_length);
        acc.add(RouteLaneEnd, viol2(p.lane_end_threshold - remaining));
    }
}
