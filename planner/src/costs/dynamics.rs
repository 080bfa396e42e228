//! Dynamics family (paper III-I): jerk, acceleration, lateral acceleration and lateral jerk, each
//! squared and as the squared violation of a comfort limit; curvature, twist (κ̇) and wrench (κ̈).
//!
//! Jerk, κ̈ and lateral jerk are backward differences over one step (the first step differences
//! against the SDV's current state), which is exactly how the trajectory stage defines its
//! controls, so both stages cost the same thing.

use ipc_types::SubCost::*;

use crate::config::CostParams;
use crate::real::{Real, abs, viol2};

use super::{Motion, Sink, feat};

#[inline(always)]
pub fn add<T: Real>(p: &CostParams, dt: f64, m: &Motion<T>, sink: &mut impl Sink<T>) {
    let inv = 1.0 / dt;
    let jerk = (m.a - m.a_prev) * inv;
    sink.add(Jerk, jerk * jerk, &[(feat::A, jerk * (2.0 * inv)), (feat::AP, jerk * (-2.0 * inv))]);
    let (aj, sj) = abs(jerk);
    let (v2, dv) = viol2(aj - p.comfort_jerk);
    sink.add_violation(v2.val() > 0.0, JerkViolation, v2, &[(feat::A, dv * (sj * inv)), (feat::AP, dv * (-sj * inv))]);
    let a = m.a;
    sink.add(Acceleration, a * a, &[(feat::A, a * 2.0)]);
    let (v2, dv) = if a.val() >= 0.0 {
        viol2(a - p.comfort_acceleration)
    } else {
        let (v2, dv) = viol2(-a - p.comfort_deceleration);
        (v2, -dv)
    };
    sink.add_violation(v2.val() > 0.0, AccelerationViolation, v2, &[(feat::A, dv)]);
    let (v, k) = (m.v, m.kappa);
    let lat = v * v * k;
    let (lat_v, lat_k) = (v * k * 2.0, v * v);
    sink.add(LateralAcceleration, lat * lat, &[(feat::V, lat * lat_v * 2.0), (feat::K, lat * lat_k * 2.0)]);
    let (al, sl) = abs(lat);
    let (v2, dv) = viol2(al - p.comfort_lateral_acceleration);
    sink.add_violation(
        v2.val() > 0.0,
        LateralAccelerationViolation,
        v2,
        &[(feat::V, dv * lat_v * sl), (feat::K, dv * lat_k * sl)],
    );
    let lj = (lat - m.lat_prev) * inv;
    let g = lj * (2.0 * inv);
    sink.add(LateralJerk, lj * lj, &[(feat::V, g * lat_v), (feat::K, g * lat_k), (feat::LP, -g)]);
    let (alj, slj) = abs(lj);
    let (v2, dv) = viol2(alj - p.comfort_lateral_jerk);
    let g = dv * (slj * inv);
    sink.add_violation(
        v2.val() > 0.0,
        LateralJerkViolation,
        v2,
        &[(feat::V, g * lat_v), (feat::K, g * lat_k), (feat::LP, -g)],
    );
    sink.add(Curvature, k * k, &[(feat::K, k * 2.0)]);
    let kd = m.kappa_dot;
    sink.add(Twist, kd * kd, &[(feat::KD, kd * 2.0)]);
    let wr = (kd - m.kappa_dot_prev) * inv;
    sink.add(Wrench, wr * wr, &[(feat::KD, wr * (2.0 * inv)), (feat::KDP, wr * (-2.0 * inv))]);
}
