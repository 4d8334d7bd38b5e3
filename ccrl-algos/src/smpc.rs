//! Stochastic model predictive control with a stochastic tube (SPEC
//! section 2), for any [`System`].
//!
//! At every step, from the measured state `s`:
//!
//! 1. the previous plan, shifted by one step, is rolled out without noise
//!    and the plant is linearised along it ([`Tube`]); for a linear plant
//!    this is exact, for a nonlinear one it is one sequential-QP iteration
//!    (more with `iterations`);
//! 2. a QP over the next `H` actions maximises the discounted nominal
//!    reward (its local quadratic model) minus a small action-smoothness
//!    term, subject to the linearised dynamics, the action bounds and the
//!    tightened constraints `h(x̄_i) + z σ_i <= t_i`, with
//!    `z = Φ⁻¹(1 - delta/H)` (Boole's inequality over the horizon) and `σ_i`
//!    the propagated standard deviation of `h`;
//! 3. the slacks `t_i >= 0` carry an exact L1 penalty, so whenever the
//!    tightened problem is feasible they are zero, and when it is not (on
//!    car-following the next gap does not depend on the action, so one
//!    noisy step can make it so) the QP picks the least violation instead
//!    of failing; such steps are counted;
//! 4. the first action is applied and the plan is kept as the next step's
//!    linearisation point.
//!
//! The QP is posed in the sparse (non-condensed) form: states and actions
//! are both variables, coupled by equality constraints, so the KKT matrix
//! is banded and Clarabel factors it in time linear in `H`.

use crate::controller_stats::{ControllerStats, StepCounters};
use crate::qp::{Qp, QpSettings, QpStatus, SparsePattern};
use crate::reward_model::{make_psd, RewardModel};
use crate::tube::{noise_covariance, Tube};
use crate::{Error, Result};
use ccrl_core::noise::normal_quantile;
use ccrl_core::policy::Policy;
use ccrl_core::System;
use faer::MatRef;
use serde::{Deserialize, Serialize};

/// Settings of [`Smpc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmpcConfig {
    /// Allowed probability of leaving the safe set over the episode.
    pub delta: f64,
    /// Episode length `N` the chance constraint and the evaluation use.
    pub horizon: usize,
    /// Discount factor of the reward.
    pub gamma: f64,
    /// Prediction horizon `H` of the QP.
    #[serde(default = "default_prediction_horizon")]
    pub prediction_horizon: usize,
    /// Steps the risk `delta` is split over (`delta_i = delta / risk_steps`);
    /// `None` uses the prediction horizon `H`.
    #[serde(default)]
    pub risk_steps: Option<usize>,
    /// Weight of `sum_i |a_i - a_{i-1}|²` in the objective.
    #[serde(default = "default_smoothness")]
    pub smoothness: f64,
    /// Weight of the exact L1 penalty on violated tightened constraints; it
    /// must exceed the constraints' multipliers for the penalty to be exact.
    #[serde(default = "default_violation_penalty")]
    pub violation_penalty: f64,
    /// Sequential-QP iterations per step (1 is exact for linear plants).
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// Interior-point settings.
    #[serde(default)]
    pub solver: QpSettings,
}

fn default_prediction_horizon() -> usize {
    80
}
fn default_smoothness() -> f64 {
    1e-3
}
fn default_violation_penalty() -> f64 {
    1e3
}
fn default_iterations() -> usize {
    1
}

impl SmpcConfig {
    /// The settings with defaults for everything but `delta`, `horizon` and
    /// `gamma`.
    pub fn new(delta: f64, horizon: usize, gamma: f64) -> Self {
        Self {
            delta,
            horizon,
            gamma,
            prediction_horizon: default_prediction_horizon(),
            risk_steps: None,
            smoothness: default_smoothness(),
            violation_penalty: default_violation_penalty(),
            iterations: default_iterations(),
            solver: QpSettings::default(),
        }
    }

