//! The continuous cost `f(τ, b*, W; w)` that the trajectory stage minimises: the behaviour
//! stage's 30 sub-costs, per time bucket, in their (sub)differentiable form.
//!
//! Every sub-cost is the behaviour stage's own formula on the same states except overlap: the
//! discrete stage's indicator has no useful gradient, so here each overlap slot holds the
//! squared distance by which the SDV violates the *side* (front, behind, left, right) that the
//! behaviour stage's trajectory `τ*` put each obstacle mode on at that step ([`Side`]), weighted by
//! the mode's probability. The other terms are squares, squared violations, smooth steps and
//! `max`es, so they have gradients everywhere but at kinks, where one side's is taken.
//!
//! Each step's value is a function of a few *features* (Frenet `s` and `d`, heading, speed, …;
//! [`feat`]) of the state and of the one before; each term reports its partials over them, and
//! [`Chain`] maps them to the states once per step. Which obstacle modes can matter at each step
//! is read off `τ*` when the problem is built, so the function being minimised is fixed.

use ipc_types::SubCost::{self, *};
use ipc_types::{EgoState, NUM_SUB_COSTS};

use super::dynamics::{self, A, K, KD, State, TH, V, X, Y};
use super::frenet::{Projection, project};
use super::real::{Real, abs, c, small_sin_cos, viol2};
use crate::behaviour::{BehaviourPlan, Prepared};
use crate::config::{CostParams, PlannerConfig};
use crate::costs::bucket_of;
use crate::costs::headway::required_gap;
use crate::costs::obstacle::Discs;
use crate::path::wrap_angle;
use crate::weights::{TENSOR_LEN, Weights, tensor_index};
use crate::world::{BehaviourWorld, Coverage, ObstaclePose, mask_get};

/// The features one step's sub-costs are functions of.
pub mod feat {
    pub const S: usize = 0;
    pub const D: usize = 1;
    pub const X: usize = 2;
    pub const Y: usize = 3;
    pub const TH: usize = 4;
    pub const K: usize = 5;
    pub const V: usize = 6;
    pub const A: usize = 7;
    pub const KD: usize = 8;
    /// Heading relative to the path at `s`.
    pub const REL: usize = 9;
    /// The previous state's `s`, `a`, `κ̇` and lateral acceleration.
    pub const SP: usize = 10;
    pub const AP: usize = 11;
    pub const KDP: usize = 12;
    pub const LP: usize = 13;
    pub const COUNT: usize = 14;
}
use feat::COUNT as NF;

/// Where one step's sub-cost values and their feature partials go.
pub trait Sink<T: Real> {
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]);
}

/// Which side of the SDV an obstacle mode is on at a step, in the path's frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Front,
    Behind,
    Left,
    Right,
}

/// One obstacle mode that can matter at one step, with the side `τ*` keeps it on.
#[derive(Debug, Clone, Copy)]
pub struct Assigned {
    pub entry: u32,
    pub side: Side,
    /// The obstacle's half extent along the path.
    pub lon_extent: f64,
}

const OVERLAP: [SubCost; 3] = [OverlapVehicle, OverlapPedestrian, OverlapCyclist];
const DISTANCE: [SubCost; 3] = [DistanceVehicle, DistancePedestrian, DistanceCyclist];

/// The SDV's half extents along and across the path at relative heading `rel`, and their
/// derivatives in `rel`.
#[inline(always)]
fn extents<T: Real>(rel: T, hl: f64, hw: f64) -> (T, T, T, T) {
    let (sn, cs) = small_sin_cos(rel);
    let (asn, ssn) = abs(sn);
    let (acs, scs) = abs(cs);
    let lon = acs * hl + asn * hw;
    let lat = acs * hw + asn * hl;
    // d|sin|/drel = sgn(sin)·cos, d|cos|/drel = −sgn(cos)·sin.
    let (dsn, dcs) = (cs * ssn, sn * (-scs));
    (lon, dcs * hl + dsn * hw, lat, dcs * hw + dsn * hl)
}

