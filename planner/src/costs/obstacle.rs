//! Obstacle family (paper III-A): overlap with and safety distance to predicted obstacles.
//!
//! The SDV is a row of circles along its heading that covers its rectangle; obstacles are
//! oriented rectangles. Overlap is an indicator per obstacle mode (weighted by the mode's
//! probability) and is also checked *between* two steps: when the relative motion over the step
//! exceeds the clearance, intermediate poses are tested every circle radius, so a fast crossing
//! obstacle cannot tunnel through the SDV between two evaluation steps. The safety-distance term
//! is the squared violation of the class's safety distance, scaled by the SDV's speed.

use ipc_types::SubCost::{self, *};

use super::{Sink, Step, viol2};
use crate::config::CostParams;
use crate::world::{BehaviourWorld, ObstacleEntry, ObstaclePose};

const OVERLAP: [SubCost; 3] = [OverlapVehicle, OverlapPedestrian, OverlapCyclist];
const DISTANCE: [SubCost; 3] = [DistanceVehicle, DistancePedestrian, DistanceCyclist];
/// Most intermediate poses tested between two steps.
const MAX_SUBSTEPS: usize = 16;

/// The SDV footprint as circles.
#[derive(Debug, Clone, Copy)]
pub struct Discs {
    pub offsets: [f64; 8],
    pub count: usize,
    pub radius: f64,
}

impl Discs {
    /// `n` equal circles whose union covers a `length × width` rectangle.
    pub fn cover(length: f64, width: f64, n: usize) -> Self {
        let n = n.clamp(1, 8);
        let seg = length / n as f64;
        let mut offsets = [0.0; 8];
        for (k, o) in offsets.iter_mut().enumerate().take(n) {
            *o = -length / 2.0 + seg * (k as f64 + 0.5);
        }
        Discs { offsets, count: n, radius: (seg / 2.0).hypot(width / 2.0) }
    }
}

/// Distance from a point to an oriented rectangle (negative inside: minus the depth).
#[inline(always)]
pub fn point_box_distance((px, py): (f64, f64), (bx, by, bc, bs): (f64, f64, f64, f64), hl: f64, hw: f64) -> f64 {
    let (rx, ry) = (px - bx, py - by);
    let lx = (rx * bc + ry * bs).abs() - hl;
    let ly = (-rx * bs + ry * bc).abs() - hw;
    if lx <= 0.0 && ly <= 0.0 {
        lx.max(ly)
    } else {
        let (qx, qy) = (lx.max(0.0), ly.max(0.0));
        (qx * qx + qy * qy).sqrt()
    }
}

/// Clearance between the SDV's circles at a pose and an obstacle rectangle at a pose.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn clearance(
    discs: &Discs,
    (x, y, c, s): (f64, f64, f64, f64),
    (bx, by, bc, bs): (f64, f64, f64, f64),
    hl: f64,
    hw: f64,
) -> f64 {
    let mut best = f64::INFINITY;
    for &o in &discs.offsets[..discs.count] {
        let d = point_box_distance((x + o * c, y + o * s), (bx, by, bc, bs), hl, hw);
        best = best.min(d);
    }
    best - discs.radius
}

