//! Headway family (paper III-C): the gap to each leader must let the SDV stop with a comfortable
//! brake if the leader brakes hard. The squared violation is weighted by how much the leader
//! overlaps the SDV laterally (1 when their lateral extents overlap, fading to 0 over
//! `headway_lateral_fade` metres), so that nudging past or changing lanes releases it.

use ipc_types::SubCost::Headway;

use super::{Sink, Step};
use crate::config::CostParams;
use crate::world::{BehaviourWorld, ObstacleEntry};

/// Gap the SDV needs behind a leader at `v_leader` when driving at `v`.
#[inline(always)]
pub fn required_gap(v: f64, v_leader: f64, p: &CostParams) -> f64 {
    v * v / (2.0 * p.headway_ego_brake) - v_leader * v_leader / (2.0 * p.headway_leader_brake)
        + v * p.headway_reaction_time
        + p.headway_min_gap
}

/// Lateral weight of a leader whose lateral extents are `sep` metres apart (≤ 0: overlapping).
#[inline(always)]
pub fn lateral_weight(sep: f64, fade: f64) -> f64 {
    if sep <= 0.0 {
        1.0
    } else if sep >= fade {
        0.0
    } else {
        let x = sep / fade;
        1.0 - x * x * (3.0 - 2.0 * x)
    }
}

#[inline(always)]
pub fn add(
    step: &Step,
    entries: &[ObstacleEntry],
    near: &[u32],
    w: &BehaviourWorld,
    p: &CostParams,
    acc: &mut impl Sink,
) {
    let v = step.v.max(0.0);
    let mut total = 0.0;
    // The SDV's part of the needed gap; the leader's part is per entry.
    let own = required_gap(v, 0.0, p);
    // No leader farther than the gap needed behind a stopped one can be violated (sorted by `fs`).
    let reach = own + w.ego_half_length + w.max_reach;
    for &ix in near {
        let e = &entries[ix as usize];
        if e.fs - step.s > reach {
            break;
        }
        // Pedestrians do not lead; they are kept clear of by distance, overlap and yield.
        if e.fs <= step.s || e.class == 1 {
            continue;
        }
        let o = w.pose(e);
        let vl = e.v_along.max(0.0);
        let gap = e.fs - step.s - w.ego_half_length - o.half_length;
        let viol = own - vl * vl / (2.0 * p.headway_leader_brake) - gap;
        if viol <= 0.0 {
            continue;
        }
        let sep = (e.fd - step.d).abs() - (w.ego_half_width + o.half_width);
        let lw = lateral_weight(sep, p.headway_lateral_fade);
        total += lw * o.probability * viol * viol;
    }
    acc.add(Headway, total);
}