    /// Checks ranges; `field` names the settings in messages.
    pub fn validate(&self, field: &str) -> Result<()> {
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return Err(Error::config(format!("{field}.delta"), "must lie in (0, 1)"));
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(Error::config(format!("{field}.gamma"), "must lie in (0, 1]"));
        }
        for (name, v) in [
            ("horizon", self.horizon),
            ("prediction_horizon", self.prediction_horizon),
            ("iterations", self.iterations),
            ("risk_steps", self.risk_steps.unwrap_or(1)),
        ] {
            if v == 0 {
                return Err(Error::config(format!("{field}.{name}"), "must be at least 1"));
            }
        }
        if !(self.smoothness.is_finite() && self.smoothness >= 0.0) {
            return Err(Error::config(format!("{field}.smoothness"), "must be finite and non-negative"));
        }
        if !(self.violation_penalty.is_finite() && self.violation_penalty > 0.0) {
            return Err(Error::config(format!("{field}.violation_penalty"), "must be finite and positive"));
        }
        self.solver.validate(&format!("{field}.solver"))?;
        Ok(())
    }

    /// The tightening factor `z = Φ⁻¹(1 - delta / risk_steps)`.
    pub fn tightening(&self) -> f64 {
        normal_quantile(1.0 - self.delta / self.risk_steps.unwrap_or(self.prediction_horizon) as f64)
    }
}

/// The stochastic-tube SMPC controller of a plant `S`.
#[derive(Debug)]
pub struct Smpc<S> {
    system: S,
    config: SmpcConfig,
    z: f64,
    noise_cov: Vec<f64>,
    counters: StepCounters,
}

/// Slack above which a tightened constraint counts as relaxed.
const SOFT_TOLERANCE: f64 = 1e-5;

/// Per-thread buffers of [`Smpc`]: the QP, the tube, and one plan per
/// episode of the batch (the warm start).
#[derive(Debug)]
pub struct SmpcScratch {
    qp: Qp,
    tube: Tube,
    model: RewardModel,
    p: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    plans: Vec<Vec<f64>>,
    fresh: Vec<bool>,
    state: Vec<f64>,
    action: Vec<f64>,
}

/// What one step of [`Smpc::act`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepReport {
    /// Some tightened constraint had to be relaxed.
    pub softened: bool,
    /// The solver failed; the previous plan's action was applied.
    pub failed: bool,
    /// Interior-point iterations of the last QP.
    pub iterations: u32,
}

impl<S: System> Smpc<S> {
    /// The controller; fails on invalid settings.
    pub fn new(system: S, config: SmpcConfig) -> Result<Self> {
        config.validate("smpc")?;
        let noise_cov = noise_covariance(&system);
        let z = config.tightening();
        Ok(Self { system, config, z, noise_cov, counters: StepCounters::default() })
    }

    /// The settings.
    pub fn config(&self) -> &SmpcConfig {
        &self.config
    }

    /// The plant.
    pub fn system(&self) -> &S {
        &self.system
    }

    /// The tightening factor `z` of every predicted step.
    pub fn tightening(&self) -> f64 {
        self.z
    }

    /// Counts of relaxed and failed steps so far.
    pub fn stats(&self) -> ControllerStats {
        self.counters.snapshot()
    }

    /// Sets the counts to zero.
    pub fn reset_stats(&self) {
        self.counters.reset();
    }

    /// Buffers for batches of up to `capacity` episodes.
    pub fn new_scratch(&self, capacity: usize) -> SmpcScratch {
        let h = self.config.prediction_horizon;
        let tube = Tube::new(&self.system, h, self.noise_cov.clone());
        let (p, a, equalities) = self.pattern();
        let (np, na, rows, vars) = (p.len(), a.len(), self.rows(), self.variables());
        let mut scratch = SmpcScratch {
            qp: Qp::new(p, a, equalities, self.config.solver.clone()),
            tube,
            model: RewardModel::new(&self.system),
            p: vec![0.0; np],
            q: vec![0.0; vars],
            a: vec![0.0; na],
            b: vec![0.0; rows],
            plans: Vec::new(),
            fresh: Vec::new(),
            state: vec![0.0; self.system.state_dim()],
            action: vec![0.0; self.system.action_dim()],
        };
        self.start(&mut scratch, capacity);
        scratch
    }

