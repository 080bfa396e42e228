//! Reference paths and the Frenet frame (Werling et al. 2010) along them.
//!
//! A path is a chain of circular arcs of equal length `h`: knot `i` has heading `θᵢ`, and the arc
//! from knot `i` to `i+1` has constant curvature `κᵢ = (θᵢ₊₁ − θᵢ)/h`. The chain is parameterised
//! exactly by arc length, `dθ/ds = κ` and `dr/ds = (cos θ, sin θ)` hold everywhere, so Γ and Γ⁻¹
//! below are exact inverses of each other (up to the projection's Newton tolerance), and the
//! curvature terms of the transforms use the path's true curvature (`κ' = 0` inside an arc).

use ipc_types::Point2;

/// Why a polyline could not become a reference path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    #[error("a reference path needs at least 2 distinct points")]
    TooShort,
    #[error("knot spacing {0} must be positive and finite")]
    BadSpacing(f64),
}

#[derive(Debug, Clone, Copy)]
struct Knot {
    x: f64,
    y: f64,
    theta: f64,
    cos: f64,
    sin: f64,
    /// Curvature of the arc that starts at this knot.
    kappa: f64,
}

/// A point on the path: position, heading (and its cosine and sine) and curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub cos: f64,
    pub sin: f64,
    pub kappa: f64,
}

#[derive(Debug, Clone)]
pub struct ReferencePath {
    h: f64,
    inv_h: f64,
    knots: Vec<Knot>,
    /// Heading bounds over runs of blocks of [`HEADING_BLOCK`] arcs, as a sparse table: level
    /// `l`, entry `i` covers blocks `i .. i + 2^l` (`heading_bounds` reads two entries).
    blocks: Vec<Vec<HeadingBounds>>,
}

/// Arcs per block of [`ReferencePath::heading_bounds`]: its queries cost one step per block.
const HEADING_BLOCK: usize = 64;

/// A heading with its cosine and sine.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Heading {
    pub theta: f64,
    pub cos: f64,
    pub sin: f64,
}

/// The least and greatest heading over a stretch of path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadingBounds {
    pub lo: Heading,
    pub hi: Heading,
}

impl HeadingBounds {
    fn of(k: &Knot) -> Self {
        let h = Heading { theta: k.theta, cos: k.cos, sin: k.sin };
        HeadingBounds { lo: h, hi: h }
    }

    fn widen(&mut self, o: &HeadingBounds) {
        if o.lo.theta < self.lo.theta {
            self.lo = o.lo;
        }
        if o.hi.theta > self.hi.theta {
            self.hi = o.hi;
        }
    }
}

/// `(x, y)` in the frame of an arc's start point `p`: along `ξ`, across `η`, `q = 1 − κη` and
/// `z = κξ/q` (the tangent of the angle the foot point is round the arc).
#[inline(always)]
fn arc_frame(p: &PathPoint, x: f64, y: f64) -> (f64, f64, f64, f64) {
    let (ex, ey) = (x - p.x, y - p.y);
    let xi = ex * p.cos + ey * p.sin;
    let eta = ey * p.cos - ex * p.sin;
    let q = 1.0 - eta * p.kappa;
    (xi, eta, q, xi * p.kappa / q)
}

/// `sin(x)/x` and `(1 − cos x)/x`, accurate to ~1e-16 for |x| ≤ 0.25 by their series.
#[inline(always)]
fn arc_factors(x: f64) -> (f64, f64) {
    if x.abs() <= 0.25 {
        let x2 = x * x;
        // Reciprocals as constants: a division per term would dominate the path lookups.
        const S3: f64 = 1.0 / 6.0;
        const S5: f64 = 1.0 / 20.0;
        const S7: f64 = 1.0 / 42.0;
        const S9: f64 = 1.0 / 72.0;
        const C4: f64 = 1.0 / 12.0;
        const C6: f64 = 1.0 / 30.0;
        const C8: f64 = 1.0 / 56.0;
        const C10: f64 = 1.0 / 90.0;
        let s = 1.0 - x2 * S3 * (1.0 - x2 * S5 * (1.0 - x2 * S7 * (1.0 - x2 * S9)));
        let c = x * 0.5 * (1.0 - x2 * C4 * (1.0 - x2 * C6 * (1.0 - x2 * C8 * (1.0 - x2 * C10))));
        (s, c)
    } else {
        let (sn, cs) = x.sin_cos();
        (sn / x, (1.0 - cs) / x)
    }
}

