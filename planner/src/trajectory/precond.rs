//! A Riccati preconditioner for L-BFGS: the inverse of a linear-quadratic model of the cost.
//!
//! In control space the cost is badly conditioned: a jerk at 0.1 s moves the SDV a thousand
//! times farther by 10 s than one at 9.9 s, and neighbouring controls act almost alike. A
//! diagonal cannot undo that. The model `½ Σ_t δτ_tᵀ Q_t δτ_t + ½ Σ_t δu_tᵀ R δu_t` with the
//! dynamics linearised along a rollout (`δτ_t = A_t δτ_{t−1} + B_t δu_t`) has Hessian
//! `JᵀQJ + R` in the controls, and its inverse applied to any vector is one LQR solve: a backward
//! Riccati pass (once per linearisation) and, per application, a linear backward and a forward
//! pass — O(steps) instead of a dense 200 × 200 solve. L-BFGS then corrects the model with the
//! curvature it observes, so the model only has to be roughly right (and positive definite).

// Small dense kernels over fixed 7 × 7 blocks read best with explicit indices.
#![allow(clippy::needless_range_loop)]

use super::dynamics::{NQ, StepJacobian};

type M7 = [[f64; 7]; 7];

/// The model's state and control weights of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepModel {
    /// Symmetric positive semi-definite, over `[x, y, θ, κ, v, a, κ̇]`.
    pub q: M7,
    /// Diagonal, over `[jerk, wrench]`; positive.
    pub r: [f64; 2],
}

/// Where the bicycle model's `A_t = ∂τ_t/∂τ_{t−1}` can be non-zero, per row (22 of 49).
const PATTERN: [[bool; 7]; 7] = {
    let mut p = [[false; 7]; 7];
    let rows: [&[usize]; 7] =
        [&[0, 2, 3, 4, 5, 6], &[1, 2, 3, 4, 5, 6], &[2, 3, 4, 5, 6], &[3, 6], &[4, 5], &[5], &[6]];
    let mut r = 0;
    while r < 7 {
        let mut k = 0;
        while k < rows[r].len() {
            p[r][rows[r][k]] = true;
            k += 1;
        }
        r += 1;
    }
    p
};

/// `A·v` and `Aᵀ·v`, written out for [`PATTERN`] when `sparse`, dense otherwise.
#[inline(always)]
fn a_mul(a: &M7, v: &[f64; 7], sparse: bool) -> [f64; 7] {
    if !sparse {
        return std::array::from_fn(|r| (0..7).map(|c| a[r][c] * v[c]).sum());
    }
    let tail = |r: usize| a[r][2] * v[2] + a[r][3] * v[3] + a[r][4] * v[4] + a[r][5] * v[5] + a[r][6] * v[6];
    [
        a[0][0] * v[0] + tail(0),
        a[1][1] * v[1] + tail(1),
        tail(2),
        a[3][3] * v[3] + a[3][6] * v[6],
        a[4][4] * v[4] + a[4][5] * v[5],
        a[5][5] * v[5],
        a[6][6] * v[6],
    ]
}

#[inline(always)]
fn at_mul(a: &M7, v: &[f64; 7], sparse: bool) -> [f64; 7] {
    if !sparse {
        return std::array::from_fn(|c| (0..7).map(|r| a[r][c] * v[r]).sum());
    }
    let head = |c: usize| a[0][c] * v[0] + a[1][c] * v[1] + a[2][c] * v[2];
    [
        a[0][0] * v[0],
        a[1][1] * v[1],
        head(2),
        head(3) + a[3][3] * v[3],
        head(4) + a[4][4] * v[4],
        head(5) + a[4][5] * v[4] + a[5][5] * v[5],
        head(6) + a[3][6] * v[3] + a[6][6] * v[6],
    ]
}

#[derive(Debug, Clone, Default)]
pub struct Riccati {
    a: Vec<M7>,
    b: Vec<[[f64; 2]; 7]>,
    /// `H_uu⁻¹` (2 × 2), `H_ux` (2 × 7) and the feedback gain `K = −H_uu⁻¹ H_ux` per step.
    huu_inv: Vec<[[f64; 2]; 2]>,
    hux: Vec<[[f64; 7]; 2]>,
    gain: Vec<[[f64; 7]; 2]>,
    lin: Vec<[f64; 2]>,
    dx: [f64; 7],
    /// Every `A_t` is zero outside [`PATTERN`].
    sparse: bool,
}

