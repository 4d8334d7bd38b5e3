//! A small dense, strictly convex QP solved by the dual active-set method
//! of Goldfarb and Idnani.
//!
//! ```text
//! minimise   ½ xᵀ G x + aᵀ x
//! subject to c_iᵀ x >= b_i           (general rows, i < rows)
//!            low_j <= x_j <= high_j   (the first `bounded` variables)
//! ```
//!
//! The method starts from the unconstrained minimum and adds violated
//! constraints one at a time, dropping those whose multiplier would turn
//! negative; every step keeps the dual feasible, so the first primal
//! feasible point is the optimum, exact up to rounding. It works on
//! `J = L⁻ᵀ` (`G = L Lᵀ`) and the `QR` factor `R` of the active normals,
//! updated by Householder reflections and Givens rotations, so one step
//! costs `O(n²)`. `J` is kept by columns: every update of it (adding a
//! constraint reflects its trailing columns, dropping one rotates two
//! neighbours) then runs over whole contiguous columns.
//!
//! `G` may cover only the leading variables: the others (the slacks of
//! soft rows, say) enter the objective linearly and need proximal rounds.
//!
//! # Requirements on the problem
//! `G` symmetric positive definite (else [`DenseStatus::NotConvex`]), or
//! positive semi-definite with proximal rounds.
//!
//! # Reference
//! D. Goldfarb and A. Idnani (1983). A numerically stable dual method for
//! solving strictly convex quadratic programs. *Mathematical Programming*
//! 27, 1-33.

use super::dense_vector::{axpy, dot};
use ccrl_core::elementwise::wide;

/// How a dense solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DenseStatus {
    /// The optimum was found.
    Solved,
    /// No point satisfies the constraints.
    Infeasible,
    /// `G` is not positive definite (or not finite).
    NotConvex,
    /// The iteration limit was reached.
    Stalled,
}

/// The data of one dense QP; see the module documentation.
#[derive(Debug, Clone, Copy)]
pub struct DenseProblem<'a> {
    /// `G`, `k x k` row-major for the first `k = quadratic` variables (only
    /// the lower triangle is read); the curvature of the others is zero.
    pub g: &'a [f64],
    /// How many leading variables `G` covers (`quadratic² = g.len()`).
    pub quadratic: usize,
    /// The linear term `a`.
    pub a: &'a [f64],
    /// The general rows `c_i`, `rows x n` row-major.
    pub c: &'a [f64],
    /// Their right-hand sides `b_i`.
    pub b: &'a [f64],
    /// Lower bounds of the first `low.len()` variables.
    pub low: &'a [f64],
    /// Upper bounds of the same variables.
    pub high: &'a [f64],
}

impl DenseProblem<'_> {
    #[inline(always)]
    fn rows(&self) -> usize {
        self.b.len()
    }

    #[inline(always)]
    fn constraints(&self) -> usize {
        self.rows() + 2 * self.low.len()
    }

    /// Constraint `i` as a bound, `(j, 1.0)` for `x_j >= low_j` (at
    /// `rows + 2j`) and `(j, -1.0)` for `-x_j >= -high_j` (at
    /// `rows + 2j + 1`); `None` for a general row.
    #[inline(always)]
    fn bound(&self, i: usize) -> Option<(usize, f64)> {
        let k = i.checked_sub(self.rows())?;
        Some((k / 2, if k.is_multiple_of(2) { 1.0 } else { -1.0 }))
    }

    /// `b_i`, the right-hand side of constraint `i`.
    #[inline(always)]
    fn rhs(&self, i: usize) -> f64 {
        match self.bound(i) {
            None => self.b[i],
            Some((j, sign)) if sign > 0.0 => self.low[j],
            Some((j, _)) => -self.high[j],
        }
    }

    /// `c_iᵀ v`.
    #[inline(always)]
    fn normal_dot(&self, i: usize, v: &[f64]) -> f64 {
        let n = self.a.len();
        match self.bound(i) {
            None => dot(&self.c[i * n..(i + 1) * n], v),
            Some((j, sign)) => sign * v[j],
        }
    }

    /// `c_iᵀ v - b_i`.
    #[inline(always)]
    fn slack(&self, i: usize, v: &[f64]) -> f64 {
        self.normal_dot(i, v) - self.rhs(i)
    }
}

