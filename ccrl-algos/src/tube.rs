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

use ccrl_core::jacobian::{write_row_major, JacobianWorkspace, Transition};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;

/// Draws used to estimate the noise covariance of a plant that does not
/// state it ([`System::noise_covariance`]).
pub const COVARIANCE_SAMPLES: usize = 200_000;

/// The noise covariance of `system` (`q x q`, row-major): the plant's own if
/// it states one, else the sample covariance of [`COVARIANCE_SAMPLES`]
/// draws from a fixed stream (so it is the same on every run).
pub fn noise_covariance<S: System>(system: &S) -> Vec<f64> {
    let q = system.noise_dim();
    if let Some(c) = system.noise_covariance() {
        if c.len() == q * q && c.iter().all(|v| v.is_finite()) {
            return c;
        }
    }
    let mut rng = stream(0, Purpose::Other, u64::MAX, 0);
    let mut xi = vec![0.0; q];
    let mut cov = vec![0.0; q * q];
    for _ in 0..COVARIANCE_SAMPLES {
        system.sample_noise(&mut rng, &mut xi);
        for a in 0..q {
            for b in 0..q {
                cov[a * q + b] += xi[a] * xi[b];
            }
        }
    }
    cov.iter_mut().for_each(|v| *v /= COVARIANCE_SAMPLES as f64);
    cov
}

/// A nominal trajectory of `steps` steps with the plant linearised along
/// it; every buffer is allocated once, in [`Tube::new`].
///
/// Step `i` (`0 <= i < steps`) goes from `x̄_i` to `x̄_{i+1}` under `ū_i`.
/// Constraint quantities are indexed by the step that *reaches* the state:
/// `h[i] = h(x̄_{i+1})`.
#[derive(Debug, Clone)]
pub struct Tube {
    n: usize,
    m: usize,
    q: usize,
    steps: usize,
    noise_cov: Vec<f64>,
    /// `x̄_0 .. x̄_steps`, `(steps + 1) x n`.
    pub states: Vec<f64>,
    /// `ū_0 .. ū_{steps-1}`, `steps x m`.
    pub actions: Vec<f64>,
    /// `A_i = ∂f/∂s`, each `n x n` row-major.
    pub fs: Vec<f64>,
    /// `B_i = ∂f/∂a`, each `n x m` row-major.
    pub fa: Vec<f64>,
    /// Closed-loop `A_i + B_i K_i`, each `n x n` row-major.
    pub closed: Vec<f64>,
    /// `h(x̄_{i+1})`.
    pub h: Vec<f64>,
    /// `∇h(x̄_{i+1})`, each length `n`.
    pub hs: Vec<f64>,
    /// Standard deviation of `h(x_{i+1})` under the linearised noise.
    pub sigma: Vec<f64>,
    gain: Vec<f64>,
    cov: Vec<f64>,
    tmp: Vec<f64>,
    noise_in: Vec<f64>,
    /// `G_i = ∂f/∂ξ`, `n x q` row-major, as [`sandwich`] reads it.
    fxi: Vec<f64>,
    zero_noise: Vec<f64>,
    transition: Transition,
    ws: JacobianWorkspace,
}

impl Tube {
    /// Buffers for trajectories of `steps` steps of `system`, whose noise
    /// has covariance `noise_cov` (`q x q`).
    pub fn new<S: System>(system: &S, steps: usize, noise_cov: Vec<f64>) -> Self {
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        assert_eq!(noise_cov.len(), q * q, "noise covariance must be q x q");
        let ws = JacobianWorkspace::new(system);
        Self {
            n,
            m,
            q,
            steps,
            noise_cov,
            states: vec![0.0; (steps + 1) * n],
            actions: vec![0.0; steps * m],
            fs: vec![0.0; steps * n * n],
            fa: vec![0.0; steps * n * m],
            closed: vec![0.0; steps * n * n],
            h: vec![0.0; steps],
            hs: vec![0.0; steps * n],
            sigma: vec![0.0; steps],
            gain: vec![0.0; m * n],
            cov: vec![0.0; n * n],
            tmp: vec![0.0; n * n],
            noise_in: vec![0.0; n * n],
            fxi: vec![0.0; n * q],
            zero_noise: vec![0.0; q],
            transition: ws.new_transition(),
            ws,
        }
    }

    /// Steps of the trajectory.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Rolls the nominal trajectory out from `s` and linearises along it.
    ///
    /// `control(i, x̄_i, ū_i, K_i)` writes the action of step `i` and its
    /// feedback gain `∂ū_i/∂x̄_i` (`m x n` row-major, zeroed beforehand; leave
    /// it zero for a fixed plan).
    pub fn propagate<S: System>(
        &mut self,
        system: &S,
        s: &[f64],
        mut control: impl FnMut(usize, &[f64], &mut [f64], &mut [f64]),
    ) {
        let (n, m, q) = (self.n, self.m, self.q);
        self.states[..n].copy_from_slice(s);
        self.cov.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..self.steps {
            self.gain.iter_mut().for_each(|v| *v = 0.0);
            let (past, future) = self.states.split_at_mut((i + 1) * n);
            let x = &past[i * n..];
            let u = &mut self.actions[i * m..(i + 1) * m];
            control(i, x, u, &mut self.gain);
            self.ws.transition(system, x, u, &self.zero_noise, &mut self.transition);
            future[..n].copy_from_slice(&self.transition.next);
            let a = &mut self.fs[i * n * n..(i + 1) * n * n];
            write_row_major(self.transition.fs.as_ref(), a);
            write_row_major(self.transition.fa.as_ref(), &mut self.fa[i * n * m..(i + 1) * n * m]);
            let closed = &mut self.closed[i * n * n..(i + 1) * n * n];
            closed.copy_from_slice(a);
            for r in 0..n {
                for c in 0..n {
                    let mut v = 0.0;
                    for k in 0..m {
                        v += self.transition.fa[(r, k)] * self.gain[k * n + c];
                    }
                    closed[r * n + c] += v;
                }
            }
            // Σ ← Ā Σ Āᵀ + G W Gᵀ.
            sandwich(closed, &self.cov, n, n, &mut self.tmp);
            write_row_major(self.transition.fxi.as_ref(), &mut self.fxi);
            sandwich(&self.fxi, &self.noise_cov, n, q, &mut self.noise_in);
            for ((c, t), w) in self.cov.iter_mut().zip(&self.tmp).zip(&self.noise_in) {
                *c = t + w;
            }
            let next = &self.states[(i + 1) * n..(i + 2) * n];
            let grad = &mut self.hs[i * n..(i + 1) * n];
            self.h[i] = self.ws.constraint(system, next, grad);
            let mut var = 0.0;
            for r in 0..n {
                for c in 0..n {
                    var += grad[r] * self.cov[r * n + c] * grad[c];
                }
            }
            self.sigma[i] = var.max(0.0).sqrt();
        }
    }
}

/// `out = M X Mᵀ` for `M` (`n x k`) and symmetric `X` (`k x k`), row-major.
fn sandwich(mat: &[f64], x: &[f64], n: usize, k: usize, out: &mut [f64]) {
    for r in 0..n {
        for c in 0..n {
            let mut v = 0.0;
            for a in 0..k {
                let ma = mat[r * k + a];
                if ma == 0.0 {
                    continue;
                }
                let mut row = 0.0;
                for b in 0..k {
                    row += x[a * k + b] * mat[c * k + b];
                }
                v += ma * row;
            }
            out[r * n + c] = v;
        }
    }
}