impl Riccati {
    /// From each step's Jacobian (step t maps τ_{t−1}, u_t to τ_t) and model.
    pub fn new(jacs: &[StepJacobian<f64>], model: impl Fn(usize) -> StepModel) -> Self {
        let mut r = Riccati::default();
        r.rebuild(jacs, model);
        r
    }

    /// As [`Self::new`], in this one's buffers.
    pub fn rebuild(&mut self, jacs: &[StepJacobian<f64>], model: impl Fn(usize) -> StepModel) {
        let n = jacs.len();
        let Riccati { a, b, huu_inv, hux, gain, lin, .. } = self;
        a.clear();
        a.resize(n, [[0.0; 7]; 7]);
        b.clear();
        b.resize(n, [[0.0; 2]; 7]);
        for (t, j) in jacs.iter().enumerate() {
            for r in 0..7 {
                a[t][r].copy_from_slice(&j[r][..7]);
                b[t][r] = [j[r][NQ - 2], j[r][NQ - 1]];
            }
        }
        let sparse = a.iter().all(|m| (0..7).all(|r| (0..7).all(|c| PATTERN[r][c] || m[r][c] == 0.0)));
        huu_inv.clear();
        huu_inv.resize(n, [[0.0; 2]; 2]);
        hux.clear();
        hux.resize(n, [[0.0; 7]; 2]);
        gain.clear();
        gain.resize(n, [[0.0; 7]; 2]);
        // V: Hessian of the cost-to-go at τ_t from the steps after t.
        let mut v = [[0.0; 7]; 7];
        for t in (0..n).rev() {
            let m = model(t + 1);
            let mut s = v;
            for r in 0..7 {
                for c in 0..7 {
                    s[r][c] += m.q[r][c];
                }
            }
            let (at, bt) = (&a[t], &b[t]);
            // SA = S·A, SB = S·B.
            // SA = S·A row by row (row r of SA is Aᵀ times row r of S, S symmetric), SB = S·B.
            let mut sa = [[0.0; 7]; 7];
            let mut sb = [[0.0; 2]; 7];
            for r in 0..7 {
                sa[r] = at_mul(at, &s[r], sparse);
                for k in 0..7 {
                    sb[r][0] += s[r][k] * bt[k][0];
                    sb[r][1] += s[r][k] * bt[k][1];
                }
            }
            let mut huu = [[m.r[0], 0.0], [0.0, m.r[1]]];
            let mut hx = [[0.0; 7]; 2];
            for k in 0..7 {
                for i in 0..2 {
                    huu[i][0] += bt[k][i] * sb[k][0];
                    huu[i][1] += bt[k][i] * sb[k][1];
                    for c in 0..7 {
                        hx[i][c] += bt[k][i] * sa[k][c];
                    }
                }
            }
            let det = huu[0][0] * huu[1][1] - huu[0][1] * huu[1][0];
            let inv = [[huu[1][1] / det, -huu[0][1] / det], [-huu[1][0] / det, huu[0][0] / det]];
            let mut kk = [[0.0; 7]; 2];
            for i in 0..2 {
                for c in 0..7 {
                    kk[i][c] = -(inv[i][0] * hx[0][c] + inv[i][1] * hx[1][c]);
                }
            }
            // V ← AᵀSA + H_uxᵀ K, symmetrised.
            let mut nv = [[0.0; 7]; 7];
            for c in 0..7 {
                let col: [f64; 7] = std::array::from_fn(|k| sa[k][c]);
                let atsa = at_mul(at, &col, sparse);
                for r in 0..7 {
                    nv[r][c] = atsa[r] + hx[0][r] * kk[0][c] + hx[1][r] * kk[1][c];
                }
            }
            for r in 0..7 {
                for c in 0..r {
                    let m = 0.5 * (nv[r][c] + nv[c][r]);
                    nv[r][c] = m;
                    nv[c][r] = m;
                }
            }
            v = nv;
            huu_inv[t] = inv;
            hux[t] = hx;
            gain[t] = kk;
        }
        lin.clear();
        lin.resize(n, [0.0; 2]);
        self.dx = [0.0; 7];
        self.sparse = sparse;
    }

