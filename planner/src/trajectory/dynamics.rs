//! Bicycle-model dynamics driven by controls `u = (jerk, wrench)` per step:
//! `τ_t = D(τ_{t−1}, u_t)` over states `[x, y, θ, κ, v, a, κ̇]`.
//!
//! Within a step of length `dt` the controls are constant, so acceleration, speed, curvature
//! rate and curvature are exact polynomials of time (`a = a₀ + j·t`, `κ̇ = κ̇₀ + w·t`, ...), and so is
//! the heading `θ = θ₀ + ∫ v κ` (degree 5, integrated exactly). Only the position
//! `∫ v (cos θ, sin θ)` has no closed form; it uses 5-point Gauss–Legendre quadrature, whose error
//! over a 0.1 s step is far below a micrometre for any drivable motion.

use ipc_types::EgoState;

/// `[x, y, θ, κ, v, a, κ̇]`.
pub type State = [f64; 7];
/// `[jerk, wrench]`: the time derivatives of acceleration and of curvature rate.
pub type Control = [f64; 2];

pub fn state_of(e: &EgoState) -> State {
    e.as_array()
}

pub fn ego_of(s: &State) -> EgoState {
    EgoState { x: s[0], y: s[1], theta: s[2], kappa: s[3], v: s[4], a: s[5], kappa_dot: s[6] }
}

/// Nodes and weights of 5-point Gauss–Legendre quadrature on [0, 1].
const GL_NODES: [f64; 5] =
    [0.046_910_077_030_668, 0.230_765_344_947_158_5, 0.5, 0.769_234_655_052_841_5, 0.953_089_922_969_332];
const GL_WEIGHTS: [f64; 5] = [
    0.118_463_442_528_094_5,
    0.239_314_335_249_683_2,
    0.284_444_444_444_444_4,
    0.239_314_335_249_683_2,
    0.118_463_442_528_094_5,
];

/// Speed, curvature and heading at time `t` into the step.
#[inline]
fn profile(s: &State, u: &Control, t: f64) -> (f64, f64, f64) {
    let [_, _, th, k, v, a, kd] = *s;
    let [j, w] = *u;
    let (t2, t3) = (t * t, t * t * t);
    let vt = v + a * t + j * t2 / 2.0;
    let kt = k + kd * t + w * t2 / 2.0;
    // θ(t) = θ₀ + ∫₀ᵗ v(τ) κ(τ) dτ, with both factors polynomials: expand the product.
    let (c0, c1, c2) = (v, a, j / 2.0);
    let (d0, d1, d2) = (k, kd, w / 2.0);
    let t4 = t2 * t2;
    let t5 = t4 * t;
    let th_t = th
        + c0 * d0 * t
        + (c0 * d1 + c1 * d0) * t2 / 2.0
        + (c0 * d2 + c1 * d1 + c2 * d0) * t3 / 3.0
        + (c1 * d2 + c2 * d1) * t4 / 4.0
        + c2 * d2 * t5 / 5.0;
    (vt, kt, th_t)
}

/// One step of the dynamics.
pub fn step(s: &State, u: &Control, dt: f64) -> State {
    let [x, y, _, _, _, a, kd] = *s;
    let [j, w] = *u;
    let (mut dx, mut dy) = (0.0, 0.0);
    for (n, wt) in GL_NODES.iter().zip(GL_WEIGHTS) {
        let (v, _, th) = profile(s, u, n * dt);
        dx += wt * v * th.cos();
        dy += wt * v * th.sin();
    }
    let (v1, k1, th1) = profile(s, u, dt);
    [x + dx * dt, y + dy * dt, th1, k1, v1, a + j * dt, kd + w * dt]
}

/// The states from `s0` under `controls`, `s0` first.
pub fn rollout(s0: &State, controls: &[Control], dt: f64) -> Vec<State> {
    let mut out = Vec::with_capacity(controls.len() + 1);
    out.push(*s0);
    let mut s = *s0;
    for u in controls {
        s = step(&s, u, dt);
        out.push(s);
    }
    out
}

