//! The active-set route of an online QP: the soft QP solved exactly in its
//! decisions alone, with Clarabel as the fallback.
//!
//! The soft QP's slack `t_i` of a tightened row whose coefficients are all
//! zero is fixed, `t_i = max(0, h̄_i + z σ_i)`, whatever the decisions. The
//! other rows are kept hard. If the hard QP is feasible and every kept
//! row's multiplier is below the L1 penalty `λ`, its solution with zero
//! slacks satisfies the soft QP's optimality conditions, so it is the soft
//! QP's solution. Otherwise ([`ActiveSetQp::solve`] returns `None`) the
//! caller solves the soft QP with Clarabel.

use super::dense_qp::{DenseProblem, DenseQp, DenseStatus};
use super::soft_qp::SOFT_TOLERANCE;
use ccrl_core::bounds::ActionBounds;

/// A dense QP in the decisions: `½ uᵀ G u + aᵀ u` under hard tightened rows
/// and the action box on the first `bounded` decisions.
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    bounded: usize,
    /// `G`, `n x n` row-major (lower triangle read).
    pub hessian: Vec<f64>,
    /// The linear term `a`.
    pub linear: Vec<f64>,
    rows: Vec<f64>,
    rhs: Vec<f64>,
    /// For each kept row, its index among all tightened rows.
    row_ids: Vec<usize>,
    declared: usize,
    internal: Vec<usize>,
    low: Vec<f64>,
    high: Vec<f64>,
    fixed_violation: bool,
    solver: DenseQp,
}

impl ActiveSetQp {
    /// A QP of `n` decisions, the first `bounded` of which are actions.
    pub fn new(n: usize, bounded: usize) -> Self {
        Self {
            n,
            bounded,
            hessian: vec![0.0; n * n],
            linear: vec![0.0; n],
            rows: Vec::new(),
            rhs: Vec::new(),
            row_ids: Vec::new(),
            declared: 0,
            internal: Vec::new(),
            low: vec![0.0; bounded],
            high: vec![0.0; bounded],
            fixed_violation: false,
            solver: DenseQp::new(n),
        }
    }

    /// Forgets the tightened rows of the last step.
    pub fn clear_rows(&mut self) {
        self.rows.clear();
        self.rhs.clear();
        self.row_ids.clear();
        self.declared = 0;
        self.fixed_violation = false;
    }

    /// Tightened row `h̄ + c (u - ū) + z σ <= t` with coefficients `c`
    /// (`n`) at the point `ū` (`n`); `z_sigma` is `z σ`.
    pub fn tightened(&mut self, h: f64, z_sigma: f64, c: &[f64], point: &[f64]) {
        self.declared += 1;
        if c.iter().all(|&v| v == 0.0) {
            self.fixed_violation |= h + z_sigma > SOFT_TOLERANCE;
            return;
        }
        // Hard: -c u >= h̄ + z σ - c ū.
        let mut b = h + z_sigma;
        for (&cj, &pj) in c.iter().zip(point) {
            b -= cj * pj;
            self.rows.push(-cj);
        }
        self.rhs.push(b);
        self.row_ids.push(self.declared - 1);
    }

    /// Solves under `bounds` with L1 penalty `penalty`; `Some(softened)` if
    /// the solution is the soft QP's, `None` if Clarabel must decide. A
    /// `G` that is only positive semi-definite needs `prox > 0` (proximal
    /// rounds from `start`, [`DenseQp::solve`]).
    ///
    /// `warm` is a hot start: on entry the active set of an earlier solve
    /// (as this function leaves it), to be moved `shift` stages of `m`
    /// decisions and one tightened row each earlier; on return this
    /// solve's active set.
    pub fn solve(
        &mut self,
        bounds: &ActionBounds,
        penalty: f64,
        prox: f64,
        start: &[f64],
        warm: &mut Vec<usize>,
        shift: usize,
    ) -> Option<bool> {
        let m = bounds.dim();
        for j in 0..self.bounded {
            self.low[j] = bounds.low()[j % m];
            self.high[j] = bounds.high()[j % m];
        }
        self.hot_start(warm, shift, m);
        let problem = DenseProblem {
            g: &self.hessian,
            a: &self.linear,
            c: &self.rows,
            b: &self.rhs,
            low: &self.low,
            high: &self.high,
        };
        let status = self.solver.solve(&problem, prox, start, &self.internal);
        warm.clear();
        if status != DenseStatus::Solved {
            return None;
        }
        let kept = self.rhs.len();
        warm.extend(
            self.solver.active().iter().map(|&i| if i < kept { self.row_ids[i] } else { self.declared + i - kept }),
        );
        let exact = self.solver.multipliers()[..kept].iter().all(|&mu| mu < penalty);
        exact.then_some(self.fixed_violation)
    }

    /// The solver's indices of the constraints named in `warm` (tightened
    /// row ids, then `declared + 2j (+1)` for the bounds of decision `j`),
    /// moved `shift` stages earlier.
    fn hot_start(&mut self, warm: &[usize], shift: usize, m: usize) {
        self.internal.clear();
        let kept = self.rhs.len();
        for &id in warm {
            if id < self.declared {
                if let Some(i) = id.checked_sub(shift) {
                    if let Ok(pos) = self.row_ids.binary_search(&i) {
                        self.internal.push(pos);
                    }
                }
            } else if let Some(b) = (id - self.declared).checked_sub(2 * shift * m) {
                if b < 2 * self.bounded {
                    self.internal.push(kept + b);
                }
            }
        }
    }

    /// A proximal weight for the Hessian: `1e-7` of its largest diagonal
    /// entry (or `1e-6` for a zero Hessian).
    pub fn prox_weight(&self) -> f64 {
        let d = (0..self.n).fold(0.0f64, |m, k| m.max(self.hessian[k * self.n + k].abs()));
        if d > 0.0 {
            1e-7 * d
        } else {
            1e-6
        }
    }

    /// The decisions of the last solve.
    pub fn solution(&self) -> &[f64] {
        &self.solver.solution()[..self.n]
    }

    /// Constraints added or dropped in the last solve.
    pub fn iterations(&self) -> u32 {
        self.solver.iterations()
    }
}
