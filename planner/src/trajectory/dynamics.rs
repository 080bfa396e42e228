//! Bicycle-model dynamics driven by controls `u = (jerk, wrench)` per step:
//! `τ_t = D(τ_{t−1}, u_t)` over states `[x, y, θ, κ, v, a, κ̇]`.
//!
//! Within a step of length `dt` the controls are constant, so acceleration, speed, curvature
//! rate and curvature are exact polynomials of time (`a = a₀ + j·t`, `κ̇ = κ̇₀ + w·t`, ...), and so is
//! the heading `θ = θ₀ + ∫ v κ` (degree 5, integrated exactly). Only the position
//! `∫ v (cos θ, sin θ)` has no closed form; it uses 3-point Gauss–Legendre quadrature, whose error
//! over a 0.1 s step is far below a micrometre for any drivable motion.

use ipc_types::EgoState;

use crate::real::{Real, c, small_sin_cos};
pub use crate::state::{A, K, KD, State, TH, V, X, Y, ego_of, state_of};

/// `[jerk, wrench]`: the time derivatives of acceleration and of curvature rate.
pub type Control = [f64; 2];

/// Nodes and weights of 3-point Gauss–Legendre quadrature on [0, 1]: exact for degree 5, so
/// over a 0.1 s step its error in `∫ v cos θ` is ~dt⁷·v·θ̇⁶/2·10⁶, far below a micrometre.
const GL_NODES: [f64; 3] = [0.112_701_665_379_258_3, 0.5, 0.887_298_334_620_741_7];
const GL_WEIGHTS: [f64; 3] = [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0];

/// Columns of a step's Jacobian: the previous state's 7 components, then jerk and wrench.
pub const NQ: usize = 9;
/// `∂τ_t / ∂(τ_{t−1}, u_t)`, rows by state component.
pub type StepJacobian<T> = [[T; NQ]; 7];

/// The powers `tᵏ/k`, k = 1..=5, that the heading polynomial is built from.
#[inline(always)]
fn moments(t: f64) -> [f64; 5] {
    // Reciprocals as constants: divisions here would dominate a step.
    const THIRD: f64 = 1.0 / 3.0;
    let t2 = t * t;
    [t, t2 * 0.5, t2 * t * THIRD, t2 * t2 * 0.25, t2 * t2 * t * 0.2]
}

/// Heading at time `t` into the step, and its gradient over the 9 Jacobian columns.
///
/// `θ(t) = θ₀ + ∫₀ᵗ v(τ) κ(τ) dτ` with `v = c₀ + c₁τ + c₂τ²`, `κ = d₀ + d₁τ + d₂τ²`
/// (`c = (v, a, j/2)`, `d = (κ, κ̇, w/2)`), so `θ = θ₀ + Σᵢⱼ cᵢ dⱼ t^{i+j+1}/(i+j+1)`.
#[inline(always)]
fn heading<T: Real>(s: &[T; 7], u: &[T; 2], m: &[f64; 5], grad: bool) -> (T, [T; NQ]) {
    let cs = [s[V], s[A], u[0] * 0.5];
    let ds = [s[K], s[KD], u[1] * 0.5];
    let mut th = s[TH];
    let mut g = [c::<T>(0.0); NQ];
    for (i, &ci) in cs.iter().enumerate() {
        for (j, &dj) in ds.iter().enumerate() {
            th += ci * dj * m[i + j];
        }
    }
    if grad {
        let dc = |i: usize| ds[0] * m[i] + ds[1] * m[i + 1] + ds[2] * m[i + 2];
        let dd = |j: usize| cs[0] * m[j] + cs[1] * m[j + 1] + cs[2] * m[j + 2];
        g[TH] = c(1.0);
        g[V] = dc(0);
        g[A] = dc(1);
        g[7] = dc(2) * 0.5;
        g[K] = dd(0);
        g[KD] = dd(1);
        g[8] = dd(2) * 0.5;
    }
    (th, g)
}

/// One step of the dynamics.
pub fn step<T: Real>(s: &[T; 7], u: &[T; 2], dt: f64) -> [T; 7] {
    step_impl(s, u, dt, None, s[TH].sin_cos()).0
}

