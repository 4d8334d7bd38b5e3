//! Convex quadratic programs with a fixed sparsity pattern, solved by
//! Clarabel.
//!
//! Online controllers solve the same QP structure at every step with new
//! numbers. [`Qp`] builds the Clarabel solver once (symbolic analysis, KKT
//! assembly, equilibration from the first data) and afterwards only
//! overwrites values, so a step costs the interior-point iterations alone.
//!
//! The problem is
//!
//! ```text
//! minimise   ½ xᵀ P x + qᵀ x
//! subject to A x = b        (the first `equalities` rows)
//!            A x ≤ b        (the remaining rows)
//! ```
//!
//! Clarabel is pure Rust, maintained, and handles infeasible and badly
//! scaled problems by returning a status rather than panicking.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use serde::{Deserialize, Serialize};

/// Where the non-zeros of a sparse matrix may be; entries are added one at
/// a time and addressed by the handle [`SparsePattern::add`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct SparsePattern {
    rows: usize,
    cols: usize,
    entries: Vec<(usize, usize)>,
}

impl SparsePattern {
    /// An empty `rows x cols` pattern.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols, entries: Vec::new() }
    }

    /// Declares entry `(row, col)` and returns its handle (an index into the
    /// value vector passed to [`Qp::solve`]). Repeated entries are summed.
    pub fn add(&mut self, row: usize, col: usize) -> usize {
        debug_assert!(row < self.rows && col < self.cols, "entry ({row}, {col}) outside the pattern");
        self.entries.push((row, col));
        self.entries.len() - 1
    }

    /// Number of declared entries (the length of the value vector).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Entry `(row, col)` of handle `h`.
    pub(crate) fn entry(&self, h: usize) -> (usize, usize) {
        self.entries[h]
    }

    /// Whether no entry is declared.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The compressed-column matrix holding `values` (by handle), and for
    /// each handle the position of its value in the matrix's non-zeros.
    fn compress(&self, values: &[f64]) -> (CscMatrix<f64>, Vec<usize>) {
        let mut order: Vec<usize> = (0..self.entries.len()).collect();
        order.sort_by_key(|&h| (self.entries[h].1, self.entries[h].0));
        let mut colptr = vec![0usize; self.cols + 1];
        let mut rowval = Vec::with_capacity(order.len());
        let mut nzval: Vec<f64> = Vec::with_capacity(order.len());
        let mut slot = vec![0usize; self.entries.len()];
        let mut last = None;
        for &h in &order {
            let (r, c) = self.entries[h];
            if last != Some((r, c)) {
                rowval.push(r);
                nzval.push(0.0);
                colptr[c + 1] += 1;
                last = Some((r, c));
            }
            let pos = nzval.len() - 1;
            slot[h] = pos;
            nzval[pos] += values[h];
        }
        for c in 0..self.cols {
            colptr[c + 1] += colptr[c];
        }
        (CscMatrix::new(self.rows, self.cols, colptr, rowval, nzval), slot)
    }
}

/// Which solver an online controller's QP goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum QpMethod {
    /// Clarabel's interior point on the sparse soft QP: the reference, and
    /// the default (the shipped results were made with it).
    #[default]
    Clarabel,
    /// A dense active-set method (Goldfarb–Idnani) on the QP condensed into
    /// the actions ([`crate::online::active_set`]), exact up to rounding;
    /// steps it cannot settle (no action meets every tightened row) go to
    /// Clarabel with the settings below. Recommended for speed.
    ActiveSet,
}

impl QpMethod {
    fn is_clarabel(&self) -> bool {
        *self == QpMethod::Clarabel
    }
}

/// Solver settings of an online QP: the method, and Clarabel's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpSettings {
    /// The solver; see [`QpMethod`].
    #[serde(skip_serializing_if = "QpMethod::is_clarabel")]
    pub method: QpMethod,
    /// Iteration limit of one solve.
    pub max_iter: u32,
    /// Absolute duality-gap tolerance.
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Feasibility tolerance.
    pub tol_feas: f64,
    /// Ruiz equilibration of the data (computed once, from the first problem).
    pub equilibrate: bool,
    /// Iterative refinement of every KKT solve. Off by default: on the
    /// controllers' small, well-conditioned QPs it doubles the time of a
    /// solve without changing the action beyond the tolerances.
    pub iterative_refinement: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            method: QpMethod::Clarabel,
            max_iter: 60,
            tol_gap_abs: 1e-7,
            tol_gap_rel: 1e-7,
            tol_feas: 1e-7,
            equilibrate: true,
            iterative_refinement: false,
        }
    }
}

