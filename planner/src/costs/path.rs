//! Path family (paper III-B): distance to the driving path, and the lane (corridor) boundaries.

use ipc_types::SubCost::*;

use crate::real::{Real, c, viol2};

use super::{Context, Sink, StepState, extents, feat};

#[inline(always)]
pub fn add<T: Real>(cx: &Context, st: &StepState<T>, sink: &mut impl Sink<T>) {
    let (w, p) = (cx.world, cx.params);
    let d = st.d;
    sink.add(DrivingPath, d * d, &[(feat::D, d * 2.0)]);
    // The footprint's lateral half extent, from its heading relative to the path.
    let ext = extents(st.rel_sin, st.rel_cos, w.ego_half_length, w.ego_half_width);
    let (v2, dv) = viol2(d + ext.lat - (w.corridor_left - p.lane_boundary_margin));
    sink.add_violation(v2.val() > 0.0, LaneBoundaryLeft, v2, &[(feat::D, dv), (feat::REL, dv * ext.dlat)]);
    let (v2, dv) = viol2(c::<T>(w.corridor_right + p.lane_boundary_margin) - (d - ext.lat));
    sink.add_violation(v2.val() > 0.0, LaneBoundaryRight, v2, &[(feat::D, -dv), (feat::REL, dv * ext.dlat)]);
}
