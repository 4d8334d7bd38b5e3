//! Safety shielding: the action of an unconstrained policy, projected each
//! step onto the actions after which a backup controller keeps the
//! tightened constraint for a look-ahead of `H_s` steps.
//!
//! From state `s` with proposal `π(s)`, the shield solves
//!
//! ```text
//! minimise   |a - π(s)|² + λ Σ t_i
//! subject to h(x̄_i) + ∇h(x̄_i) S_i (a - ā) + z σ_i <= t_i,  t_i >= 0,  i = 1..H_s
//!            low <= a <= high
//! ```
//!
//! where `x̄` is the noise-free trajectory that applies `ā = π(s)` (clipped)
//! and then the backup controller, `S_i = ∂x̄_i/∂a` its sensitivity to the
//! first action, `σ_i` the propagated standard deviation of `h` under the
//! backup's closed loop ([`Tube`]) and `z = Φ⁻¹(1 - delta/R)`, with `R`
//! the steps the risk is split over: for a joint constraint over an episode
//! of `N` steps, `R = N` (Boole: the shield protects every step in turn),
//! which is what `ShieldConfig::risk_steps = None` means. Splitting over
//! the look-ahead instead is too loose: every step may spend the per-step
//! share again. A one-step
//! shield cannot work on car-following: the action reaches the gap only two
//! steps later. The slacks make the projection always solvable; steps that
//! need them are counted, as are steps the solver fails on (the backup's
//! action is applied then).

use crate::controller_stats::{ControllerStats, StepCounters};
use crate::qp::{Qp, QpSettings, QpStatus, SparsePattern};
use crate::tube::{noise_covariance, Tube};
use crate::{Error, Result};
use ccrl_core::noise::normal_quantile;
use ccrl_core::policy::Policy;
use ccrl_core::{Real, System};
use faer::MatRef;
use num_dual::Dual64;
use serde::{Deserialize, Serialize};

/// The controller that takes over after the shielded action in the
/// look-ahead. Written generically so the shield can differentiate it.
pub trait Backup: Send + Sync {
    /// Writes the backup action for state `s` into `a`.
    fn act<D: Real>(&self, s: &[D], a: &mut [D]);
}

/// A backup that always applies one fixed action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstantBackup {
    /// The action.
    pub action: Vec<f64>,
}

impl ConstantBackup {
    /// The vertex of the action box that, held for `look_ahead` steps from
    /// `reference` without noise, keeps the largest constraint value lowest
    /// (full braking on car-following). Plants with more than 16 actions
    /// have too many vertices; for them the lower bound is taken.
    pub fn most_reducing_bound<S: System>(system: &S, reference: &[f64], look_ahead: usize) -> Self {
        let bounds = system.action_bounds();
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        if m > 16 {
            return Self { action: bounds.low().to_vec() };
        }
        let (mut x, mut next, xi) = (vec![0.0; n], vec![0.0; n], vec![0.0; q]);
        let mut a = vec![0.0; m];
        let mut best = (f64::INFINITY, bounds.low().to_vec());
        for vertex in 0..(1usize << m) {
            for (k, v) in a.iter_mut().enumerate() {
                *v = if vertex >> k & 1 == 1 { bounds.high()[k] } else { bounds.low()[k] };
            }
            x.copy_from_slice(reference);
            let mut worst = f64::NEG_INFINITY;
            for _ in 0..look_ahead.max(1) {
                system.step(&x[..], &a[..], &xi[..], &mut next[..]);
                x.copy_from_slice(&next);
                worst = worst.max(system.constraint(&x[..]));
            }
            if worst < best.0 {
                best = (worst, a.clone());
            }
        }
        Self { action: best.1 }
    }
}

impl Backup for ConstantBackup {
    fn act<D: Real>(&self, _s: &[D], a: &mut [D]) {
        for (d, &v) in a.iter_mut().zip(&self.action) {
            *d = D::from(v);
        }
    }
}

