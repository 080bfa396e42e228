//! Limited-memory BFGS with a backtracking Armijo line search, anytime.
//!
//! L-BFGS rather than dense BFGS: with 2 controls per step over 100 steps there are 200
//! variables, and the inverse-Hessian update of dense BFGS (40 000 entries touched per
//! iteration, 320 KB of state) costs as much as a gradient here while adding little over a
//! memory of 8–10 pairs on this problem; L-BFGS needs no allocation per iteration either.
//!
//! The initial inverse Hessian `H₀` is the caller's preconditioner (for the trajectory stage, a
//! Riccati solve of a linear-quadratic model: [`super::precond`]), scaled by `sᵀy / yᵀH₀y`.
//! Every iterate is no worse than the one before (sufficient decrease), so stopping anywhere —
//! at the deadline, say — returns the best point seen.

use std::time::{Duration, Instant};

/// When to stop.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    pub memory: usize,
    pub max_iterations: usize,
    /// Stop once `√(∇fᵀ H ∇f) ≤ gtol` (H the current inverse-Hessian estimate).
    pub gtol: f64,
    /// Stop once an iteration lowers `f` by less than `ftol · max(1, |f|)`.
    pub ftol: f64,
    /// Stop once the last `k` iterations together lowered `f` by at most `gain`, for
    /// `Some((k, gain))`: convergence judged over a span, where one iteration says little.
    pub stall: Option<(usize, f64)>,
    /// Armijo constant of sufficient decrease.
    pub c1: f64,
    /// No evaluation starts that is expected to end past this.
    pub deadline: Option<Instant>,
    /// What an evaluation is expected to take before any has been timed.
    pub expected_evaluation: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            memory: 8,
            max_iterations: 200,
            gtol: 1e-6,
            ftol: 1e-9,
            stall: None,
            c1: 1e-4,
            deadline: None,
            expected_evaluation: Duration::ZERO,
        }
    }
}

/// Why the optimiser stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The gradient or the decrease fell below tolerance.
    Converged,
    MaxIterations,
    /// The next evaluation would have ended past the deadline.
    Deadline,
    /// No step along the search direction gave sufficient decrease.
    LineSearch,
}

#[derive(Debug, Clone)]
pub struct Outcome {
    pub x: Vec<f64>,
    pub f: f64,
    /// `∇f(x)`.
    pub g: Vec<f64>,
    /// `f(x0)`.
    pub f_start: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub stop: Stop,
}

/// The curvature pairs `(s, y)` L-BFGS keeps, reusable across calls (when the preconditioner is
/// rebuilt, say: the pairs stay valid information about the same function).
#[derive(Debug, Clone, Default)]
pub struct Memory {
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    rho: Vec<f64>,
    stored: usize,
    head: usize,
    work: Work,
    /// A vector handed back with [`Memory::keep`]: the gradient of a call that has to evaluate
    /// its start, so that the caller's vectors go round instead of being allocated anew.
    spare: Vec<f64>,
}

/// The scratch vectors of one [`minimize`] call, kept with the pairs so that a call allocates
/// none of them once they have grown (the trajectory stage calls it once per relinearisation
/// window, several times a cycle).
#[derive(Debug, Clone, Default)]
struct Work {
    hq: Vec<f64>,
    d: Vec<f64>,
    q: Vec<f64>,
    alpha: Vec<f64>,
    xt: Vec<f64>,
    gt: Vec<f64>,
    recent: Vec<f64>,
}

impl Work {
    /// Each vector at its length for this call and filled as a fresh one would be.
    fn fit(&mut self, n: usize, m: usize, span: usize, f: f64) {
        for v in [&mut self.hq, &mut self.d, &mut self.q, &mut self.xt, &mut self.gt] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.alpha.clear();
        self.alpha.resize(m, 0.0);
        self.recent.clear();
        self.recent.resize(span + 1, f);
    }
}

impl Memory {
    /// Forgets the pairs, keeping the buffers: the same as a new `Memory` for what follows.
    pub fn forget(&mut self) {
        self.stored = 0;
        self.head = 0;
    }