/// Whether the SDV and the obstacle touch anywhere in the open interval between the previous
/// step and this one (both endpoints are tested by the caller).
#[inline]
pub fn collides_between(step: &Step, e: &ObstaclePose, discs: &Discs, clear_now: f64) -> bool {
    // How far any point of either body can move relative to the other over the step.
    let rel_dx = (step.x - step.prev_x) - (e.x - e.prev_x);
    let rel_dy = (step.y - step.prev_y) - (e.y - e.prev_y);
    let ego_rot = (step.sin * step.prev_cos - step.cos * step.prev_sin).abs();
    let obs_rot = (e.sin * e.prev_cos - e.cos * e.prev_sin).abs();
    let reach_e = discs.offsets[discs.count - 1].abs();
    let sweep = (rel_dx * rel_dx + rel_dy * rel_dy).sqrt() + ego_rot * reach_e + obs_rot * e.reach;
    if clear_now > sweep {
        return false; // clearance shrinks by at most `sweep` over the step
    }
    let k = ((sweep / discs.radius).ceil() as usize).clamp(1, MAX_SUBSTEPS);
    for m in 1..k {
        let a = m as f64 / k as f64;
        let lerp = |p: f64, q: f64| p + a * (q - p);
        let (ec, es) = (lerp(step.prev_cos, step.cos), lerp(step.prev_sin, step.sin));
        let en = ec.hypot(es).max(1e-12);
        let (oc, os) = (lerp(e.prev_cos, e.cos), lerp(e.prev_sin, e.sin));
        let on = oc.hypot(os).max(1e-12);
        let c = clearance(
            discs,
            (lerp(step.prev_x, step.x), lerp(step.prev_y, step.y), ec / en, es / en),
            (lerp(e.prev_x, e.x), lerp(e.prev_y, e.y), oc / on, os / on),
            e.half_length,
            e.half_width,
        );
        if c < 0.0 {
            return true;
        }
    }
    false
}

/// Whether overlap is also checked between the previous step and this one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Swept {
    /// The full cost: `step.prev_*` is the previous state.
    Yes,
    /// Only at the step itself (`step.prev_*` is ignored): a lower bound of the full cost, for
    /// screening candidates from one state per step.
    No,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn add(
    step: &Step,
    entries: &[ObstacleEntry],
    near: &[u32],
    w: &BehaviourWorld,
    p: &CostParams,
    discs: &Discs,
    swept: Swept,
    acc: &mut impl Sink,
) {
    // Half extent of the SDV's circles across the path at this step, and how far any point of
    // them moved since the previous step.
    let rel_sin = (step.sin * step.path_cos - step.cos * step.path_sin).abs();
    let reach_e = discs.offsets[discs.count - 1].abs();
    let ego_lat = reach_e * rel_sin + discs.radius;
    let disc_reach = reach_e + discs.radius;
    let swept = swept == Swept::Yes;
    let ego_sweep = if swept {
        let (mx, my) = (step.x - step.prev_x, step.y - step.prev_y);
        (mx * mx + my * my).sqrt() + reach_e * (step.sin * step.prev_cos - step.cos * step.prev_sin).abs()
    } else {
        0.0
    };
    // Past this Frenet distance ahead nothing can matter; the 4 m covers the stretch of `s`
    // against Euclidean distance off the path on curves.
    let far = disc_reach + w.max_reach + w.max_safety.max(if swept { ego_sweep + w.max_sweep } else { 0.0 }) + 4.0;
    for &ix in near {
        let e = &entries[ix as usize];
        // Entries are sorted by `fs`: past this one, every later one is farther ahead.
        if e.fs - step.s > far {
            break;
        }
        // Neither an overlap (now or since the previous step) nor a safety-distance violation is
        // possible when the gap exceeds both extents plus the larger of the safety distance and
        // the relative sweep. The signed distance to the path is 1-Lipschitz, so the lateral
        // Frenet gap is a lower bound of the Euclidean one (0.2 m covers the circle centres'
        // offset on curves).
        let margin =
            if swept { p.safety_distance[e.class].max(ego_sweep + e.sweep) } else { p.safety_distance[e.class] };
        if (e.fd - step.d).abs() > ego_lat + e.lat_extent + margin + 0.2 {
            continue;
        }
        let o = w.pose(e);
        let (dx, dy) = (o.x - step.x, o.y - step.y);
        let r = disc_reach + o.reach + margin;
        if dx * dx + dy * dy > r * r {
            continue;
        }
        let clear = clearance(
            discs,
            (step.x, step.y, step.cos, step.sin),
            (o.x, o.y, o.cos, o.sin),
            o.half_length,
            o.half_width,
        );
        if clear < 0.0 || (swept && collides_between(step, o, discs, clear)) {
            acc.add(OVERLAP[e.class], o.probability);
        }
        let v = step.v.max(0.0);
        acc.add(DISTANCE[e.class], o.probability * v * viol2(p.safety_distance[e.class] - clear));
    }
}