/// Distance from a point to an oriented rectangle (negative inside) and its gradient.
#[inline(always)]
fn box_distance<T: Real>(px: T, py: T, e: &ObstaclePose) -> (T, T, T) {
    let (rx, ry) = (px - e.x, py - e.y);
    let along = rx * e.cos + ry * e.sin;
    let across = ry * e.cos - rx * e.sin;
    let (aa, sa) = abs(along);
    let (ac, sc) = abs(across);
    let (lx, ly) = (aa - e.half_length, ac - e.half_width);
    // ∂lx/∂p = sa·(cos, sin), ∂ly/∂p = sc·(−sin, cos).
    let (lxx, lxy, lyx, lyy) = (sa * e.cos, sa * e.sin, -sc * e.sin, sc * e.cos);
    let zero = c::<T>(0.0);
    if lx.val() <= 0.0 && ly.val() <= 0.0 {
        if lx.val() >= ly.val() { (lx, zero + lxx, zero + lxy) } else { (ly, zero + lyx, zero + lyy) }
    } else {
        let qx = if lx.val() > 0.0 { lx } else { zero };
        let qy = if ly.val() > 0.0 { ly } else { zero };
        let r = (qx * qx + qy * qy).sqrt();
        let inv = r.recip();
        (r, (qx * lxx + qy * lyx) * inv, (qx * lxy + qy * lyy) * inv)
    }
}

/// Maps one step's feature partials to gradients over the previous and the current state.
#[derive(Debug, Clone, Copy)]
pub struct Chain<T> {
    cur: Projection<T>,
    prev: Projection<T>,
    v_prev: T,
    k_prev: T,
}

impl<T: Real> Chain<T> {
    /// For costs of the states alone (no path features): the fitter's.
    pub fn states_only(prev: &[T; 7]) -> Self {
        let p = Projection::zero();
        Chain { cur: p, prev: p, v_prev: prev[V], k_prev: prev[K] }
    }

    #[inline(always)]
    pub fn apply(&self, p: &[T; NF]) -> ([T; 7], [T; 7]) {
        let zero = c::<T>(0.0);
        let mut g = [zero; 7];
        let mut gp = [zero; 7];
        let ps = p[feat::S] - p[feat::REL] * self.cur.kappa;
        g[X] = p[feat::X] + ps * self.cur.s_x + p[feat::D] * self.cur.d_x;
        g[Y] = p[feat::Y] + ps * self.cur.s_y + p[feat::D] * self.cur.d_y;
        g[TH] = p[feat::TH] + p[feat::REL];
        g[K] = p[feat::K];
        g[V] = p[feat::V];
        g[A] = p[feat::A];
        g[KD] = p[feat::KD];
        gp[X] = p[feat::SP] * self.prev.s_x;
        gp[Y] = p[feat::SP] * self.prev.s_y;
        gp[A] = p[feat::AP];
        gp[KD] = p[feat::KDP];
        gp[V] = p[feat::LP] * self.v_prev * self.k_prev * 2.0;
        gp[K] = p[feat::LP] * self.v_prev * self.v_prev;
        (gp, g)
    }
}

/// The weighted sum `Σ_k w[k]·c_k` of one step and its feature partials.
pub struct Weighted<'w, T> {
    pub w: &'w [f64],
    pub value: T,
    pub feat: [T; NF],
}

/// Callers skip terms that are exactly zero with zero partials (inactive violations): adding them
/// changes nothing in any sink.
impl<T: Real> Sink<T> for Weighted<'_, T> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]) {
        let w = self.w[k.index()];
        if w == 0.0 {
            return;
        }
        self.value += value * w;
        for &(f, p) in partials {
            self.feat[f] += p * w;
        }
    }
}

/// Each sub-cost's value and feature partials at one step, unweighted.
pub struct PerSubCost<T> {
    pub value: [T; NUM_SUB_COSTS],
    pub feat: [[T; NF]; NUM_SUB_COSTS],
}

impl<T: Real> Sink<T> for PerSubCost<T> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, partials: &[(usize, T)]) {
        let i = k.index();
        self.value[i] += value;
        for &(f, p) in partials {
            self.feat[i][f] += p;
        }
    }
}

/// A Gauss–Newton model of one step's weighted cost in feature space: a term of the form
/// `w·ρ·r²` (every square and squared violation here) reports partials `p = 2wρr∇r`, so its
/// Gauss–Newton Hessian `2wρ∇r∇rᵀ` is `p pᵀ / (2·value)`. Terms that are differences over the
/// step (jerk, wrench, lateral jerk) are modelled on the controls instead, and progress is linear.
pub struct GaussNewton<'w> {
    pub w: &'w [f64],
    pub h: [[f64; NF]; NF],
}

