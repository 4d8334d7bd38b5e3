//! The active-set route of an online QP: the soft QP solved exactly in its
//! decisions and the slacks it needs, with Clarabel as the fallback.
//!
//! The soft QP's slack `t_i` of a tightened row whose coefficients are all
//! zero is fixed, `t_i = max(0, h̄_i + z σ_i)`, whatever the decisions. Of
//! the other rows, a set `S` gets its slack as a variable (penalised by
//! `λ t_i`, `t_i >= 0`) and the rest are kept hard. If that QP is feasible
//! and every hard row's multiplier is below the L1 penalty `λ`, its
//! solution satisfies the soft QP's optimality conditions (a hard row's
//! slack is zero with its multiplier in `[0, λ)`), so it is the soft QP's
//! solution.
//!
//! `S` starts as the rows the episode's last step relaxed, moved one stage,
//! and grows by the row that made the QP infeasible, or by the hard rows
//! whose multiplier reached `λ`, until the solution is the soft QP's. Most
//! steps relax nothing and solve the QP in the decisions alone. Only when a
//! solve fails ([`ActiveSetQp::solve`] returns `None`) does the caller
//! solve the soft QP with Clarabel.

use super::dense_qp::{DenseProblem, DenseQp, DenseStatus};
use super::soft_qp::SOFT_TOLERANCE;
use ccrl_core::bounds::ActionBounds;

/// Most rounds of growing `S` in one solve (each a whole dense solve).
const MAX_SOFT_ROUNDS: usize = 16;

/// What a solve leaves for the next step's hot start: its active set and
/// the rows it relaxed, named by tightened-row ids and bound ids
/// (`declared + 2j (+1)` for the bounds of decision `j`), which the next
/// step's rows share.
#[derive(Debug, Clone, Default)]
pub struct HotStart {
    active: Vec<usize>,
    relaxed: Vec<usize>,
}

impl HotStart {
    /// Forgets the last solve: the next one starts cold.
    pub fn clear(&mut self) {
        self.active.clear();
        self.relaxed.clear();
    }
}

