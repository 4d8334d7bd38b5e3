//! Exact local Jacobians of a [`System`] by forward-mode dual numbers.
//!
//! State and action dimensions of plants are small, so one dual pass per
//! input column is the cheapest exact method. All buffers live in a
//! [`JacobianWorkspace`] created once per batch of work, so evaluating
//! Jacobians inside the per-step loops allocates nothing.

use crate::System;
use num_dual::Dual64;

/// Local derivatives of one transition, row-major.
///
/// `fs[i * n + j] = d f_i / d s_j`, `fa[i * m + k] = d f_i / d a_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// The next state `f(s, a, xi)`.
    pub next: Vec<f64>,
    /// `df/ds`, `n x n` row-major.
    pub fs: Vec<f64>,
    /// `df/da`, `n x m` row-major.
    pub fa: Vec<f64>,
    /// `df/dxi`, `n x q` row-major.
    pub fxi: Vec<f64>,
}

/// What the adjoint recursion needs at one step, filled by
/// [`JacobianWorkspace::local`]; matrices row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalDerivatives {
    /// `f(s, a, xi)`.
    pub next: Vec<f64>,
    /// `df/ds`, `n x n`.
    pub fs: Vec<f64>,
    /// `df/da`, `n x m`.
    pub fa: Vec<f64>,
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
        let zero = Dual64::from_re(0.0);
        Self { n, m, q, s: vec![zero; n], a: vec![zero; m], xi: vec![zero; q], out: vec![zero; n] }
    }

    /// An empty [`Transition`] of the right sizes, to be filled by
    /// [`JacobianWorkspace::transition`].
    pub fn new_transition(&self) -> Transition {
        Transition {
            next: vec![0.0; self.n],
            fs: vec![0.0; self.n * self.n],
            fa: vec![0.0; self.n * self.m],
            fxi: vec![0.0; self.n * self.q],
        }
    }

    /// An empty [`LocalDerivatives`] of the right sizes.
    pub fn new_local(&self) -> LocalDerivatives {
        LocalDerivatives {
            next: vec![0.0; self.n],
            fs: vec![0.0; self.n * self.n],
            fa: vec![0.0; self.n * self.m],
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
        let (n, m) = (self.n, self.m);
        self.load(s, a, xi);
        for j in 0..n {
            self.s[j].eps = 1.0;
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
            for i in 0..n {
                out.fs[i * n + j] = self.out[i].eps;
            }
            if want_reward {
                let r = system.reward(&self.s, &self.a);
                out.rs[j] = r.eps;
                out.reward = r.re;
            }
            if want_constraint {
                let h = system.constraint(&self.s);
                out.hs[j] = h.eps;
                out.constraint = h.re;
            }
            self.s[j].eps = 0.0;
        }
        for k in 0..m {
            self.a[k].eps = 1.0;
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
            for i in 0..n {
                out.fa[i * m + k] = self.out[i].eps;
            }
            if want_reward {
                out.ra[k] = system.reward(&self.s, &self.a).eps;
            }
            self.a[k].eps = 0.0;
        }
        for (x, d) in out.next.iter_mut().zip(&self.out) {
            *x = d.re;
        }
    }

    fn load(&mut self, s: &[f64], a: &[f64], xi: &[f64]) {
        for (d, &x) in self.s.iter_mut().zip(s) {
            *d = Dual64::from_re(x);
        }
        for (d, &x) in self.a.iter_mut().zip(a) {
            *d = Dual64::from_re(x);
        }
        for (d, &x) in self.xi.iter_mut().zip(xi) {
            *d = Dual64::from_re(x);
        }
    }

    /// Derivatives of `f` with respect to `s` and `a` at `(s, a, xi)` into
    /// `fs` (`n x n`) and `fa` (`n x m`), both row-major; the next state
    /// itself goes to `next`.
    #[allow(clippy::too_many_arguments)]
    pub fn dynamics<S: System>(
        &mut self,
        system: &S,
        s: &[f64],
        a: &[f64],
        xi: &[f64],
        next: &mut [f64],
        fs: &mut [f64],
        fa: &mut [f64],
    ) {
        let (n, m) = (self.n, self.m);
        self.load(s, a, xi);
        for j in 0..n {
            self.s[j].eps = 1.0;
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
            self.s[j].eps = 0.0;
            for i in 0..n {
                fs[i * n + j] = self.out[i].eps;
            }
        }
        for k in 0..m {
            self.a[k].eps = 1.0;
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
            self.a[k].eps = 0.0;
            for i in 0..n {
                fa[i * m + k] = self.out[i].eps;
            }
        }
        if m == 0 {
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
        }
        for (x, d) in next.iter_mut().zip(&self.out) {
            *x = d.re;
        }
    }

    /// All first derivatives of one transition, including `df/dxi`.
    pub fn transition<S: System>(&mut self, system: &S, s: &[f64], a: &[f64], xi: &[f64], out: &mut Transition) {
        let (n, q) = (self.n, self.q);
        self.dynamics(system, s, a, xi, &mut out.next, &mut out.fs, &mut out.fa);
        for l in 0..q {
            self.xi[l].eps = 1.0;
            system.step(&self.s, &self.a, &self.xi, &mut self.out);
            self.xi[l].eps = 0.0;
            for i in 0..n {
                out.fxi[i * q + l] = self.out[i].eps;
            }
        }
    }

    /// Reward `r(s, a)` with its gradients `dr/ds` (length n) and `dr/da`
    /// (length m).
    pub fn reward<S: System>(&mut self, system: &S, s: &[f64], a: &[f64], rs: &mut [f64], ra: &mut [f64]) -> f64 {
        self.load(s, a, &[]);
        let mut value = None;
        for (j, d) in rs.iter_mut().enumerate().take(self.n) {
            self.s[j].eps = 1.0;
            let r = system.reward(&self.s, &self.a);
            self.s[j].eps = 0.0;
            *d = r.eps;
            value = Some(r.re);
        }
        for (k, d) in ra.iter_mut().enumerate().take(self.m) {
            self.a[k].eps = 1.0;
            let r = system.reward(&self.s, &self.a);
            self.a[k].eps = 0.0;
            *d = r.eps;
            value = Some(r.re);
        }
        value.unwrap_or_else(|| system.reward(&self.s, &self.a).re)
    }

    /// Constraint `h(s)` with its gradient `dh/ds` (length n).
    pub fn constraint<S: System>(&mut self, system: &S, s: &[f64], hs: &mut [f64]) -> f64 {
        self.load(s, &[], &[]);
        let mut value = None;
        for (j, d) in hs.iter_mut().enumerate().take(self.n) {
            self.s[j].eps = 1.0;
            let h = system.constraint(&self.s);
            self.s[j].eps = 0.0;
            *d = h.eps;
            value = Some(h.re);
        }
        value.unwrap_or_else(|| system.constraint(&self.s).re)
    }
}
