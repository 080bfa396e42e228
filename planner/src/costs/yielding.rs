//! Yield family (paper III-D): stopping points before crosswalks with pedestrians, crossing
//! vehicles' conflict zones, stop-sign lines and red signals. Each is the squared longitudinal
//! violation of the point by the SDV's front, weighted by the probability of the prediction mode
//! that makes it active at that step. It depends only on the arc length `s`.

use crate::real::{Real, viol2};
use crate::world::{BehaviourWorld, mask_get};

use super::{Sink, feat};

#[inline(always)]
pub fn add<T: Real>(w: &BehaviourWorld, i: usize, s: T, sink: &mut impl Sink<T>) {
    let front = s + w.ego_half_length;
    for y in &w.yields {
        if mask_get(&y.active, i) {
            let (v2, dv) = viol2(front - y.s_stop);
            sink.add_violation(v2.val() > 0.0, y.kind, v2 * y.probability, &[(feat::S, dv * y.probability)]);
        }
    }
}
