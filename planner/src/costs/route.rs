//! Route family (paper III-E): lane changes still needed to reach the route, and the distance
//! left before the occupied lane ends.

use ipc_types::SubCost::*;

use crate::real::{Real, c, viol2};
use crate::world::LaneView;

use super::{Context, Sink, StepState, feat};

/// `lane` is the lane the SDV occupies at this step ([`BehaviourWorld::occupied`](crate::world::BehaviourWorld::occupied)).
#[inline(always)]
pub fn add<T: Real>(cx: &Context, st: &StepState<T>, lane: &LaneView, sink: &mut impl Sink<T>) {
    sink.add(RouteLaneChanges, c(lane.route_changes), &[]);
    if let Some(end) = lane.end_s {
        let remaining = c::<T>(end) - (st.s + cx.world.ego_half_length);
        let (v2, dv) = viol2(c::<T>(cx.params.lane_end_threshold) - remaining);
        sink.add_violation(v2.val() > 0.0, RouteLaneEnd, v2, &[(feat::S, dv)]);
    }
}
