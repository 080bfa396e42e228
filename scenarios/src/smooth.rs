//! Smoothing recorded positions and estimating the states the planner's model has but the
//! recordings do not: curvature, its rate, and acceleration.
//!
//! NGSIM positions are video-tracked and noisy (tenths of a metre from step to step), and
//! CommonRoad stores no curvature. Differencing raw positions twice or thrice amplifies that
//! noise into absurd curvatures and jerks, and a zero curvature makes the human's curvature,
//! twist, wrench and lateral terms exactly zero, which a learner would read as "humans never
//! steer". So each track is fitted with a local cubic by least squares over a window of
//! [`HALF_WINDOW`] steps either side (Savitzky–Golay; shorter, one-sided at the ends), and the
//! state at each step is read off the fitted polynomial and its derivatives:
//!
//! * position: the fit's value; heading `θ = atan2(ẏ, ẋ)`; speed `v = |ṗ|`;
//! * acceleration `a = (ẋẍ + ẏÿ) / v` (along the path);
//! * curvature `κ = (ẋÿ − ẏẍ) / v³`, and its rate `κ̇ = dκ/dt` from the third derivatives.
//!
//! Below [`SLOW`] m/s the heading and curvature of a fit are noise: the recorded heading is
//! kept and curvature and its rate are 0.

/// Steps either side of each point in the fit (±1 s at 0.1 s).
pub const HALF_WINDOW: usize = 10;
/// Speed below which heading and curvature are not estimated, m/s.
pub const SLOW: f64 = 1.0;
/// Curvatures beyond this (a radius under 5 m) are clamped: a highway vehicle does not turn so.
pub const MAX_CURVATURE: f64 = 0.2;

/// A smoothed state is the planner's own state type (x, y, heading, curvature, speed,
/// acceleration, curvature rate).
pub use ipc_types::EgoState as Smoothed;

/// Value and first three derivatives at `t = 0` of the least-squares cubic through
/// `(t_i, z_i)`; a lower degree when there are too few points.
fn local_cubic(ts: &[f64], zs: &[f64]) -> [f64; 4] {
    let degree = ts.len().saturating_sub(1).min(3);
    let n = degree + 1;
    // Normal equations (tiny, well conditioned for t in steps of 0.1 s centred near 0).
    let mut m = [[0.0f64; 4]; 4];
    let mut r = [0.0f64; 4];
    for (&t, &z) in ts.iter().zip(zs) {
        let mut p = [1.0, t, t * t, t * t * t];
        p[n..].fill(0.0);
        for i in 0..n {
            r[i] += p[i] * z;
            for j in 0..n {
                m[i][j] += p[i] * p[j];
            }
        }
    }
    let c = solve(&mut m, &mut r, n);
    // z(0), z'(0), z''(0), z'''(0).
    [c[0], c[1], 2.0 * c[2], 6.0 * c[3]]
}

/// Gaussian elimination with partial pivoting on the leading `n × n` block.
fn solve(m: &mut [[f64; 4]; 4], r: &mut [f64; 4], n: usize) -> [f64; 4] {
    for col in 0..n {
        let pivot = (col..n).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs())).unwrap_or(col);
        m.swap(col, pivot);
        r.swap(col, pivot);
        let d = m[col][col];
        if d.abs() < 1e-300 {
            continue;
        }
        for row in col + 1..n {
            let f = m[row][col] / d;
            let top = m[col];
            for (a, b) in m[row][col..n].iter_mut().zip(&top[col..n]) {
                *a -= f * b;
            }
            r[row] -= f * r[col];
        }
    }
    let mut x = [0.0; 4];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| m[row][k] * x[k]).sum();
        let d = m[row][row];
        x[row] = if d.abs() < 1e-300 { 0.0 } else { (r[row] - s) / d };
    }
    x
}

