//! Obstacle family (paper III-A): overlap with and safety distance to predicted obstacles.
//!
//! Obstacles are oriented rectangles, and so is the SDV. Its clearance to them (with a
//! gradient, for the safety distance and the trajectory stage's side violations) is measured
//! from a row of circles along its heading that covers its rectangle; whether it *overlaps* one
//! is decided on the two rectangles themselves, because the circles bulge past the SDV's sides
//! (by 0.16 m for a 4.5 × 1.8 m car in four circles, at most [`MAX_BULGE`] for any SDV: a long
//! one gets more circles) and would call a vehicle alongside a collision. The safety-distance
//! term is the squared violation of the class's safety distance by the clearance, scaled by the
//! SDV's speed and the mode's probability — the same function in both stages. The overlap slots
//! take one of two forms ([`OverlapForm`]).

use crate::config::CostClass;
use crate::real::{Real, abs, c, viol2};
use crate::world::{ObstacleEntry, ObstaclePose};

use super::{Context, Extents, Sink, StepState, extents, feat, positive};

/// Most intermediate poses tested between two steps.
const MAX_SUBSTEPS: usize = 16;

/// Most circles of a [`Discs`].
pub const MAX_DISCS: usize = 16;

/// How far the circles may bulge past the SDV's sides, m: the clearance they measure is short
/// of the rectangle's by at most this. Four circles on a 4.5 × 1.8 m car (the default
/// `ego_circles`) bulge 0.16 m; a 19.8 × 2.6 m truck in four would bulge 1.5 m, and gets 14.
pub const MAX_BULGE: f64 = 0.2;

/// The SDV footprint: its rectangle, and circles that cover it.
#[derive(Debug, Clone, Copy)]
pub struct Discs {
    pub offsets: [f64; MAX_DISCS],
    pub count: usize,
    pub radius: f64,
    /// Half the SDV's length and width: the rectangle the circles cover.
    pub half_length: f64,
    pub half_width: f64,
}

impl Discs {
    /// Equal circles whose union covers a `length × width` rectangle: at least `min_n`, and
    /// as many more as keep them from bulging past its sides by more than [`MAX_BULGE`] (up to
    /// [`MAX_DISCS`]).
    pub fn cover(length: f64, width: f64, min_n: usize) -> Self {
        // Circles `s` apart bulge by hypot(s/2, w/2) − w/2; at most b needs s ≤ 2·√(b·(w + b)).
        let spacing = 2.0 * (MAX_BULGE * (width + MAX_BULGE)).sqrt();
        // `as` saturates (NaN and negatives to 0); the clamp bounds the count either way.
        let by_bulge = (length / spacing - 1e-9).ceil() as usize;
        let n = min_n.max(by_bulge).clamp(1, MAX_DISCS);
        let seg = length / n as f64;
        let mut offsets = [0.0; MAX_DISCS];
        for (k, o) in offsets.iter_mut().enumerate().take(n) {
            *o = -length / 2.0 + seg * (k as f64 + 0.5);
        }
        Discs {
            offsets,
            count: n,
            radius: (seg / 2.0).hypot(width / 2.0),
            half_length: length / 2.0,
            half_width: width / 2.0,
        }
    }

    /// The SDV's rectangle at `pose`.
    #[inline(always)]
    pub fn rect(&self, pose: Pose) -> Rect {
        Rect { pose, half_length: self.half_length, half_width: self.half_width }
    }

    /// Farthest any circle's centre is from the SDV's centre.
    #[inline(always)]
    pub fn centre_reach(&self) -> f64 {
        self.offsets[self.count - 1].abs()
    }

    /// Farthest any point of the circles is from the SDV's centre.
    #[inline(always)]
    pub fn reach(&self) -> f64 {
        self.centre_reach() + self.radius
    }
}

/// A position with a heading (as cosine and sine).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub cos: f64,
    pub sin: f64,
}

/// An oriented rectangle: a pose and half extents along and across its heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub pose: Pose,
    pub half_length: f64,
    pub half_width: f64,
}

impl Rect {
    #[inline(always)]
    pub fn of(o: &ObstaclePose) -> Self {
        Rect {
            pose: Pose { x: o.x, y: o.y, cos: o.cos, sin: o.sin },
            half_length: o.half_length,
            half_width: o.half_width,
        }
    }
}

/// Which side of the SDV an obstacle mode is on at a step, in the path's frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Front,
    Behind,
    Left,
    Right,
}

