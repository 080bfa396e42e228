//! Γ for a position, differentiably: the Frenet `(s, d)` of a point and their gradients.
//!
//! The reference path is a chain of arcs, so near a foot point it *is* one circle (or line) and
//! the projection has a closed form. The foot point is found on real parts by Newton's method;
//! the closed form around it then carries every derivative exactly, to any order, whatever the
//! scalar type.

use crate::path::ReferencePath;
use crate::real::{Real, c, small_sin_cos};

/// A point's Frenet coordinates and what the costs need with them.
#[derive(Debug, Clone, Copy)]
pub struct Projection<T> {
    pub s: T,
    pub d: T,
    /// Heading of the path at `s`.
    pub path_theta: T,
    /// Curvature of the path at `s` (constant on an arc).
    pub kappa: f64,
    /// `∂s/∂(x, y) = t̂ / (1 − κd)` and `∂d/∂(x, y) = n̂`.
    pub s_x: T,
    pub s_y: T,
    pub d_x: T,
    pub d_y: T,
}

impl<T: Real> Projection<T> {
    /// A placeholder for costs that do not use the path.
    pub fn zero() -> Self {
        let z = c::<T>(0.0);
        Projection { s: z, d: z, path_theta: z, kappa: 0.0, s_x: z, s_y: z, d_x: z, d_y: z }
    }
}

/// `atan(z)/z`, smooth through 0.
#[inline(always)]
fn atanc<T: Real>(z: T) -> T {
    if z.val().abs() < 0.05 {
        let z2 = z * z;
        c::<T>(1.0) - z2 * (c::<T>(1.0 / 3.0) - z2 * (c::<T>(0.2) - z2 * (c::<T>(1.0 / 7.0) - z2 * (1.0 / 9.0))))
    } else {
        z.atan() * z.recip()
    }
}

/// Projects `(x, y)` onto `path`, starting from arc length `hint` (the previous answer there,
/// say: then one path lookup usually suffices).
pub fn project<T: Real>(path: &ReferencePath, x: T, y: T, hint: f64) -> Projection<T> {
    let (xr, yr) = (x.val(), y.val());
    // The arc the foot point lies on, found on real parts; the closed form below is exact on
    // it, whatever the scalar. The base point is the arc's start.
    let (s0, p) = match path.foot_arc(xr, yr, hint) {
        Some((s0, p, _)) => (s0, p),
        None => {
            let (_, s0, p) = path.arc_at(path.project(xr, yr, Some(hint)).0);
            (s0, p)
        }
    };
    let k = p.kappa;
    // Local frame at the base point: ξ along the path, η across it.
    let (ex, ey) = (x - p.x, y - p.y);
    let xi = ex * p.cos + ey * p.sin;
    let eta = ey * p.cos - ex * p.sin;
    // On the circle through the base point with curvature κ (a line when κ = 0):
    // u = atan2(κξ, 1 − κη)/κ and d = (1 − √((κξ)² + (1 − κη)²))/κ, in forms stable at κ → 0.
    let q = c::<T>(1.0) - eta * k;
    // Divisions by a scalar of type T are written as products with its reciprocal: that is how
    // dual numbers divide, so the real parts stay bit-identical to the f64 computation.
    let inv_q = q.recip();
    let z = xi * k * inv_q;
    let u = xi * inv_q * atanc(z);
    let m = q * (c::<T>(1.0) + z * z).sqrt();
    let d = (eta * 2.0 - (eta * eta + xi * xi) * k) * (m + 1.0).recip();
    let turn = u * k;
    let path_theta = turn + p.theta;
    let (st, ct) = small_sin_cos(turn);
    let (sn, cs) = (st * p.cos + ct * p.sin, ct * p.cos - st * p.sin);
    let inv = (c::<T>(1.0) - d * k).recip();
    Projection { s: u + s0, d, path_theta, kappa: k, s_x: cs * inv, s_y: sn * inv, d_x: -sn, d_y: cs }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::real::Dual64;
    use ipc_types::Point2;

    fn curved() -> ReferencePath {
        let pts: Vec<Point2> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.004;
                Point2 { x: 60.0 * a.sin(), y: 60.0 * (1.0 - a.cos()) }
            })
            .collect();
        ReferencePath::from_polyline(&pts, 1.0, 0.0).unwrap()
    }

    #[test]
    fn matches_the_paths_projection() {
        let path = curved();
        for (x, y) in [(10.0, 2.0), (20.0, -1.5), (30.0, 9.0)] {
            let (s, d) = path.project(x, y, None);
            let pr = project(&path, x, y, s);
            assert!((pr.s - s).abs() < 1e-6 && (pr.d - d).abs() < 1e-6, "{pr:?} vs {s} {d}");
            let (bx, by) = path.to_cartesian(pr.s, pr.d);
            assert!((bx - x).hypot(by - y) < 1e-9);
        }
    }

    #[test]
    fn gradients_match_dual_numbers_and_differences() {
        let path = curved();
        let (x, y) = (20.0, 1.3);
        let pr = project(&path, x, y, 20.0);
        for (dir, ds, dd) in [((1.0, 0.0), pr.s_x, pr.d_x), ((0.0, 1.0), pr.s_y, pr.d_y)] {
            let dx = project(&path, Dual64::new(x, dir.0), Dual64::new(y, dir.1), 20.0);
            assert!((dx.s.eps - ds).abs() < 1e-12 && (dx.d.eps - dd).abs() < 1e-12);
            let h = 1e-5;
            let p = project(&path, x + h * dir.0, y + h * dir.1, 20.0);
            let m = project(&path, x - h * dir.0, y - h * dir.1, 20.0);
            assert!(((p.s - m.s) / (2.0 * h) - ds).abs() < 1e-7);
            assert!(((p.d - m.d) / (2.0 * h) - dd).abs() < 1e-7);
        }
    }
}