    /// Hands back a vector (an [`Outcome`]'s `x` or `g` no longer needed) for the next call
    /// that needs a gradient buffer.
    pub fn keep(&mut self, v: Vec<f64>) {
        if v.capacity() > self.spare.capacity() {
            self.spare = v;
        }
    }

    fn fit(&mut self, m: usize, n: usize) {
        if self.s.len() != m || self.s.first().is_some_and(|v| v.len() != n) {
            let work = std::mem::take(&mut self.work);
            let spare = std::mem::take(&mut self.spare);
            *self = Memory {
                spare,
                s: vec![vec![0.0; n]; m],
                y: vec![vec![0.0; n]; m],
                rho: vec![0.0; m],
                stored: 0,
                head: 0,
                work,
            };
        }
    }
}

/// Tracks evaluation time so that none starts that would overrun the deadline.
struct Clock {
    deadline: Option<Instant>,
    longest: Duration,
}

impl Clock {
    fn allows(&self) -> bool {
        self.deadline.is_none_or(|d| Instant::now() + self.longest + self.longest / 4 <= d)
    }
    fn time<R>(&mut self, f: impl FnOnce() -> R) -> R {
        let t = Instant::now();
        let r = f();
        self.longest = self.longest.max(t.elapsed());
        r
    }
}

