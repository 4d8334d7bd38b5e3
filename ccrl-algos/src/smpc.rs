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
//!    tightened constraints `h(x̄_i) + z σ_i <= t_i`, with `z` the one
//!    tightening rule of the online controllers
//!    ([`crate::online::tightening`]: `Φ⁻¹(1 - delta/N)` by default, Boole's
//!    inequality over the episode) and `σ_i` the propagated standard
//!    deviation of `h`;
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
//! is banded and Clarabel factors it in time linear in `H`. The frame of
//! the QP (slacks, tightened rows, bounds), its solver and the step
//! counters come from [`crate::online`]; this module writes the reward
//! model and the dynamics.

use crate::condensed::{Condensed, Dims, StageModel};
use crate::online::active_set::HotStart;
use crate::online::batch::RowBuffers;
use crate::online::{Layout, OnlineController, OnlineCore, RowWriter, SoftQp, StepReport, Tightening};
use crate::qp::{QpMethod, QpSettings, QpStatus};
use crate::reward_model::{make_psd, RewardModel};
use crate::tube::Tube;
use crate::{Error, Result};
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
    /// `None` uses the episode length `horizon`, the one default of every
    /// online controller ([`crate::online::tightening`]).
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
    /// Solver settings: the method (Clarabel by default, or the active-set
    /// route) and Clarabel's tolerances.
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
        Tightening::check(self.delta, self.risk_steps, field)?;
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(Error::out_of_range(format!("{field}.gamma"), "must lie in (0, 1]"));
        }
        for (name, v) in [
            ("horizon", self.horizon),
            ("prediction_horizon", self.prediction_horizon),
            ("iterations", self.iterations),
        ] {
            if v == 0 {
                return Err(Error::out_of_range(format!("{field}.{name}"), "must be at least 1"));
            }
        }
        if !(self.smoothness.is_finite() && self.smoothness >= 0.0) {
            return Err(Error::out_of_range(format!("{field}.smoothness"), "must be finite and non-negative"));
        }
        if !(self.violation_penalty.is_finite() && self.violation_penalty > 0.0) {
            return Err(Error::out_of_range(format!("{field}.violation_penalty"), "must be finite and positive"));
        }
        self.solver.validate(&format!("{field}.solver"))?;
        Ok(())
    }

    /// The tightening `z = Φ⁻¹(1 - delta / R)`, `R = risk_steps` or by
    /// default the episode length `horizon`.
    pub fn tightening(&self) -> Result<Tightening> {
        Tightening::new(self.delta, self.risk_steps, self.horizon, "smpc")
    }
}

/// The stochastic-tube SMPC controller of a plant `S`.
#[derive(Debug)]
pub struct Smpc<S> {
    core: OnlineCore<S>,
    config: SmpcConfig,
}

/// Per-thread buffers of [`Smpc`]: one row of a batch, and the buffers of a
/// step.
#[derive(Debug)]
pub struct SmpcScratch {
    rows: RowBuffers,
    step: StepBuffers,
}

/// The QP, the tube, the reward model, and one plan per episode of the
/// batch (the warm start).
#[derive(Debug)]
struct StepBuffers {
    qp: SoftQp,
    tube: Tube,
    model: RewardModel,
    stages: Stages,
    /// The condensed QP, with `solver.method: ActiveSet`.
    condensed: Option<Condensed>,
    plans: Vec<Vec<f64>>,
    /// The active set of each episode's last active-set solve.
    warm: Vec<HotStart>,
    fresh: Vec<bool>,
}

/// The local quadratic reward model of every predicted stage, in the QP's
/// sign (minimised): per stage `w = (x_i, u_i)` of `k = n + m` entries.
#[derive(Debug)]
struct Stages {
    /// `k x k` curvature per stage, row-major, made positive semi-definite.
    curvature: Vec<f64>,
    /// `k` linear coefficients per stage.
    linear: Vec<f64>,
    /// `k` entries of the gradient at the tube per stage.
    gradient: Vec<f64>,
}

impl<S: System> OnlineController for Smpc<S> {
    type Plant = S;
    fn core(&self) -> &OnlineCore<S> {
        &self.core
    }
}

impl<S: System> Smpc<S> {
    /// The controller; fails on invalid settings.
    pub fn new(system: S, config: SmpcConfig) -> Result<Self> {
        config.validate("smpc")?;
        let tightening = config.tightening()?;
        Ok(Self { core: OnlineCore::new(system, tightening), config })
    }

    /// The settings.
    pub fn config(&self) -> &SmpcConfig {
        &self.config
    }

    fn layout(&self) -> Layout {
        let (n, m, h) = self.dims();
        Layout { decisions: h * (m + n), bounded: h * m, equalities: h * n, soft_rows: h }
    }

    fn dims(&self) -> (usize, usize, usize) {
        let s = self.core.system();
        (s.state_dim(), s.action_dim(), self.config.prediction_horizon)
    }