impl ReferencePath {
    /// Fits an arc chain with knot spacing `h` to a polyline.
    ///
    /// The polyline is resampled every `h`; headings come from central differences, smoothed over
    /// ±`smoothing` metres (a triangular window) so that small kinks of surveyed lane centres do
    /// not turn into curvature spikes or steps (moving averages keep a constant-curvature arc
    /// exact).
    pub fn from_polyline(points: &[Point2], h: f64, smoothing: f64) -> Result<Self, PathError> {
        if !(h > 0.0 && h.is_finite()) {
            return Err(PathError::BadSpacing(h));
        }
        let mut cum = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        cum.push(0.0);
        for w in points.windows(2) {
            acc += (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            cum.push(acc);
        }
        if points.len() < 2 || acc < h {
            return Err(PathError::TooShort);
        }
        let n = (acc / h).floor() as usize + 1;
        let mut q = Vec::with_capacity(n);
        let mut seg = 0;
        for i in 0..n {
            let s = i as f64 * h;
            while seg + 2 < points.len() && cum[seg + 1] < s {
                seg += 1;
            }
            let len = cum[seg + 1] - cum[seg];
            let u = if len > 0.0 { ((s - cum[seg]) / len).clamp(0.0, 1.0) } else { 0.0 };
            let (a, b) = (points[seg], points[seg + 1]);
            q.push((a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)));
        }
        // Unwrapped headings by differences.
        let mut theta = Vec::with_capacity(n);
        for i in 0..n {
            let (i0, i1) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let (i0, i1) = if i0 == i1 { (0, n - 1) } else { (i0, i1) };
            let t = (q[i1].1 - q[i0].1).atan2(q[i1].0 - q[i0].0);
            theta.push(t);
        }
        for i in 1..n {
            let mut t = theta[i];
            while t - theta[i - 1] > std::f64::consts::PI {
                t -= 2.0 * std::f64::consts::PI;
            }
            while t - theta[i - 1] < -std::f64::consts::PI {
                t += 2.0 * std::f64::consts::PI;
            }
            theta[i] = t;
        }
        // One-sided differences give the chord heading half a knot inwards: extrapolate instead.
        if n >= 4 {
            theta[0] = 2.0 * theta[1] - theta[2];
            theta[n - 1] = 2.0 * theta[n - 2] - theta[n - 3];
        }
        // Two passes of a moving average over ±smoothing/√2 each: a triangular window as wide
        // (in standard deviation) as one moving average over ±smoothing. One pass leaves the
        // curvature (the heading's difference) a step function that jumps whenever a kink of the
        // polyline enters or leaves the window: along NGSIM's 144 lane centres at 20 m/s, 3.28
        // m/s³ rms of lateral jerk at ±6 m against 2.51 after two passes (2.01 against 0.66 at
        // ±12 m), which the planner avoided by braking. After two passes curvature is continuous.
        let half = (smoothing / (std::f64::consts::SQRT_2 * h)).round() as usize;
        let average = |theta: &[f64]| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    // Symmetric window, shrunk at the ends, so linear headings stay exact.
                    let w = half.min(i).min(n - 1 - i);
                    let sum: f64 = theta[i - w..=i + w].iter().sum();
                    sum / (2 * w + 1) as f64
                })
                .collect()
        };
        let smoothed = average(&average(&theta));
        let mut knots = Vec::with_capacity(n);
        let (mut x, mut y) = q[0];
        for i in 0..n {
            let th = smoothed[i];
            let kappa = if i + 1 < n { (smoothed[i + 1] - th) / h } else { 0.0 };
            knots.push(Knot { x, y, theta: th, cos: th.cos(), sin: th.sin(), kappa });
            let (sf, cf) = arc_factors(kappa * h);
            let (c, s) = (th.cos(), th.sin());
            x += h * (c * sf - s * cf);
            y += h * (s * sf + c * cf);
        }
        // Headings are linear along each arc, so a block's extremes are at its knots (the next
        // block's first knot included: it ends the block's last arc).
        let base: Vec<HeadingBounds> = (0..n.div_ceil(HEADING_BLOCK))
            .map(|b| {
                let (from, to) = (b * HEADING_BLOCK, ((b + 1) * HEADING_BLOCK).min(n - 1));
                let mut hb = HeadingBounds::of(&knots[from]);
                for k in &knots[from..=to] {
                    hb.widen(&HeadingBounds::of(k));
                }
                hb
            })
            .collect();
        let mut blocks = vec![base];
        while let Some(prev) = blocks.last().filter(|p| p.len() > 1) {
            let half = 1 << (blocks.len() - 1);
            let next: Vec<HeadingBounds> = (0..prev.len().saturating_sub(half))
                .map(|i| {
                    let mut hb = prev[i];
                    hb.widen(&prev[i + half]);
                    hb
                })
                .collect();
            if next.is_empty() {
                break;
            }
            blocks.push(next);
        }
        Ok(ReferencePath { h, inv_h: 1.0 / h, knots, blocks })
    }

    /// Bounds on the path's heading over arc lengths `[a, b]`, straight extensions included:
    /// exact at block granularity, so possibly wider than the stretch itself, never narrower.
    pub fn heading_bounds(&self, a: f64, b: f64) -> HeadingBounds {
        let last = self.knots.len() - 1;
        let base = &self.blocks[0];
        let block = |s: f64| {
            let i = if s.is_nan() || s <= 0.0 { 0.0 } else { (s * self.inv_h).min(last as f64) };
            (i as usize / HEADING_BLOCK).min(base.len() - 1)
        };
        let (first, end) = (block(a.min(b)), block(a.max(b)));
        // Two overlapping runs of 2^l blocks cover [first, end].
        let l = (usize::BITS - 1 - (end - first + 1).leading_zeros()) as usize;
        let level = &self.blocks[l];
        let mut hb = level[first];
        hb.widen(&level[end + 1 - (1 << l)]);
        hb
    }

    pub fn length(&self) -> f64 {
        (self.knots.len() - 1) as f64 * self.h
    }

    pub fn spacing(&self) -> f64 {
        self.h
    }

    /// The point at arc length `s`. Before 0 and past the end the path goes on straight.
    #[inline]
    pub fn eval(&self, s: f64) -> PathPoint {
        let last = self.knots.len() - 1;
        let (i, u) = if s < 0.0 {
            (0, s)
        } else {
            let i = ((s * self.inv_h) as usize).min(last);
            (i, s - i as f64 * self.h)
        };
        let k = &self.knots[i];
        let kappa = if s < 0.0 || i == last { 0.0 } else { k.kappa };
        let xk = kappa * u;
        let (sf, cf) = arc_factors(xk);
        let x = k.x + u * (k.cos * sf - k.sin * cf);
        let y = k.y + u * (k.sin * sf + k.cos * cf);
        // cos/sin of θ + xk without trig: cos xk = 1 − xk·cf, sin xk = xk·sf.
        let (cx, sx) = (1.0 - xk * cf, xk * sf);
        PathPoint { x, y, theta: k.theta + xk, cos: k.cos * cx - k.sin * sx, sin: k.sin * cx + k.cos * sx, kappa }
    }

    /// The arc that arc length `s` lies on: its index (−1 before the path, where it goes on
    /// straight from the first knot), the arc length where it starts, and its start point with
    /// the arc's curvature (0 on the straight extensions). [`Self::eval`] reads the same arcs.
    #[inline]
    pub fn arc_at(&self, s: f64) -> (i64, f64, PathPoint) {
        let last = self.knots.len() - 1;
        let (i, idx) = if s < 0.0 {
            (0, -1)
        } else {
            let i = ((s * self.inv_h) as usize).min(last);
            (i, i as i64)
        };
        let k = &self.knots[i];
        let kappa = if s < 0.0 || i == last { 0.0 } else { k.kappa };
        (idx, i as f64 * self.h, PathPoint { x: k.x, y: k.y, theta: k.theta, cos: k.cos, sin: k.sin, kappa })
    }

    /// The arc the foot point of `(x, y)` lies on, found from the arc `hint` lies on by hopping,
    /// arc to arc, to where the closed-form projection onto each circle lands (usually no hop):
    /// the arc's start `s₀` and start point, and the foot's offset `u` along it. `None` past a
    /// centre of curvature or if the hops do not settle.
    #[inline(always)]
    pub fn foot_arc(&self, x: f64, y: f64, hint: f64) -> Option<(f64, PathPoint, f64)> {
        let (mut seg, mut s0, mut p) = self.arc_at(hint);
        for _ in 0..8 {
            let (xi, _, q, z) = arc_frame(&p, x, y);
            if q <= 1e-9 {
                return None;
            }
            // u = atan2(κξ, 1 − κη)/κ, stable at κ → 0.
            let u = if z.abs() < 0.05 {
                // atan(z)/z by its series (error below z⁸/9 ≈ 4e-12).
                let z2 = z * z;
                const C3: f64 = 1.0 / 3.0;
                const C7: f64 = 1.0 / 7.0;
                xi / q * (1.0 - z2 * (C3 - z2 * (0.2 - z2 * C7)))
            } else {
                z.atan() / p.kappa
            };
            // A hop moves at most one arc's worth (and a bit) at a time; but past either end the
            // path goes on straight for ever, so there the foot may lie any distance out.
            let last = self.knots.len() as i64 - 1;
            let lo = if seg < 0 { f64::NEG_INFINITY } else { -8.0 };
            let hi = if seg == last { f64::INFINITY } else { 8.0 + self.h };
            let u = u.clamp(lo, hi);
            let (next, start, point) = self.arc_at(s0 + u);
            if next == seg {
                return Some((s0, p, u));
            }
            (seg, s0, p) = (next, start, point);
        }
        None
    }

    /// Γ for a position from a nearby arc length `hint` ([`Self::foot_arc`], exact): `(s, d)`
    /// and the path point at `s`. `None` where `foot_arc` gives up (the caller then falls back
    /// to [`Self::project_point`]).
    #[inline]
    pub fn project_from(&self, x: f64, y: f64, hint: f64) -> Option<(f64, f64, PathPoint)> {
        let (s0, p, u) = self.foot_arc(x, y, hint)?;
        // d = (1 − √((κξ)² + (1 − κη)²))/κ, stable at κ → 0.
        let (xi, eta, q, z) = arc_frame(&p, x, y);
        let m = q * (1.0 + z * z).sqrt();
        let d = (2.0 * eta - (eta * eta + xi * xi) * p.kappa) / (1.0 + m);
        Some((s0 + u, d, self.eval(s0 + u)))
    }

    /// Γ⁻¹ for a position: Frenet `(s, d)` to Cartesian `(x, y)`.
    pub fn to_cartesian(&self, s: f64, d: f64) -> (f64, f64) {
        let p = self.eval(s);
        (p.x - d * p.sin, p.y + d * p.cos)
    }

    /// Γ for a position: the Frenet `(s, d)` of `(x, y)`, `d` positive to the left.
    ///
    /// `hint` is a guess of the answer (the previous step's, moved on, say), from which Newton's
    /// method starts; without it the nearest knot is searched over the whole path first.
    pub fn project(&self, x: f64, y: f64, hint: Option<f64>) -> (f64, f64) {
        let (s, d, _) = self.project_point(x, y, hint);
        (s, d)
    }

    /// [`Self::project`], also returning the path point at the projection.
    pub fn project_point(&self, x: f64, y: f64, hint: Option<f64>) -> (f64, f64, PathPoint) {
        let n = self.knots.len();
        let d2 = |i: usize| {
            let k = &self.knots[i];
            (k.x - x).powi(2) + (k.y - y).powi(2)
        };
        let mut s = match hint {
            Some(s) => s,
            None => {
                // A coarse scan, then downhill to the nearest knot.
                let mut best = (0..n).step_by(4).min_by(|&a, &b| d2(a).total_cmp(&d2(b))).unwrap_or(0);
                loop {
                    let here = d2(best);
                    if best + 1 < n && d2(best + 1) < here {
                        best += 1;
                    } else if best > 0 && d2(best - 1) < here {
                        best -= 1;
                    } else {
                        break;
                    }
                }
                best as f64 * self.h
            }
        };
        // Newton on f(s) = (p − r(s))·t(s) = 0; f'(s) = −(1 − κ d). Once a step is below
        // 1e-3 m, the error after it is of order κ·step² < 1e-7 m: stop there, taking that last
        // step (the offset `d`, evaluated before it, is off by the same second-order amount).
        let mut p = self.eval(s);
        for _ in 0..30 {
            let (ex, ey) = (x - p.x, y - p.y);
            let f = ex * p.cos + ey * p.sin;
            let d = -ex * p.sin + ey * p.cos;
            let fp = -(1.0 - p.kappa * d);
            let step = if fp.abs() > 1e-9 { -f / fp } else { f };
            let step = step.clamp(-8.0, 8.0);
            s += step;
            if step.abs() < 1e-3 {
                return (s, d, p);
            }
            p = self.eval(s);
        }
        (s, -(x - p.x) * p.sin + (y - p.y) * p.cos, p)
    }

    /// Γ for a full state: Cartesian `[x, y, θ, κ, v, a]` to Frenet `(s, ṡ, s̈, d, d', d'')`
    /// with `'` = d/ds.
    pub fn state_to_frenet(&self, x: f64, y: f64, theta: f64, kappa: f64, v: f64, a: f64) -> FrenetState {
        let (s, d) = self.project(x, y, None);
        let p = self.eval(s);
        let dth = wrap_angle(theta - p.theta);
        let q = 1.0 - p.kappa * d;
        let (tan, cos) = (dth.tan(), dth.cos());
        let dp = q * tan;
        let s_dot = v * cos / q;
        // κr' = 0 inside an arc.
        let kd = kappa * q / cos - p.kappa;
        let dpp = -(p.kappa * dp) * tan + q / (cos * cos) * kd;
        let s_ddot = (a * cos - s_dot * s_dot * (dp * kd - p.kappa * dp)) / q;
        FrenetState { s, s_dot, s_ddot, d, dp, dpp }
    }

    /// Γ⁻¹ for a full state. Returns `None` past the path's centre of curvature (`1 − κd ≤ 0`).
    #[inline]
    pub fn state_to_cartesian(&self, f: &FrenetState) -> Option<CartesianState> {
        let p = self.eval(f.s);
        frenet_to_cartesian(&p, f)
    }
}