impl Sink<f64> for GaussNewton<'_> {
    fn add(&mut self, k: SubCost, value: f64, partials: &[(usize, f64)]) {
        if matches!(k, Jerk | JerkViolation | Wrench | LateralJerk | LateralJerkViolation | Progress) || value <= 1e-12
        {
            return;
        }
        let scale = self.w[k.index()] / (2.0 * value);
        for &(a, pa) in partials {
            for &(b, pb) in partials {
                self.h[a][b] += scale * pa * pb;
            }
        }
    }
}

/// The continuous problem around one behaviour-stage choice.
#[derive(Debug, Clone)]
pub struct Problem<'p> {
    pub world: &'p BehaviourWorld,
    pub costs: &'p CostParams,
    pub discs: Discs,
    /// Farthest any point of the SDV's circles is from its centre.
    ego_reach: f64,
    pub dt: f64,
    /// Steps after the current state.
    pub n: usize,
    pub x0: State,
    /// The behaviour's weights (`[bucket][sub-cost]`), premultiplied by `dt`.
    pub weights: Box<[f64; TENSOR_LEN]>,
    /// `τ*`'s arc length at each step: where each projection's Newton iteration starts.
    pub hints: Vec<f64>,
    sides: Vec<Assigned>,
    side_offsets: Vec<usize>,
    leaders: Vec<Leader>,
    leader_offsets: Vec<usize>,
    /// Factor on the side-violation (continuous overlap) terms: 1 for `f` itself; refinement
    /// raises it only to pull iterates back inside their side assignments (a penalty
    /// continuation), and judges every result by `f`.
    pub side_scale: f64,
}

/// A possible leader at one step: its entry, and the arc length past which the SDV's safe gap
/// to it is violated at zero own speed (its stopping point less both half lengths). The SDV's
/// own stopping distance only adds to that, so a leader whose `stop` lies beyond the SDV's arc
/// length plus its own stopping distance is skipped without reading its entry.
#[derive(Debug, Clone, Copy)]
struct Leader {
    entry: u32,
    stop: f64,
}

/// How much farther than `τ*`'s reach an obstacle mode is still considered.
const NEAR_MARGIN: f64 = 6.0;

