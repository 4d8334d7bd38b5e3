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
            // Keep the guess for the next step: a step Clarabel settles is
            // usually followed by one this route settles, and a cold start
            // there costs several times a hot one.
            warm.extend(self.internal.iter().map(|&i| self.public_id(i)));
            return None;
        }
        warm.extend(self.solver.active().iter().map(|&i| self.public_id(i)));
        let kept = self.rhs.len();
        let exact = self.solver.multipliers()[..kept].iter().all(|&mu| mu < penalty);
        exact.then_some(self.fixed_violation)
    }

    /// The id (as in `warm`) of the solver's constraint `i`.
    fn public_id(&self, i: usize) -> usize {
        let kept = self.rhs.len();
        if i < kept {
            self.row_ids[i]
        } else {
            self.declared + i - kept
        }
    }

    /// The solver's indices of the constraints named in `warm` (tightened
    /// row ids, then `declared + 2j (+1)` for the bounds of decision `j`),
    /// moved `shift` stages earlier.
    ///
    /// The stages that enter at the end of the horizon inherit the guess of
    /// the last old stage: a constraint active there is guessed active at
    /// the new end too. Without it the multipliers of a nearly vertex-like
    /// optimum (a causal row structure fixes them from the end backwards)
    /// come out wrong all along the horizon, and the solver drops and adds
    /// back a dozen constraints or more.
    fn hot_start(&mut self, warm: &[usize], shift: usize, m: usize) {
        self.internal.clear();
        for &id in warm {
            if id < self.declared {
                self.guess_row(id.checked_sub(shift));
                if shift > 0 && id + 1 == self.declared {
                    for i in self.declared.saturating_sub(shift)..self.declared {
                        self.guess_row(Some(i));
                    }
                }
            } else {
                let b = id - self.declared;
                let (j, side) = (b / 2, b % 2);
                let tail = self.bounded.saturating_sub(shift * m);
                self.guess_bound((j).checked_sub(shift * m), side);
                if shift > 0 && j >= self.bounded.saturating_sub(m) && j < self.bounded {
                    // Decision j is component j - (bounded - m) of the old
                    // last stage: the same component of every new stage.
                    let c = j + m - self.bounded;
                    for stage in (tail..self.bounded).step_by(m) {
                        self.guess_bound(Some(stage + c), side);
                    }
                }
            }
        }
    }

    /// Guesses tightened row `i` (if kept) active.
    fn guess_row(&mut self, i: Option<usize>) {
        if let Some(pos) = i.and_then(|i| self.row_ids.binary_search(&i).ok()) {
            self.internal.push(pos);
        }
    }

    /// Guesses bound `side` (0 lower, 1 upper) of decision `j` active.
    fn guess_bound(&mut self, j: Option<usize>, side: usize) {
        if let Some(j) = j.filter(|&j| j < self.bounded) {
            self.internal.push(self.rhs.len() + 2 * j + side);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed pseudo-random sequence in [-1, 1) (a test needs no rng).
    fn noise(k: usize) -> f64 {
        let x = (k as f64 * 12.9898 + 78.233).sin() * 43758.5453;
        2.0 * (x - x.floor()) - 1.0
    }

    /// A strictly convex QP of `n` bounded decisions with causal rows
    /// (row `i` reads decisions `0..=i`), pulled against its rows by a
    /// large linear term, so that many rows and bounds are active.
    fn problem(n: usize) -> ActiveSetQp {
        let mut qp = ActiveSetQp::new(n, n);
        for r in 0..n {
            for c in 0..n {
                let v: f64 = (0..n).map(|k| noise(r * n + k) * noise(c * n + k)).sum();
                qp.hessian[r * n + c] = 0.1 * v + if r == c { 0.5 } else { 0.0 };
            }
            qp.linear[r] = -3.0 - 2.0 * noise(1000 + r);
        }
        let point = vec![0.0; n];
        for i in 0..n {
            let c: Vec<f64> = (0..n).map(|j| if j <= i { 0.5 + 0.5 * noise(2000 + i * n + j) } else { 0.0 }).collect();
            // h + z σ < 0 at u = 0: every row can hold.
            qp.tightened(-0.5 - 0.3 * noise(3000 + i).abs(), 0.1, &c, &point);
        }
        qp
    }

    fn bounds(m: usize) -> ActionBounds {
        ActionBounds::new(vec![-1.0; m], vec![1.0; m]).unwrap()
    }

    /// Wrong guesses (everything, or the optimum's own set moved by a
    /// stage with the last stage copied) still end at the optimum.
    #[test]
    fn wrong_hot_starts_reach_the_optimum() {
        let n = 12;
        let mut qp = problem(n);
        let start = vec![0.0; n];
        let mut warm = Vec::new();
        assert_eq!(qp.solve(&bounds(1), 1e6, 0.0, &start, &mut warm, 0), Some(false));
        let optimum = qp.solution().to_vec();
        assert!(warm.len() >= 3, "too few active constraints to test: {warm:?}");
        let everything: Vec<usize> = (0..n + 2 * n).collect();
        for (mut guess, shift) in [(everything, 0), (warm.clone(), 1), (warm.clone(), 3)] {
            assert_eq!(qp.solve(&bounds(1), 1e6, 0.0, &start, &mut guess, shift), Some(false));
            for (x, y) in qp.solution().iter().zip(&optimum) {
                assert!((x - y).abs() < 1e-10, "{:?} against {optimum:?}", qp.solution());
            }
        }
    }

    /// The hot start moves rows and bounds one stage earlier, and the new
    /// last stage inherits the guess of the old last stage.
    #[test]
    fn the_hot_start_copies_the_last_stage() {
        let (n, m) = (6, 2);
        let mut qp = ActiveSetQp::new(n, n);
        let point = vec![0.0; n];
        for i in 0..3 {
            let c: Vec<f64> = (0..n).map(|j| if j < 2 * (i + 1) { 1.0 } else { 0.0 }).collect();
            qp.tightened(-1.0, 0.0, &c, &point);
        }
        let declared = 3;
        // Row 2 (the last), the upper bound of decision 4 (stage 2, component 0)
        // and the lower bound of decision 3 (stage 1, component 1).
        qp.hot_start(&[2, declared + 2 * 4 + 1, declared + 2 * 3], 1, m);
        let kept = 3;
        assert_eq!(qp.internal, vec![1, 2, kept + 2 * 2 + 1, kept + 2 * 4 + 1, kept + 2]);
    }
}