    /// Forgets every plan: the next step of each of `rows` episodes starts
    /// from a neutral plan.
    ///
    /// The QP solver is rebuilt too, so a batch's results depend only on its
    /// own episodes (and not on the thread that ran an earlier batch).
    pub fn start(&self, scratch: &mut SmpcScratch, rows: usize) {
        scratch.qp.reset();
        let len = self.config.prediction_horizon * self.system.action_dim();
        if scratch.plans.len() < rows {
            scratch.plans.resize_with(rows, || vec![0.0; len]);
            scratch.fresh.resize(rows, true);
        }
        scratch.fresh.iter_mut().for_each(|f| *f = true);
    }

    /// The action for state `s` of episode `slot` (its plan is the warm
    /// start and is updated), written into `a`.
    pub fn act(&self, s: &[f64], a: &mut [f64], scratch: &mut SmpcScratch, slot: usize) -> StepReport {
        let (m, h) = (self.system.action_dim(), self.config.prediction_horizon);
        let bounds = self.system.action_bounds();
        if slot >= scratch.plans.len() {
            self.grow(scratch, slot + 1);
        }
        let mut plan = std::mem::take(&mut scratch.plans[slot]);
        if scratch.fresh[slot] {
            for i in 0..h {
                for k in 0..m {
                    plan[i * m + k] = neutral(bounds.low()[k], bounds.high()[k]);
                }
            }
            scratch.fresh[slot] = false;
        } else {
            plan.copy_within(m.., 0);
        }
        let mut report = StepReport { softened: false, failed: false, iterations: 0 };
        for _ in 0..self.config.iterations {
            scratch.tube.propagate(&self.system, s, |i, _x, u, _k| u.copy_from_slice(&plan[i * m..(i + 1) * m]));
            self.fill(scratch, s);
            let status = scratch.qp.solve(&scratch.p, &scratch.q, &scratch.a, &scratch.b);
            report.iterations = scratch.qp.iterations();
            if status == QpStatus::Failed {
                report.failed = true;
                break;
            }
            let x = scratch.qp.solution();
            for i in 0..h {
                for k in 0..m {
                    plan[i * m + k] = x[i * m + k].clamp(bounds.low()[k], bounds.high()[k]);
                }
            }
            let slack = &x[self.slack_offset()..];
            report.softened = slack.iter().any(|&t| t > SOFT_TOLERANCE);
        }
        a.copy_from_slice(&plan[..m]);
        scratch.plans[slot] = plan;
        self.counters.record(false, report.softened, report.failed);
        report
    }

    fn grow(&self, scratch: &mut SmpcScratch, rows: usize) {
        let len = self.config.prediction_horizon * self.system.action_dim();
        scratch.plans.resize_with(rows, || vec![0.0; len]);
        scratch.fresh.resize(rows, true);
    }

    fn variables(&self) -> usize {
        let (n, m, h) = (self.system.state_dim(), self.system.action_dim(), self.config.prediction_horizon);
        h * (m + n + 1)
    }

    fn rows(&self) -> usize {
        let (n, m, h) = (self.system.state_dim(), self.system.action_dim(), self.config.prediction_horizon);
        h * n + 2 * h + 2 * h * m
    }

    fn slack_offset(&self) -> usize {
        let (n, m, h) = (self.system.state_dim(), self.system.action_dim(), self.config.prediction_horizon);
        h * (m + n)
    }

    /// Variable index of action component `k` of step `i`.
    fn u(&self, i: usize, k: usize) -> usize {
        i * self.system.action_dim() + k
    }

