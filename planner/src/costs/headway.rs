//! Headway family (paper III-C): the gap to each leader must let the SDV stop with a comfortable
//! brake if the leader brakes hard ([`CostParams::required_gap`](crate::config::CostParams::required_gap)).
//! The squared violation is weighted by how much the leader overlaps the SDV laterally (1 when
//! their lateral extents overlap, fading smoothly to 0 over `headway_lateral_fade` metres), so
//! that nudging past or changing lanes releases it.

use ipc_types::SubCost::Headway;

use crate::config::CostClass;
use crate::real::{Real, abs, c};

use super::{Context, Sink, StepState, feat, positive};

/// Lateral weight of a leader whose lateral extents are `sep` metres apart (≤ 0: overlapping),
/// and its derivative in `sep`.
#[inline(always)]
pub fn lateral_weight<T: Real>(sep: T, fade: f64) -> (T, T) {
    let zero = c::<T>(0.0);
    if sep.val() <= 0.0 {
        (c(1.0), zero)
    } else if sep.val() >= fade {
        (zero, zero)
    } else {
        let x = sep / fade;
        (c::<T>(1.0) - x * x * (c::<T>(3.0) - x * 2.0), (x - x * x) * (-6.0 / fade))
    }
}

/// `leaders`: the entries to consider at this step, sorted by `fs`.
#[inline(always)]
pub fn add<T: Real>(cx: &Context, st: &StepState<T>, leaders: &[u32], sink: &mut impl Sink<T>) {
    let (w, p) = (cx.world, cx.params);
    let (v, dvpos) = positive(st.motion.v);
    // The SDV's part of the needed gap and its derivative in v; the leader's part is per entry.
    let own = p.required_gap(v, 0.0);
    let down = v / p.headway_ego_brake + p.headway_reaction_time;
    let s = st.s.val();
    // No leader farther than the gap needed behind a stopped one can be violated.
    let reach = own.val() + w.ego_half_length + w.max_reach;
    let zero = c::<T>(0.0);
    let (mut total, mut ds, mut dv, mut dd) = (zero, zero, zero, zero);
    for &ix in leaders {
        let e = &w.entries[ix as usize];
        if e.fs - s > reach {
            break;
        }
        // Pedestrians do not lead; they are kept clear of by distance, overlap and yield.
        if e.fs <= s || e.class == CostClass::Pedestrian {
            continue;
        }
        let o = w.pose(e);
        let vl = e.v_along.max(0.0);
        let gap = c::<T>(e.fs) - st.s - w.ego_half_length - o.half_length;
        let viol = own - vl * vl / (2.0 * p.headway_leader_brake) - gap;
        if viol.val() <= 0.0 {
            continue;
        }
        let (ad, sd) = abs(c::<T>(e.fd) - st.d);
        let sep = ad - (w.ego_half_width + o.half_width);
        let (lw, dlw) = lateral_weight(sep, p.headway_lateral_fade);
        let pv = viol * o.probability;
        total += lw * pv * viol;
        ds += lw * pv * 2.0;
        dv += lw * pv * (down * dvpos * 2.0);
        dd += pv * viol * dlw * (-sd);
    }
    sink.add_violation(total.val() > 0.0, Headway, total, &[(feat::S, ds), (feat::V, dv), (feat::D, dd)]);
}