    /// Buffers for batches of up to `capacity` episodes.
    pub fn new_scratch(&self, capacity: usize) -> SmpcScratch {
        let (n, m, h) = self.dims();
        let k = n + m;
        let tube = self.core.tube(h);
        let stages = Stages { curvature: vec![0.0; h * k * k], linear: vec![0.0; h * k], gradient: vec![0.0; h * k] };
        let qp = SoftQp::new(self.layout(), self.tightening(), self.config.solver.clone(), |w| {
            self.write(&tube, &stages, w)
        });
        let model = RewardModel::new(self.core.system());
        let condensed = (self.config.solver.method == QpMethod::ActiveSet).then(|| Condensed::new(Dims { n, m, h }));
        let step =
            StepBuffers { qp, tube, model, stages, condensed, plans: Vec::new(), warm: Vec::new(), fresh: Vec::new() };
        let mut scratch = SmpcScratch { rows: RowBuffers::new(n, m), step };
        self.start(&mut scratch, capacity);
        scratch
    }

    /// Forgets every plan: the next step of each of `rows` episodes starts
    /// from a neutral plan.
    ///
    /// The QP solver is rebuilt too, so a batch's results depend only on its
    /// own episodes (and not on the thread that ran an earlier batch).
    pub fn start(&self, scratch: &mut SmpcScratch, rows: usize) {
        let step = &mut scratch.step;
        step.qp.reset();
        if let Some(dense) = &mut step.condensed {
            dense.qp.forget_factors();
        }
        if step.plans.len() < rows {
            self.grow(step, rows);
        }
        step.fresh.iter_mut().for_each(|f| *f = true);
    }

    fn grow(&self, step: &mut StepBuffers, rows: usize) {
        let len = self.config.prediction_horizon * self.core.system().action_dim();
        step.plans.resize_with(rows, || vec![0.0; len]);
        step.warm.resize_with(rows, HotStart::default);
        step.fresh.resize(rows, true);
    }

    /// The action for state `s` of episode `slot` (its plan is the warm
    /// start and is updated), written into `a`.
    pub fn act(&self, s: &[f64], a: &mut [f64], scratch: &mut SmpcScratch, slot: usize) -> StepReport {
        self.step(s, a, &mut scratch.step, slot)
    }

    fn step(&self, s: &[f64], a: &mut [f64], step: &mut StepBuffers, slot: usize) -> StepReport {
        let (_, m, _) = self.dims();
        if slot >= step.plans.len() {
            self.grow(step, slot + 1);
        }
        let mut plan = std::mem::take(&mut step.plans[slot]);
        let mut warm = std::mem::take(&mut step.warm[slot]);
        let fresh = std::mem::replace(&mut step.fresh[slot], false);
        self.shift(&mut plan, fresh);
        if fresh {
            warm.clear();
        }
        let mut report = StepReport::default();
        for it in 0..self.config.iterations {
            step.tube.propagate(self.core.system(), s, |i, _x, u, _k| u.copy_from_slice(&plan[i * m..(i + 1) * m]));
            self.model_stages(step);
            let hot = (&mut warm, usize::from(it == 0 && !fresh));
            if !self.solve(step, &mut plan, hot, &mut report) {
                break;
            }
        }
        a.copy_from_slice(&plan[..m]);
        step.plans[slot] = plan;
        step.warm[slot] = warm;
        self.core.record(&report);
        report
    }

    /// Solves this step's QP into `plan`; false if the solver failed.
    /// `hot` is the episode's last active set and the stages to shift it
    /// by (the active-set route's hot start).
    fn solve(
        &self,
        step: &mut StepBuffers,
        plan: &mut [f64],
        hot: (&mut HotStart, usize),
        report: &mut StepReport,
    ) -> bool {
        let StepBuffers { qp, tube, stages, condensed, .. } = step;
        if let Some(dense) = condensed {
            let model = StageModel {
                curvature: &stages.curvature,
                gradient: &stages.gradient,
                smoothness: self.config.smoothness,
            };
            dense.build(tube, &model, self.tightening());
            let (bounds, prox) = (self.core.system().action_bounds(), dense.qp.prox_weight());
            let start = &tube.actions()[..plan.len()];
            let settled = dense.qp.solve(bounds, self.config.violation_penalty, prox, start, hot.0, hot.1);
            if let Some(softened) = settled {
                report.iterations = dense.qp.iterations();
                self.clamp_plan(dense.qp.solution(), plan);
                report.softened = softened;
                return true;
            }
        }
        report.clarabel_fallback = condensed.is_some();
        qp.fill(|w| self.write(tube, stages, w));
        let status = qp.solve();
        report.iterations = qp.iterations();
        if status == QpStatus::Failed {
            report.failed = true;
            return false;
        }
        self.clamp_plan(&qp.solution()[..plan.len()], plan);
        report.softened = qp.softened();
        true
    }

    /// The linearisation point of this step: a neutral plan for a fresh
    /// episode, else the last plan shifted by one step.
    fn shift(&self, plan: &mut [f64], fresh: bool) {
        let bounds = self.core.system().action_bounds();
        let m = bounds.dim();
        if fresh {
            for (j, v) in plan.iter_mut().enumerate() {
                *v = neutral(bounds.low()[j % m], bounds.high()[j % m]);
            }
        } else {
            plan.copy_within(m.., 0);
        }
    }