/// One obstacle mode that can matter at one step, with the side the behaviour stage's choice
/// `τ*` keeps it on.
#[derive(Debug, Clone, Copy)]
pub struct Assigned {
    pub entry: u32,
    pub side: Side,
    /// The obstacle's half extent along the path.
    pub lon_extent: f64,
}

/// How the overlap slots are costed, and which obstacle entries a step considers: the one place
/// where the two stages use different forms of a sub-cost, on purpose. Every other slot, the
/// safety distance included, is the same function of the same state in both.
#[derive(Debug, Clone, Copy)]
pub enum OverlapForm<'a> {
    /// The behaviour stage's (and [`Prepared::cost_states`](crate::Prepared::cost_states)'):
    /// `Σ_modes p·1[SDV's rectangle ∩ mode's rectangle ≠ ∅]`. `near` are the world's entries to consider at
    /// this step, sorted by `fs`. With `since`, the SDV's pose at the previous step, overlap is
    /// also caught *between* the steps: when the relative motion over the step exceeds the
    /// clearance, intermediate poses are tested every circle radius, so a fast crossing obstacle
    /// cannot tunnel through the SDV. Without it (screening from single states) the value is a
    /// lower bound of the full one.
    Indicator { near: &'a [u32], since: Option<Pose> },
    /// The trajectory stage's: an indicator has no useful gradient, so each slot holds
    /// `Σ p·scale·max(0, v)²`, `v` the distance by which the SDV's footprint crosses to the wrong
    /// side of the side ([`Side`]) that `τ*` keeps each mode on at this step. `scale` is 1 for
    /// `f` itself; refinement raises it only to pull iterates back inside their assignments.
    SideViolation { sides: &'a [Assigned], scale: f64 },
}

/// Whether two oriented rectangles share a point (touching counts): the separating-axis test
/// on the four edge directions. Exact, and it needs no gradient: it decides the overlap slots,
/// where the circles' clearance is only a bound.
#[inline]
pub fn rects_overlap(a: &Rect, b: &Rect) -> bool {
    let (dx, dy) = (b.pose.x - a.pose.x, b.pose.y - a.pose.y);
    let (ac, as_, bc, bs) = (a.pose.cos, a.pose.sin, b.pose.cos, b.pose.sin);
    // Half extent of a rectangle projected on the unit axis (ux, uy).
    let half = |r: &Rect, c: f64, s: f64, ux: f64, uy: f64| {
        r.half_length * (c * ux + s * uy).abs() + r.half_width * (c * uy - s * ux).abs()
    };
    [(ac, as_), (-as_, ac), (bc, bs), (-bs, bc)]
        .iter()
        .all(|&(ux, uy)| (dx * ux + dy * uy).abs() <= half(a, ac, as_, ux, uy) + half(b, bc, bs, ux, uy))
}

/// Distance from a point to an oriented rectangle (negative inside: minus the depth) and its
/// gradient over the point.
#[inline(always)]
pub fn box_distance<T: Real>(px: T, py: T, r: &Rect) -> (T, T, T) {
    let b = &r.pose;
    let (rx, ry) = (px - b.x, py - b.y);
    let along = rx * b.cos + ry * b.sin;
    let across = ry * b.cos - rx * b.sin;
    let (aa, sa) = abs(along);
    let (ac, sc) = abs(across);
    let (lx, ly) = (aa - r.half_length, ac - r.half_width);
    // ∂lx/∂p = sa·(cos, sin), ∂ly/∂p = sc·(−sin, cos).
    let (lxx, lxy, lyx, lyy) = (sa * b.cos, sa * b.sin, -sc * b.sin, sc * b.cos);
    let zero = c::<T>(0.0);
    if lx.val() <= 0.0 && ly.val() <= 0.0 {
        if lx.val() >= ly.val() { (lx, zero + lxx, zero + lxy) } else { (ly, zero + lyx, zero + lyy) }
    } else {
        let qx = if lx.val() > 0.0 { lx } else { zero };
        let qy = if ly.val() > 0.0 { ly } else { zero };
        let d = (qx * qx + qy * qy).sqrt();
        let inv = d.recip();
        (d, (qx * lxx + qy * lyx) * inv, (qx * lxy + qy * lyy) * inv)
    }
}

/// Clearance between the SDV's circles at `(x, y, cos θ, sin θ)` and a rectangle (negative:
/// they overlap), with its gradient over `(x, y, θ)` (the nearest circle's).
#[inline(always)]
pub fn clearance<T: Real>(discs: &Discs, (x, y, cos, sin): (T, T, T, T), r: &Rect) -> (T, [T; 3]) {
    // The first circle, then any nearer one (by selects: which one is nearest changes from
    // step to step, and a branch on it would be mispredicted).
    let o0 = discs.offsets[0];
    let (mut d, mut gx, mut gy) = box_distance(x + cos * o0, y + sin * o0, r);
    let mut o = o0;
    for &oi in &discs.offsets[1..discs.count.max(1)] {
        let (di, gxi, gyi) = box_distance(x + cos * oi, y + sin * oi, r);
        let nearer = di.val() < d.val();
        d = if nearer { di } else { d };
        gx = if nearer { gxi } else { gx };
        gy = if nearer { gyi } else { gy };
        o = if nearer { oi } else { o };
    }
    // The circle's centre moves by o·(−sin θ, cos θ) per radian of heading.
    (d - discs.radius, [gx, gy, (gy * cos - gx * sin) * o])
}

/// Whether the SDV and the obstacle touch anywhere in the open interval between the previous
/// step (`since`, and the pose's own previous pose) and this one (both endpoints are tested by
/// the caller; `clear_now` is the clearance at this one).
#[inline]
pub fn collides_between(now: Pose, since: Pose, e: &ObstaclePose, discs: &Discs, clear_now: f64) -> bool {
    // How far any point of either body can move relative to the other over the step.
    let rel_dx = (now.x - since.x) - (e.x - e.prev_x);
    let rel_dy = (now.y - since.y) - (e.y - e.prev_y);
    let ego_rot = (now.sin * since.cos - now.cos * since.sin).abs();
    let obs_rot = (e.sin * e.prev_cos - e.cos * e.prev_sin).abs();
    let sweep = (rel_dx * rel_dx + rel_dy * rel_dy).sqrt() + ego_rot * discs.centre_reach() + obs_rot * e.reach;
    if clear_now > sweep {
        return false; // clearance shrinks by at most `sweep` over the step
    }
    let k = ((sweep / discs.radius).ceil() as usize).clamp(1, MAX_SUBSTEPS);
    for m in 1..k {
        let a = m as f64 / k as f64;
        let lerp = |p: f64, q: f64| p + a * (q - p);
        let (ec, es) = (lerp(since.cos, now.cos), lerp(since.sin, now.sin));
        let en = ec.hypot(es).max(1e-12);
        let (oc, os) = (lerp(e.prev_cos, e.cos), lerp(e.prev_sin, e.sin));
        let on = oc.hypot(os).max(1e-12);
        let r = Rect {
            pose: Pose { x: lerp(e.prev_x, e.x), y: lerp(e.prev_y, e.y), cos: oc / on, sin: os / on },
            half_length: e.half_length,
            half_width: e.half_width,
        };
        let ego = Pose { x: lerp(since.x, now.x), y: lerp(since.y, now.y), cos: ec / en, sin: es / en };
        let (cl, _) = clearance(discs, (ego.x, ego.y, ego.cos, ego.sin), &r);
        // The circles' clearance bounds the rectangles' from below: only a negative one needs
        // the exact test.
        if cl < 0.0 && rects_overlap(&discs.rect(ego), &r) {
            return true;
        }
    }
    false
}

#[inline(always)]
pub fn add<T: Real>(cx: &Context, st: &StepState<T>, form: &OverlapForm, sink: &mut impl Sink<T>) {
    match *form {
        OverlapForm::Indicator { near, since } => indicator(cx, st, near, since, sink),
        OverlapForm::SideViolation { sides, scale } => side_violation(cx, st, sides, scale, sink),
    }
}

/// The safety-distance term of one obstacle mode from the clearance to it.
#[inline(always)]
fn distance<T: Real>(
    st: &StepState<T>,
    (class, probability, safety): (CostClass, f64, f64),
    (clear, g): (T, [T; 3]),
    sink: &mut impl Sink<T>,
) {
    let (v2, dv) = viol2(c::<T>(safety) - clear);
    let (v, dvpos) = positive(st.motion.v);
    // ∂/∂clear of p·v·(safety − clear)² is −p·v·dv.
    let k = v * (-dv) * probability;
    sink.add_violation(
        v2.val() > 0.0,
        class.distance(),
        v * v2 * probability,
        &[(feat::V, v2 * (probability * dvpos)), (feat::X, k * g[0]), (feat::Y, k * g[1]), (feat::TH, k * g[2])],
    );
}

/// [`OverlapForm::Indicator`] and the safety distance over the entries `near`.
#[inline(always)]
fn indicator<T: Real>(cx: &Context, st: &StepState<T>, near: &[u32], since: Option<Pose>, sink: &mut impl Sink<T>) {
    let (w, p, discs) = (cx.world, cx.params, cx.discs);
    let now = Pose { x: st.x.val(), y: st.y.val(), cos: st.cos.val(), sin: st.sin.val() };
    let (s, d) = (st.s.val(), st.d.val());
    // Half extent of the SDV's circles across the path at this step, and how far any point of
    // them moved since the previous step.
    let reach_e = discs.centre_reach();
    let ego_lat = reach_e * st.rel_sin.val().abs() + discs.radius;
    let disc_reach = discs.reach();
    let ego_sweep = since.map_or(0.0, |q| {
        let (mx, my) = (now.x - q.x, now.y - q.y);
        (mx * mx + my * my).sqrt() + reach_e * (now.sin * q.cos - now.cos * q.sin).abs()
    });
    let swept = since.is_some();
    // Past this Frenet distance ahead nothing can matter; the 4 m covers the stretch of `s`
    // against Euclidean distance off the path on curves.
    let far = disc_reach + w.max_reach + w.max_safety.max(if swept { ego_sweep + w.max_sweep } else { 0.0 }) + 4.0;
    for &ix in near {
        let e = &w.entries[ix as usize];
        // Entries are sorted by `fs`: past this one, every later one is farther ahead.
        if e.fs - s > far {
            break;
        }
        // Neither an overlap (now or since the previous step) nor a safety-distance violation is
        // possible when the gap exceeds both extents plus the larger of the safety distance and
        // the relative sweep. The signed distance to the path is 1-Lipschitz, so the lateral
        // Frenet gap is a lower bound of the Euclidean one (0.2 m covers the circle centres'
        // offset on curves).
        let safety = p.safety(e.class);
        let margin = if swept { safety.max(ego_sweep + e.sweep) } else { safety };
        if (e.fd - d).abs() > ego_lat + e.lat_extent + margin + 0.2 {
            continue;
        }
        let o = w.pose(e);
        let (dx, dy) = (o.x - now.x, o.y - now.y);
        let r = disc_reach + o.reach + margin;
        if dx * dx + dy * dy > r * r {
            continue;
        }
        let rect = Rect::of(o);
        let cl = clearance(discs, (st.x, st.y, st.cos, st.sin), &rect);
        let clear = cl.0.val();
        let touches = clear < 0.0 && rects_overlap(&discs.rect(now), &rect);
        if touches || since.is_some_and(|q| collides_between(now, q, o, discs, clear)) {
            sink.add(e.class.overlap(), c(o.probability), &[]);
        }
        distance(st, (e.class, o.probability, safety), cl, sink);
    }
}

/// [`OverlapForm::SideViolation`] and the safety distance over the assigned entries.
#[inline(always)]
fn side_violation<T: Real>(cx: &Context, st: &StepState<T>, sides: &[Assigned], scale: f64, sink: &mut impl Sink<T>) {
    let (w, p, discs) = (cx.world, cx.params, cx.discs);
    let (s, d) = (st.s, st.d);
    let ext = extents(st.rel_sin, st.rel_cos, w.ego_half_length, w.ego_half_width);
    for a in sides {
        let e = &w.entries[a.entry as usize];
        let o = w.pose(e);
        let (v, parts) = side_excess(a, e, (s, d), &ext);
        let (v2, dv) = viol2(v);
        let q = o.probability * scale;
        let g = dv * q;
        let partials = [(parts[0].0, parts[0].1 * g), (parts[1].0, parts[1].1 * g)];
        sink.add_violation(v2.val() > 0.0, e.class.overlap(), v2 * q, &partials);
        // None of the circles can be within the safety distance when the centres are farther
        // apart than both reaches and that distance.
        let safety = p.safety(e.class);
        let (cx_, cy_) = (st.x.val() - o.x, st.y.val() - o.y);
        let r = discs.reach() + o.reach + safety;
        if cx_ * cx_ + cy_ * cy_ > r * r {
            continue;
        }
        let cl = clearance(discs, (st.x, st.y, st.cos, st.sin), &Rect::of(o));
        distance(st, (e.class, o.probability, safety), cl, sink);
    }
}

/// By how far the SDV at `(s, d)` with extents `ext` is past the side `a` keeps entry `e` on
/// (≤ 0: on its side), with its partials over two features.
#[inline(always)]
fn side_excess<T: Real>(a: &Assigned, e: &ObstacleEntry, (s, d): (T, T), ext: &Extents<T>) -> (T, [(usize, T); 2]) {
    match a.side {
        Side::Front => ((s + ext.lon) - (e.fs - a.lon_extent), [(feat::S, c(1.0)), (feat::REL, ext.dlon)]),
        Side::Behind => (c::<T>(e.fs + a.lon_extent) - (s - ext.lon), [(feat::S, c(-1.0)), (feat::REL, ext.dlon)]),
        Side::Left => ((d + ext.lat) - (e.fd - e.lat_extent), [(feat::D, c(1.0)), (feat::REL, ext.dlat)]),
        Side::Right => (c::<T>(e.fd + e.lat_extent) - (d - ext.lat), [(feat::D, c(-1.0)), (feat::REL, ext.dlat)]),
    }
}

/// By how far the SDV at `(s, d)` with relative heading `(rel_sin, rel_cos)` is past the side
/// `a` keeps entry `e` on, m (≤ 0: on its side): the quantity the side-violation form squares.
pub fn side_excess_value(
    a: &Assigned,
    e: &ObstacleEntry,
    (s, d): (f64, f64),
    (rel_sin, rel_cos): (f64, f64),
    (half_length, half_width): (f64, f64),
) -> f64 {
    side_excess(a, e, (s, d), &extents(rel_sin, rel_cos, half_length, half_width)).0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether every point of the rectangle's boundary (and so, the circles being convex and
    /// in a row, all of it) lies in some circle, sampled every 1 cm.
    fn covers(d: &Discs) -> bool {
        let (hl, hw) = (d.half_length, d.half_width);
        let n = ((4.0 * (hl + hw)) / 0.01) as usize;
        (0..=n).all(|i| {
            let s = i as f64 / n as f64 * 4.0 * (hl + hw);
            let (x, y) = if s < 2.0 * hl {
                (-hl + s, hw)
            } else if s < 2.0 * hl + 2.0 * hw {
                (hl, hw - (s - 2.0 * hl))
            } else if s < 4.0 * hl + 2.0 * hw {
                (hl - (s - 2.0 * hl - 2.0 * hw), -hw)
            } else {
                (-hl, -hw + (s - 4.0 * hl - 2.0 * hw))
            };
            d.offsets[..d.count].iter().any(|&o| (x - o).hypot(y) <= d.radius + 1e-9)
        })
    }

    #[test]
    fn long_sdvs_get_more_circles_and_bulge_no_more_than_the_bound() {
        let bulge = |d: &Discs| d.radius - d.half_width;
        // The default car keeps its four circles 1.125 m apart, bulging 0.16 m.
        let car = Discs::cover(4.5, 1.8, 4);
        assert_eq!(car.count, 4);
        assert_eq!(car.offsets[..4], [-1.6875, -0.5625, 0.5625, 1.6875]);
        assert!((bulge(&car) - 0.1613).abs() < 1e-3, "{}", bulge(&car));
        // The longest NGSIM truck, 19.812 × 2.5908 m: in four circles it bulged 1.50 m.
        let four = (19.812f64 / 8.0).hypot(1.2954) - 1.2954;
        assert!((four - 1.4994).abs() < 1e-3, "{four}");
        let truck = Discs::cover(19.812, 2.5908, 4);
        assert_eq!(truck.count, 14);
        assert!(bulge(&truck) <= MAX_BULGE && bulge(&truck) > 0.15, "{}", bulge(&truck));
        // One circle fewer would bulge past the bound: the count is the least that keeps it.
        let fewer = (19.812f64 / 26.0).hypot(1.2954) - 1.2954;
        assert!(fewer > MAX_BULGE, "{fewer}");
        // A minimum above what the bound asks for is kept; the count is capped.
        assert_eq!(Discs::cover(4.5, 1.8, 6).count, 6);
        assert_eq!(Discs::cover(60.0, 2.5, 4).count, MAX_DISCS);
        for d in [car, truck, Discs::cover(60.0, 2.5, 4), Discs::cover(2.0, 2.0, 1), Discs::cover(5.5, 1.8, 4)] {
            assert!(covers(&d), "{d:?}");
        }
    }
}