/// Frenet state of a point moving along a path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrenetState {
    pub s: f64,
    pub s_dot: f64,
    pub s_ddot: f64,
    pub d: f64,
    /// dd/ds
    pub dp: f64,
    /// d²d/ds²
    pub dpp: f64,
}

/// Cartesian state with the heading as cosine and sine (the angle itself costs an `atan2`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CartesianState {
    pub x: f64,
    pub y: f64,
    pub cos: f64,
    pub sin: f64,
    pub kappa: f64,
    pub v: f64,
    pub a: f64,
}

impl CartesianState {
    pub fn theta(&self) -> f64 {
        self.sin.atan2(self.cos)
    }
}

/// Werling et al. (2010), eqs. for Γ⁻¹, with κr' = 0.
#[inline(always)]
pub fn frenet_to_cartesian(p: &PathPoint, f: &FrenetState) -> Option<CartesianState> {
    let q = 1.0 - p.kappa * f.d;
    if q <= 1e-6 {
        return None;
    }
    let inv_q = 1.0 / q;
    let tan = f.dp * inv_q;
    let sec = (1.0 + tan * tan).sqrt();
    let cos = 1.0 / sec;
    let sin = tan * cos;
    let kappa = ((f.dpp + p.kappa * f.dp * tan) * cos * cos * inv_q + p.kappa) * cos * inv_q;
    let v = f.s_dot * q * sec;
    let dth_p = kappa * q * sec - p.kappa;
    let a = f.s_ddot * q * sec + f.s_dot * f.s_dot * sec * (q * tan * dth_p - p.kappa * f.dp);
    Some(CartesianState {
        x: p.x - f.d * p.sin,
        y: p.y + f.d * p.cos,
        cos: p.cos * cos - p.sin * sin,
        sin: p.sin * cos + p.cos * sin,
        kappa,
        v,
        a,
    })
}

pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut a = a % two_pi;
    if a > std::f64::consts::PI {
        a -= two_pi;
    } else if a < -std::f64::consts::PI {
        a += two_pi;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    fn arc(radius: f64, length: f64, ds: f64) -> Vec<Point2> {
        let n = (length / ds) as usize + 1;
        (0..n)
            .map(|i| {
                let th = i as f64 * ds / radius;
                Point2 { x: radius * th.sin(), y: radius * (1.0 - th.cos()) }
            })
            .collect()
    }

    /// Past either end the path goes on straight: a point far beyond it projects onto that
    /// extension, from a hint on the path too (the hops once stopped 8.5 m past the end).
    #[test]
    fn points_beyond_the_ends_project_onto_the_straight_extensions() {
        let p = ReferencePath::from_polyline(&arc(80.0, 100.0, 1.0), 0.5, 0.0).unwrap();
        let len = p.length();
        for (s, d) in [(len + 3.0, 1.5), (len + 12.0, -3.3), (len + 60.0, 2.0), (-4.0, 1.0), (-25.0, -2.5)] {
            let (x, y) = p.to_cartesian(s, d);
            // From the nearest end (where the last projection of a road user that drives on
            // past it lands), and from the answer.
            for hint in [if s > 0.0 { len - 1.0 } else { 0.5 }, s] {
                let (fs, fd, _) = p.project_from(x, y, hint).unwrap_or_else(|| p.project_point(x, y, Some(hint)));
                close(fs, s, 1e-6);
                close(fd, d, 1e-6);
            }
            let (fs, fd) = p.project(x, y, None);
            close(fs, s, 1e-6);
            close(fd, d, 1e-6);
        }
    }

    #[test]
    fn heading_bounds_hold_every_heading_of_the_stretch() {
        // An S-bend: headings rise, then fall, so extremes lie inside stretches too.
        let pts: Vec<Point2> = (0..=600)
            .map(|i| {
                let x = i as f64 * 0.5;
                Point2 { x, y: 20.0 * (x / 40.0).sin() }
            })
            .collect();
        let p = ReferencePath::from_polyline(&pts, 0.5, 0.0).unwrap();
        let mut widest: f64 = 0.0;
        for (a, b) in [(-20.0, 5.0), (3.0, 40.0), (30.0, 31.0), (55.0, 170.0), (120.0, 400.0), (250.0, 260.0)] {
            let hb = p.heading_bounds(a, b);
            assert!(hb.lo.theta <= hb.hi.theta);
            close(hb.lo.cos, hb.lo.theta.cos(), 1e-12);
            close(hb.hi.sin, hb.hi.theta.sin(), 1e-12);
            let mut s = a;
            while s <= b {
                let th = p.eval(s).theta;
                assert!(
                    th >= hb.lo.theta - 1e-12 && th <= hb.hi.theta + 1e-12,
                    "[{a}, {b}] at {s}: {th} not in {hb:?}"
                );
                s += 0.05;
            }
            widest = widest.max(hb.hi.theta - hb.lo.theta);
        }
        assert!(widest > 0.8, "the bend is exercised: {widest}");
    }

    /// A kink of a polyline turns into a curvature bump that rises and falls gradually (no
    /// step for the lateral jerk to see), still turning by the kink's angle and no wider than
    /// the smoothing window.
    #[test]
    fn a_kink_becomes_continuous_curvature() {
        let angle: f64 = 0.05;
        let mut pts: Vec<Point2> = (0..=60).map(|i| Point2 { x: i as f64, y: 0.0 }).collect();
        pts.extend((1..=60).map(|i| Point2 { x: 60.0 + i as f64 * angle.cos(), y: i as f64 * angle.sin() }));
        let (h, smoothing) = (0.5, 6.0);
        let p = ReferencePath::from_polyline(&pts, h, smoothing).unwrap();
        let k: Vec<f64> = p.knots.iter().map(|k| k.kappa).collect();
        let peak = k.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let biggest_step = k.windows(2).fold(0.0f64, |m, w| m.max((w[1] - w[0]).abs()));
        // One moving average makes the bump a box (a step as tall as its peak); a triangular
        // window rises over about 2·smoothing/√2 / h knots.
        assert!(biggest_step < 0.15 * peak, "step {biggest_step} against peak {peak}");
        close(k.iter().sum::<f64>() * h, angle, 1e-9);
        let wide = k.iter().filter(|x| x.abs() > 1e-12).count() as f64 * h;
        assert!(wide <= 2.0 * smoothing * std::f64::consts::SQRT_2 + 2.0 * h, "bump {wide} m wide");
    }

    #[test]
    fn arc_chain_reproduces_a_circle() {
        let path = ReferencePath::from_polyline(&arc(50.0, 120.0, 1.0), 0.5, 3.0).unwrap();
        for i in 0..200 {
            let s = i as f64 * 0.55;
            let p = path.eval(s);
            let r = (p.x.powi(2) + (p.y - 50.0).powi(2)).sqrt();
            assert!((r - 50.0).abs() < 2e-3, "radius {r} at s {s}");
            assert!((p.kappa - 0.02).abs() < 1e-3, "kappa {} at {s}", p.kappa);
        }
    }

    #[test]
    fn position_round_trip_on_a_curve() {
        let path = ReferencePath::from_polyline(&arc(30.0, 80.0, 0.7), 0.5, 2.0).unwrap();
        for i in 0..60 {
            let s = 1.0 + i as f64 * 1.3;
            for d in [-4.0, -1.5, 0.0, 0.7, 3.9] {
                let (x, y) = path.to_cartesian(s, d);
                let (s2, d2) = path.project(x, y, None);
                let (x2, y2) = path.to_cartesian(s2, d2);
                assert!((x - x2).hypot(y - y2) < 1e-6, "round trip {s} {d}");
                assert!((s - s2).abs() < 1e-6 && (d - d2).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn state_round_trip_on_a_curve() {
        let path = ReferencePath::from_polyline(&arc(40.0, 100.0, 1.0), 0.5, 2.0).unwrap();
        let f = FrenetState { s: 33.3, s_dot: 12.0, s_ddot: -0.7, d: 1.2, dp: 0.05, dpp: -0.004 };
        let c = path.state_to_cartesian(&f).unwrap();
        let g = path.state_to_frenet(c.x, c.y, c.theta(), c.kappa, c.v, c.a);
        for (a, b) in [(f.s, g.s), (f.d, g.d), (f.s_dot, g.s_dot), (f.s_ddot, g.s_ddot), (f.dp, g.dp), (f.dpp, g.dpp)] {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn cartesian_state_matches_finite_differences_of_positions() {
        // The Γ⁻¹ heading, speed and curvature must be those of the curve it traces.
        let path = ReferencePath::from_polyline(&arc(25.0, 100.0, 0.5), 0.5, 1.0).unwrap();
        let traj = |t: f64| FrenetState {
            s: 10.0 + 8.0 * t + 0.3 * t * t,
            s_dot: 8.0 + 0.6 * t,
            s_ddot: 0.6,
            d: 0.5 + 0.1 * (10.0 + 8.0 * t + 0.3 * t * t - 10.0),
            dp: 0.1,
            dpp: 0.0,
        };
        let t = 1.0;
        let e = 1e-4;
        let c = path.state_to_cartesian(&traj(t)).unwrap();
        let cp = path.state_to_cartesian(&traj(t + e)).unwrap();
        let cm = path.state_to_cartesian(&traj(t - e)).unwrap();
        let (vx, vy) = ((cp.x - cm.x) / (2.0 * e), (cp.y - cm.y) / (2.0 * e));
        assert!((vx.hypot(vy) - c.v).abs() < 1e-5);
        assert!((vy.atan2(vx) - c.theta()).abs() < 1e-6);
        let speed_fd = |a: &CartesianState| a.v;
        assert!(((speed_fd(&cp) - speed_fd(&cm)) / (2.0 * e) - c.a).abs() < 1e-4);
        let dth = wrap_angle(cp.theta() - cm.theta()) / (2.0 * e);
        assert!((dth / c.v - c.kappa).abs() < 1e-5);
    }
}
