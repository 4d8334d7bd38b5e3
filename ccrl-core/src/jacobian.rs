//! Exact local Jacobians of a [`System`] by forward-mode dual numbers.
//!
//! State and action dimensions of plants are small, so one dual pass per
//! input column is the cheapest exact method ([`crate::dual_seed`]). All
//! buffers live in a [`JacobianWorkspace`] created once per batch of work,
//! so evaluating Jacobians inside the per-step loops allocates nothing.
//! Matrices are faer [`Mat`]s, column-major like the networks' batches and
//! the rollout's blocks.

use crate::dual_seed::{columns, constants};
use crate::System;
use faer::{Mat, MatMut, MatRef};
use num_dual::Dual64;

/// Local derivatives of one transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// The next state `f(s, a, xi)`.
    pub next: Vec<f64>,
    /// `df/ds`, `n x n`: `fs[(i, j)] = d f_i / d s_j`.
    pub fs: Mat<f64>,
    /// `df/da`, `n x m`.
    pub fa: Mat<f64>,
    /// `df/dxi`, `n x q`.
    pub fxi: Mat<f64>,
}

/// What the adjoint recursion needs at one step, filled by
/// [`JacobianWorkspace::local`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocalDerivatives {
    /// `f(s, a, xi)`.
    pub next: Vec<f64>,
    /// `df/ds`, `n x n`.
    pub fs: Mat<f64>,
    /// `df/da`, `n x m`.
    pub fa: Mat<f64>,
    /// `r(s, a)` (when asked for).
    pub reward: f64,
    /// `dr/ds` (when asked for).
    pub rs: Vec<f64>,
    /// `dr/da` (when asked for).
    pub ra: Vec<f64>,
    /// `h(s)` (when asked for).
    pub constraint: f64,
    /// `dh/ds` (when asked for).
    pub hs: Vec<f64>,
}

/// Writes `src` into `out` row by row, for code that keeps row-major
/// buffers of its own.
pub fn write_row_major(src: MatRef<'_, f64>, out: &mut [f64]) {
    let cols = src.ncols();
    for i in 0..src.nrows() {
        for j in 0..cols {
            out[i * cols + j] = src[(i, j)];
        }
    }
}

/// `src` as a row-major vector, for front ends that reshape it row by row.
pub fn row_major(src: MatRef<'_, f64>) -> Vec<f64> {
    let mut out = vec![0.0; src.nrows() * src.ncols()];
    write_row_major(src, &mut out);
    out
}

/// Scratch space for dual-number evaluations of one system.
#[derive(Debug, Clone)]
pub struct JacobianWorkspace {
    n: usize,
    m: usize,
    q: usize,
    s: Vec<Dual64>,
    a: Vec<Dual64>,
    xi: Vec<Dual64>,
    out: Vec<Dual64>,
}

impl JacobianWorkspace {
    /// A workspace sized for `system`.
    pub fn new<S: System>(system: &S) -> Self {
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        let zero = Dual64::from(0.0);
        Self { n, m, q, s: vec![zero; n], a: vec![zero; m], xi: vec![zero; q], out: vec![zero; n] }
    }

    /// An empty [`Transition`] of the right sizes, to be filled by
    /// [`JacobianWorkspace::transition`].
    pub fn new_transition(&self) -> Transition {
        Transition {
            next: vec![0.0; self.n],
            fs: Mat::zeros(self.n, self.n),
            fa: Mat::zeros(self.n, self.m),
            fxi: Mat::zeros(self.n, self.q),
        }
    }

    /// An empty [`LocalDerivatives`] of the right sizes.
    pub fn new_local(&self) -> LocalDerivatives {
        LocalDerivatives {
            next: vec![0.0; self.n],
            fs: Mat::zeros(self.n, self.n),
            fa: Mat::zeros(self.n, self.m),
            reward: 0.0,
            rs: vec![0.0; self.n],
            ra: vec![0.0; self.m],
            constraint: 0.0,
            hs: vec![0.0; self.n],
        }
    }