/// Controls that reproduce a trajectory's accelerations and curvature rates exactly:
/// `j_t = (a_t − a_{t−1})/dt`, `w_t = (κ̇_t − κ̇_{t−1})/dt` (the behaviour stage's own backward
/// differences). The fitter starts from these.
pub fn controls_from(traj: &[EgoState], dt: f64) -> Vec<Control> {
    traj.windows(2).map(|p| [(p[1].a - p[0].a) / dt, (p[1].kappa_dot - p[0].kappa_dot) / dt]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.1;

    /// Reference integration of the same ODE with many small RK4 steps.
    fn reference(s0: &State, u: &Control, t: f64) -> State {
        let f = |s: &State| -> State { [s[4] * s[2].cos(), s[4] * s[2].sin(), s[4] * s[3], s[6], s[5], u[0], u[1]] };
        let n = 20_000;
        let h = t / n as f64;
        let mut s = *s0;
        for _ in 0..n {
            let add = |a: &State, b: &State, c: f64| -> State {
                let mut r = *a;
                for i in 0..7 {
                    r[i] += c * b[i];
                }
                r
            };
            let k1 = f(&s);
            let k2 = f(&add(&s, &k1, h / 2.0));
            let k3 = f(&add(&s, &k2, h / 2.0));
            let k4 = f(&add(&s, &k3, h));
            for i in 0..7 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        s
    }

    #[test]
    fn constant_speed_and_curvature_is_a_circular_arc() {
        let (v, k) = (12.0, 0.02);
        let s0 = [1.0, -2.0, 0.3, k, v, 0.0, 0.0];
        let states = rollout(&s0, &[[0.0, 0.0]; 50], DT);
        for (i, s) in states.iter().enumerate() {
            let th = 0.3 + v * k * i as f64 * DT;
            let (cx, cy) = (1.0 - 0.3f64.sin() / k, -2.0 + 0.3f64.cos() / k);
            let (x, y) = (cx + th.sin() / k, cy - th.cos() / k);
            assert!((s[0] - x).abs() < 1e-9 && (s[1] - y).abs() < 1e-9, "step {i}: {s:?} vs {x} {y}");
            assert!((s[2] - th).abs() < 1e-12);
        }
    }

    #[test]
    fn constant_jerk_on_a_straight_line_is_a_cubic() {
        let s0 = [0.0, 0.0, 0.0, 0.0, 5.0, 1.0, 0.0];
        let states = rollout(&s0, &[[0.4, 0.0]; 30], DT);
        let t = 3.0;
        let s = states[30];
        assert!((s[0] - (5.0 * t + t * t / 2.0 + 0.4 * t * t * t / 6.0)).abs() < 1e-9);
        assert!((s[4] - (5.0 + t + 0.2 * t * t)).abs() < 1e-12);
        assert!(s[1].abs() < 1e-12);
    }

    #[test]
    fn linear_curvature_at_constant_speed_is_a_clothoid() {
        // κ̇ held constant (no wrench): a clothoid; compare with a fine reference integration.
        let s0 = [0.0, 0.0, 0.1, -0.01, 10.0, 0.0, 0.015];
        let states = rollout(&s0, &[[0.0, 0.0]; 40], DT);
        let r = reference(&s0, &[0.0, 0.0], 4.0);
        for i in 0..7 {
            assert!((states[40][i] - r[i]).abs() < 1e-7, "component {i}: {} vs {}", states[40][i], r[i]);
        }
    }

    #[test]
    fn general_constant_controls_match_the_reference() {
        let s0 = [3.0, 1.0, -0.4, 0.01, 8.0, -0.5, -0.01];
        let u = [0.3, 0.004];
        let states = rollout(&s0, &[u; 25], DT);
        let r = reference(&s0, &u, 2.5);
        for i in 0..7 {
            assert!((states[25][i] - r[i]).abs() < 1e-7, "component {i}: {} vs {}", states[25][i], r[i]);
        }
    }

    #[test]
    fn finite_difference_controls_reproduce_accelerations_and_curvature_rates() {
        let s0 = [0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0];
        let us: Vec<Control> = (0..20).map(|i| [0.1 * (i as f64).sin(), 0.002 * (i as f64 * 0.7).cos()]).collect();
        let states: Vec<EgoState> = rollout(&s0, &us, DT).iter().map(ego_of).collect();
        let back = controls_from(&states, DT);
        for (a, b) in us.iter().zip(&back) {
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
        }
    }
}