/// Settings of [`Shield`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldConfig {
    /// Steps `H_s` the backup must keep the tightened constraint.
    pub look_ahead: usize,
    /// Steps the risk is split over (`delta_i = delta / risk_steps`); `None`
    /// uses the episode length given to [`Shield::new`], which Boole's
    /// inequality needs for a joint chance constraint over the episode.
    pub risk_steps: Option<usize>,
    /// Weight of the exact L1 penalty on violated tightened constraints.
    pub violation_penalty: f64,
    /// Interior-point settings.
    pub solver: QpSettings,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        Self { look_ahead: 20, risk_steps: None, violation_penalty: 1e3, solver: QpSettings::default() }
    }
}

impl ShieldConfig {
    /// Checks ranges; `field` names the settings in messages.
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.look_ahead == 0 || self.risk_steps == Some(0) {
            return Err(Error::config(format!("{field}.look_ahead/risk_steps"), "must be at least 1"));
        }
        if !(self.violation_penalty.is_finite() && self.violation_penalty > 0.0) {
            return Err(Error::config(format!("{field}.violation_penalty"), "must be finite and positive"));
        }
        self.solver.validate(&format!("{field}.solver"))
    }
}

/// Policy `P` on plant `S`, shielded with backup `B`.
#[derive(Debug)]
pub struct Shield<S, P, B = ConstantBackup> {
    system: S,
    policy: P,
    backup: B,
    config: ShieldConfig,
    z: f64,
    noise_cov: Vec<f64>,
    counters: StepCounters,
}

/// Per-thread buffers of [`Shield`].
#[derive(Debug)]
pub struct ShieldScratch<T> {
    policy: T,
    proposals: Vec<f64>,
    qp: Qp,
    tube: Tube,
    p: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    sens: Vec<f64>,
    next_sens: Vec<f64>,
    ds: Vec<Dual64>,
    da: Vec<Dual64>,
    state: Vec<f64>,
    action: Vec<f64>,
    row: Vec<f64>,
}

/// What one projection found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShieldReport {
    /// The action differs from the proposal.
    pub corrected: bool,
    /// Some tightened constraint could not hold (least violation chosen).
    pub softened: bool,
    /// The solver failed and the backup's action was applied.
    pub failed: bool,
}

/// Slack above which a tightened constraint counts as relaxed.
const SOFT_TOLERANCE: f64 = 1e-5;
/// Change of the action that counts as a correction.
const CORRECTION_TOLERANCE: f64 = 1e-9;

impl<S: System, P: Policy, B: Backup> Shield<S, P, B> {
    /// The shield of `policy` keeping the joint risk over episodes of
    /// `episode_steps` steps below `delta`.
    pub fn new(
        system: S,
        policy: P,
        backup: B,
        delta: f64,
        episode_steps: usize,
        config: ShieldConfig,
    ) -> Result<Self> {
        config.validate("shield")?;
        if !(delta > 0.0 && delta < 1.0) {
            return Err(Error::config("delta", "must lie in (0, 1)"));
        }
        if episode_steps == 0 {
            return Err(Error::config("episode_steps", "must be at least 1"));
        }
        ccrl_core::Error::check_dim("shielded policy state dimension", system.state_dim(), policy.state_dim())?;
        ccrl_core::Error::check_dim("shielded policy action dimension", system.action_dim(), policy.action_dim())?;
        let z = normal_quantile(1.0 - delta / config.risk_steps.unwrap_or(episode_steps) as f64);
        let noise_cov = noise_covariance(&system);
        Ok(Self { system, policy, backup, config, z, noise_cov, counters: StepCounters::default() })
    }

    /// The unconstrained policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    /// The plant.
    pub fn system(&self) -> &S {
        &self.system
    }

    /// The tightening factor `z`.
    pub fn tightening(&self) -> f64 {
        self.z
    }

    /// Counts of corrected, relaxed and failed steps so far.
    pub fn stats(&self) -> ControllerStats {
        self.counters.snapshot()
    }

    /// Sets the counts to zero.
    pub fn reset_stats(&self) {
        self.counters.reset();
    }

