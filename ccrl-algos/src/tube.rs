//! The stochastic tube: a nominal (noise-free) trajectory, the plant
//! linearised along it, and the spread of the constraint function around it.
//!
//! Along a nominal trajectory `x̄_{i+1} = f(x̄_i, ū_i, 0)` the deviation
//! caused by noise obeys, to first order,
//! `δx_{i+1} = (A_i + B_i K_i) δx_i + G_i ξ_i` with `A = ∂f/∂s`, `B = ∂f/∂a`,
//! `G = ∂f/∂ξ` and `K_i` the feedback gain of whatever chooses the actions
//! along the trajectory (zero for an open-loop plan). Its covariance is
//! therefore `Σ_{i+1} = Ā_i Σ_i Ā_iᵀ + G_i W G_iᵀ` from `Σ_0 = 0`, and the
//! standard deviation of `h(x_i)` is `σ_i = sqrt(∇h_i Σ_i ∇h_iᵀ)`. For a
//! linear plant with Gaussian noise this is exact; otherwise it is the
//! linearisation SMPC and shielding both rely on. All Jacobians come from
//! num-dual ([`JacobianWorkspace`]), never from finite differences.
//!
//! Matrices are faer [`Mat`]s, column-major like the Jacobians of
//! [`Transition`]. The products are written as loops, not faer products:
//! the matrices are tiny (`n`, `m`, `q` of a few), and the loops keep the
//! operation order, and so the bits, of the results recorded before.

use ccrl_core::jacobian::{JacobianWorkspace, Transition};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;
use faer::{ColRef, Mat, MatMut, MatRef};

/// Draws used to estimate the noise covariance of a plant that does not
/// state it ([`System::noise_covariance`]).
pub const COVARIANCE_SAMPLES: usize = 200_000;

/// The noise covariance of `system` (`q x q`): the plant's own if it states
/// one, else the sample covariance of [`COVARIANCE_SAMPLES`] draws from a
/// fixed stream (so it is the same on every run).
pub fn noise_covariance<S: System>(system: &S) -> Mat<f64> {
    let q = system.noise_dim();
    if let Some(c) = system.noise_covariance() {
        if c.len() == q * q && c.iter().all(|v| v.is_finite()) {
            // The trait states it row-major.
            return Mat::from_fn(q, q, |a, b| c[a * q + b]);
        }
    }
    let mut rng = stream(0, Purpose::Other, u64::MAX, 0);
    let mut xi = vec![0.0; q];
    let mut cov = Mat::zeros(q, q);
    for _ in 0..COVARIANCE_SAMPLES {
        system.sample_noise(&mut rng, &mut xi);
        for a in 0..q {
            for b in 0..q {
                cov[(a, b)] += xi[a] * xi[b];
            }
        }
    }
    for b in 0..q {
        for a in 0..q {
            cov[(a, b)] /= COVARIANCE_SAMPLES as f64;
        }
    }
    cov
}

/// A nominal trajectory of `steps` steps with the plant linearised along
/// it; every buffer is allocated once, in [`Tube::new`].
///
/// Step `i` (`0 <= i < steps`) goes from `x̄_i` to `x̄_{i+1}` under `ū_i`.
/// Constraint quantities are indexed by the step that *reaches* the state:
/// [`Tube::h`]`(i) = h(x̄_{i+1})`.
#[derive(Debug, Clone)]
pub struct Tube {
    n: usize,
    m: usize,
    steps: usize,
    /// `W`, `q x q`.
    noise_cov: Mat<f64>,
    /// `x̄_0 .. x̄_steps`, `(steps + 1) x n`, state after state.
    states: Vec<f64>,
    /// `ū_0 .. ū_{steps-1}`, `steps x m`, action after action.
    actions: Vec<f64>,
    fs: Vec<Mat<f64>>,
    fa: Vec<Mat<f64>>,
    closed: Vec<Mat<f64>>,
    h: Vec<f64>,
    /// Column `i` is `∇h(x̄_{i+1})`, `n x steps`.
    hs: Mat<f64>,
    sigma: Vec<f64>,
    /// `K_i`, `m x n`, rewritten by the control callback at every step.
    gain: Mat<f64>,
    /// `Σ_i`, then `Ā_i Σ_i Ā_iᵀ` and `G_i W G_iᵀ`, all `n x n`.
    cov: Mat<f64>,
    tmp: Mat<f64>,
    noise_in: Mat<f64>,
    zero_noise: Vec<f64>,
    transition: Transition,
    ws: JacobianWorkspace,
}

impl Tube {
    /// Buffers for trajectories of `steps` steps of `system`, whose noise
    /// has covariance `noise_cov` (`q x q`, e.g. from [`noise_covariance`]).
    pub fn new<S: System>(system: &S, steps: usize, noise_cov: Mat<f64>) -> Self {
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        assert!(noise_cov.nrows() == q && noise_cov.ncols() == q, "noise covariance must be q x q");
        let ws = JacobianWorkspace::new(system);
        let mats = |rows, cols| (0..steps).map(|_| Mat::zeros(rows, cols)).collect();
        Self {
            n,
            m,
            steps,
            noise_cov,
            states: vec![0.0; (steps + 1) * n],
            actions: vec![0.0; steps * m],
            fs: mats(n, n),
            fa: mats(n, m),
            closed: mats(n, n),
            h: vec![0.0; steps],
            hs: Mat::zeros(n, steps),
            sigma: vec![0.0; steps],
            gain: Mat::zeros(m, n),
            cov: Mat::zeros(n, n),
            tmp: Mat::zeros(n, n),
            noise_in: Mat::zeros(n, n),
            zero_noise: vec![0.0; q],
            transition: ws.new_transition(),
            ws,
        }
    }

