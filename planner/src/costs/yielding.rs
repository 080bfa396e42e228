//! Yield family (paper III-D): stopping points before crosswalks with pedestrians, crossing
//! vehicles' conflict zones, stop-sign lines and red signals. Each is the squared longitudinal
//! violation of the point by the SDV's front, weighted by the probability of the prediction mode
//! that makes it active at that step. It depends only on the longitudinal profile.

use super::{Sink, viol2};
use crate::world::{BehaviourWorld, mask_get};

#[inline(always)]
pub fn add(i: usize, s: f64, w: &BehaviourWorld, acc: &mut impl Sink) {
    let front = s + w.ego_half_length;
    for y in &w.yields {
        if mask_get(&y.active, i) {
            acc.add(y.kind, y.probability * viol2(front - y.s_stop));
        }
    }
}
