//! Dynamics family (paper III-I): jerk, acceleration, lateral acceleration and lateral jerk, each
//! squared and as the squared violation of a comfort limit; curvature, twist (κ̇) and wrench (κ̈).
//!
//! Jerk, κ̇, κ̈ and lateral jerk are backward differences over one step (the first step
//! differences against the SDV's current state), which is exactly how the trajectory stage
//! defines its controls, so both stages cost the same thing.

use ipc_types::SubCost::*;

use super::{Sink, Step, sq, viol2};
use crate::config::CostParams;

#[inline(always)]
pub fn add(step: &Step, p: &CostParams, acc: &mut impl Sink) {
    acc.add(Jerk, sq(step.jerk));
    acc.add(JerkViolation, viol2(step.jerk.abs() - p.comfort_jerk));
    acc.add(Acceleration, sq(step.a));
    let a_viol = if step.a >= 0.0 { step.a - p.comfort_acceleration } else { -step.a - p.comfort_deceleration };
    acc.add(AccelerationViolation, viol2(a_viol));
    acc.add(LateralAcceleration, sq(step.lat_acc));
    acc.add(LateralAccelerationViolation, viol2(step.lat_acc.abs() - p.comfort_lateral_acceleration));
    acc.add(LateralJerk, sq(step.lat_jerk));
    acc.add(LateralJerkViolation, viol2(step.lat_jerk.abs() - p.comfort_lateral_jerk));
    acc.add(Curvature, sq(step.kappa));
    acc.add(Twist, sq(step.kappa_dot));
    acc.add(Wrench, sq(step.wrench));
}