impl<'p> Problem<'p> {
    /// The problem around `reference` (`τ*`, state 0 the SDV's current one) in `world`, with the
    /// behaviour's weights `w` (`[bucket][sub-cost]`).
    ///
    /// `band` is where the behaviour's candidates are
    /// ([`LonProfiles::band`](crate::behaviour::LonProfiles::band)): leaders are looked for as far
    /// ahead as any trajectory in it could need, not only `τ*`, so that a refinement that drives
    /// on faster than `τ*` still sees the vehicle it closes in on.
    pub fn new(
        world: &'p BehaviourWorld,
        cfg: &'p PlannerConfig,
        discs: Discs,
        reference: &[EgoState],
        w: &[f64],
        band: &Coverage,
    ) -> Self {
        let dt = cfg.dt;
        let n = reference.len().saturating_sub(1).min(cfg.steps());
        let mut weights = Box::new([0.0; TENSOR_LEN]);
        for (o, x) in weights.iter_mut().zip(w) {
            *o = x * dt;
        }
        let x0 = reference.first().map_or([0.0; 7], dynamics::state_of);
        let mut hints = Vec::with_capacity(n + 1);
        hints.push(world.start.s);
        let (mut sides, mut side_offsets) = (Vec::new(), vec![0]);
        let (mut leaders, mut leader_offsets) = (Vec::new(), vec![0]);
        let p = &cfg.costs;
        let reach_e = discs.offsets[discs.count - 1].abs() + discs.radius;
        for (i, st) in reference.iter().enumerate().skip(1).take(n) {
            let prev = hints[i - 1];
            let hint = prev + st.v.max(0.0) * dt;
            let (s, d) = match world.path.project_from(st.x, st.y, hint) {
                Some((s, d, _)) => (s, d),
                None => world.path.project(st.x, st.y, Some(hint)),
            };
            hints.push(s);
            let rel = wrap_angle(st.theta - world.path.eval(s).theta);
            let (lon, _, lat, _) = extents(rel, world.ego_half_length, world.ego_half_width);
            let lead_tail = world.ego_half_length + world.max_reach + 10.0;
            let own_reach = required_gap(st.v.max(0.0) + 3.0, 0.0, p) + lead_tail;
            // Within the entries every world keeps (the coverage cut reaches this far ahead of
            // the band too), so a cut world and a full one see the same leaders.
            let band_reach = match (band.hi.get(i), band.v_hi.get(i)) {
                (Some(&hi), Some(&v)) if hi.is_finite() && v.is_finite() => {
                    (hi - s).max(0.0) + required_gap(v, 0.0, p) + lead_tail
                }
                _ => 0.0,
            };
            let lead_reach = own_reach.max(band_reach);
            // Entries are sorted by `fs`; none farther along the path than the Euclidean radius
            // (plus slack for curvature) can be near.
            let order = world.step_order(i);
            let back = reach_e + world.max_reach + world.max_safety.max(2.0) + NEAR_MARGIN + 4.0;
            let ahead = back.max(lead_reach);
            let first = order.partition_point(|&ix| world.entries[ix as usize].fs < s - back);
            for &ix in &order[first..] {
                let e = &world.entries[ix as usize];
                if e.fs > s + ahead {
                    break;
                }
                let o = world.pose(e);
                let near = reach_e + o.reach + p.safety_distance[e.class].max(2.0) + NEAR_MARGIN;
                let (dx, dy) = (o.x - st.x, o.y - st.y);
                if dx * dx + dy * dy < near * near {
                    // The obstacle's heading relative to the path at its `s`, as cosine and sine.
                    let pe = world.path.eval(e.fs);
                    let (rc, rs) = (o.cos * pe.cos + o.sin * pe.sin, o.sin * pe.cos - o.cos * pe.sin);
                    let lon_extent = o.half_length * rc.abs() + o.half_width * rs.abs();
                    let (g_lon, lon_side) = if e.fs >= s {
                        ((e.fs - lon_extent) - (s + lon), Side::Front)
                    } else {
                        ((s - lon) - (e.fs + lon_extent), Side::Behind)
                    };
                    let (g_lat, lat_side) = if e.fd >= d {
                        ((e.fd - e.lat_extent) - (d + lat), Side::Left)
                    } else {
                        ((d - lat) - (e.fd + e.lat_extent), Side::Right)
                    };
                    let side = if g_lat >= g_lon { lat_side } else { lon_side };
                    sides.push(Assigned { entry: ix, side, lon_extent });
                }
                let sep = (e.fd - d).abs() - (world.ego_half_width + o.half_width);
                if e.class != 1 && e.fs > s - 2.0 && e.fs - s < lead_reach && sep < p.headway_lateral_fade + 1.5 {
                    let stop = e.fs - world.ego_half_length - o.half_length
                        + e.v_along.max(0.0).powi(2) / (2.0 * p.headway_leader_brake);
                    leaders.push(Leader { entry: ix, stop });
                }
            }
            side_offsets.push(sides.len());
            leader_offsets.push(leaders.len());
        }
        Problem {
            world,
            costs: &cfg.costs,
            discs,
            ego_reach: reach_e,
            dt,
            n,
            x0,
            weights,
            hints,
            sides,
            side_offsets,
            leaders,
            leader_offsets,
            side_scale: 1.0,
        }
    }

    /// The problem around the behaviour stage's `plan` (made from `prepared` with `weights`), in
    /// its behaviour's world. `None` if that behaviour is not in `prepared`.
    pub fn around(prepared: &'p Prepared, plan: &BehaviourPlan, weights: &Weights) -> Option<Self> {
        let b = plan.id.behaviour;
        let set = prepared.set(b)?;
        Some(Problem::new(
            &set.world,
            prepared.config(),
            *prepared.discs(),
            &plan.trajectory,
            weights.behaviour(b.index()),
            &set.lon.band,
        ))
    }

    /// The side assignments of step `i` (1..=n).
    pub fn sides(&self, i: usize) -> &[Assigned] {
        &self.sides[self.side_offsets[i - 1]..self.side_offsets[i]]
    }

    fn leaders(&self, i: usize) -> &[Leader] {
        &self.leaders[self.leader_offsets[i - 1]..self.leader_offsets[i]]
    }

    /// The weights of step `i`'s bucket, × dt.
    pub fn step_weights(&self, i: usize) -> &[f64] {
        let t = bucket_of(i, self.n);
        &self.weights[tensor_index(0, t)..tensor_index(0, t) + NUM_SUB_COSTS]
    }

