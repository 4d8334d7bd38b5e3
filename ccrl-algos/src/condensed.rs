//! SMPC's QP condensed into its actions, for the active-set route
//! ([`crate::online::active_set`]).
//!
//! Along the tube the predicted states are affine in the actions:
//! `x_i = x̄_i + Σ_{j<i} Γ_{i,j} (u_j - ū_j)` with `Γ_{i+1,i} = B_i` and
//! `Γ_{i+1,j} = A_i Γ_{i,j}`. Substituting them leaves a dense QP in the
//! `H m` actions. Its Hessian uses `S_i = C^xx_i + A_iᵀ S_{i+1} A_i`
//! (`S_H = 0`): block `(j, l)`, `j <= l`, is
//! `Γ_{l+1,j}ᵀ S_{l+1} B_l + Γ_{l,j}ᵀ C^xu_l [j < l] + C^uu_l [j = l]`, and
//! its gradient at the plan is `ĝ^u_l + B_lᵀ λ_{l+1}` with
//! `λ_l = ĝ^x_l + A_lᵀ λ_{l+1}`: `O(H² n m + H n³)` in all.

use crate::online::active_set::ActiveSetQp;
use crate::online::dense_vector::{axpy, dot};
use crate::tube::Tube;
use ccrl_core::elementwise::wide;

/// Sizes of the condensed problem.
#[derive(Debug, Clone, Copy)]
pub struct Dims {
    /// State dimension `n`.
    pub n: usize,
    /// Action dimension `m`.
    pub m: usize,
    /// Prediction horizon `H`.
    pub h: usize,
}

/// The stage model the condensing reads: per stage `w_i = (x_i, u_i)`, the
/// curvature `C_i` (`k x k`, `k = n + m`) and the gradient `ĝ_i` of the
/// minimised objective at the tube.
#[derive(Debug, Clone, Copy)]
pub struct StageModel<'a> {
    /// `C_i`, row-major, stage after stage.
    pub curvature: &'a [f64],
    /// `ĝ_i`, stage after stage.
    pub gradient: &'a [f64],
    /// Weight `ρ` of `Σ_i |u_i - u_{i-1}|²`.
    pub smoothness: f64,
}

/// Buffers of the condensing and the dense QP.
#[derive(Debug, Clone)]
pub struct Condensed {
    dims: Dims,
    /// `Γ_i` for `i = 0..=H`, each `n x H m` row-major with block `j`
    /// (columns `j m..(j + 1) m`) holding `Γ_{i,j}` for `j < i`: the sums
    /// over the blocks of one stage then run along contiguous rows.
    gamma: Vec<f64>,
    s: Vec<f64>,
    s_next: Vec<f64>,
    sb: Vec<f64>,
    lambda: Vec<f64>,
    lambda_next: Vec<f64>,
    tmp: Vec<f64>,
    /// A tightened row's coefficients, then a Hessian column (`H m`).
    row: Vec<f64>,
    /// The dense QP in the actions.
    pub qp: ActiveSetQp,
}

impl Condensed {
    /// Buffers for `dims`.
    pub fn new(dims: Dims) -> Self {
        let Dims { n, m, h } = dims;
        Self {
            dims,
            gamma: vec![0.0; (h + 1) * h * n * m],
            s: vec![0.0; n * n],
            s_next: vec![0.0; n * n],
            sb: vec![0.0; h * n * m],
            lambda: vec![0.0; n],
            lambda_next: vec![0.0; n],
            tmp: vec![0.0; n * n + m],
            row: vec![0.0; h * m],
            qp: ActiveSetQp::new(h * m, h * m),
        }
    }

    /// Builds the dense QP of the tube `t` with stage model `model` and
    /// tightening factor `z`.
    pub fn build(&mut self, t: &Tube, model: &StageModel<'_>, z: f64) {
        // Compiled for the widest vectors the processor has: the same
        // operations in the same order, so the same results on any. The
        // steps are `#[inline(always)]` so that they are compiled in here.
        wide(
            #[inline(always)]
            || {
                self.sensitivities(t);
                self.backward(t, model);
                self.hessian(model);
                self.shift_and_smooth(t, model.smoothness);
                self.rows(t, z);
            },
        )
    }

    /// `Γ_{i+1,j} = A_i Γ_{i,j}` (`j < i`) and `Γ_{i+1,i} = B_i`.
    #[inline(always)]
    fn sensitivities(&mut self, t: &Tube) {
        let Dims { n, m, h } = self.dims;
        let (hm, size) = (h * m, n * h * m);
        for i in 0..h {
            let (a, b) = (t.fs(i), t.fa(i));
            let (done, next) = self.gamma.split_at_mut((i + 1) * size);
            let from = &done[i * size..];
            let width = i * m;
            for (r, out) in next[..size].chunks_exact_mut(hm).enumerate() {
                let (earlier, own) = out[..width + m].split_at_mut(width);
                earlier.fill(0.0);
                for l in 0..n {
                    axpy(a[(r, l)], &from[l * hm..l * hm + width], earlier);
                }
                for (c, o) in own.iter_mut().enumerate() {
                    *o = b[(r, c)];
                }
            }
        }
    }

