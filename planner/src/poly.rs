//! Polynomials of the sampled candidates: quartics in time (longitudinal) and quintics in arc
//! length (lateral), each stitched from two pieces.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// `x(u) = Σ cᵢ uⁱ`, i ≤ 5 (a quartic has c5 = 0).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Poly5 {
    pub c: [f64; 6],
}

impl Poly5 {
    /// Value and first three derivatives at `u` (Horner).
    #[inline(always)]
    pub fn eval(&self, u: f64) -> [f64; 4] {
        let c = &self.c;
        let x = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
        let d1 = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])));
        let d2 = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]));
        let d3 = 6.0 * c[3] + u * (24.0 * c[4] + u * 60.0 * c[5]);
        [x, d1, d2, d3]
    }

    /// Quartic with `x(0)=x0, x'(0)=v0, x''(0)=a0, x'(T)=v1, x''(T)=a1`. `None` if `T ≤ 0`.
    pub fn quartic(x0: f64, v0: f64, a0: f64, v1: f64, a1: f64, t: f64) -> Option<Poly5> {
        if t.is_nan() || t <= 0.0 {
            return None;
        }
        let m = Matrix2::new(3.0 * t * t, 4.0 * t * t * t, 6.0 * t, 12.0 * t * t);
        let rhs = Vector2::new(v1 - v0 - a0 * t, a1 - a0);
        let sol = m.lu().solve(&rhs)?;
        Some(Poly5 { c: [x0, v0, a0 / 2.0, sol[0], sol[1], 0.0] })
    }

    /// Quintic with value, slope and second derivative given at 0 and `T`. `None` if `T ≤ 0`.
    pub fn quintic(start: [f64; 3], end: [f64; 3], t: f64) -> Option<Poly5> {
        if t.is_nan() || t <= 0.0 {
            return None;
        }
        let [x0, v0, a0] = start;
        let [x1, v1, a1] = end;
        let (t2, t3) = (t * t, t * t * t);
        let m = Matrix3::new(t3, t2 * t2, t3 * t2, 3.0 * t2, 4.0 * t3, 5.0 * t2 * t2, 6.0 * t, 12.0 * t2, 20.0 * t3);
        let rhs = Vector3::new(x1 - (x0 + v0 * t + a0 / 2.0 * t2), v1 - (v0 + a0 * t), a1 - a0);
        let sol = m.lu().solve(&rhs)?;
        Some(Poly5 { c: [x0, v0, a0 / 2.0, sol[0], sol[1], sol[2]] })
    }
}

/// Two polynomial pieces joined at `u1`, the second defined on `[u1, u2]` in its own local
/// coordinate `u − u1`; past `u2` the motion continues with the end value's derivative and no
/// higher ones (constant speed for a longitudinal profile, zero offset for a lateral one).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stitched {
    pub first: Poly5,
    pub second: Poly5,
    pub u1: f64,
    pub u2: f64,
    end: [f64; 2],
}

impl Stitched {
    pub fn new(first: Poly5, second: Poly5, u1: f64, u2: f64) -> Self {
        let e = second.eval(u2 - u1);
        Stitched { first, second, u1, u2, end: [e[0], e[1]] }
    }

    /// Value and first three derivatives at `u ≥ 0`.
    #[inline(always)]
    pub fn eval(&self, u: f64) -> [f64; 4] {
        if u <= self.u1 {
            self.first.eval(u)
        } else if u <= self.u2 {
            self.second.eval(u - self.u1)
        } else {
            [self.end[0] + self.end[1] * (u - self.u2), self.end[1], 0.0, 0.0]
        }
    }