    pub fn bucket(&self, i: usize) -> usize {
        bucket_of(i, self.n)
    }

    /// Projection of state `i` (state 0 is the SDV's current one, fixed).
    #[inline]
    pub fn project<T: Real>(&self, i: usize, x: &[T; 7]) -> Projection<T> {
        self.project_from(i, x, None)
    }

    /// [`Self::project`] starting from `hint` rather than `τ*`'s arc length.
    #[inline]
    pub fn project_from<T: Real>(&self, i: usize, x: &[T; 7], hint: Option<f64>) -> Projection<T> {
        if i == 0 {
            let zero = c::<T>(0.0);
            let s = self.world.start.s;
            let p = self.world.path.eval(s);
            return Projection {
                s: c(s),
                d: c(self.world.start.d),
                path_theta: c(p.theta),
                kappa: p.kappa,
                s_x: zero,
                s_y: zero,
                d_x: zero,
                d_y: zero,
            };
        }
        project(&self.world.path, x[X], x[Y], hint.unwrap_or(self.hints[i]))
    }

    /// Step `i`'s sub-costs from the previous state `xp` and this one `x` with their
    /// projections, into `sink`; returns the chain that maps feature partials to the states.
    #[inline]
    pub fn step<T: Real>(
        &self,
        i: usize,
        (xp, pp): (&[T; 7], &Projection<T>),
        (x, pc): (&[T; 7], &Projection<T>),
        sink: &mut impl Sink<T>,
    ) -> Chain<T> {
        let (w, p, dt) = (self.world, self.costs, self.dt);
        let (s, d) = (pc.s, pc.d);
        let rel = x[TH] - pc.path_theta;
        // The angle difference is wrapped on its real part; the derivatives are unaffected.
        let rel =
            if rel.val().abs() > std::f64::consts::PI { rel - c::<T>(rel.val() - wrap_angle(rel.val())) } else { rel };
        let (hlon, dhlon, hlat, dhlat) = extents(rel, w.ego_half_length, w.ego_half_width);
        let zero = c::<T>(0.0);
        let v = x[V];
        let (vpos, dvpos) = if v.val() > 0.0 { (v, 1.0) } else { (zero, 0.0) };

        // Obstacles: side violations (overlap slots) and safety distance.
        let mut trig = None;
        for a in self.sides(i) {
            let e = &w.entries[a.entry as usize];
            let (viol, parts): (T, [(usize, T); 2]) = match a.side {
                Side::Front => ((s + hlon) - (e.fs - a.lon_extent), [(feat::S, c(1.0)), (feat::REL, dhlon)]),
                Side::Behind => (c::<T>(e.fs + a.lon_extent) - (s - hlon), [(feat::S, c(-1.0)), (feat::REL, dhlon)]),
                Side::Left => ((d + hlat) - (e.fd - e.lat_extent), [(feat::D, c(1.0)), (feat::REL, dhlat)]),
                Side::Right => (c::<T>(e.fd + e.lat_extent) - (d - hlat), [(feat::D, c(-1.0)), (feat::REL, dhlat)]),
            };
            let ob = w.pose(e);
            let (v2, dv) = viol2(viol);
            if v2.val() > 0.0 {
                let q = ob.probability * self.side_scale;
                let g = dv * q;
                sink.add(OVERLAP[e.class], v2 * q, &[(parts[0].0, parts[0].1 * g), (parts[1].0, parts[1].1 * g)]);
            }
            // Clearance of the nearest circle; none can be within the safety distance when the
            // centres are farther apart than both reaches and that distance.
            let (cx, cy) = (x[X].val() - ob.x, x[Y].val() - ob.y);
            let r = self.ego_reach + ob.reach + p.safety_distance[e.class];
            if cx * cx + cy * cy > r * r {
                continue;
            }
            let (sn, cs) = *trig.get_or_insert_with(|| x[TH].sin_cos());
            let mut best: Option<(T, T, T, f64)> = None;
            for &o in &self.discs.offsets[..self.discs.count] {
                let (dist, gx, gy) = box_distance(x[X] + cs * o, x[Y] + sn * o, ob);
                if best.is_none_or(|b| dist.val() < b.0.val()) {
                    best = Some((dist, gx, gy, o));
                }
            }
            let Some((dist, gx, gy, o)) = best else { continue };
            let (v2, dv) = viol2(c::<T>(p.safety_distance[e.class] + self.discs.radius) - dist);
            if v2.val() > 0.0 {
                let pr = ob.probability;
                let gth = (gy * cs - gx * sn) * o;
                let k = vpos * (-dv) * pr;
                sink.add(
                    DISTANCE[e.class],
                    vpos * v2 * pr,
                    &[(feat::V, v2 * (pr * dvpos)), (feat::X, k * gx), (feat::Y, k * gy), (feat::TH, k * gth)],
                );
            }
        }

        // Path: distance to it and the corridor boundaries.
        sink.add(DrivingPath, d * d, &[(feat::D, d * 2.0)]);
        let (v2, dv) = viol2(d + hlat - (w.corridor_left - p.lane_boundary_margin));
        if v2.val() > 0.0 {
            sink.add(LaneBoundaryLeft, v2, &[(feat::D, dv), (feat::REL, dv * dhlat)]);
        }
        let (v2, dv) = viol2(c::<T>(w.corridor_right + p.lane_boundary_margin) - (d - hlat));
        if v2.val() > 0.0 {
            sink.add(LaneBoundaryRight, v2, &[(feat::D, -dv), (feat::REL, dv * dhlat)]);
        }

        // Headway.
        let own = vpos * vpos / (2.0 * p.headway_ego_brake) + vpos * p.headway_reaction_time + p.headway_min_gap;
        let down = vpos / p.headway_ego_brake + p.headway_reaction_time;
        let (mut hw, mut hs, mut hd, mut hv) = (zero, zero, zero, zero);
        // Rounding room for the prefilter: below it the exact test decides.
        let reach = own.val() + s.val() + 1e-6;
        for l in self.leaders(i) {
            if l.stop > reach {
                continue;
            }
            let e = &w.entries[l.entry as usize];
            if e.fs <= s.val() {
                continue;
            }
            let ob = w.pose(e);
            let vl = e.v_along.max(0.0);
            let gap = c::<T>(e.fs - w.ego_half_length - ob.half_length) - s;
            let viol = own - vl * vl / (2.0 * p.headway_leader_brake) - gap;
            if viol.val() <= 0.0 {
                continue;
            }
            let (ad, sd) = abs(c::<T>(e.fd) - d);
            let sep = ad - (w.ego_half_width + ob.half_width);
            let (lw, dlw) = lateral_weight(sep, p.headway_lateral_fade);
            let pv = viol * ob.probability;
            hw += lw * pv * viol;
            hs += lw * pv * 2.0;
            hv += lw * pv * (down * dvpos * 2.0);
            hd += pv * viol * dlw * (-sd);
        }
        if hw.val() > 0.0 {
            sink.add(Headway, hw, &[(feat::S, hs), (feat::V, hv), (feat::D, hd)]);
        }

        // Route.
        let lane = w.occupied(d.val());
        sink.add(RouteLaneChanges, c(lane.route_changes), &[]);
        if let Some(end) = lane.end_s {
            let (v2, dv) = viol2(c::<T>(p.lane_end_threshold - end + w.ego_half_length) + s);
            if v2.val() > 0.0 {
                sink.add(RouteLaneEnd, v2, &[(feat::S, dv)]);
            }
        }

        // Speed limit and cost-to-go.
        let front = s + w.ego_half_length;
        let mut limit_here = lane.zones.first().map_or(f64::INFINITY, |z| z.1);
        let mut worst: Option<(T, T, T)> = None;
        for &(s0, limit) in &lane.zones {
            if s.val() >= s0 {
                limit_here = limit;
            }
            let gap = c::<T>(s0) - front;
            if gap.val() > 0.0 && limit < v.val() {
                let needed = (v * v - limit * limit) / (gap * 2.0);
                let excess = needed - p.cost_to_go_deceleration;
                if excess.val() > worst.map_or(0.0, |w| w.0.val()) {
                    // ∂needed/∂v = v/gap, ∂needed/∂s = needed/gap (the gap shrinks as s grows).
                    worst = Some((excess, v / gap, needed / gap));
                }
            }
        }
        // Bounded to [0, limit]: reversing is a violation too.
        let (v2, dv) = if limit_here.is_finite() { viol2(v - limit_here) } else { (zero, zero) };
        let (r2, dr) = viol2(-v);
        let rev = crate::costs::speed::REVERSING;
        if v2.val() > 0.0 || r2.val() > 0.0 {
            sink.add(SpeedLimit, v2 + r2 * rev, &[(feat::V, dv - dr * rev)]);
        }
        if let Some((excess, dv_, ds_)) = worst {
            let (v2, dv) = viol2(excess);
            sink.add(CostToGo, v2, &[(feat::V, dv * dv_), (feat::S, dv * ds_)]);
        }

        // Progress, as a rate (× dt in the weights gives metres).
        sink.add(Progress, (pp.s - s) * (1.0 / dt), &[(feat::S, c(-1.0 / dt)), (feat::SP, c(1.0 / dt))]);

        // Yields.
        for y in &w.yields {
            if mask_get(&y.active, i) {
                let (v2, dv) = viol2(front - y.s_stop);
                if v2.val() > 0.0 {
                    sink.add(y.kind, v2 * y.probability, &[(feat::S, dv * y.probability)]);
                }
            }
        }

        dynamics_terms(p, dt, xp, x, sink);

        Chain { cur: *pc, prev: *pp, v_prev: xp[V], k_prev: xp[K] }
    }
}

