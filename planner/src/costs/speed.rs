//! Speed family: cost-to-go for upcoming limits (III-F), the speed limit (III-G) and progress (III-H).

use ipc_types::SubCost::*;

use crate::real::{Real, c, viol2};
use crate::world::LaneView;

use super::{Context, Sink, StepState, feat};

/// How much more a m/s of reversing costs than a m/s over the limit: the stages plan forward
/// motion, and the trajectory stage must not creep backwards at a stop.
pub const REVERSING: f64 = 1e4;

/// Speed limit and cost-to-go in `lane`, the lane the SDV occupies at this step.
#[inline(always)]
pub fn add<T: Real>(cx: &Context, st: &StepState<T>, lane: &LaneView, sink: &mut impl Sink<T>) {
    let (s, v) = (st.s, st.motion.v);
    let front = s + cx.world.ego_half_length;
    // The zone needing the hardest braking: its excess over the comfortable deceleration, and
    // the partials of the needed deceleration over v and s.
    let mut worst: Option<(T, T, T)> = None;
    for &(s0, limit) in &lane.zones {
        let gap = c::<T>(s0) - front;
        if gap.val() > 0.0 && limit < v.val() {
            // As a product with the reciprocal: how dual numbers divide, so that both scalars'
            // real parts agree to the bit.
            let inv_gap = gap.recip();
            let needed = (v * v - limit * limit) * inv_gap * 0.5;
            let excess = needed - cx.params.cost_to_go_deceleration;
            if excess.val() > worst.map_or(0.0, |w| w.0.val()) {
                // ∂needed/∂v = v/gap, ∂needed/∂s = needed/gap (the gap shrinks as s grows).
                worst = Some((excess, v * inv_gap, needed * inv_gap));
            }
        }
    }
    // Bounded to [0, limit]: reversing is a violation too. No zone (validation refuses such a
    // lane): no limit.
    let limit = lane.limit_at(s.val());
    let (v2, dv) = if limit.is_finite() { viol2(v - limit) } else { (c(0.0), c(0.0)) };
    let (r2, dr) = viol2(-v);
    sink.add_violation(
        v2.val() > 0.0 || r2.val() > 0.0,
        SpeedLimit,
        v2 + r2 * REVERSING,
        &[(feat::V, dv - dr * REVERSING)],
    );
    if let Some((excess, dn_dv, dn_ds)) = worst {
        let (v2, dv) = viol2(excess);
        sink.add(CostToGo, v2, &[(feat::V, dv * dn_dv), (feat::S, dv * dn_ds)]);
    }
}

/// Progress along the path over the step, negated (a reward); as a rate, so that `× dt` gives
/// metres.
#[inline(always)]
pub fn progress<T: Real>(s: T, s_prev: T, dt: f64, sink: &mut impl Sink<T>) {
    let inv = 1.0 / dt;
    sink.add(Progress, (s_prev - s) * inv, &[(feat::S, c(-inv)), (feat::SP, c(inv))]);
}