    /// `S_{l+1} B_l` for every `l`, and the gradient in the actions.
    #[inline(always)]
    fn backward(&mut self, t: &Tube, model: &StageModel<'_>) {
        let Dims { n, m, h } = self.dims;
        let k = n + m;
        self.s.iter_mut().for_each(|v| *v = 0.0);
        self.lambda.iter_mut().for_each(|v| *v = 0.0);
        for l in (0..h).rev() {
            let (a, b) = (t.fs(l), t.fa(l));
            for r in 0..n {
                for c in 0..m {
                    self.sb[l * n * m + r * m + c] = (0..n).map(|x| self.s[r * n + x] * b[(x, c)]).sum();
                }
            }
            let g = &model.gradient[l * k..(l + 1) * k];
            for c in 0..m {
                let bl: f64 = (0..n).map(|r| b[(r, c)] * self.lambda[r]).sum();
                self.qp.linear[l * m + c] = g[n + c] + bl;
            }
            if l == 0 {
                break;
            }
            let cxx = &model.curvature[l * k * k..(l + 1) * k * k];
            // S_l = C^xx_l + A_lᵀ S_{l+1} A_l; λ_l = ĝ^x_l + A_lᵀ λ_{l+1}.
            for r in 0..n {
                for c in 0..n {
                    self.tmp[r * n + c] = (0..n).map(|x| self.s[r * n + x] * a[(x, c)]).sum();
                }
            }
            for r in 0..n {
                for c in 0..n {
                    let v: f64 = (0..n).map(|x| a[(x, r)] * self.tmp[x * n + c]).sum();
                    self.s_next[r * n + c] = cxx[r * k + c] + v;
                }
                let v: f64 = (0..n).map(|x| a[(x, r)] * self.lambda[x]).sum();
                self.lambda_next[r] = g[r] + v;
            }
            std::mem::swap(&mut self.s, &mut self.s_next);
            std::mem::swap(&mut self.lambda, &mut self.lambda_next);
        }
    }

    /// The stage part of the Hessian, both triangles. Column `l m + b`
    /// above its diagonal block is
    /// `Σ_r (S_{l+1} B_l)_{r b} Γ_{l+1}[r] + Σ_r (C^xu_l)_{r b} Γ_l[r]`,
    /// and the diagonal block adds `C^uu_l`.
    #[inline(always)]
    fn hessian(&mut self, model: &StageModel<'_>) {
        let Dims { n, m, h } = self.dims;
        let (k, big) = (n + m, h * m);
        for l in 0..h {
            let cl = &model.curvature[l * k * k..(l + 1) * k * k];
            let sb = &self.sb[l * n * m..(l + 1) * n * m];
            let (g0, g1) = (gamma_at(&self.gamma, self.dims, l), gamma_at(&self.gamma, self.dims, l + 1));
            let len = (l + 1) * m;
            for b in 0..m {
                let column = &mut self.row[..len];
                column.fill(0.0);
                for r in 0..n {
                    axpy(sb[r * m + b], &g1[r * big..r * big + len], column);
                }
                for r in 0..n {
                    axpy(cl[r * k + n + b], &g0[r * big..r * big + l * m], column);
                }
                for a in 0..m {
                    column[l * m + a] += cl[(n + a) * k + n + b];
                }
                let col = l * m + b;
                self.qp.hessian[col * big..col * big + len].copy_from_slice(column);
                for (row, &v) in column.iter().enumerate() {
                    self.qp.hessian[row * big + col] = v;
                }
            }
        }
    }

    /// The linear term in `u` (not `u - ū`), then the smoothness term.
    #[inline(always)]
    fn shift_and_smooth(&mut self, t: &Tube, rho: f64) {
        let big = self.dims.h * self.dims.m;
        let plan = &t.actions()[..big];
        for (l, row) in self.qp.linear.iter_mut().zip(self.qp.hessian.chunks_exact(big)) {
            *l -= dot(row, plan);
        }
        let m = self.dims.m;
        for i in 1..self.dims.h {
            for c in 0..m {
                let (prev, cur) = ((i - 1) * m + c, i * m + c);
                self.qp.hessian[prev * big + prev] += 2.0 * rho;
                self.qp.hessian[cur * big + cur] += 2.0 * rho;
                self.qp.hessian[prev * big + cur] -= 2.0 * rho;
                self.qp.hessian[cur * big + prev] -= 2.0 * rho;
            }
        }
    }

    /// The tightened rows `h̄_i + ∇h_i Γ_i (u - ū) + z σ_i <= t_i`.
    #[inline(always)]
    fn rows(&mut self, t: &Tube, z: f64) {
        let Dims { m, h, .. } = self.dims;
        let big = h * m;
        self.qp.clear_rows();
        for i in 1..=h {
            let gamma = gamma_at(&self.gamma, self.dims, i);
            let width = i * m;
            self.row.fill(0.0);
            for (r, &g_r) in t.hs(i - 1).iter().enumerate() {
                axpy(g_r, &gamma[r * big..r * big + width], &mut self.row[..width]);
            }
            self.qp.tightened(t.h(i - 1), z * t.sigma(i - 1), &self.row, &t.actions()[..big]);
        }
    }
}

/// `Γ_i` in `gamma` (see [`Condensed`]'s field).
#[inline(always)]
fn gamma_at(gamma: &[f64], dims: Dims, i: usize) -> &[f64] {
    let Dims { n, m, h } = dims;
    let size = n * h * m;
    &gamma[i * size..(i + 1) * size]
}
