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
//! backup's closed loop ([`Tube`]) and `z = Φ⁻¹(1 - delta/R)` the one
//! tightening rule of the online controllers ([`crate::online::tightening`]),
//! with `R` the steps the risk is split over: by default the episode's `N`
//! steps (Boole: the shield protects every step in turn), which is what
//! `ShieldConfig::risk_steps = None` means. Splitting over the look-ahead
//! instead is too loose: every step may spend the per-step share again.
//! The frame of the QP, its solver and the step counters come from
//! [`crate::online`]. A one-step
//! shield cannot work on car-following: the action reaches the gap only two
//! steps later. The slacks make the projection always solvable; steps that
//! need them are counted, as are steps the solver fails on (the backup's
//! action is applied then).

use crate::online::active_set::{ActiveSetQp, HotStart};
use crate::online::batch::{gather, RowBuffers};
use crate::online::{Layout, OnlineController, OnlineCore, RowWriter, SoftQp, StepReport, Tightening};
use crate::qp::{QpMethod, QpSettings, QpStatus};
use crate::tube::Tube;
use crate::{Error, Result};
use ccrl_core::dual_seed;
use ccrl_core::policy::Policy;
use ccrl_core::{Real, System};
use faer::{Mat, MatRef};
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
    /// uses the episode length given to [`Shield::new`], the one default of
    /// every online controller ([`crate::online::tightening`]).
    pub risk_steps: Option<usize>,
    /// Weight of the exact L1 penalty on violated tightened constraints.
    pub violation_penalty: f64,
    /// Solver settings: the method (Clarabel by default, or the active-set
    /// route) and Clarabel's tolerances.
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
        if self.look_ahead == 0 {
            return Err(Error::out_of_range(format!("{field}.look_ahead"), "must be at least 1"));
        }
        if self.risk_steps == Some(0) {
            return Err(Error::out_of_range(format!("{field}.risk_steps"), "must be at least 1"));
        }
        if !(self.violation_penalty.is_finite() && self.violation_penalty > 0.0) {
            return Err(Error::out_of_range(format!("{field}.violation_penalty"), "must be finite and positive"));
        }
        self.solver.validate(&format!("{field}.solver"))
    }
}

/// Policy `P` on plant `S`, shielded with backup `B`.
#[derive(Debug)]
pub struct Shield<S, P, B = ConstantBackup> {
    core: OnlineCore<S>,
    policy: P,
    backup: B,
    config: ShieldConfig,
}

/// Per-thread buffers of [`Shield`].
#[derive(Debug)]
pub struct ShieldScratch<T> {
    policy: T,
    proposals: Vec<f64>,
    proposal: Vec<f64>,
    rows: RowBuffers,
    step: StepBuffers,
}

/// The buffers of one projection.
#[derive(Debug)]
struct StepBuffers {
    qp: SoftQp,
    /// The projection in the action alone, with `solver.method: ActiveSet`.
    dense: Option<ActiveSetQp>,
    /// Its active set (each projection starts cold).
    warm: HotStart,
    tube: Tube,
    /// `∇h(x̄_{i+1}) S_{i+1}`, the tightened rows' coefficients of the
    /// action, `H_s x m` row-major.
    gains: Vec<f64>,
    /// `S_i = ∂x̄_i/∂a`, `n x m`, and the next one.
    sens: Mat<f64>,
    next_sens: Mat<f64>,
    ds: Vec<Dual64>,
    da: Vec<Dual64>,
}

/// Change of the action that counts as a correction.
const CORRECTION_TOLERANCE: f64 = 1e-9;