    /// `f` with `df/ds` and `df/da`, and when asked `r` with its gradients and
    /// `h(s)` with its gradient, all in `n + m` dual passes: each seeded
    /// input direction serves every function at once.
    #[allow(clippy::too_many_arguments)]
    pub fn local<S: System>(
        &mut self,
        system: &S,
        s: &[f64],
        a: &[f64],
        xi: &[f64],
        want_reward: bool,
        want_constraint: bool,
        out: &mut LocalDerivatives,
    ) {
        self.load(s, a, xi);
        let (da, dxi, step) = (&self.a, &self.xi, &mut self.out);
        columns(&mut self.s, |j, ds| {
            system.step(ds, da, dxi, step);
            for (i, d) in step.iter().enumerate() {
                out.fs[(i, j)] = d.eps;
            }
            if want_reward {
                let r = system.reward(ds, da);
                out.rs[j] = r.eps;
                out.reward = r.re;
            }
            if want_constraint {
                let h = system.constraint(ds);
                out.hs[j] = h.eps;
                out.constraint = h.re;
            }
        });
        let ds = &self.s;
        columns(&mut self.a, |k, da| {
            system.step(ds, da, dxi, step);
            for (i, d) in step.iter().enumerate() {
                out.fa[(i, k)] = d.eps;
            }
            if want_reward {
                out.ra[k] = system.reward(ds, da).eps;
            }
        });
        for (x, d) in out.next.iter_mut().zip(step.iter()) {
            *x = d.re;
        }
    }

    fn load(&mut self, s: &[f64], a: &[f64], xi: &[f64]) {
        constants(&mut self.s, s);
        constants(&mut self.a, a);
        constants(&mut self.xi, xi);
    }

    /// Derivatives of `f` with respect to `s` and `a` at `(s, a, xi)` into
    /// `fs` (`n x n`) and `fa` (`n x m`); the next state itself goes to
    /// `next`.
    #[allow(clippy::too_many_arguments)]
    pub fn dynamics<S: System>(
        &mut self,
        system: &S,
        s: &[f64],
        a: &[f64],
        xi: &[f64],
        next: &mut [f64],
        mut fs: MatMut<'_, f64>,
        mut fa: MatMut<'_, f64>,
    ) {
        self.load(s, a, xi);
        let (da, dxi, step) = (&self.a, &self.xi, &mut self.out);
        columns(&mut self.s, |j, ds| {
            system.step(ds, da, dxi, step);
            for (i, d) in step.iter().enumerate() {
                fs[(i, j)] = d.eps;
            }
        });
        let ds = &self.s;
        columns(&mut self.a, |k, da| {
            system.step(ds, da, dxi, step);
            for (i, d) in step.iter().enumerate() {
                fa[(i, k)] = d.eps;
            }
        });
        if self.m == 0 {
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
        }
        for (x, d) in next.iter_mut().zip(&self.out) {
            *x = d.re;
        }
    }

    /// All first derivatives of one transition, including `df/dxi`.
    pub fn transition<S: System>(&mut self, system: &S, s: &[f64], a: &[f64], xi: &[f64], out: &mut Transition) {
        self.dynamics(system, s, a, xi, &mut out.next, out.fs.as_mut(), out.fa.as_mut());
        let (ds, da, step) = (&self.s, &self.a, &mut self.out);
        columns(&mut self.xi, |l, dxi| {
            system.step(ds, da, dxi, step);
            for (i, d) in step.iter().enumerate() {
                out.fxi[(i, l)] = d.eps;
            }
        });
    }

    /// Reward `r(s, a)` with its gradients `dr/ds` (length n) and `dr/da`
    /// (length m).
    pub fn reward<S: System>(&mut self, system: &S, s: &[f64], a: &[f64], rs: &mut [f64], ra: &mut [f64]) -> f64 {
        self.load(s, a, &[]);
        let mut value = None;
        let da = &self.a;
        columns(&mut self.s, |j, ds| {
            let r = system.reward(ds, da);
            rs[j] = r.eps;
            value = Some(r.re);
        });
        let ds = &self.s;
        columns(&mut self.a, |k, da| {
            let r = system.reward(ds, da);
            ra[k] = r.eps;
            value = Some(r.re);
        });
        // Any seeded pass carries the value; a plant without inputs needs one
        // pass of its own.
        value.unwrap_or_else(|| system.reward(&self.s, &self.a).re)
    }

    /// Constraint `h(s)` with its gradient `dh/ds` (length n).
    pub fn constraint<S: System>(&mut self, system: &S, s: &[f64], hs: &mut [f64]) -> f64 {
        self.load(s, &[], &[]);
        let mut value = None;
        columns(&mut self.s, |j, ds| {
            let h = system.constraint(ds);
            hs[j] = h.eps;
            value = Some(h.re);
        });
        value.unwrap_or_else(|| system.constraint(&self.s).re)
    }
}