impl QpSettings {
    /// Tight tolerances, for checking how far the default ones are from the
    /// exact optimum.
    pub fn tight() -> Self {
        Self {
            method: QpMethod::Clarabel,
            max_iter: 200,
            tol_gap_abs: 1e-11,
            tol_gap_rel: 1e-11,
            tol_feas: 1e-11,
            equilibrate: true,
            iterative_refinement: true,
        }
    }

    /// Checks ranges; `field` names the settings in messages.
    pub fn validate(&self, field: &str) -> crate::Result<()> {
        if self.max_iter == 0 {
            return Err(crate::Error::out_of_range(format!("{field}.max_iter"), "must be at least 1"));
        }
        for (name, v) in
            [("tol_gap_abs", self.tol_gap_abs), ("tol_gap_rel", self.tol_gap_rel), ("tol_feas", self.tol_feas)]
        {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(crate::Error::out_of_range(
                    format!("{field}.{name}"),
                    format!("must lie in (0, 1), got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn clarabel(&self) -> DefaultSettings<f64> {
        DefaultSettings {
            max_iter: self.max_iter,
            verbose: false,
            tol_gap_abs: self.tol_gap_abs,
            tol_gap_rel: self.tol_gap_rel,
            tol_feas: self.tol_feas,
            equilibrate_enable: self.equilibrate,
            // Data updates need the problem exactly as declared.
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_threads: 1,
            iterative_refinement_enable: self.iterative_refinement,
            ..DefaultSettings::default()
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved to the requested tolerances (or Clarabel's reduced ones).
    Solved,
    /// No solution: infeasible, iteration limit or numerical trouble.
    Failed,
}

/// A QP of fixed structure that is solved repeatedly with new values.
pub struct Qp {
    p_pattern: SparsePattern,
    a_pattern: SparsePattern,
    equalities: usize,
    settings: QpSettings,
    solver: Option<Built>,
    x: Vec<f64>,
    iterations: u32,
}

struct Built {
    solver: DefaultSolver<f64>,
    p_slot: Vec<usize>,
    a_slot: Vec<usize>,
    p_nz: Vec<f64>,
    a_nz: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl std::fmt::Debug for Qp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Qp")
            .field("variables", &self.p_pattern.cols)
            .field("constraints", &self.a_pattern.rows)
            .field("equalities", &self.equalities)
            .finish()
    }
}

impl Qp {
    /// A QP whose `P` has the pattern `p` (upper triangle only: entries with
    /// `row <= col`) and whose constraint matrix has pattern `a`, the first
    /// `equalities` rows of which are equalities.
    pub fn new(p: SparsePattern, a: SparsePattern, equalities: usize, settings: QpSettings) -> Self {
        assert_eq!(p.rows, p.cols, "P must be square");
        assert_eq!(p.cols, a.cols, "P and A must have as many columns as variables");
        assert!(p.entries.iter().all(|(r, c)| r <= c), "P takes its upper triangle only");
        assert!(equalities <= a.rows);
        let n = p.cols;
        Self { p_pattern: p, a_pattern: a, equalities, settings, solver: None, x: vec![0.0; n], iterations: 0 }
    }

    /// Number of variables.
    pub fn variables(&self) -> usize {
        self.p_pattern.cols
    }

    /// Number of constraint rows.
    pub fn constraints(&self) -> usize {
        self.a_pattern.rows
    }

    /// The patterns of `P` and `A`.
    pub(crate) fn patterns(&self) -> (&SparsePattern, &SparsePattern) {
        (&self.p_pattern, &self.a_pattern)
    }

    /// Solves with `P` values `p` and `A` values `a` (by handle), linear
    /// term `q` and right-hand side `rhs`. The solution is in [`Qp::solution`].
    pub fn solve(&mut self, p: &[f64], q: &[f64], a: &[f64], rhs: &[f64]) -> QpStatus {
        debug_assert_eq!(p.len(), self.p_pattern.len());
        debug_assert_eq!(a.len(), self.a_pattern.len());
        if q.iter().chain(rhs).chain(p).chain(a).any(|v| !v.is_finite()) {
            return QpStatus::Failed;
        }
        let built = match &mut self.solver {
            Some(b) => {
                refill(&mut b.p_nz, &b.p_slot, p);
                refill(&mut b.a_nz, &b.a_slot, a);
                b.q.copy_from_slice(q);
                b.b.copy_from_slice(rhs);
                if b.solver.update_data(&b.p_nz, &b.q, &b.a_nz, &b.b).is_err() {
                    return QpStatus::Failed;
                }
                b
            }
            None => match self.build(p, q, a, rhs) {
                Some(built) => self.solver.insert(built),
                None => return QpStatus::Failed,
            },
        };
        built.solver.solve();
        let sol = &built.solver.solution;
        self.iterations = sol.iterations;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                self.x.copy_from_slice(&sol.x);
                QpStatus::Solved
            }
            _ => QpStatus::Failed,
        }
    }

    fn build(&self, p: &[f64], q: &[f64], a: &[f64], b: &[f64]) -> Option<Built> {
        let (pm, p_slot) = self.p_pattern.compress(p);
        let (am, a_slot) = self.a_pattern.compress(a);
        let p_nz = pm.nzval.clone();
        let a_nz = am.nzval.clone();
        let mut cones = Vec::with_capacity(2);
        if self.equalities > 0 {
            cones.push(SupportedConeT::ZeroConeT(self.equalities));
        }
        if self.a_pattern.rows > self.equalities {
            cones.push(SupportedConeT::NonnegativeConeT(self.a_pattern.rows - self.equalities));
        }
        let solver = DefaultSolver::new(&pm, q, &am, b, &cones, self.settings.clarabel()).ok()?;
        Some(Built { solver, p_slot, a_slot, p_nz, a_nz, q: q.to_vec(), b: b.to_vec() })
    }

    /// Forgets the built solver: the next solve builds it again, with the
    /// equilibration of that problem. Controllers call it at the start of a
    /// batch of episodes, so that results do not depend on which thread
    /// solved which problem first.
    pub fn reset(&mut self) {
        self.solver = None;
    }

    /// The last solution (valid after [`QpStatus::Solved`]).
    pub fn solution(&self) -> &[f64] {
        &self.x
    }

    /// Interior-point iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }
}

fn refill(nz: &mut [f64], slot: &[usize], values: &[f64]) {
    nz.iter_mut().for_each(|v| *v = 0.0);
    for (&s, &v) in slot.iter().zip(values) {
        nz[s] += v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn solver_can_move_between_threads() {
        assert_send::<Qp>();
    }

    /// min (x0 - 1)² + (x1 - 2)² s.t. x0 + x1 = 1 and x0 <= c: the optimum
    /// is (c, 1 - c) for c <= 0 and (0, 1) otherwise.
    #[test]
    fn solves_and_resolves_with_new_values() {
        let mut p = SparsePattern::new(2, 2);
        p.add(0, 0);
        p.add(1, 1);
        let mut a = SparsePattern::new(2, 2);
        a.add(0, 0);
        a.add(0, 1);
        a.add(1, 0);
        let mut qp = Qp::new(p, a, 1, QpSettings::default());
        for (c, expect) in [(-0.5, [-0.5, 1.5]), (0.2, [0.0, 1.0]), (-1.0, [-1.0, 2.0])] {
            let status = qp.solve(&[2.0, 2.0], &[-2.0, -4.0], &[1.0, 1.0, 1.0], &[1.0, c]);
            assert_eq!(status, QpStatus::Solved);
            let x = qp.solution();
            assert!((x[0] - expect[0]).abs() < 1e-6 && (x[1] - expect[1]).abs() < 1e-6, "c {c}: {x:?}");
        }
    }

    #[test]
    fn infeasible_and_non_finite_problems_fail_cleanly() {
        let mut p = SparsePattern::new(1, 1);
        p.add(0, 0);
        let mut a = SparsePattern::new(2, 1);
        a.add(0, 0);
        a.add(1, 0);
        let mut qp = Qp::new(p, a, 0, QpSettings::default());
        // x <= -1 and -x <= -1 (x >= 1): empty.
        assert_eq!(qp.solve(&[1.0], &[0.0], &[1.0, -1.0], &[-1.0, -1.0]), QpStatus::Failed);
        assert_eq!(qp.solve(&[1.0], &[f64::NAN], &[1.0, -1.0], &[1.0, 1.0]), QpStatus::Failed);
        assert_eq!(qp.solve(&[1.0], &[0.0], &[1.0, -1.0], &[1.0, 1.0]), QpStatus::Solved);
    }

    #[test]
    fn repeated_entries_are_summed() {
        let mut p = SparsePattern::new(1, 1);
        p.add(0, 0);
        p.add(0, 0);
        let a = SparsePattern::new(0, 1);
        let mut qp = Qp::new(p, a, 0, QpSettings::default());
        // ½ (1 + 3) x² - 4 x: optimum x = 1.
        assert_eq!(qp.solve(&[1.0, 3.0], &[-4.0], &[], &[]), QpStatus::Solved);
        assert!((qp.solution()[0] - 1.0).abs() < 1e-7);
    }
}