    /// `out = (JᵀQJ + R)⁻¹ q`, both flattened `[jerk, wrench]` per step.
    pub fn apply(&mut self, q: &[f64], out: &mut [f64]) {
        let n = self.a.len();
        // Backward: the linear part of the cost-to-go, and the feed-forward terms.
        let mut s = [0.0; 7];
        for t in (0..n).rev() {
            let bt = &self.b[t];
            let mut hu = [-q[2 * t], -q[2 * t + 1]];
            for k in 0..7 {
                hu[0] += bt[k][0] * s[k];
                hu[1] += bt[k][1] * s[k];
            }
            let inv = &self.huu_inv[t];
            let kf = [-(inv[0][0] * hu[0] + inv[0][1] * hu[1]), -(inv[1][0] * hu[0] + inv[1][1] * hu[1])];
            self.lin[t] = kf;
            let at = &self.a[t];
            let hx = &self.hux[t];
            let mut ns = at_mul(at, &s, self.sparse);
            for (c, o) in ns.iter_mut().enumerate() {
                *o += hx[0][c] * kf[0] + hx[1][c] * kf[1];
            }
            s = ns;
        }
        // Forward from δτ_0 = 0.
        self.dx = [0.0; 7];
        for t in 0..n {
            let g = &self.gain[t];
            let mut du = self.lin[t];
            for c in 0..7 {
                du[0] += g[0][c] * self.dx[c];
                du[1] += g[1][c] * self.dx[c];
            }
            out[2 * t] = du[0];
            out[2 * t + 1] = du[1];
            let (at, bt) = (&self.a[t], &self.b[t]);
            let mut nx = a_mul(at, &self.dx, self.sparse);
            for (r, o) in nx.iter_mut().enumerate() {
                *o += bt[r][0] * du[0] + bt[r][1] * du[1];
            }
            self.dx = nx;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::dynamics::step_jac;

    #[test]
    fn inverts_the_model_hessian() {
        // The bicycle model's sparsity, and a dense A (the general kernels).
        for dense in [false, true] {
            inverts(dense);
        }
    }

    fn inverts(dense: bool) {
        // Jacobians along a curving, accelerating rollout.
        let mut s = [0.0, 0.0, 0.1, 0.01, 10.0, 0.5, 0.001];
        let mut jacs = Vec::new();
        for i in 0..30 {
            let mut j = [[0.0; NQ]; 7];
            s = step_jac(&s, &[0.1 * (i as f64).sin(), 1e-4], 0.1, &mut j);
            if dense {
                j[5][0] = 1e-3;
                j[6][2] = -2e-3;
            }
            jacs.push(j);
        }
        let model = |t: usize| {
            let mut q = [[0.0; 7]; 7];
            for (i, row) in q.iter_mut().enumerate() {
                row[i] = 0.5 + (i + t) as f64 * 0.1;
            }
            q[0][1] = 0.2;
            q[1][0] = 0.2;
            StepModel { q, r: [1.0, 1e-3] }
        };
        let mut ric = Riccati::new(&jacs, model);
        assert_eq!(ric.sparse, !dense);
        // Dense H = JᵀQJ + R by sensitivities, then check H · (H⁻¹ q) = q.
        let n = jacs.len();
        let mut sens = vec![vec![[0.0; 7]; n + 1]; 2 * n];
        for (j, col) in sens.iter_mut().enumerate() {
            let t0 = j / 2;
            for t in t0..n {
                let mut nx = [0.0; 7];
                for r in 0..7 {
                    let mut acc = if t == t0 { jacs[t][r][7 + j % 2] } else { 0.0 };
                    for c in 0..7 {
                        acc += jacs[t][r][c] * col[t][c];
                    }
                    nx[r] = acc;
                }
                col[t + 1] = nx;
            }
        }
        let q: Vec<f64> = (0..2 * n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        let mut x = vec![0.0; 2 * n];
        ric.apply(&q, &mut x);
        for i in 0..2 * n {
            let mut hx = model(0).r[i % 2] * x[i];
            for (j, xj) in x.iter().enumerate() {
                for t in 1..=n {
                    let qm = model(t).q;
                    let (a, b) = (&sens[i][t], &sens[j][t]);
                    let mut qa = 0.0;
                    for r in 0..7 {
                        for c in 0..7 {
                            qa += a[r] * qm[r][c] * b[c];
                        }
                    }
                    hx += qa * xj;
                }
            }
            assert!((hx - q[i]).abs() < 1e-6 * (1.0 + q[i].abs()), "row {i}: {hx} vs {}", q[i]);
        }
    }
}