/// A dense QP in the decisions: `½ uᵀ G u + aᵀ u` under tightened rows
/// (hard, or soft with their slack) and the action box on the first
/// `bounded` decisions.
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
    /// The kept rows (positions, ascending) given their slack, `S`.
    soft: Vec<usize>,
    /// The QP with the slacks of `S` after the decisions: rows, right-hand
    /// sides, linear term and start.
    slack_rows: Vec<f64>,
    slack_rhs: Vec<f64>,
    slack_linear: Vec<f64>,
    slack_start: Vec<f64>,
    /// A round's active set by id, the next round's guess.
    ids: Vec<usize>,
    iterations: u32,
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
            soft: Vec::new(),
            slack_rows: Vec::new(),
            slack_rhs: Vec::new(),
            slack_linear: Vec::new(),
            slack_start: Vec::new(),
            ids: Vec::new(),
            iterations: 0,
            solver: DenseQp::new(n),
        }
    }

    /// Forgets the dense solver's factors ([`DenseQp::forget`]): the next
    /// solve's result then depends on its own problem alone.
    pub fn forget_factors(&mut self) {
        self.solver.forget();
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
    /// `hot` is a hot start: on entry what an earlier solve left, to be
    /// moved `shift` stages of `m` decisions and one tightened row each
    /// earlier; on return what this solve leaves.
    pub fn solve(
        &mut self,
        bounds: &ActionBounds,
        penalty: f64,
        prox: f64,
        start: &[f64],
        hot: &mut HotStart,
        shift: usize,
    ) -> Option<bool> {
        let m = bounds.dim();
        for j in 0..self.bounded {
            self.low[j] = bounds.low()[j % m];
            self.high[j] = bounds.high()[j % m];
        }
        self.soft.clear();
        for &id in &hot.relaxed {
            if let Some(pos) = id.checked_sub(shift).and_then(|i| self.row_ids.binary_search(&i).ok()) {
                self.soft.push(pos);
            }
        }
        self.soften_unreachable();
        self.soft.sort_unstable();
        self.soft.dedup();
        let settled = self.settle(penalty, prox, start, (&hot.active, shift, m));
        self.leave(hot, settled.is_some());
        settled
    }

    /// Solves with slacks for `S`, growing `S` until the solution is the
    /// soft QP's (see the module documentation); `None` if a solve fails.
    ///
    /// Every round starts from the hot start `guess` (ids, stages moved,
    /// stage size): the active set of a failed round is a worse guess.
    fn settle(&mut self, penalty: f64, prox: f64, start: &[f64], guess: (&[usize], usize, usize)) -> Option<bool> {
        self.iterations = 0;
        // Every round but the last adds a row to `S`; past a few rounds
        // Clarabel's one solve is the cheaper way to the optimum.
        for _ in 0..=self.rhs.len().min(MAX_SOFT_ROUNDS) {
            self.hot_start(guess.0, guess.1, guess.2);
            let status = self.solve_with_slacks(penalty, prox, start);
            self.iterations += self.solver.iterations();
            let before = self.soft.len();
            match status {
                DenseStatus::Solved => {
                    self.soften_dear_rows(penalty);
                    if self.soft.len() == before {
                        self.record_active();
                        return Some(self.fixed_violation || self.slacks().iter().any(|&t| t > SOFT_TOLERANCE));
                    }
                }
                DenseStatus::Infeasible => {
                    self.soften_conflict();
                    if self.soft.len() == before {
                        return None;
                    }
                }
                DenseStatus::NotConvex | DenseStatus::Stalled => return None,
            }
            self.soft.sort_unstable();
        }
        // The guess in the solver's indices of the grown `S`, for `leave`.
        self.hot_start(guess.0, guess.1, guess.2);
        None
    }

    /// Adds kept row `i` to `S` unless it is there.
    fn soften(&mut self, i: usize) {
        if i < self.rhs.len() && !self.soft.contains(&i) {
            self.soft.push(i);
        }
    }

    /// Adds to `S` the hard rows whose multiplier reached the penalty.
    fn soften_dear_rows(&mut self, penalty: f64) {
        for i in 0..self.rhs.len() {
            if self.solver.multipliers()[i] >= penalty {
                self.soften(i);
            }
        }
    }

    /// Adds to `S` the rows of the blocked step's infeasible set: the
    /// blocking row and the active rows of Farkas' certificate.
    fn soften_conflict(&mut self) {
        let blocking = self.solver.blocking();
        for k in 0..self.solver.active().len() {
            if self.solver.conflicting(k) {
                self.soften(self.solver.active()[k]);
            }
        }
        if let Some(p) = blocking {
            self.soften(p);
        }
    }

    /// This solve's active set by id, into `ids`.
    fn record_active(&mut self) {
        self.ids.clear();
        for k in 0..self.solver.active().len() {
            if let Some(id) = self.public_id(self.solver.active()[k]) {
                self.ids.push(id);
            }
        }
    }

    /// Adds to `S` the rows no action in the box can satisfy, on their own:
    /// the hard QP would only find that out after many steps.
    fn soften_unreachable(&mut self) {
        let n = self.n;
        for (i, row) in self.rows.chunks_exact(n).enumerate() {
            let mut best = 0.0;
            for (j, &c) in row.iter().enumerate() {
                best += match j < self.bounded {
                    true => (c * self.low[j]).max(c * self.high[j]),
                    false if c != 0.0 => f64::INFINITY,
                    false => 0.0,
                };
            }
            if best < self.rhs[i] - SOFT_TOLERANCE {
                self.soft.push(i);
            }
        }
    }

    /// One dense solve: the decisions alone while `S` is empty, else with
    /// the slacks of `S` after them (curvature zero, so proximal rounds).
    fn solve_with_slacks(&mut self, penalty: f64, prox: f64, start: &[f64]) -> DenseStatus {
        let (n, kept, s) = (self.n, self.rhs.len(), self.soft.len());
        if s == 0 {
            let problem = DenseProblem {
                g: &self.hessian,
                quadratic: n,
                a: &self.linear,
                c: &self.rows,
                b: &self.rhs,
                low: &self.low,
                high: &self.high,
            };
            return self.solver.solve(&problem, prox, start, &self.internal);
        }
        // Row i: -c_i u + t_i >= b_i for i in S; then t >= 0.
        self.slack_rows.clear();
        for (i, row) in self.rows.chunks_exact(n).enumerate() {
            self.slack_rows.extend_from_slice(row);
            let slot = self.soft.binary_search(&i).ok();
            self.slack_rows.extend((0..s).map(|j| if slot == Some(j) { 1.0 } else { 0.0 }));
        }
        for j in 0..s {
            self.slack_rows.extend((0..n + s).map(|c| if c == n + j { 1.0 } else { 0.0 }));
        }
        self.slack_rhs.clear();
        self.slack_rhs.extend_from_slice(&self.rhs);
        self.slack_rhs.resize(kept + s, 0.0);
        self.slack_linear.clear();
        self.slack_linear.extend_from_slice(&self.linear);
        self.slack_linear.resize(n + s, penalty);
        self.slack_start.clear();
        self.slack_start.extend_from_slice(start);
        self.slack_start.resize(n + s, 0.0);
        let problem = DenseProblem {
            g: &self.hessian,
            quadratic: n,
            a: &self.slack_linear,
            c: &self.slack_rows,
            b: &self.slack_rhs,
            low: &self.low,
            high: &self.high,
        };
        let prox = if prox > 0.0 { prox } else { self.prox_weight() };
        // The slacks start at zero, `t >= 0` active: the proximal weight is
        // tiny, and a slack left free would first jump to `-λ / prox`,
        // which costs the other variables their digits.
        self.internal.splice(0..0, kept..kept + s);
        self.solver.solve(&problem, prox, &self.slack_start, &self.internal)
    }

    /// The slacks of `S` in the last solution.
    fn slacks(&self) -> &[f64] {
        &self.solver.solution()[self.n..]
    }

    /// Leaves the hot start for the next step: this solve's active set and
    /// relaxed rows, or after a failure the last guess and all of `S`.
    fn leave(&mut self, hot: &mut HotStart, settled: bool) {
        hot.clear();
        if settled {
            hot.active.extend_from_slice(&self.ids);
            for (j, &t) in self.slacks().iter().enumerate() {
                if t > SOFT_TOLERANCE {
                    hot.relaxed.push(self.row_ids[self.soft[j]]);
                }
            }
        } else {
            // A step Clarabel settles is usually followed by one this route
            // settles, and a cold start there costs several times a hot one.
            for k in 0..self.internal.len() {
                if let Some(id) = self.public_id(self.internal[k]) {
                    hot.active.push(id);
                }
            }
            hot.relaxed.extend(self.soft.iter().map(|&i| self.row_ids[i]));
        }
    }

    /// The id (as in [`HotStart`]) of the solver's constraint `i`; `None`
    /// for a slack's own bound `t >= 0`.
    fn public_id(&self, i: usize) -> Option<usize> {
        let (kept, s) = (self.rhs.len(), self.soft.len());
        if i < kept {
            Some(self.row_ids[i])
        } else if i < kept + s {
            None
        } else {
            Some(self.declared + i - kept - s)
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
            self.internal.push(self.rhs.len() + self.soft.len() + 2 * j + side);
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

    /// Constraints added or dropped in the last solve, over its rounds.
    pub fn iterations(&self) -> u32 {
        self.iterations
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
        let mut hot = HotStart::default();
        assert_eq!(qp.solve(&bounds(1), 1e6, 0.0, &start, &mut hot, 0), Some(false));
        let optimum = qp.solution().to_vec();
        assert!(hot.active.len() >= 3, "too few active constraints to test: {hot:?}");
        let everything = HotStart { active: (0..n + 2 * n).collect(), relaxed: Vec::new() };
        for (mut guess, shift) in [(everything, 0), (hot.clone(), 1), (hot.clone(), 3)] {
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

    /// `min ½|u|²` in the box `[-1, 1]²` with rows `u_0 >= 2` (out of the
    /// box's reach), `u_0 + u_1 >= 1.5` and `u_0 - u_1 >= 1.5` (each
    /// reachable, not both) under penalty 10: the L1 violation is least
    /// at `u_0 = 1` and flat in `u_1 ∈ [-0.5, 0.5]`, so the optimum is
    /// (1, 0), with rows relaxed. A later solve from the hot start it left
    /// ends there too.
    #[test]
    fn infeasible_rows_get_their_slack() {
        let mut qp = ActiveSetQp::new(2, 2);
        qp.hessian.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        let point = [0.0; 2];
        // Row `h + c u <= t` is `-c u >= h`.
        qp.tightened(2.0, 0.0, &[-1.0, 0.0], &point);
        qp.tightened(1.5, 0.0, &[-1.0, -1.0], &point);
        qp.tightened(1.5, 0.0, &[-1.0, 1.0], &point);
        let mut hot = HotStart::default();
        for _ in 0..2 {
            assert_eq!(qp.solve(&bounds(1), 10.0, 0.0, &[0.0; 2], &mut hot, 0), Some(true));
            let u = qp.solution();
            assert!((u[0] - 1.0).abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
            assert!(!hot.relaxed.is_empty(), "{hot:?}");
        }
    }

    /// `min ½ (u_0 - 3)² + ½ u_1²` with `u_0 <= 1` under penalty 0.5: the
    /// hard row's multiplier would be 2, so its slack is cheaper; the soft
    /// optimum has `u_0 - 3 + 0.5 = 0`, `u_0 = 2.5`.
    #[test]
    fn rows_dearer_than_the_penalty_get_their_slack() {
        let mut qp = ActiveSetQp::new(2, 2);
        qp.hessian.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        qp.linear.copy_from_slice(&[-3.0, 0.0]);
        qp.tightened(-1.0, 0.0, &[1.0, 0.0], &[0.0; 2]);
        let wide = ActionBounds::new(vec![-5.0], vec![5.0]).unwrap();
        let mut hot = HotStart::default();
        assert_eq!(qp.solve(&wide, 0.5, 0.0, &[0.0; 2], &mut hot, 0), Some(true));
        let u = qp.solution();
        assert!((u[0] - 2.5).abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
        // Under penalty 3 the row holds: u_0 = 1.
        assert_eq!(qp.solve(&wide, 3.0, 0.0, &[0.0; 2], &mut HotStart::default(), 0), Some(false));
        assert!((qp.solution()[0] - 1.0).abs() < 1e-9, "{:?}", qp.solution());
    }
}