/// The dynamics family (jerk, acceleration, lateral acceleration and jerk, curvature, twist,
/// wrench) of a step, as in the behaviour stage: differences over the step, κ̇ the state's.
#[inline(always)]
pub fn dynamics_terms<T: Real>(p: &CostParams, dt: f64, xp: &[T; 7], x: &[T; 7], sink: &mut impl Sink<T>) {
    let v = x[V];
    let inv = 1.0 / dt;
    let jerk = (x[A] - xp[A]) * inv;
    sink.add(Jerk, jerk * jerk, &[(feat::A, jerk * (2.0 * inv)), (feat::AP, jerk * (-2.0 * inv))]);
    let (aj, sj) = abs(jerk);
    let (v2, dv) = viol2(aj - p.comfort_jerk);
    if v2.val() > 0.0 {
        sink.add(JerkViolation, v2, &[(feat::A, dv * (sj * inv)), (feat::AP, dv * (-sj * inv))]);
    }
    let a = x[A];
    sink.add(Acceleration, a * a, &[(feat::A, a * 2.0)]);
    let (v2, dv) = if a.val() >= 0.0 {
        viol2(a - p.comfort_acceleration)
    } else {
        let (v2, dv) = viol2(-a - p.comfort_deceleration);
        (v2, -dv)
    };
    if v2.val() > 0.0 {
        sink.add(AccelerationViolation, v2, &[(feat::A, dv)]);
    }
    let lat = v * v * x[K];
    let (lat_v, lat_k) = (v * x[K] * 2.0, v * v);
    sink.add(LateralAcceleration, lat * lat, &[(feat::V, lat * lat_v * 2.0), (feat::K, lat * lat_k * 2.0)]);
    let (al, sl) = abs(lat);
    let (v2, dv) = viol2(al - p.comfort_lateral_acceleration);
    if v2.val() > 0.0 {
        sink.add(LateralAccelerationViolation, v2, &[(feat::V, dv * lat_v * sl), (feat::K, dv * lat_k * sl)]);
    }
    let lat_prev = xp[V] * xp[V] * xp[K];
    let lj = (lat - lat_prev) * inv;
    let g = lj * (2.0 * inv);
    sink.add(LateralJerk, lj * lj, &[(feat::V, g * lat_v), (feat::K, g * lat_k), (feat::LP, -g)]);
    let (alj, slj) = abs(lj);
    let (v2, dv) = viol2(alj - p.comfort_lateral_jerk);
    let g = dv * (slj * inv);
    if v2.val() > 0.0 {
        sink.add(LateralJerkViolation, v2, &[(feat::V, g * lat_v), (feat::K, g * lat_k), (feat::LP, -g)]);
    }
    let k = x[K];
    sink.add(Curvature, k * k, &[(feat::K, k * 2.0)]);
    let kd = x[KD];
    sink.add(Twist, kd * kd, &[(feat::KD, kd * 2.0)]);
    let wr = (kd - xp[KD]) * inv;
    sink.add(Wrench, wr * wr, &[(feat::KD, wr * (2.0 * inv)), (feat::KDP, wr * (-2.0 * inv))]);
}