/// Workspace of the Goldfarb–Idnani method; its buffers grow to the
/// largest problem solved.
#[derive(Debug, Clone)]
pub struct DenseQp {
    /// Variables of the current problem.
    n: usize,
    /// `J`, `n x n` column-major: column `k` is `j[k n..(k + 1) n]`.
    j: Vec<f64>,
    /// `R`, upper triangular, `n x n` row-major (the leading `q x q` used).
    r: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    u: Vec<f64>,
    x: Vec<f64>,
    prev: Vec<f64>,
    shifted: Vec<f64>,
    y: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rv: Vec<f64>,
    /// `J₂ v` of a reflection (`n`).
    w: Vec<f64>,
    multipliers: Vec<f64>,
    iterations: u32,
    rounds: u32,
    blocking: Option<usize>,
    /// The general rows of the last solve that ended solved: its `J`, `R`
    /// and active set then stay valid for a problem
    /// with the same `G`, `prox` and constraints (a linear plant's SMPC
    /// keeps them from step to step), whatever the right-hand sides.
    last_rows: Vec<f64>,
    /// The bound count of that solve; `None` when there is none to reuse.
    last_bounds: Option<usize>,
    /// Solves in a row that started from the last one's factors.
    reuses: u32,
    /// The constraints the hot start names (a scratch of `retarget`).
    wanted: Vec<bool>,
    /// The `G + prox I` whose `L⁻ᵀ` (`k x k` by columns) is in `base_j`
    /// (empty before the first factorisation): on a linear plant `G` is
    /// the same at every step.
    factored: Vec<f64>,
    factored_prox: f64,
    base_j: Vec<f64>,
}

/// Feasibility tolerance of a constraint, relative to its scale.
const TOLERANCE: f64 = 1e-11;
/// Proximal-point rounds end when no entry of the point moves by more than
/// this, relative to the point's size.
const PROX_TOLERANCE: f64 = 1e-12;
/// Most proximal-point rounds of one solve.
const MAX_ROUNDS: usize = 500;
/// Most solves in a row that update the last one's factors instead of
/// factoring afresh (which bounds the rounding the updates accumulate).
const MAX_REUSES: u32 = 100;