/// Smooths a track of positions at `dt` spacing (with its recorded headings, used where it
/// is too slow to estimate one).
pub fn smooth(xs: &[f64], ys: &[f64], headings: &[f64], dt: f64) -> Vec<Smoothed> {
    let n = xs.len().min(ys.len()).min(headings.len());
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(HALF_WINDOW);
            let hi = (i + HALF_WINDOW + 1).min(n);
            let ts: Vec<f64> = (lo..hi).map(|j| (j as f64 - i as f64) * dt).collect();
            let [x, vx, ax, jx] = local_cubic(&ts, &xs[lo..hi]);
            let [y, vy, ay, jy] = local_cubic(&ts, &ys[lo..hi]);
            let v = vx.hypot(vy);
            if v < SLOW {
                let a = if v > 1e-9 { (vx * ax + vy * ay) / v } else { 0.0 };
                return Smoothed { x, y, theta: headings[i], kappa: 0.0, v, a, kappa_dot: 0.0 };
            }
            let cross = vx * ay - vy * ax;
            let dot = vx * ax + vy * ay;
            let kappa = cross / (v * v * v);
            // d/dt (cross / v³) = (ẋ y⃛ − ẏ x⃛) / v³ − 3 cross · dot / v⁵.
            let kappa_dot = (vx * jy - vy * jx) / (v * v * v) - 3.0 * cross * dot / v.powi(5);
            let clamped = kappa.clamp(-MAX_CURVATURE, MAX_CURVATURE);
            Smoothed {
                x,
                y,
                theta: vy.atan2(vx),
                kappa: clamped,
                v,
                a: dot / v,
                kappa_dot: if clamped == kappa { kappa_dot } else { 0.0 },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A noise source without a crate: a fixed linear congruential sequence in [-1, 1).
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    #[test]
    fn a_circle_driven_at_constant_speed_gives_its_curvature_speed_and_no_acceleration() {
        // Radius 200 m at 20 m/s, positions with ±0.15 m of noise, 10 s.
        let (r, v, dt) = (200.0, 20.0, 0.1);
        let n = 101;
        let (ex, ey) = (noise(n, 1), noise(n, 2));
        let xs: Vec<f64> = (0..n).map(|i| r * (v * i as f64 * dt / r).sin() + 0.15 * ex[i]).collect();
        let ys: Vec<f64> = (0..n).map(|i| r * (1.0 - (v * i as f64 * dt / r).cos()) + 0.15 * ey[i]).collect();
        let th = vec![0.0; n];
        let s = smooth(&xs, &ys, &th, dt);
        // Away from the ends, where the window is whole.
        for st in &s[HALF_WINDOW..n - HALF_WINDOW] {
            assert!((st.kappa - 1.0 / r).abs() < 2e-3, "κ {} vs {}", st.kappa, 1.0 / r);
            assert!((st.v - v).abs() < 0.3, "v {}", st.v);
            assert!(st.a.abs() < 0.6, "a {}", st.a);
        }
        // Smoothed positions are nearer the true circle than the raw ones.
        let err = |i: usize, x: f64, y: f64| {
            let phi = v * i as f64 * dt / r;
            (x - r * phi.sin()).hypot(y - r * (1.0 - phi.cos()))
        };
        let raw: f64 = (0..n).map(|i| err(i, xs[i], ys[i]).powi(2)).sum::<f64>() / n as f64;
        let fit: f64 = (0..n).map(|i| err(i, s[i].x, s[i].y).powi(2)).sum::<f64>() / n as f64;
        assert!(fit < raw / 2.0, "smoothed rms {} vs raw {}", fit.sqrt(), raw.sqrt());
    }

    #[test]
    fn braking_on_a_straight_line_gives_the_deceleration_and_a_curvature_rate_from_a_clothoid() {
        let dt = 0.1;
        let n = 61;
        // x = 25 t − 1.5 t²: a = −3 m/s².
        let xs: Vec<f64> = (0..n).map(|i| 25.0 * i as f64 * dt - 1.5 * (i as f64 * dt).powi(2)).collect();
        let ys = vec![0.0; n];
        let s = smooth(&xs, &ys, &vec![0.0; n], dt);
        for st in &s {
            assert!((st.a + 3.0).abs() < 1e-6 && st.kappa.abs() < 1e-9, "{st:?}");
        }
        // A clothoid at 15 m/s with κ = 0.002 t: κ̇ = 0.002 /s.
        let (v, c) = (15.0, 0.002);
        let (mut x, mut y, mut th) = (0.0, 0.0, 0.0);
        let (mut xs, mut ys) = (vec![], vec![]);
        let sub = 100;
        for i in 0..n * sub {
            if i % sub == 0 {
                xs.push(x);
                ys.push(y);
            }
            let t = i as f64 * dt / sub as f64;
            let h = dt / sub as f64;
            th += v * c * t * h;
            x += v * th.cos() * h;
            y += v * th.sin() * h;
        }
        let s = smooth(&xs, &ys, &vec![0.0; n], dt);
        for (i, st) in s.iter().enumerate().take(n - HALF_WINDOW).skip(HALF_WINDOW) {
            let t = i as f64 * dt;
            assert!((st.kappa - c * t).abs() < 2e-4, "κ at {t}: {} vs {}", st.kappa, c * t);
            assert!((st.kappa_dot - c).abs() < 2e-4, "κ̇ at {t}: {}", st.kappa_dot);
        }
    }

    #[test]
    fn a_stopped_vehicle_keeps_its_recorded_heading_and_no_curvature() {
        let n = 30;
        let (ex, ey) = (noise(n, 3), noise(n, 4));
        let xs: Vec<f64> = ex.iter().map(|e| 10.0 + 0.05 * e).collect();
        let ys: Vec<f64> = ey.iter().map(|e| 0.05 * e).collect();
        let s = smooth(&xs, &ys, &vec![0.3; n], 0.1);
        assert!(s.iter().all(|st| st.theta == 0.3 && st.kappa == 0.0 && st.kappa_dot == 0.0 && st.v < SLOW));
    }
}