/// One step of the dynamics and its Jacobian (exact: it differentiates the quadrature too).
pub fn step_jac<T: Real>(s: &[T; 7], u: &[T; 2], dt: f64, jac: &mut StepJacobian<T>) -> [T; 7] {
    *jac = [[c(0.0); NQ]; 7];
    step_impl(s, u, dt, Some(jac), s[TH].sin_cos()).0
}

/// [`step`] or [`step_jac`] given `(sin θ, cos θ)` of `s`; also returns those of the result
/// (rotated by the step's small turn, so a rollout needs no trigonometric call per step).
/// `jac` is written only where a step's Jacobian can be non-zero: pass a zeroed buffer, or one
/// that only this function has filled (a rollout's, reused).
#[inline]
pub fn step_trig<T: Real>(
    s: &[T; 7],
    u: &[T; 2],
    dt: f64,
    jac: Option<&mut StepJacobian<T>>,
    trig: (T, T),
) -> ([T; 7], (T, T)) {
    step_impl(s, u, dt, jac, trig)
}

#[inline(always)]
fn step_impl<T: Real>(
    s: &[T; 7],
    u: &[T; 2],
    dt: f64,
    jac: Option<&mut StepJacobian<T>>,
    (s0, c0): (T, T),
) -> ([T; 7], (T, T)) {
    let zero = c::<T>(0.0);
    let [x, y, th0, k, v, a, kd] = *s;
    let [j, w] = *u;
    let grad = jac.is_some();
    let cs = [v, a, j * 0.5];
    let ds = [k, kd, w * 0.5];
    let (mut dx, mut dy) = (zero, zero);
    // For the Jacobian: Σₙ wₙ vₙ (sin, cos)θₙ · t_nᵏ/k (k = 1..5), and Σₙ wₙ (cos, sin)θₙ · ∂vₙ/∂(v, a, j).
    let (mut sm, mut cm) = ([zero; 5], [zero; 5]);
    let (mut cv, mut sv) = ([zero; 3], [zero; 3]);
    for (n, wt) in GL_NODES.iter().zip(GL_WEIGHTS) {
        let t = n * dt;
        let wt = wt * dt;
        let m = moments(t);
        let vt = v + a * t + j * (t * t * 0.5);
        let mut dth = zero;
        for (i, &ci) in cs.iter().enumerate() {
            dth += ci * (ds[0] * m[i] + ds[1] * m[i + 1] + ds[2] * m[i + 2]);
        }
        // cos/sin of θ₀ + Δ from those of θ₀: Δ is small over a step.
        let (sd, cd) = small_sin_cos(dth);
        let (sn, cn) = (s0 * cd + c0 * sd, c0 * cd - s0 * sd);
        let (vc, vs) = (vt * cn * wt, vt * sn * wt);
        dx += vc;
        dy += vs;
        if grad {
            for q in 0..5 {
                sm[q] += vs * m[q];
                cm[q] += vc * m[q];
            }
            for (q, dv) in [1.0, t, t * t * 0.5].into_iter().enumerate() {
                cv[q] += cn * (wt * dv);
                sv[q] += sn * (wt * dv);
            }
        }
    }
    let m = moments(dt);
    let (th1, gth1) = heading(s, u, &m, grad);
    if let Some(jac) = jac {
        // Only the entries that can be non-zero are written (see `step_trig`).
        // ∂θₙ/∂cᵢ = Σⱼ dⱼ Mᵢ₊ⱼ and ∂θₙ/∂dⱼ = Σᵢ cᵢ Mᵢ₊ⱼ, so each x/y entry is a combination of the
        // moment sums; c₂ = j/2 and d₂ = w/2 bring the halves.
        let by_c = |acc: &[T; 5], i: usize| ds[0] * acc[i] + ds[1] * acc[i + 1] + ds[2] * acc[i + 2];
        let by_d = |acc: &[T; 5], jj: usize| cs[0] * acc[jj] + cs[1] * acc[jj + 1] + cs[2] * acc[jj + 2];
        jac[X][X] = c(1.0);
        jac[X][TH] = -dy;
        jac[X][V] = cv[0] - by_c(&sm, 0);
        jac[X][A] = cv[1] - by_c(&sm, 1);
        jac[X][7] = cv[2] - by_c(&sm, 2) * 0.5;
        jac[X][K] = -by_d(&sm, 0);
        jac[X][KD] = -by_d(&sm, 1);
        jac[X][8] = -by_d(&sm, 2) * 0.5;
        jac[Y][Y] = c(1.0);
        jac[Y][TH] = dx;
        jac[Y][V] = sv[0] + by_c(&cm, 0);
        jac[Y][A] = sv[1] + by_c(&cm, 1);
        jac[Y][7] = sv[2] + by_c(&cm, 2) * 0.5;
        jac[Y][K] = by_d(&cm, 0);
        jac[Y][KD] = by_d(&cm, 1);
        jac[Y][8] = by_d(&cm, 2) * 0.5;
        jac[TH] = gth1;
        jac[K][K] = c(1.0);
        jac[K][KD] = c(dt);
        jac[K][8] = c(dt * dt * 0.5);
        jac[V][V] = c(1.0);
        jac[V][A] = c(dt);
        jac[V][7] = c(dt * dt * 0.5);
        jac[A][A] = c(1.0);
        jac[A][7] = c(dt);
        jac[KD][KD] = c(1.0);
        jac[KD][8] = c(dt);
    }
    let (st, ct) = small_sin_cos(th1 - th0);
    let trig = (s0 * ct + c0 * st, c0 * ct - s0 * st);
    let next = [
        x + dx,
        y + dy,
        th1,
        k + kd * dt + w * (dt * dt * 0.5),
        v + a * dt + j * (dt * dt * 0.5),
        a + j * dt,
        kd + w * dt,
    ];
    (next, trig)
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
    let mut u = Vec::with_capacity(traj.len().saturating_sub(1));
    controls_into(traj, dt, &mut u);
    u
}