/// [`crate::costs::headway::lateral_weight`] and its derivative.
#[inline(always)]
fn lateral_weight<T: Real>(sep: T, fade: f64) -> (T, T) {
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

/// A sink that keeps only values, into a tensor bucket row.
pub struct Values<'t> {
    pub tensor: &'t mut [f64; TENSOR_LEN],
    pub bucket: usize,
    pub dt: f64,
}

impl<T: Real> Sink<T> for Values<'_> {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: T, _: &[(usize, T)]) {
        self.tensor[tensor_index(k.index(), self.bucket)] += value.val() * self.dt;
    }
}

impl Problem<'_> {
    /// The continuous cost tensor of a state sequence (state 0 first), `[bucket][sub-cost]`.
    pub fn tensor(&self, states: &[State]) -> Box<[f64; TENSOR_LEN]> {
        self.tensor_and_sides(states).0
    }

    /// [`Self::tensor`] and the largest side-assignment violation (m) in one pass.
    pub fn tensor_and_sides(&self, states: &[State]) -> (Box<[f64; TENSOR_LEN]>, f64) {
        let mut t = Box::new([0.0; TENSOR_LEN]);
        let mut worst: f64 = 0.0;
        let Some(first) = states.first() else { return (t, worst) };
        let mut pp = self.project(0, first);
        for i in 1..=self.n.min(states.len().saturating_sub(1)) {
            let pc = self.project(i, &states[i]);
            let mut sink = Values { tensor: &mut t, bucket: self.bucket(i), dt: self.dt };
            self.step(i, (&states[i - 1], &pp), (&states[i], &pc), &mut sink);
            worst = worst.max(self.step_side_violation(i, &states[i], &pc));
            pp = pc;
        }
        (t, worst)
    }

    /// The Gauss–Newton Hessian of each step's cost over its own state (7 × 7, steps 1..=n at
    /// indices 0..n), along `states`: the state part of the refinement's preconditioner.
    /// `proj`, when given, holds the states' projections (from the gradient evaluation there).
    pub fn gauss_newton(&self, states: &[State], proj: Option<&[Projection<f64>]>) -> Vec<[[f64; 7]; 7]> {
        let m = self.n.min(states.len().saturating_sub(1));
        let mut out = vec![[[0.0; 7]; 7]; m];
        if states.is_empty() {
            return out;
        }
        let proj = proj.filter(|p| p.len() == states.len());
        let project = |i: usize| proj.map_or_else(|| self.project(i, &states[i]), |p| p[i]);
        let mut pp = project(0);
        for i in 1..=m {
            let pc = project(i);
            let mut sink = GaussNewton { w: self.step_weights(i), h: [[0.0; NF]; NF] };
            let chain = self.step(i, (&states[i - 1], &pp), (&states[i], &pc), &mut sink);
            // Cᵀ H C, keeping the current state's block.
            let mut g = [[0.0; NF]; 7];
            for j in 0..NF {
                let col: [f64; NF] = std::array::from_fn(|r| sink.h[r][j]);
                let (_, gc) = chain.apply(&col);
                for (row, v) in g.iter_mut().zip(gc) {
                    row[j] = v;
                }
            }
            for (o, row) in out[i - 1].iter_mut().zip(&g) {
                *o = chain.apply(row).1;
            }
            pp = pc;
        }
        out
    }

    /// The largest side-assignment violation along `states`, m (≤ 0 where every obstacle mode
    /// is clear of its side; 0 without any).
    pub fn side_violation(&self, states: &[State]) -> f64 {
        (1..=self.n.min(states.len().saturating_sub(1)))
            .map(|i| self.step_side_violation(i, &states[i], &self.project(i, &states[i])))
            .fold(0.0, f64::max)
    }

    /// Largest side-assignment violation at step `i`, m.
    fn step_side_violation(&self, i: usize, x: &State, pc: &Projection<f64>) -> f64 {
        let rel = wrap_angle(x[TH] - pc.path_theta);
        let (hlon, _, hlat, _) = extents(rel, self.world.ego_half_length, self.world.ego_half_width);
        let mut worst = f64::NEG_INFINITY;
        for a in self.sides(i) {
            let e = &self.world.entries[a.entry as usize];
            let v = match a.side {
                Side::Front => (pc.s + hlon) - (e.fs - a.lon_extent),
                Side::Behind => (e.fs + a.lon_extent) - (pc.s - hlon),
                Side::Left => (pc.d + hlat) - (e.fd - e.lat_extent),
                Side::Right => (e.fd + e.lat_extent) - (pc.d - hlat),
            };
            worst = worst.max(v);
        }
        worst
    }
}