/// Minimises `eval` (which returns `f(x)` and writes `∇f(x)`) from `x0`, whose value and
/// gradient may be `known`. `precond(q, out)` writes `H₀·q` for a symmetric positive definite
/// `H₀` (an approximate inverse Hessian). `mem` carries curvature pairs in and out.
pub fn minimize(
    x0: Vec<f64>,
    known: Option<(f64, Vec<f64>)>,
    mut precond: impl FnMut(&[f64], &mut [f64]),
    mut eval: impl FnMut(&[f64], &mut [f64]) -> f64,
    opts: &Options,
    mem: &mut Memory,
) -> Outcome {
    let n = x0.len();
    let mut clock = Clock { deadline: opts.deadline, longest: opts.expected_evaluation };
    let mut x = x0;
    let (mut f, mut g, mut evaluations) = match known {
        Some((f, g)) if g.len() == n => (f, g, 0),
        _ => {
            let mut g = std::mem::take(&mut mem.spare);
            g.clear();
            g.resize(n, 0.0);
            let f = clock.time(|| eval(&x, &mut g));
            (f, g, 1)
        }
    };
    let f_start = f;
    let m = opts.memory.max(1);
    mem.fit(m, n);
    // f after each iteration of the current stall span (a ring, f before the span first).
    let span = opts.stall.map_or(0, |(k, _)| k);
    mem.work.fit(n, m, span, f);
    let Memory { s: s_hist, y: y_hist, rho, stored, head, work, .. } = mem;
    let (s_hist, y_hist, rho) = (s_hist.as_mut_slice(), y_hist.as_mut_slice(), rho.as_mut_slice());
    let Work { hq, d, q, alpha: alpha_hist, xt, gt, recent } = work;
    // Scale H₀ by the latest pair under this preconditioner.
    let mut gamma = 1.0;
    if *stored > 0 {
        let j = (*head + m - 1) % m;
        precond(&y_hist[j], hq);
        let yhy = dot(&y_hist[j], hq);
        if yhy > 0.0 {
            gamma = 1.0 / (rho[j] * yhy);
        }
    }
    for iter in 0..opts.max_iterations {
        if !f.is_finite() {
            return Outcome { x, f, g, f_start, iterations: iter, evaluations, stop: Stop::Converged };
        }
        // Two-loop recursion: d = −H·g.
        q.copy_from_slice(&g);
        for k in 0..*stored {
            let j = (*head + m - 1 - k) % m;
            let a = rho[j] * dot(&s_hist[j], q);
            alpha_hist[j] = a;
            axpy(-a, &y_hist[j], q);
        }
        precond(q, d);
        for di in d.iter_mut() {
            *di *= gamma;
        }
        for k in (0..*stored).rev() {
            let j = (*head + m - 1 - k) % m;
            let b = rho[j] * dot(&y_hist[j], d);
            axpy(alpha_hist[j] - b, &s_hist[j], d);
        }
        for di in d.iter_mut() {
            *di = -*di;
        }
        let mut slope = dot(&g, d);
        if slope >= 0.0 {
            // Not a descent direction (numerical trouble): restart from the preconditioner.
            *stored = 0;
            gamma = 1.0;
            precond(&g, d);
            for di in d.iter_mut() {
                *di = -*di;
            }
            slope = dot(&g, d);
        }
        // The quasi-Newton decrement √(gᵀHg): scale-free.
        if (-slope).max(0.0).sqrt() <= opts.gtol {
            return Outcome { x, f, g, f_start, iterations: iter, evaluations, stop: Stop::Converged };
        }
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            if !clock.allows() {
                return Outcome { x, f, g, f_start, iterations: iter, evaluations, stop: Stop::Deadline };
            }
            for ((t, xi), di) in xt.iter_mut().zip(&x).zip(d.iter()) {
                *t = xi + step * di;
            }
            let ft = clock.time(|| eval(xt, gt));
            evaluations += 1;
            if ft.is_finite() && ft <= f + opts.c1 * step * slope {
                accepted = Some(ft);
                break;
            }
            // Minimiser of the quadratic through f, the slope and ft, kept within [0.1, 0.5]·step.
            let quad = if ft.is_finite() { -slope * step * step / (2.0 * (ft - f - slope * step)) } else { 0.0 };
            step = quad.clamp(0.1 * step, 0.5 * step);
        }
        let Some(ft) = accepted else {
            return Outcome { x, f, g, f_start, iterations: iter, evaluations, stop: Stop::LineSearch };
        };
        // s = xt − x, y = gt − g.
        let j = *head;
        for i in 0..n {
            s_hist[j][i] = xt[i] - x[i];
            y_hist[j][i] = gt[i] - g[i];
        }
        let sy = dot(&s_hist[j], &y_hist[j]);
        precond(&y_hist[j], hq);
        let yhy = dot(&y_hist[j], hq);
        if sy > 1e-12 * yhy.max(1e-300) && sy > 0.0 {
            rho[j] = 1.0 / sy;
            gamma = sy / yhy;
            *head = (*head + 1) % m;
            *stored = (*stored + 1).min(m);
        }
        let decrease = f - ft;
        std::mem::swap(&mut x, xt);
        std::mem::swap(&mut g, gt);
        f = ft;
        if decrease <= opts.ftol * f.abs().max(1.0) {
            return Outcome { x, f, g, f_start, iterations: iter + 1, evaluations, stop: Stop::Converged };
        }
        if let Some((k, gain)) = opts.stall.filter(|(k, _)| *k > 0) {
            // f after iteration m (m = 0: before any) sits in slot m mod (k + 1), so f from k
            // iterations ago is in slot (iter + 1 − k) mod (k + 1) = (iter + 2) mod (k + 1).
            if iter + 1 >= k && recent[(iter + 2) % (k + 1)] - f <= gain {
                return Outcome { x, f, g, f_start, iterations: iter + 1, evaluations, stop: Stop::Converged };
            }
            recent[(iter + 1) % (k + 1)] = f;
        }
    }
    Outcome { x, f, g, f_start, iterations: opts.max_iterations, evaluations, stop: Stop::MaxIterations }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_badly_scaled_rosenbrock() {
        // f(x, y) = (1 − x)² + 100 (y − x²)², with y given in units 1000× smaller.
        let eval = |v: &[f64], g: &mut [f64]| {
            let (x, y) = (v[0], v[1] * 1000.0);
            let r = y - x * x;
            g[0] = -2.0 * (1.0 - x) - 400.0 * x * r;
            g[1] = 200.0 * r * 1000.0;
            (1.0 - x).powi(2) + 100.0 * r * r
        };
        let diag = |q: &[f64], o: &mut [f64]| {
            o[0] = q[0];
            o[1] = q[1] * 1e-6;
        };
        let opts = Options { gtol: 1e-10, ftol: 0.0, ..Options::default() };
        let o = minimize(vec![-1.2, 1e-3], None, diag, eval, &opts, &mut Memory::default());
        assert_eq!(o.stop, Stop::Converged);
        assert!((o.x[0] - 1.0).abs() < 1e-6 && (o.x[1] - 1e-3).abs() < 1e-9, "{:?}", o);
    }

    #[test]
    fn a_memory_forgotten_and_reused_minimises_as_a_fresh_one_does() {
        // The scratch vectors stay in the memory from call to call: what an earlier call left
        // in them (of another size, too) must not change the next.
        let rosen = |v: &[f64], g: &mut [f64]| {
            g.fill(0.0);
            let mut f = 0.0;
            for i in 0..v.len() - 1 {
                let (x, y) = (v[i], v[i + 1]);
                let r = y - x * x;
                f += (1.0 - x).powi(2) + 100.0 * r * r;
                g[i] += -2.0 * (1.0 - x) - 400.0 * x * r;
                g[i + 1] += 200.0 * r;
            }
            f
        };
        let id = |q: &[f64], o: &mut [f64]| o.copy_from_slice(q);
        let opts = Options { max_iterations: 40, stall: Some((3, 1e-9)), ..Options::default() };
        let mut mem = Memory::default();
        let _ = minimize(vec![-1.2, 1.0, 0.5, 2.0, -0.3], None, id, rosen, &opts, &mut mem);
        for start in [vec![0.3, -0.7, 1.1], vec![-1.5, 2.0, 0.2]] {
            mem.forget();
            let reused = minimize(start.clone(), None, id, rosen, &opts, &mut mem);
            let fresh = minimize(start, None, id, rosen, &opts, &mut Memory::default());
            assert_eq!((reused.x, reused.f, reused.iterations), (fresh.x, fresh.f, fresh.iterations));
        }
    }

    #[test]
    fn never_increases_and_respects_a_past_deadline() {
        let eval = |v: &[f64], g: &mut [f64]| {
            g[0] = 2.0 * v[0];
            v[0] * v[0]
        };
        let id = |q: &[f64], o: &mut [f64]| o.copy_from_slice(q);
        let opts = Options { deadline: Some(Instant::now()), ..Options::default() };
        let o = minimize(vec![3.0], None, id, eval, &opts, &mut Memory::default());
        assert_eq!(o.stop, Stop::Deadline);
        assert_eq!(o.x, vec![3.0]);
    }

    #[test]
    fn stall_stops_once_a_span_gains_too_little() {
        // Rosenbrock from its usual start: the span test must fire exactly when the last k
        // iterations together gained at most `gain`, and not before.
        let eval = |v: &[f64], g: &mut [f64]| {
            let (x, y) = (v[0], v[1]);
            let r = y - x * x;
            g[0] = -2.0 * (1.0 - x) - 400.0 * x * r;
            g[1] = 200.0 * r;
            (1.0 - x).powi(2) + 100.0 * r * r
        };
        let id = |q: &[f64], o: &mut [f64]| o.copy_from_slice(q);
        let base = Options { gtol: 0.0, ftol: 0.0, max_iterations: 60, ..Options::default() };
        // The f after every iteration, from a run without the test.
        let mut fs = vec![eval(&[-1.2, 1.0], &mut [0.0; 2])];
        for its in 1..=60 {
            let o = minimize(
                vec![-1.2, 1.0],
                None,
                id,
                eval,
                &Options { max_iterations: its, ..base },
                &mut Memory::default(),
            );
            fs.push(o.f);
        }
        let (k, gain) = (3, 0.05);
        let expect = (k..=60).find(|&i| fs[i - k] - fs[i] <= gain).unwrap();
        let o = minimize(
            vec![-1.2, 1.0],
            None,
            id,
            eval,
            &Options { stall: Some((k, gain)), ..base },
            &mut Memory::default(),
        );
        assert_eq!(o.stop, Stop::Converged);
        assert!(expect > k, "the test should not fire at once: {fs:?}");
        assert_eq!(o.iterations, expect, "{fs:?}");
        assert_eq!(o.f, fs[expect]);
    }
}