impl<S: System, P, B> OnlineController for Shield<S, P, B> {
    type Plant = S;
    fn core(&self) -> &OnlineCore<S> {
        &self.core
    }
}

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
        let tightening = Tightening::new(delta, config.risk_steps, episode_steps, "shield")?;
        ccrl_core::Error::check_dim("shielded policy state dimension", system.state_dim(), policy.state_dim())?;
        ccrl_core::Error::check_dim("shielded policy action dimension", system.action_dim(), policy.action_dim())?;
        Ok(Self { core: OnlineCore::new(system, tightening), policy, backup, config })
    }

    /// The unconstrained policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    fn layout(&self) -> Layout {
        let m = self.core.system().action_dim();
        Layout { decisions: m, bounded: m, equalities: 0, soft_rows: self.config.look_ahead }
    }

    /// Buffers for batches of up to `capacity` states.
    pub fn new_scratch(&self, capacity: usize) -> ShieldScratch<P::Scratch> {
        let (n, m, l) = (self.core.system().state_dim(), self.core.system().action_dim(), self.config.look_ahead);
        let tube = self.core.tube(l);
        let gains = vec![0.0; l * m];
        let zero = vec![0.0; m];
        let qp = SoftQp::new(self.layout(), self.tightening(), self.config.solver.clone(), |w| {
            self.write(&tube, &gains, &zero, w)
        });
        let dense = (self.config.solver.method == QpMethod::ActiveSet).then(|| {
            let mut d = ActiveSetQp::new(m, m);
            (0..m).for_each(|k| d.hessian[k * m + k] = 2.0);
            d
        });
        let step = StepBuffers {
            qp,
            dense,
            warm: HotStart::default(),
            tube,
            gains,
            sens: Mat::zeros(n, m),
            next_sens: Mat::zeros(n, m),
            ds: vec![Dual64::from(0.0); n],
            da: vec![Dual64::from(0.0); m],
        };
        ShieldScratch {
            policy: self.policy.scratch(capacity),
            proposals: vec![0.0; capacity * m],
            proposal: zero,
            rows: RowBuffers::new(n, m),
            step,
        }
    }

    /// Projects `proposal` for state `s` into `a`.
    pub fn project<T>(&self, s: &[f64], proposal: &[f64], a: &mut [f64], scratch: &mut ShieldScratch<T>) -> StepReport {
        self.project_with(s, proposal, a, &mut scratch.step)
    }

    fn project_with(&self, s: &[f64], proposal: &[f64], a: &mut [f64], step: &mut StepBuffers) -> StepReport {
        self.propagate(s, proposal, step);
        self.sensitivities(step);
        if let Some(report) = self.shortcut(&step.tube, &step.gains, proposal) {
            a.copy_from_slice(proposal);
            self.core.record(&report);
            return report;
        }
        let mut report = self.solve_projection(s, proposal, a, step);
        report.corrected = a.iter().zip(proposal).any(|(x, p)| (x - p).abs() > CORRECTION_TOLERANCE);
        self.core.record(&report);
        report
    }

    /// The projection's QP, by the active-set route if chosen and able,
    /// else by Clarabel; the backup's action if the solver fails.
    fn solve_projection(&self, s: &[f64], proposal: &[f64], a: &mut [f64], step: &mut StepBuffers) -> StepReport {
        let bounds = self.core.system().action_bounds();
        let clamp = |a: &mut [f64], x: &[f64]| {
            for (k, (ak, &x)) in a.iter_mut().zip(x).enumerate() {
                *ak = x.clamp(bounds.low()[k], bounds.high()[k]);
            }
        };
        let mut report = StepReport::default();
        if let Some(softened) = self.dense_projection(step, proposal) {
            clamp(a, step.dense.as_ref().map_or(&[][..], |d| d.solution()));
            report.softened = softened;
            return report;
        }
        report.clarabel_fallback = step.dense.is_some();
        let StepBuffers { qp, tube, gains, .. } = step;
        qp.fill(|w| self.write(tube, gains, proposal, w));
        match qp.solve() {
            QpStatus::Solved => {
                clamp(a, &qp.solution()[..bounds.dim()]);
                report.softened = qp.softened();
            }
            QpStatus::Failed => {
                self.backup.act(s, a);
                let backup = a.to_vec();
                clamp(a, &backup);
                report.failed = true;
            }
        }
        report.iterations = qp.iterations();
        report
    }

    /// The projection by the active-set route; `None` without it or when
    /// Clarabel must decide.
    fn dense_projection(&self, step: &mut StepBuffers, proposal: &[f64]) -> Option<bool> {
        let StepBuffers { dense, tube, gains, warm, .. } = step;
        let dense = dense.as_mut()?;
        let (m, z) = (proposal.len(), self.tightening());
        for (l, &p) in dense.linear.iter_mut().zip(proposal) {
            *l = -2.0 * p;
        }
        dense.clear_rows();
        for i in 0..self.config.look_ahead {
            dense.tightened(tube.h(i), z * tube.sigma(i), &gains[i * m..(i + 1) * m], tube.action(0));
        }
        warm.clear();
        dense.solve(self.core.system().action_bounds(), self.config.violation_penalty, 0.0, proposal, warm, 0)
    }

    /// The nominal trajectory: the clipped proposal, then the backup, with
    /// the backup's feedback gain by dual numbers.
    fn propagate(&self, s: &[f64], proposal: &[f64], step: &mut StepBuffers) {
        let m = self.core.system().action_dim();
        let bounds = self.core.system().action_bounds();
        let StepBuffers { tube, ds, da, .. } = step;
        let backup = &self.backup;
        tube.propagate(self.core.system(), s, |i, x, u, mut gain| {
            if i == 0 {
                for k in 0..m {
                    u[k] = proposal[k].clamp(bounds.low()[k], bounds.high()[k]);
                }
                return;
            }
            dual_seed::constants(ds, x);
            dual_seed::columns(ds, |j, seeded| {
                backup.act(seeded, da);
                for k in 0..m {
                    gain[(k, j)] = da[k].eps;
                    u[k] = da[k].re;
                }
            });
        });
    }

    /// The rows' coefficients of the first action, `∇h_i S_i`, with the
    /// sensitivity `S_1 = B_0`, `S_{i+1} = Ā_i S_i`.
    fn sensitivities(&self, step: &mut StepBuffers) {
        let (n, m) = (self.core.system().state_dim(), self.core.system().action_dim());
        let StepBuffers { tube, gains, sens, next_sens, .. } = step;
        sens.copy_from(tube.fa(0));
        // Loops, not faer products: the sums then run in the order of the
        // results recorded before (and the matrices have a few entries).
        for i in 0..self.config.look_ahead {
            if i > 0 {
                let closed = tube.closed(i);
                for r in 0..n {
                    for k in 0..m {
                        next_sens[(r, k)] = (0..n).map(|c| closed[(r, c)] * sens[(c, k)]).sum();
                    }
                }
                std::mem::swap(sens, next_sens);
            }
            let grad = tube.hs(i);
            for k in 0..m {
                gains[i * m + k] = (0..n).map(|r| grad[r] * sens[(r, k)]).sum();
            }
        }
    }

    /// The clipped proposal is the linearisation point, so each row reads
    /// `margin_i - t_i <= 0` there. If every row the action can move holds,
    /// the proposal itself is the exact projection: no QP is needed. Rows
    /// the action cannot move only fix their own slack.
    fn shortcut(&self, tube: &Tube, gains: &[f64], proposal: &[f64]) -> Option<StepReport> {
        let m = proposal.len();
        let bounds = self.core.system().action_bounds();
        let z = self.tightening();
        let mut fixed_violation = false;
        for i in 0..self.config.look_ahead {
            if tube.h(i) + z * tube.sigma(i) > 0.0 {
                if gains[i * m..(i + 1) * m].iter().any(|&g| g != 0.0) {
                    return None;
                }
                fixed_violation = true;
            }
        }
        let inside = (0..m).all(|k| proposal[k] >= bounds.low()[k] && proposal[k] <= bounds.high()[k]);
        inside.then_some(StepReport { softened: fixed_violation, ..StepReport::default() })
    }

    /// Walks the projection QP: `|a - π(s)|²`, the tightened rows in the
    /// first action, and the shared frame of slacks and bounds.
    fn write(&self, tube: &Tube, gains: &[f64], proposal: &[f64], w: &mut RowWriter<'_>) {
        let m = proposal.len();
        for (k, &p) in proposal.iter().enumerate() {
            w.objective(k, k, 2.0);
            w.set_linear(k, -2.0 * p);
        }
        for i in 0..self.config.look_ahead {
            let terms = (0..m).map(|k| (k, gains[i * m + k], tube.action(0)[k]));
            w.tightened(i, tube.h(i), tube.sigma(i), terms);
        }
        w.slacks_and_bounds(self.core.system().action_bounds(), self.config.violation_penalty);
    }
}