    /// Buffers for batches of up to `capacity` states.
    pub fn new_scratch(&self, capacity: usize) -> ShieldScratch<P::Scratch> {
        let (n, m, l) = (self.system.state_dim(), self.system.action_dim(), self.config.look_ahead);
        let vars = m + l;
        let mut p = SparsePattern::new(vars, vars);
        for k in 0..m {
            p.add(k, k);
        }
        let rows = 2 * l + 2 * m;
        let mut a = SparsePattern::new(rows, vars);
        for i in 0..l {
            for k in 0..m {
                a.add(i, k);
            }
            a.add(i, m + i);
        }
        for i in 0..l {
            a.add(l + i, m + i);
        }
        for k in 0..m {
            a.add(2 * l + 2 * k, k);
            a.add(2 * l + 2 * k + 1, k);
        }
        let (np, na) = (p.len(), a.len());
        ShieldScratch {
            policy: self.policy.scratch(capacity),
            proposals: vec![0.0; capacity * m],
            qp: Qp::new(p, a, 0, self.config.solver.clone()),
            tube: Tube::new(&self.system, l, self.noise_cov.clone()),
            p: vec![0.0; np],
            q: vec![0.0; vars],
            a: vec![0.0; na],
            b: vec![0.0; rows],
            sens: vec![0.0; n * m],
            next_sens: vec![0.0; n * m],
            ds: vec![Dual64::from(0.0); n],
            da: vec![Dual64::from(0.0); m],
            state: vec![0.0; n],
            action: vec![0.0; m],
            row: vec![0.0; m],
        }
    }

    /// Projects `proposal` for state `s` into `a`.
    pub fn project<T>(
        &self,
        s: &[f64],
        proposal: &[f64],
        a: &mut [f64],
        scratch: &mut ShieldScratch<T>,
    ) -> ShieldReport {
        let (n, m, l) = (self.system.state_dim(), self.system.action_dim(), self.config.look_ahead);
        let bounds = self.system.action_bounds();
        let ShieldScratch { qp, tube, p, q, a: av, b, sens, next_sens, ds, da, .. } = scratch;
        let backup = &self.backup;
        tube.propagate(&self.system, s, |i, x, u, gain| {
            if i == 0 {
                for k in 0..m {
                    u[k] = proposal[k].clamp(bounds.low()[k], bounds.high()[k]);
                }
                return;
            }
            for (d, &v) in ds.iter_mut().zip(x) {
                *d = Dual64::from(v);
            }
            for j in 0..n {
                ds[j].eps = 1.0;
                backup.act(ds, da);
                ds[j].eps = 0.0;
                for k in 0..m {
                    gain[k * n + j] = da[k].eps;
                    u[k] = da[k].re;
                }
            }
        });
        // Sensitivity of x̄_i to the first action: S_1 = B_0, S_{i+1} = Ā_i S_i.
        sens.copy_from_slice(&tube.fa[..n * m]);
        let mut ia = 0;
        for (i, rhs_i) in b[..l].iter_mut().enumerate() {
            if i > 0 {
                let closed = &tube.closed[i * n * n..(i + 1) * n * n];
                for r in 0..n {
                    for k in 0..m {
                        next_sens[r * m + k] = (0..n).map(|c| closed[r * n + c] * sens[c * m + k]).sum();
                    }
                }
                sens.copy_from_slice(next_sens);
            }
            let grad = &tube.hs[i * n..(i + 1) * n];
            let mut rhs = -tube.h[i] - self.z * tube.sigma[i];
            for k in 0..m {
                let g: f64 = (0..n).map(|r| grad[r] * sens[r * m + k]).sum();
                av[ia] = g;
                ia += 1;
                rhs += g * tube.actions[k];
            }
            av[ia] = -1.0;
            ia += 1;
            *rhs_i = rhs;
        }
        for i in 0..l {
            av[ia] = -1.0;
            ia += 1;
            b[l + i] = 0.0;
        }
        for k in 0..m {
            av[ia] = 1.0;
            av[ia + 1] = -1.0;
            ia += 2;
            b[2 * l + 2 * k] = bounds.high()[k];
            b[2 * l + 2 * k + 1] = -bounds.low()[k];
        }
        for k in 0..m {
            p[k] = 2.0;
            q[k] = -2.0 * proposal[k];
        }
        q[m..].iter_mut().for_each(|v| *v = self.config.violation_penalty);
        let mut report = ShieldReport { corrected: false, softened: false, failed: false };
        // The clipped proposal is the linearisation point, so each row reads
        // `margin_i - t_i <= 0` there. If every row the action can move holds,
        // the proposal itself is the exact projection: no QP is needed. Rows
        // the action cannot move only fix their own slack.
        let stride = m + 1;
        let mut proposal_ok = true;
        let mut fixed_violation = false;
        for i in 0..l {
            let margin = tube.h[i] + self.z * tube.sigma[i];
            if margin > 0.0 {
                if av[i * stride..i * stride + m].iter().all(|&g| g == 0.0) {
                    fixed_violation = true;
                } else {
                    proposal_ok = false;
                }
            }
        }
        let inside = (0..m).all(|k| proposal[k] >= bounds.low()[k] && proposal[k] <= bounds.high()[k]);
        if proposal_ok && inside {
            a.copy_from_slice(proposal);
            report.softened = fixed_violation;
            self.counters.record(false, report.softened, false);
            return report;
        }
        match qp.solve(p, q, av, b) {
            QpStatus::Solved => {
                let x = qp.solution();
                for k in 0..m {
                    a[k] = x[k].clamp(bounds.low()[k], bounds.high()[k]);
                }
                report.softened = x[m..].iter().any(|&t| t > SOFT_TOLERANCE);
            }
            QpStatus::Failed => {
                self.backup.act(s, a);
                for (x, (lo, hi)) in a.iter_mut().zip(bounds.low().iter().zip(bounds.high())) {
                    *x = x.clamp(*lo, *hi);
                }
                report.failed = true;
            }
        }
        report.corrected = a.iter().zip(proposal).any(|(x, p)| (x - p).abs() > CORRECTION_TOLERANCE);
        self.counters.record(report.corrected, report.softened, report.failed);
        report
    }
}