    /// Variable index of state component `j` at step `i >= 1`.
    fn x(&self, i: usize, j: usize) -> usize {
        let (n, m, h) = (self.system.state_dim(), self.system.action_dim(), self.config.prediction_horizon);
        h * m + (i - 1) * n + j
    }

    fn pattern(&self) -> (SparsePattern, SparsePattern, usize) {
        let vars = self.variables();
        let mut p = SparsePattern::new(vars, vars);
        let mut a = SparsePattern::new(self.rows(), vars);
        self.visit(
            None,
            &mut |r, c, _| {
                p.add(r, c);
            },
            &mut |r, c, _| {
                a.add(r, c);
            },
        );
        let n = self.system.state_dim();
        (p, a, self.config.prediction_horizon * n)
    }

    /// Writes the QP's values for the current tube into the scratch.
    fn fill(&self, scratch: &mut SmpcScratch, s: &[f64]) {
        let SmpcScratch { tube, model, p, q, a, b, .. } = scratch;
        let (mut ip, mut ia) = (0, 0);
        q.iter_mut().for_each(|v| *v = 0.0);
        b.iter_mut().for_each(|v| *v = 0.0);
        self.visit(
            Some((tube, model, q, b, s)),
            &mut |_, _, v| {
                p[ip] = v;
                ip += 1;
            },
            &mut |_, _, v| {
                a[ia] = v;
                ia += 1;
            },
        );
    }

    /// Walks every entry of `P` and `A` in one fixed order, so that the
    /// pattern and the values cannot disagree. With `data`, also computes
    /// the values and fills `q` and `b`.
    #[allow(clippy::type_complexity)]
    fn visit(
        &self,
        mut data: Option<(&Tube, &mut RewardModel, &mut [f64], &mut [f64], &[f64])>,
        p: &mut dyn FnMut(usize, usize, f64),
        a: &mut dyn FnMut(usize, usize, f64),
    ) {
        let (n, m, h) = (self.system.state_dim(), self.system.action_dim(), self.config.prediction_horizon);
        let k = n + m;
        let cfg = &self.config;
        let bounds = self.system.action_bounds();
        // Objective: one quadratic model of the reward per stage.
        let mut discount = 1.0;
        for i in 0..h {
            // Index of entry w_r of stage i: w = (x_i, u_i).
            let var = |r: usize| if r < n { self.x(i, r) } else { self.u(i, r - n) };
            let first = if i == 0 { n } else { 0 };
            if let Some((tube, model, q, _, _)) = data.as_mut() {
                let x = &tube.states[i * n..(i + 1) * n];
                let u = &tube.actions[i * m..(i + 1) * m];
                model.expand(&self.system, x, u);
                let RewardModel { hessian, gradient, curvature, .. } = &mut **model;
                for (d, &v) in curvature.iter_mut().zip(hessian.iter()) {
                    *d = -discount * v;
                }
                make_psd(curvature, k);
                for r in first..k {
                    // Minimise -r: q = -g - Q w̄ (the state part of w̄ at
                    // stage 0 is the measured state, which cancels).
                    let mut qw = 0.0;
                    for c in first..k {
                        let wc = if c < n { x[c] } else { u[c - n] };
                        qw += curvature[r * k + c] * wc;
                    }
                    q[var(r)] += -discount * gradient[r] - qw;
                }
            }
            for r in first..k {
                for c in r..k {
                    let (vr, vc) = (var(r), var(c));
                    let v = data.as_ref().map_or(0.0, |d| d.1.curvature[r * k + c]);
                    p(vr.min(vc), vr.max(vc), v);
                }
            }
            discount *= cfg.gamma;
        }
        let rho2 = 2.0 * cfg.smoothness;
        for i in 1..h {
            for c in 0..m {
                let (prev, cur) = (self.u(i - 1, c), self.u(i, c));
                p(prev, prev, rho2);
                p(cur, cur, rho2);
                p(prev, cur, -rho2);
            }
        }
        let slack = self.slack_offset();
        if let Some((_, _, q, _, _)) = data.as_mut() {
            q[slack..].iter_mut().for_each(|v| *v = cfg.violation_penalty);
        }

        // Dynamics: x_{i+1} - A_i x_i - B_i u_i = c_i.
        for i in 0..h {
            for j in 0..n {
                let row = i * n + j;
                a(row, self.x(i + 1, j), 1.0);
                let tube = data.as_ref().map(|d| d.0);
                if i > 0 {
                    for l in 0..n {
                        a(row, self.x(i, l), tube.map_or(0.0, |t| -t.fs[i * n * n + j * n + l]));
                    }
                }
                for c in 0..m {
                    a(row, self.u(i, c), tube.map_or(0.0, |t| -t.fa[i * n * m + j * m + c]));
                }
                if let Some((t, _, _, b, _)) = data.as_mut() {
                    let next = t.states[(i + 1) * n + j];
                    let mut c0 = next;
                    for c in 0..m {
                        c0 -= t.fa[i * n * m + j * m + c] * t.actions[i * m + c];
                    }
                    if i > 0 {
                        for l in 0..n {
                            c0 -= t.fs[i * n * n + j * n + l] * t.states[i * n + l];
                        }
                    }
                    b[row] = c0;
                }
            }
        }
        // Tightened constraints: ∇h_i x_i - t_i <= -h̄_i + ∇h_i x̄_i - z σ_i.
        let tube_row = h * n;
        for i in 1..=h {
            let row = tube_row + i - 1;
            let tube = data.as_ref().map(|d| d.0);
            for j in 0..n {
                a(row, self.x(i, j), tube.map_or(0.0, |t| t.hs[(i - 1) * n + j]));
            }
            a(row, slack + i - 1, -1.0);
            if let Some((t, _, _, b, _)) = data.as_mut() {
                let mut rhs = -t.h[i - 1] - self.z * t.sigma[i - 1];
                for j in 0..n {
                    rhs += t.hs[(i - 1) * n + j] * t.states[i * n + j];
                }
                b[row] = rhs;
            }
        }
        let slack_row = tube_row + h;
        for i in 0..h {
            a(slack_row + i, slack + i, -1.0);
        }
        let bound_row = slack_row + h;
        for i in 0..h {
            for c in 0..m {
                let row = bound_row + 2 * (i * m + c);
                a(row, self.u(i, c), 1.0);
                a(row + 1, self.u(i, c), -1.0);
                if let Some((_, _, _, b, _)) = data.as_mut() {
                    b[row] = bounds.high()[c];
                    b[row + 1] = -bounds.low()[c];
                }
            }
        }
    }
}