    /// Value, first and second derivative at `u ≥ 0` (the costing loop needs no third).
    #[inline(always)]
    pub fn eval3(&self, u: f64) -> [f64; 3] {
        let (p, u) = if u <= self.u1 {
            (&self.first, u)
        } else if u <= self.u2 {
            (&self.second, u - self.u1)
        } else {
            return [self.end[0] + self.end[1] * (u - self.u2), self.end[1], 0.0];
        };
        let c = &p.c;
        let x = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
        let d1 = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])));
        let d2 = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]));
        [x, d1, d2]
    }

    /// Longitudinal: two quartics in t, `s̈ = 0` at `t1` and `T` (paper Section IV-A).
    pub fn longitudinal(s0: f64, v0: f64, a0: f64, v1: f64, t1: f64, v_end: f64, t_end: f64) -> Option<Self> {
        let first = Poly5::quartic(s0, v0, a0, v1, 0.0, t1)?;
        let s1 = first.eval(t1)[0];
        let second = Poly5::quartic(s1, v1, 0.0, v_end, 0.0, t_end - t1)?;
        Some(Stitched::new(first, second, t1, t_end))
    }

    /// Lateral: two quintics in arc length (u = s − s_start), `d' = d'' = 0` at the stitch `u1`,
    /// and `[d, d', d''] = 0` at `u2` (back on the driving path).
    pub fn lateral(start: [f64; 3], d1: f64, u1: f64, u2: f64) -> Option<Self> {
        let first = Poly5::quintic(start, [d1, 0.0, 0.0], u1)?;
        let second = Poly5::quintic([d1, 0.0, 0.0], [0.0, 0.0, 0.0], u2 - u1)?;
        Some(Stitched::new(first, second, u1, u2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * (1.0 + b.abs())
    }

    #[test]
    fn stitched_longitudinal_meets_every_condition() {
        for &(v0, a0, v1, t1, ve, te) in
            &[(15.0, 0.5, 10.0, 2.0, 12.0, 6.0), (0.0, 0.0, 5.0, 3.0, 8.0, 10.0), (20.0, -1.0, 0.0, 4.0, 0.0, 7.0)]
        {
            let p = Stitched::longitudinal(3.0, v0, a0, v1, t1, ve, te).unwrap();
            let e0 = p.eval(0.0);
            assert!(close(e0[0], 3.0) && close(e0[1], v0) && close(e0[2], a0));
            let l = p.first.eval(t1);
            let r = p.second.eval(0.0);
            assert!(close(l[1], v1) && close(l[2], 0.0), "mid conditions");
            assert!(close(l[0], r[0]) && close(l[1], r[1]) && close(l[2], r[2]), "continuity");
            let e = p.second.eval(te - t1);
            assert!(close(e[1], ve) && close(e[2], 0.0), "end conditions");
            let after = p.eval(te + 1.0);
            assert!(close(after[0], e[0] + ve) && close(after[1], ve) && close(after[2], 0.0));
        }
    }

    #[test]
    fn stitched_lateral_meets_every_condition() {
        for &(d0, dp0, dpp0, d1, u1, u2) in &[
            (-3.5, 0.02, 0.001, 0.0, 30.0, 60.0),
            (0.2, 0.0, 0.0, 0.8, 15.0, 50.0),
            (1.0, -0.05, 0.0, -0.5, 10.0, 11.0),
        ] {
            let p = Stitched::lateral([d0, dp0, dpp0], d1, u1, u2).unwrap();
            let e0 = p.eval(0.0);
            assert!(close(e0[0], d0) && close(e0[1], dp0) && close(e0[2], dpp0));
            let l = p.first.eval(u1);
            let r = p.second.eval(0.0);
            assert!(close(l[0], d1) && close(l[1], 0.0) && close(l[2], 0.0), "mid conditions");
            assert!(close(l[0], r[0]) && close(r[1], 0.0) && close(r[2], 0.0), "continuity");
            let e = p.second.eval(u2 - u1);
            assert!(e[0].abs() < 1e-9 && e[1].abs() < 1e-9 && e[2].abs() < 1e-9, "end {e:?}");
        }
    }

    #[test]
    fn degenerate_durations_are_rejected() {
        assert!(Poly5::quartic(0.0, 1.0, 0.0, 1.0, 0.0, 0.0).is_none());
        assert!(Stitched::longitudinal(0.0, 1.0, 0.0, 1.0, 3.0, 1.0, 3.0).is_none());
        assert!(Stitched::lateral([0.0; 3], 0.0, 5.0, 5.0).is_none());
    }
}