impl<S: System, P: Policy, B: Backup> Policy for Shield<S, P, B> {
    type Scratch = ShieldScratch<P::Scratch>;

    fn state_dim(&self) -> usize {
        self.core.system().state_dim()
    }

    fn action_dim(&self) -> usize {
        self.core.system().action_dim()
    }

    fn scratch(&self, capacity: usize) -> Self::Scratch {
        self.new_scratch(capacity)
    }

    fn start_episodes(&self, scratch: &mut Self::Scratch, rows: usize) {
        // A fresh solver per batch: its equilibration then depends only on
        // the batch, not on the thread that ran an earlier one.
        scratch.step.qp.reset();
        if let Some(dense) = &mut scratch.step.dense {
            dense.forget_factors();
        }
        self.policy.start_episodes(&mut scratch.policy, rows);
    }

    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut Self::Scratch) {
        let ShieldScratch { policy, proposal, step, .. } = scratch;
        self.policy.act_one(s, proposal, policy);
        self.project_with(s, proposal, a, step);
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut Self::Scratch) {
        let (rows, m) = (states.nrows(), self.core.system().action_dim());
        if scratch.proposals.len() < rows * m {
            scratch.proposals.resize(rows * m, 0.0);
        }
        let ShieldScratch { policy, proposals, proposal, rows: buffers, step } = scratch;
        self.policy.act_batch(states, &mut proposals[..rows * m], policy);
        buffers.each_row(states, actions, |r, s, a| {
            gather(proposals, rows, r, proposal);
            self.project_with(s, proposal, a, step);
        });
    }
}