    /// Steps of the trajectory.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The nominal state `x̄_i`, `0 <= i <= steps`.
    pub fn state(&self, i: usize) -> &[f64] {
        &self.states[i * self.n..(i + 1) * self.n]
    }

    /// The nominal action `ū_i`, `0 <= i < steps`.
    pub fn action(&self, i: usize) -> &[f64] {
        &self.actions[i * self.m..(i + 1) * self.m]
    }

    /// The whole plan `ū_0 .. ū_{steps-1}`, action after action.
    pub fn actions(&self) -> &[f64] {
        &self.actions
    }

    /// `A_i = ∂f/∂s` at step `i`, `n x n`.
    pub fn fs(&self, i: usize) -> MatRef<'_, f64> {
        self.fs[i].as_ref()
    }

    /// `B_i = ∂f/∂a` at step `i`, `n x m`.
    pub fn fa(&self, i: usize) -> MatRef<'_, f64> {
        self.fa[i].as_ref()
    }

    /// The closed loop `Ā_i = A_i + B_i K_i` at step `i`, `n x n`.
    pub fn closed(&self, i: usize) -> MatRef<'_, f64> {
        self.closed[i].as_ref()
    }

    /// `h(x̄_{i+1})`.
    pub fn h(&self, i: usize) -> f64 {
        self.h[i]
    }

    /// `∇h(x̄_{i+1})`, length `n`.
    pub fn hs(&self, i: usize) -> ColRef<'_, f64> {
        self.hs.col(i)
    }

    /// The standard deviation of `h(x_{i+1})` under the linearised noise.
    pub fn sigma(&self, i: usize) -> f64 {
        self.sigma[i]
    }

    /// Rolls the nominal trajectory out from `s` and linearises along it.
    ///
    /// `control(i, x̄_i, ū_i, K_i)` writes the action of step `i` and its
    /// feedback gain `∂ū_i/∂x̄_i` (`m x n`, zeroed beforehand; leave it
    /// zero for a fixed plan).
    pub fn propagate<S: System>(
        &mut self,
        system: &S,
        s: &[f64],
        mut control: impl FnMut(usize, &[f64], &mut [f64], MatMut<'_, f64>),
    ) {
        let (n, m) = (self.n, self.m);
        self.states[..n].copy_from_slice(s);
        self.cov.as_mut().fill(0.0);
        for i in 0..self.steps {
            self.gain.as_mut().fill(0.0);
            let (past, future) = self.states.split_at_mut((i + 1) * n);
            let x = &past[i * n..];
            let u = &mut self.actions[i * m..(i + 1) * m];
            control(i, x, u, self.gain.as_mut());
            self.ws.transition(system, x, u, &self.zero_noise, &mut self.transition);
            future[..n].copy_from_slice(&self.transition.next);
            self.fs[i].copy_from(&self.transition.fs);
            self.fa[i].copy_from(&self.transition.fa);
            self.close_loop(i);
            self.propagate_covariance(i);
            self.spread(system, i);
        }
    }

    /// `Ā_i = A_i + B_i K_i`.
    fn close_loop(&mut self, i: usize) {
        let (n, m) = (self.n, self.m);
        let (fa, gain, closed) = (&self.transition.fa, &self.gain, &mut self.closed[i]);
        closed.copy_from(&self.transition.fs);
        for r in 0..n {
            for c in 0..n {
                let mut v = 0.0;
                for k in 0..m {
                    v += fa[(r, k)] * gain[(k, c)];
                }
                closed[(r, c)] += v;
            }
        }
    }

    /// `Σ_{i+1} = Ā_i Σ_i Ā_iᵀ + G_i W G_iᵀ`.
    fn propagate_covariance(&mut self, i: usize) {
        sandwich(self.closed[i].as_ref(), self.cov.as_ref(), self.tmp.as_mut());
        sandwich(self.transition.fxi.as_ref(), self.noise_cov.as_ref(), self.noise_in.as_mut());
        for c in 0..self.n {
            for r in 0..self.n {
                self.cov[(r, c)] = self.tmp[(r, c)] + self.noise_in[(r, c)];
            }
        }
    }

    /// `h(x̄_{i+1})`, its gradient, and `σ_i = sqrt(∇h_i Σ_{i+1} ∇h_iᵀ)`.
    fn spread<S: System>(&mut self, system: &S, i: usize) {
        let n = self.n;
        let next = &self.states[(i + 1) * n..(i + 2) * n];
        let grad = self.hs.col_as_slice_mut(i);
        self.h[i] = self.ws.constraint(system, next, grad);
        let mut var = 0.0;
        for r in 0..n {
            for c in 0..n {
                var += grad[r] * self.cov[(r, c)] * grad[c];
            }
        }
        self.sigma[i] = var.max(0.0).sqrt();
    }
}

/// `out = M X Mᵀ` for `M` (`n x k`) and symmetric `X` (`k x k`).
fn sandwich(mat: MatRef<'_, f64>, x: MatRef<'_, f64>, mut out: MatMut<'_, f64>) {
    let (n, k) = (mat.nrows(), mat.ncols());
    for r in 0..n {
        for c in 0..n {
            let mut v = 0.0;
            for a in 0..k {
                let ma = mat[(r, a)];
                if ma == 0.0 {
                    continue;
                }
                let mut row = 0.0;
                for b in 0..k {
                    row += x[(a, b)] * mat[(c, b)];
                }
                v += ma * row;
            }
            out[(r, c)] = v;
        }
    }
}