impl DenseQp {
    /// A workspace sized for problems of `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            active: Vec::with_capacity(n),
            is_active: Vec::new(),
            u: Vec::with_capacity(n + 1),
            x: vec![0.0; n],
            prev: vec![0.0; n],
            shifted: vec![0.0; n],
            y: vec![0.0; n],
            d: vec![0.0; n],
            z: vec![0.0; n],
            rv: vec![0.0; n],
            w: vec![0.0; n],
            multipliers: Vec::new(),
            iterations: 0,
            rounds: 0,
            blocking: None,
            last_rows: Vec::new(),
            last_bounds: None,
            reuses: 0,
            wanted: Vec::new(),
            factored: Vec::new(),
            factored_prox: 0.0,
            base_j: vec![0.0; n * n],
        }
    }

    /// The solution of the last solve.
    pub fn solution(&self) -> &[f64] {
        &self.x
    }

    /// The multiplier of every constraint at the last solution (zero for
    /// inactive ones), general rows first, then `low_j`, `high_j` per bound.
    pub fn multipliers(&self) -> &[f64] {
        &self.multipliers
    }

    /// Constraints added or dropped in the last solve.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// Proximal-point rounds of the last solve (1 without them).
    pub fn rounds(&self) -> u32 {
        self.rounds
    }

    /// The constraint that could not be made active when the last solve
    /// ended [`DenseStatus::Infeasible`].
    pub fn blocking(&self) -> Option<usize> {
        self.blocking
    }

    /// After [`DenseStatus::Infeasible`], whether the `k`-th active
    /// constraint ([`DenseQp::active`]) is one of those that, with
    /// [`DenseQp::blocking`], admit no common point: the blocking normal is
    /// a combination of theirs with negative weights (Farkas' certificate).
    pub fn conflicting(&self, k: usize) -> bool {
        self.blocking.is_some() && self.rv.get(k).is_some_and(|&r| r < 0.0)
    }

    /// Sizes the buffers for `n` variables (allocating only to grow).
    fn fit(&mut self, n: usize) {
        self.n = n;
        for v in [&mut self.j, &mut self.r] {
            v.resize(n * n, 0.0);
        }
        for v in [&mut self.x, &mut self.prev, &mut self.shifted, &mut self.y, &mut self.d, &mut self.z] {
            v.resize(n, 0.0);
        }
        self.rv.resize(n, 0.0);
        self.w.resize(n, 0.0);
    }

    /// Solves `problem`. With `prox > 0`, `G` need only be positive
    /// semi-definite: proximal-point rounds solve the problem with
    /// `G + prox I` and `a - prox x_k` from `x_0 = start` until the point
    /// stops moving, each round starting from the last one's active set.
    /// `warm` names constraints to start active (a guess, such as the last
    /// solve's [`DenseQp::active`]): the method then starts from the
    /// minimiser on them, after dropping those whose multiplier is negative.
    ///
    /// When the last solve ended solved on the same `G`, `prox` and
    /// constraint normals, and `warm` differs from its active set in a few
    /// constraints, the method updates that solve's factors instead of
    /// building them from `warm` (the same optimum, other rounding).
    pub fn solve(&mut self, problem: &DenseProblem<'_>, prox: f64, start: &[f64], warm: &[usize]) -> DenseStatus {
        let (n, k) = (problem.a.len(), problem.quadratic);
        assert!(k <= n && problem.g.len() == k * k, "G must be k x k for k <= n variables");
        assert_eq!(start.len(), n, "the start must have n entries");
        let same_rows = self.n == n && self.same_rows(problem);
        let reusable = same_rows && self.same_factor(problem, prox) && self.reuses < MAX_REUSES;
        self.fit(n);
        self.iterations = 0;
        self.blocking = None;
        // Compiled for the widest vectors the processor has: the same
        // operations in the same order, so the same results on any. The
        // steps are `#[inline(always)]` so that they are compiled in here.
        let status = wide(
            #[inline(always)]
            || self.proximal_rounds(problem, prox, start, warm, reusable),
        );
        self.keep_rows(problem, status == DenseStatus::Solved, same_rows);
        self.multipliers.clear();
        self.multipliers.resize(problem.constraints(), 0.0);
        for (&i, &u) in self.active.iter().zip(&self.u) {
            self.multipliers[i] = u;
        }
        status
    }

    /// Forgets the last solve's factors: the next solve builds its own, so
    /// its result depends on its problem alone.
    pub fn forget(&mut self) {
        self.last_bounds = None;
    }

    /// Whether `problem` has the last solved problem's constraint normals.
    fn same_rows(&self, problem: &DenseProblem<'_>) -> bool {
        self.last_bounds == Some(problem.low.len()) && self.last_rows.as_slice() == problem.c
    }

    /// Whether the factor of `G + prox I` at hand is `problem`'s.
    fn same_factor(&self, problem: &DenseProblem<'_>, prox: f64) -> bool {
        prox == self.factored_prox && self.factored.as_slice() == problem.g
    }

    /// Keeps the constraint normals of a solved problem for the next solve
    /// (`same`: they are those kept already).
    fn keep_rows(&mut self, problem: &DenseProblem<'_>, solved: bool, same: bool) {
        if !solved {
            self.last_bounds = None;
            return;
        }
        if !same {
            self.last_rows.clear();
            self.last_rows.extend_from_slice(problem.c);
        }
        self.last_bounds = Some(problem.low.len());
    }

    #[inline(always)]
    fn proximal_rounds(
        &mut self,
        problem: &DenseProblem<'_>,
        prox: f64,
        start: &[f64],
        warm: &[usize],
        reusable: bool,
    ) -> DenseStatus {
        if reusable && self.retarget(problem, warm) {
            self.reuses += 1;
        } else {
            self.reuses = 0;
            self.active.clear();
            self.u.clear();
            if !self.factor(problem.g, problem.quadratic, prox) {
                return DenseStatus::NotConvex;
            }
            self.force(problem, warm);
        }
        self.prev.copy_from_slice(start);
        let limit = 10 * (self.n + problem.constraints()) as u32 + 50;
        for round in 0..MAX_ROUNDS {
            self.rounds = round as u32 + 1;
            for ((s, &a), &p) in self.shifted.iter_mut().zip(problem.a).zip(&self.prev) {
                *s = a - prox * p;
            }
            self.equality_point(problem);
            while let Some(k) = self.most_negative() {
                self.remove(k);
                self.equality_point(problem);
            }
            while let Some(p) = self.most_violated(problem) {
                match self.add(problem, p, limit) {
                    DenseStatus::Solved => {}
                    other => return other,
                }
            }
            let scale = 1.0 + self.x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let change = self.x.iter().zip(&self.prev).fold(0.0f64, |m, (x, p)| m.max((x - p).abs()));
            if prox == 0.0 || change <= PROX_TOLERANCE * scale {
                return DenseStatus::Solved;
            }
            self.prev.copy_from_slice(&self.x);
        }
        DenseStatus::Stalled
    }

    /// Makes the constraints `warm` active without steps, skipping repeated,
    /// unknown and linearly dependent ones.
    #[inline(always)]
    fn force(&mut self, problem: &DenseProblem<'_>, warm: &[usize]) {
        self.is_active.clear();
        self.is_active.resize(problem.constraints(), false);
        self.push_guesses(problem, warm);
    }

    /// Turns the last solve's active set into `warm` by dropping and adding
    /// the constraints they do not share; false (nothing changed) when
    /// they differ in more than a quarter of the set, where building the
    /// factors afresh costs about as much.
    #[inline(always)]
    fn retarget(&mut self, problem: &DenseProblem<'_>, warm: &[usize]) -> bool {
        let constraints = problem.constraints();
        self.wanted.clear();
        self.wanted.resize(constraints, false);
        let mut wanted = 0;
        for &i in warm {
            if i < constraints && !self.wanted[i] {
                self.wanted[i] = true;
                wanted += 1;
            }
        }
        let q = self.active.len();
        let shared = self.active.iter().filter(|&&i| self.wanted[i]).count();
        if 4 * ((q - shared) + (wanted - shared)) > q {
            return false;
        }
        self.u.clear();
        self.u.resize(q, 0.0);
        for k in (0..q).rev() {
            if !self.wanted[self.active[k]] {
                self.remove(k);
            }
        }
        self.is_active.clear();
        self.is_active.resize(constraints, false);
        for &i in &self.active {
            self.is_active[i] = true;
        }
        self.push_guesses(problem, warm);
        true
    }

    /// Pushes the constraints of `warm` not yet active, as [`Self::force`].
    #[inline(always)]
    fn push_guesses(&mut self, problem: &DenseProblem<'_>, warm: &[usize]) {
        for &i in warm {
            if i >= problem.constraints() || self.is_active[i] || self.active.len() == self.n {
                continue;
            }
            self.normal_in_j(problem, i);
            let q = self.active.len();
            let free = dot(&self.d[q..], &self.d[q..]);
            let all = dot(&self.d, &self.d);
            if free > 1e-14 * all {
                self.u.push(0.0);
                self.push(i);
                self.is_active[i] = true;
            }
        }
    }

    /// The active constraints of the last solve.
    pub fn active(&self) -> &[usize] {
        &self.active
    }

    /// The active constraint with the most negative multiplier, if any.
    #[inline(always)]
    fn most_negative(&self) -> Option<usize> {
        let mut best = None;
        let mut worst = 0.0;
        for (k, &u) in self.u.iter().enumerate() {
            if u < worst {
                worst = u;
                best = Some(k);
            }
        }
        best
    }

    /// The minimiser with the active constraints as equalities, and their
    /// multipliers: with `y₁ = R⁻ᵀ b_W`, `x = J₁ y₁ - J₂ J₂ᵀ a` and
    /// `u = R⁻¹ (y₁ + J₁ᵀ a)`.
    #[inline(always)]
    fn equality_point(&mut self, problem: &DenseProblem<'_>) {
        let (n, q) = (self.n, self.active.len());
        for (d, col) in self.d.iter_mut().zip(self.j.chunks_exact(n)) {
            *d = dot(col, &self.shifted);
        }
        for k in 0..q {
            let mut v = problem.rhs(self.active[k]);
            for c in 0..k {
                v -= self.r[c * n + k] * self.y[c];
            }
            self.y[k] = v / self.r[k * n + k];
        }
        self.x.iter_mut().for_each(|v| *v = 0.0);
        for (k, col) in self.j.chunks_exact(n).enumerate() {
            let coefficient = if k < q { self.y[k] } else { -self.d[k] };
            axpy(coefficient, col, &mut self.x);
        }
        self.u.resize(q, 0.0);
        for k in (0..q).rev() {
            let mut v = self.y[k] + self.d[k];
            for c in k + 1..q {
                v -= self.r[k * n + c] * self.u[c];
            }
            self.u[k] = v / self.r[k * n + k];
        }
    }

    /// The constraint (not active) with the most negative scaled slack.
    #[inline(always)]
    fn most_violated(&mut self, problem: &DenseProblem<'_>) -> Option<usize> {
        self.is_active.clear();
        self.is_active.resize(problem.constraints(), false);
        for &i in &self.active {
            self.is_active[i] = true;
        }
        let mut best = None;
        let mut worst = -TOLERANCE;
        for i in 0..problem.constraints() {
            if self.is_active[i] {
                continue;
            }
            let scale = 1.0 + if i < problem.rows() { problem.b[i].abs() } else { 0.0 };
            let s = problem.slack(i, &self.x) / scale;
            if s < worst {
                worst = s;
                best = Some(i);
            }
        }
        best
    }

    /// Makes `p` active (steps 2 of the method), dropping constraints on
    /// the way as needed.
    #[inline(always)]
    fn add(&mut self, problem: &DenseProblem<'_>, p: usize, limit: u32) -> DenseStatus {
        self.u.push(0.0);
        loop {
            self.iterations += 1;
            if self.iterations > limit {
                self.u.pop();
                return DenseStatus::Stalled;
            }
            let q = self.active.len();
            self.directions(problem, p);
            // Partial (dual) step: the first active multiplier to reach zero.
            let mut t1 = f64::INFINITY;
            let mut drop = None;
            for k in 0..q {
                if self.rv[k] > 0.0 {
                    let t = self.u[k] / self.rv[k];
                    if t < t1 {
                        t1 = t;
                        drop = Some(k);
                    }
                }
            }
            // Full (primal) step: to the constraint's boundary.
            let zz = dot(&self.z, &self.z);
            let zn = problem.normal_dot(p, &self.z);
            let t2 = if zz > 1e-24 && zn > 0.0 { -problem.slack(p, &self.x) / zn } else { f64::INFINITY };
            let t = t1.min(t2);
            if !t.is_finite() {
                self.u.pop();
                self.blocking = Some(p);
                return DenseStatus::Infeasible;
            }
            if t2.is_finite() {
                for (x, z) in self.x.iter_mut().zip(&self.z) {
                    *x += t * z;
                }
            }
            for k in 0..q {
                self.u[k] -= t * self.rv[k];
            }
            self.u[q] += t;
            if t2 <= t1 {
                self.push(p);
                return DenseStatus::Solved;
            }
            match drop {
                Some(k) => self.remove(k),
                None => {
                    self.u.pop();
                    return DenseStatus::Stalled;
                }
            }
        }
    }

    /// `d = Jᵀ c_p`, `z = J₂ d₂` and `r = R⁻¹ d₁`.
    #[inline(always)]
    fn directions(&mut self, problem: &DenseProblem<'_>, p: usize) {
        let (n, q) = (self.n, self.active.len());
        self.normal_in_j(problem, p);
        self.z.iter_mut().for_each(|v| *v = 0.0);
        for (col, &dk) in self.j[q * n..].chunks_exact(n).zip(&self.d[q..]) {
            axpy(dk, col, &mut self.z);
        }
        for k in (0..q).rev() {
            let mut v = self.d[k];
            for c in k + 1..q {
                v -= self.r[k * n + c] * self.rv[c];
            }
            self.rv[k] = v / self.r[k * n + k];
        }
    }

    /// `d = Jᵀ c_p`.
    #[inline(always)]
    fn normal_in_j(&mut self, problem: &DenseProblem<'_>, p: usize) {
        let n = self.n;
        if let Some((j, sign)) = problem.bound(p) {
            for (d, col) in self.d.iter_mut().zip(self.j.chunks_exact(n)) {
                *d = sign * col[j];
            }
        } else {
            let c = &problem.c[p * n..(p + 1) * n];
            // Causal rows end in zeros: the dots stop at the last nonzero.
            let len = c.iter().rposition(|&v| v != 0.0).map_or(0, |i| i + 1);
            for (d, col) in self.d.iter_mut().zip(self.j.chunks_exact(n)) {
                *d = dot(&col[..len], &c[..len]);
            }
        }
    }

    /// Adds `p` (with `d = Jᵀ c_p`): a Householder reflection of the columns
    /// `q..` of `J` zeroes `d` below position `q`; `d[..=q]` is `R`'s new
    /// column.
    #[inline(always)]
    fn push(&mut self, p: usize) {
        let (n, q) = (self.n, self.active.len());
        let tail = &mut self.d[q..];
        let norm = dot(tail, tail).sqrt();
        if tail.len() > 1 && norm > 0.0 {
            let alpha = if tail[0] > 0.0 { -norm } else { norm };
            tail[0] -= alpha;
            let beta = dot(tail, tail);
            if beta > 0.0 {
                // J₂ ← J₂ - (2 / β) (J₂ v) vᵀ, column by column.
                let trailing = &mut self.j[q * n..];
                self.w.iter_mut().for_each(|v| *v = 0.0);
                for (col, &v) in trailing.chunks_exact(n).zip(tail.iter()) {
                    axpy(v, col, &mut self.w);
                }
                for (col, &v) in trailing.chunks_exact_mut(n).zip(tail.iter()) {
                    axpy(-2.0 * v / beta, &self.w, col);
                }
            }
            tail[0] = alpha;
            tail[1..].iter_mut().for_each(|v| *v = 0.0);
        }
        for k in 0..=q {
            self.r[k * n + q] = self.d[k];
        }
        self.active.push(p);
    }

    /// Drops the `k`-th active constraint: its column leaves `R`, and
    /// rotations restore the triangle, turning the columns of `J` alike.
    #[inline(always)]
    fn remove(&mut self, k: usize) {
        let (n, q) = (self.n, self.active.len());
        for c in k..q - 1 {
            for row in 0..=c + 1 {
                self.r[row * n + c] = self.r[row * n + c + 1];
            }
        }
        for c in k..q - 1 {
            let (a, b) = (self.r[c * n + c], self.r[(c + 1) * n + c]);
            if b != 0.0 {
                let h = a.hypot(b);
                let (cs, sn) = (a / h, b / h);
                for col in c..q - 1 {
                    let (x, y) = (self.r[c * n + col], self.r[(c + 1) * n + col]);
                    self.r[c * n + col] = cs * x + sn * y;
                    self.r[(c + 1) * n + col] = -sn * x + cs * y;
                }
                self.r[(c + 1) * n + c] = 0.0;
                let (left, right) = self.j[c * n..(c + 2) * n].split_at_mut(n);
                for (x, y) in left.iter_mut().zip(right.iter_mut()) {
                    (*x, *y) = (cs * *x + sn * *y, -sn * *x + cs * *y);
                }
            }
        }
        self.active.remove(k);
        self.u.remove(k);
    }

    /// `G + prox I = L Lᵀ`, then `J = L⁻ᵀ` (with `prox^{-1/2}` on the
    /// diagonal past `G`'s `k` variables); false if that is not positive
    /// definite. The last `L⁻ᵀ` is reused when `G` and `prox` are unchanged.
    #[inline(always)]
    fn factor(&mut self, g: &[f64], k: usize, prox: f64) -> bool {
        let n = self.n;
        if k < n && !(prox > 0.0 && prox.is_finite()) {
            return false;
        }
        if prox != self.factored_prox || self.factored.as_slice() != g {
            self.factored.clear();
            if !self.cholesky(g, k, prox) {
                return false;
            }
            self.invert_factor(k);
            self.factored.extend_from_slice(g);
            self.factored_prox = prox;
        }
        self.r.iter_mut().for_each(|v| *v = 0.0);
        self.j.iter_mut().for_each(|v| *v = 0.0);
        for (col, base) in self.j.chunks_exact_mut(n).zip(self.base_j.chunks_exact(k.max(1))) {
            col[..k].copy_from_slice(&base[..k]);
        }
        for c in k..n {
            self.j[c * n + c] = 1.0 / prox.sqrt();
        }
        true
    }

    /// `G + prox I = L Lᵀ` (`k x k`) into `r` (lower triangle, row-major),
    /// by rows so that every inner product runs over contiguous entries.
    #[inline(always)]
    fn cholesky(&mut self, g: &[f64], k: usize, prox: f64) -> bool {
        let l = &mut self.r[..k * k];
        for r in 0..k {
            for c in 0..=r {
                let (above, row) = l.split_at_mut(r * k);
                let row = &mut row[..k];
                let lc = if c < r { &above[c * k..c * k + c] } else { &row[..c] };
                let v = g[r * k + c] + if r == c { prox } else { 0.0 } - dot(&row[..c], lc);
                if r == c {
                    if !(v > 0.0 && v.is_finite()) {
                        return false;
                    }
                    row[c] = v.sqrt();
                } else {
                    row[c] = v / above[c * k + c];
                }
            }
        }
        true
    }

    /// `L⁻ᵀ` (`k x k`, by columns) into `base_j` from `L` in `r`: its row
    /// `c` is column `c` of `L⁻¹`, the solution of `L y = e_c` by forward
    /// substitution, found in `w`.
    #[inline(always)]
    fn invert_factor(&mut self, k: usize) {
        self.base_j.clear();
        self.base_j.resize(k * k, 0.0);
        let (l, j, y) = (&self.r, &mut self.base_j, &mut self.w[..k]);
        for c in 0..k {
            y.iter_mut().for_each(|v| *v = 0.0);
            for r in c..k {
                let v = if r == c { 1.0 } else { 0.0 } - dot(&l[r * k + c..r * k + r], &y[c..r]);
                y[r] = v / l[r * k + r];
                j[r * k + c] = y[r];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½|x|² + x_0 s.t. x_0 + 2 x_1 >= 1: the optimum is (-0.6, 0.8).
    #[test]
    fn solves_the_textbook_example() {
        let mut qp = DenseQp::new(2);
        let problem = DenseProblem {
            g: &[1.0, 0.0, 0.0, 1.0],
            quadratic: 2,
            a: &[1.0, 0.0],
            c: &[1.0, 2.0],
            b: &[1.0],
            low: &[],
            high: &[],
        };
        assert_eq!(qp.solve(&problem, 0.0, &[0.0; 2], &[]), DenseStatus::Solved);
        let x = qp.solution();
        assert!((x[0] + 0.6).abs() < 1e-12 && (x[1] - 0.8).abs() < 1e-12, "{x:?}");
        assert!((qp.multipliers()[0] - 0.4).abs() < 1e-12);
    }

    /// A singular `G`: min ½ (x_0 - x_1)² - x_0 in the box [-1, 1]² has the
    /// one minimiser (1, 1); the linear min x_0 + x_1 has (-1, -1).
    #[test]
    fn proximal_rounds_solve_semidefinite_problems() {
        let mut qp = DenseQp::new(2);
        let g = [1.0, -1.0, -1.0, 1.0];
        let p = DenseProblem { g: &g, quadratic: 2, a: &[-1.0, 0.0], c: &[], b: &[], low: &[-1.0; 2], high: &[1.0; 2] };
        assert_eq!(qp.solve(&p, 0.0, &[0.0; 2], &[]), DenseStatus::NotConvex);
        assert_eq!(qp.solve(&p, 1e-3, &[0.0; 2], &[]), DenseStatus::Solved);
        let x = qp.solution();
        assert!((x[0] - 1.0).abs() < 1e-9 && (x[1] - 1.0).abs() < 1e-9, "{x:?}");
        let p = DenseProblem {
            g: &[0.0; 4],
            quadratic: 2,
            a: &[1.0, 1.0],
            c: &[],
            b: &[],
            low: &[-1.0; 2],
            high: &[1.0; 2],
        };
        assert_eq!(qp.solve(&p, 1e-3, &[0.5, 0.0], &[2, 1]), DenseStatus::Solved);
        assert!(qp.solution().iter().all(|&v| (v + 1.0).abs() < 1e-12), "{:?}", qp.solution());
    }

    #[test]
    fn bounds_and_infeasibility() {
        let mut qp = DenseQp::new(1);
        // min ½ x² - 3x, x <= 1: x = 1, multiplier 2.
        let p = DenseProblem { g: &[1.0], quadratic: 1, a: &[-3.0], c: &[], b: &[], low: &[-1.0], high: &[1.0] };
        assert_eq!(qp.solve(&p, 0.0, &[0.0], &[]), DenseStatus::Solved);
        assert!((qp.solution()[0] - 1.0).abs() < 1e-14);
        assert!((qp.multipliers()[1] - 2.0).abs() < 1e-12);
        // x >= 2 and x <= 1.
        let p = DenseProblem { g: &[1.0], quadratic: 1, a: &[0.0], c: &[1.0], b: &[2.0], low: &[-1.0], high: &[1.0] };
        assert_eq!(qp.solve(&p, 0.0, &[0.0], &[]), DenseStatus::Infeasible);
        let p = DenseProblem { g: &[-1.0], quadratic: 1, a: &[0.0], c: &[], b: &[], low: &[], high: &[] };
        assert_eq!(qp.solve(&p, 0.0, &[0.0], &[]), DenseStatus::NotConvex);
    }

    /// Problems that share `G` and the normals but not the right-hand
    /// sides, solved in a row: the factors are updated from solve to solve
    /// (checked), and each optimum is a fresh workspace's.
    #[test]
    fn updated_factors_reach_the_fresh_optimum() {
        let n = 10;
        let wave = |k: usize| ((k as f64) * 0.7).sin();
        let mut g = vec![0.0; n * n];
        for r in 0..n {
            for c in 0..n {
                g[r * n + c] = (0..n).map(|k| wave(r * n + k) * wave(c * n + k)).sum::<f64>() * 0.1;
            }
            g[r * n + r] += 1.0;
        }
        // Causal rows pulled against by the linear term: many active.
        let c: Vec<f64> = (0..n * n).map(|k| if k % n <= k / n { 1.0 + 0.5 * wave(3 * k) } else { 0.0 }).collect();
        let a: Vec<f64> = (0..n).map(|k| 2.0 + wave(k)).collect();
        let (low, high) = (vec![-2.0; n], vec![2.0; n]);
        let (mut carried, mut warm) = (DenseQp::new(n), Vec::new());
        for step in 0..6 {
            let b: Vec<f64> = (0..n).map(|i| -1.0 + 0.05 * step as f64 * wave(i + 7)).collect();
            let problem = DenseProblem { g: &g, quadratic: n, a: &a, c: &c, b: &b, low: &low, high: &high };
            assert_eq!(carried.solve(&problem, 0.0, &vec![0.0; n], &warm), DenseStatus::Solved);
            let mut fresh = DenseQp::new(n);
            assert_eq!(fresh.solve(&problem, 0.0, &vec![0.0; n], &warm), DenseStatus::Solved);
            for (x, y) in carried.solution().iter().zip(fresh.solution()) {
                assert!((x - y).abs() < 1e-10, "step {step}: {:?} against {:?}", carried.solution(), fresh.solution());
            }
            assert!(carried.active().len() >= 3, "too few active constraints to test: {:?}", carried.active());
            assert_eq!(carried.reuses, step, "the factors were not carried over at step {step}");
            warm = carried.active().to_vec();
        }
    }
}