/// The action a fresh plan starts from: zero if allowed, else the middle.
fn neutral(low: f64, high: f64) -> f64 {
    if low <= 0.0 && high >= 0.0 {
        0.0
    } else {
        0.5 * (low + high)
    }
}

impl<S: System> Policy for Smpc<S> {
    type Scratch = SmpcScratch;

    fn state_dim(&self) -> usize {
        self.system.state_dim()
    }

    fn action_dim(&self) -> usize {
        self.system.action_dim()
    }

    fn scratch(&self, capacity: usize) -> SmpcScratch {
        self.new_scratch(capacity)
    }

    fn start_episodes(&self, scratch: &mut SmpcScratch, rows: usize) {
        self.start(scratch, rows);
    }

    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut SmpcScratch) {
        self.act(s, a, scratch, 0);
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut SmpcScratch) {
        let rows = states.nrows();
        let (n, m) = (self.system.state_dim(), self.system.action_dim());
        let mut s = std::mem::take(&mut scratch.state);
        let mut a = std::mem::take(&mut scratch.action);
        for r in 0..rows {
            for j in 0..n {
                s[j] = states[(r, j)];
            }
            self.act(&s, &mut a, scratch, r);
            for k in 0..m {
                actions[r + k * rows] = a[k];
            }
        }
        scratch.state = s;
        scratch.action = a;
    }
}