impl<S: System, P: Policy, B: Backup> Policy for Shield<S, P, B> {
    type Scratch = ShieldScratch<P::Scratch>;

    fn state_dim(&self) -> usize {
        self.system.state_dim()
    }

    fn action_dim(&self) -> usize {
        self.system.action_dim()
    }

    fn scratch(&self, capacity: usize) -> Self::Scratch {
        self.new_scratch(capacity)
    }

    fn start_episodes(&self, scratch: &mut Self::Scratch, rows: usize) {
        // A fresh solver per batch: its equilibration then depends only on
        // the batch, not on the thread that ran an earlier one.
        scratch.qp.reset();
        self.policy.start_episodes(&mut scratch.policy, rows);
    }

    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut Self::Scratch) {
        let m = self.system.action_dim();
        let mut proposal = std::mem::take(&mut scratch.proposals);
        self.policy.act_one(s, &mut proposal[..m], &mut scratch.policy);
        self.project(s, &proposal[..m], a, scratch);
        scratch.proposals = proposal;
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut Self::Scratch) {
        let (rows, n, m) = (states.nrows(), self.system.state_dim(), self.system.action_dim());
        if scratch.proposals.len() < rows * m {
            scratch.proposals.resize(rows * m, 0.0);
        }
        let mut proposals = std::mem::take(&mut scratch.proposals);
        self.policy.act_batch(states, &mut proposals[..rows * m], &mut scratch.policy);
        let mut s = std::mem::take(&mut scratch.state);
        let mut a = std::mem::take(&mut scratch.action);
        let mut prop = std::mem::take(&mut scratch.row);
        for r in 0..rows {
            for j in 0..n {
                s[j] = states[(r, j)];
            }
            for k in 0..m {
                prop[k] = proposals[r + k * rows];
            }
            self.project(&s, &prop, &mut a, scratch);
            for k in 0..m {
                actions[r + k * rows] = a[k];
            }
        }
        scratch.proposals = proposals;
        scratch.state = s;
        scratch.action = a;
        scratch.row = prop;
    }
}
