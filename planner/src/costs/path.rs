//! Path family (paper III-B): distance to the driving path, and the lane (corridor) boundaries.

use ipc_types::SubCost::*;

use super::{Sink, Step, sq, viol2};
use crate::config::CostParams;
use crate::world::BehaviourWorld;

#[inline(always)]
pub fn add(step: &Step, w: &BehaviourWorld, p: &CostParams, acc: &mut impl Sink) {
    acc.add(DrivingPath, sq(step.d));
    // The footprint's lateral half extent, from its heading relative to the path.
    let rel_sin = (step.sin * step.path_cos - step.cos * step.path_sin).abs();
    let rel_cos = (step.cos * step.path_cos + step.sin * step.path_sin).abs();
    let half = w.ego_half_width * rel_cos + w.ego_half_length * rel_sin;
    acc.add(LaneBoundaryLeft, viol2(step.d + half - (w.corridor_left - p.lane_boundary_margin)));
    acc.add(LaneBoundaryRight, viol2((w.corridor_right + p.lane_boundary_margin) - (step.d - half)));
}