/// [`controls_from`] into `u` (emptied first).
pub fn controls_into(traj: &[EgoState], dt: f64, u: &mut Vec<Control>) {
    u.clear();
    u.extend(traj.windows(2).map(|p| [(p[1].a - p[0].a) / dt, (p[1].kappa_dot - p[0].kappa_dot) / dt]));
}

/// [`controls_from`], but stopping where `traj` stops: those controls' rollout can pass
/// standstill by a few cm/s (a stitched polynomial's speed is no cubic within a step) and then
/// reverse for the rest of the horizon. Here the jerk tracks `traj`'s acceleration from the
/// rollout's own (`j_t = (a*_t − a_{t−1})/dt`), and a step that would take the speed below 0
/// becomes, with the step before it, the two constant jerks that end both at `v = 0, a = 0`
/// (`j₁ = −(v₀ + 1.5·a₀·dt)/dt²`, `j₂ = −a₀/dt − j₁`), or, where that would dip below 0 on the
/// way, the one jerk that ends the step at `v = 0`. Curvature rates are as [`controls_from`].
pub fn stopping_controls_from(traj: &[EgoState], dt: f64) -> Vec<Control> {
    let lon = |v: f64, a: f64, j: f64| (v + a * dt + j * dt * dt * 0.5, a + j * dt);
    let mut u = controls_from(traj, dt);
    let Some(first) = traj.first() else { return u };
    // (v, a) before each step.
    let mut before = Vec::with_capacity(u.len() + 1);
    let (mut v, mut a) = (first.v, first.a);
    for i in 0..u.len() {
        before.push((v, a));
        let mut j = (traj[i + 1].a - a) / dt;
        let (v1, a1) = lon(v, a, j);
        if v1 < 0.0 && v >= 0.0 {
            let two = i.checked_sub(1).map(|k| {
                let (v0, a0) = before[k];
                let j1 = -(v0 + 1.5 * a0 * dt) / (dt * dt);
                (k, j1, -a0 / dt - j1, lon(v0, a0, j1))
            });
            match two {
                Some((k, j1, j2, (vm, am))) if vm >= 0.0 => {
                    u[k][0] = j1;
                    j = j2;
                    (v, a) = lon(vm, am, j2);
                    before[i] = (vm, am);
                }
                _ => {
                    j = -2.0 * (v + a * dt) / (dt * dt);
                    (v, a) = lon(v, a, j);
                }
            }
        } else {
            (v, a) = (v1, a1);
        }
        u[i][0] = j;
    }
    u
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
    fn step_jacobian_matches_central_differences() {
        let s0 = [3.0, 1.0, -0.4, 0.01, 8.0, -0.5, -0.01];
        let u = [0.3, 0.004];
        let mut jac = [[0.0; NQ]; 7];
        let out = step_jac(&s0, &u, DT, &mut jac);
        assert_eq!(out, step(&s0, &u, DT));
        for q in 0..NQ {
            let h = if q == K || q == KD || q == 8 { 1e-6 } else { 1e-5 };
            let shifted = |e: f64| {
                let (mut s, mut uu) = (s0, u);
                if q < 7 {
                    s[q] += e
                } else {
                    uu[q - 7] += e
                }
                step(&s, &uu, DT)
            };
            let (p, m) = (shifted(h), shifted(-h));
            for r in 0..7 {
                let fd = (p[r] - m[r]) / (2.0 * h);
                assert!((fd - jac[r][q]).abs() <= 1e-7 * (1.0 + fd.abs()), "∂{r}/∂{q}: {} vs {fd}", jac[r][q]);
            }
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
        // Nothing stops here, so the stopping variant is the same.
        let stopping = stopping_controls_from(&states, DT);
        for (a, b) in back.iter().zip(&stopping) {
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
        }
    }

    /// Braking at 2 m/s² from `v0` to a stop between two steps, then standing: the
    /// differences' rollout reverses; the stopping controls' ends at rest and never does.
    fn braking_to_a_stop(v0: f64) -> Vec<EgoState> {
        let b = 2.0;
        let stop = v0 / b;
        (0..=40)
            .map(|i| {
                let t = (i as f64 * DT).min(stop);
                let moving = (i as f64) * DT < stop;
                EgoState {
                    x: v0 * t - 0.5 * b * t * t,
                    v: if moving { v0 - b * t } else { 0.0 },
                    a: if moving { -b } else { 0.0 },
                    ..EgoState::default()
                }
            })
            .collect()
    }

    #[test]
    fn stopping_controls_stop_where_the_differences_reverse() {
        // 0.06 m/s at the last step before the stop: the two-step stop, exact. A stop within the
        // first step has no step before it: the one-step stop, which leaves a creep (< a·dt/2).
        for v0 in [4.06, 0.05] {
            let traj = braking_to_a_stop(v0);
            let s0 = state_of(&traj[0]);
            let plain = rollout(&s0, &controls_from(&traj, DT), DT);
            let min_plain = plain.iter().map(|s| s[4]).fold(f64::INFINITY, f64::min);
            assert!(min_plain < -0.02, "v0 {v0}: the differences do not reverse ({min_plain})");
            let u = stopping_controls_from(&traj, DT);
            let stopping = rollout(&s0, &u, DT);
            for (i, s) in stopping.iter().enumerate() {
                assert!(s[4] >= -1e-12, "v0 {v0}: reverses at step {i}: {}", s[4]);
            }
            let last = stopping[stopping.len() - 1];
            assert!(last[4].abs() < 0.2 && last[5].abs() < 1e-9, "v0 {v0}: not at rest: {last:?}");
            if v0 == 4.06 {
                assert!(last[4].abs() < 1e-9, "the two-step stop ends exactly at rest: {}", last[4]);
            }
            // Up to the steps that stop, the controls are the differences.
            let plain_u = controls_from(&traj, DT);
            for i in 0..if v0 > 1.0 { 19 } else { 0 } {
                assert!((u[i][0] - plain_u[i][0]).abs() < 1e-9, "v0 {v0}: step {i} changed");
            }
        }
    }
}