    fn clamp_plan(&self, actions: &[f64], plan: &mut [f64]) {
        let bounds = self.core.system().action_bounds();
        let m = bounds.dim();
        for (j, (p, &x)) in plan.iter_mut().zip(actions).enumerate() {
            *p = x.clamp(bounds.low()[j % m], bounds.high()[j % m]);
        }
    }

    /// Variable index of action component `k` of step `i`.
    fn u(&self, i: usize, k: usize) -> usize {
        i * self.core.system().action_dim() + k
    }

    /// Variable index of state component `j` at step `i >= 1`.
    fn x(&self, i: usize, j: usize) -> usize {
        let (n, m, h) = self.dims();
        h * m + (i - 1) * n + j
    }

    /// The reward's local quadratic model at every stage of the tube.
    fn model_stages(&self, step: &mut StepBuffers) {
        let (n, m, h) = self.dims();
        let k = n + m;
        let StepBuffers { tube, model, stages, .. } = step;
        let mut discount = 1.0;
        for i in 0..h {
            let (x, u) = (tube.state(i), tube.action(i));
            model.expand(self.core.system(), x, u);
            let curvature = &mut stages.curvature[i * k * k..(i + 1) * k * k];
            for (d, &v) in curvature.iter_mut().zip(model.hessian.iter()) {
                *d = -discount * v;
            }
            make_psd(curvature, k);
            for r in 0..k {
                stages.gradient[i * k + r] = -discount * model.gradient[r];
            }
            let first = if i == 0 { n } else { 0 };
            for r in first..k {
                // Minimise -r: q = -g - Q w̄ (the state part of w̄ at stage 0
                // is the measured state, which cancels).
                let mut qw = 0.0;
                for c in first..k {
                    let wc = if c < n { x[c] } else { u[c - n] };
                    qw += curvature[r * k + c] * wc;
                }
                stages.linear[i * k + r] = -discount * model.gradient[r] - qw;
            }
            discount *= self.config.gamma;
        }
    }

    /// Walks the QP: the objective, the dynamics, the tightened rows and
    /// the shared frame of slacks and bounds.
    fn write(&self, tube: &Tube, stages: &Stages, w: &mut RowWriter<'_>) {
        let (n, _, h) = self.dims();
        self.write_objective(stages, w);
        self.write_dynamics(tube, w);
        for i in 1..=h {
            let (grad, x) = (tube.hs(i - 1), tube.state(i));
            let terms = (0..n).map(|j| (self.x(i, j), grad[j], x[j]));
            w.tightened(i - 1, tube.h(i - 1), tube.sigma(i - 1), terms);
        }
        w.slacks_and_bounds(self.core.system().action_bounds(), self.config.violation_penalty);
    }

    /// One quadratic reward model per stage, then the smoothness term.
    fn write_objective(&self, stages: &Stages, w: &mut RowWriter<'_>) {
        let (n, m, h) = self.dims();
        let k = n + m;
        for i in 0..h {
            // Index of entry w_r of stage i: w = (x_i, u_i).
            let var = |r: usize| if r < n { self.x(i, r) } else { self.u(i, r - n) };
            let first = if i == 0 { n } else { 0 };
            for r in first..k {
                w.add_linear(var(r), stages.linear[i * k + r]);
            }
            for r in first..k {
                for c in r..k {
                    let (vr, vc) = (var(r), var(c));
                    w.objective(vr.min(vc), vr.max(vc), stages.curvature[i * k * k + r * k + c]);
                }
            }
        }
        let rho2 = 2.0 * self.config.smoothness;
        for i in 1..h {
            for c in 0..m {
                let (prev, cur) = (self.u(i - 1, c), self.u(i, c));
                w.objective(prev, prev, rho2);
                w.objective(cur, cur, rho2);
                w.objective(prev, cur, -rho2);
            }
        }
    }

    /// The linearised dynamics `x_{i+1} - A_i x_i - B_i u_i = c_i`.
    fn write_dynamics(&self, t: &Tube, w: &mut RowWriter<'_>) {
        let (n, m, h) = self.dims();
        for i in 0..h {
            let (a, b) = (t.fs(i), t.fa(i));
            let (x, u, next) = (t.state(i), t.action(i), t.state(i + 1));
            for j in 0..n {
                let row = i * n + j;
                w.entry(row, self.x(i + 1, j), 1.0);
                if i > 0 {
                    for l in 0..n {
                        w.entry(row, self.x(i, l), -a[(j, l)]);
                    }
                }
                for c in 0..m {
                    w.entry(row, self.u(i, c), -b[(j, c)]);
                }
                let mut c0 = next[j];
                for c in 0..m {
                    c0 -= b[(j, c)] * u[c];
                }
                if i > 0 {
                    for l in 0..n {
                        c0 -= a[(j, l)] * x[l];
                    }
                }
                w.rhs(row, c0);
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
        self.core.system().state_dim()
    }

    fn action_dim(&self) -> usize {
        self.core.system().action_dim()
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
        let SmpcScratch { rows, step } = scratch;
        rows.each_row(states, actions, |r, s, a| {
            self.step(s, a, step, r);
        });
    }
}
