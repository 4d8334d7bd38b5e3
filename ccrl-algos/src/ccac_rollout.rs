//! CCAC's rollout: the engine of [`ccrl_core::rollout`] with
//! [`CcacObjective`], asked for `grad J_r` and `grad J_c` separately or in
//! one combination ([`GradientRequest`]), and what it returns
//! ([`RolloutOutcome`]).

use crate::ccac_objective::{CcacChunk, CcacObjective, CcacTotals, Head, ObjectiveSettings};
use ccrl_core::check::{check_directional_derivatives, CheckItem};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rollout::{Rollout, RolloutSettings, SafeCount, Storage};
use ccrl_core::{Error, Result, System};

/// Which actor gradients a rollout computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GradientRequest {
    /// None: forward simulation and critic gradient only.
    None,
    /// The gradient of `reward * J_r + constraint * J_c`, in one reverse pass.
    Combined {
        /// Weight of `J_r`.
        reward: f64,
        /// Weight of `J_c`.
        constraint: f64,
    },
    /// `grad J_r` and `grad J_c` separately (two reverse passes).
    Separate,
}

impl GradientRequest {
    /// The reverse passes that compute it.
    fn heads(self) -> Vec<Head> {
        match self {
            GradientRequest::None => vec![],
            GradientRequest::Combined { reward, constraint } => vec![Head { alpha: reward, beta: constraint }],
            GradientRequest::Separate => vec![Head { alpha: 1.0, beta: 0.0 }, Head { alpha: 0.0, beta: 1.0 }],
        }
    }
}

/// Actor gradients as requested.
#[derive(Debug, Clone, PartialEq)]
pub enum ActorGradient {
    /// Nothing was requested.
    None,
    /// The gradient of the requested combination.
    Combined(Vec<f64>),
    /// Both gradients.
    Separate {
        /// `grad_theta J_r`.
        reward: Vec<f64>,
        /// `grad_theta J_c`.
        constraint: Vec<f64>,
    },
}

impl ActorGradient {
    /// The request's gradients, from the heads' in order.
    fn of(request: GradientRequest, mut gradients: Vec<Vec<f64>>) -> Self {
        match request {
            GradientRequest::None => ActorGradient::None,
            GradientRequest::Combined { .. } => ActorGradient::Combined(gradients.pop().expect("one head")),
            GradientRequest::Separate => {
                let constraint = gradients.pop().expect("two heads");
                let reward = gradients.pop().expect("two heads");
                ActorGradient::Separate { reward, constraint }
            }
        }
    }
}

/// What one rollout measured and computed.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutOutcome {
    /// Trajectories simulated (`M`).
    pub trajectories: usize,
    /// Trajectories that stayed safe (`h(s_t) < 0`) for all `t = 1..N`.
    pub safe_count: usize,
    /// Estimate of `J_r`.
    pub reward_objective: f64,
    /// Estimate of `J_c`.
    pub constraint_objective: f64,
    /// Requested actor gradients.
    pub actor_gradient: ActorGradient,
    /// Critic loss `mean(0.5 (Q(s_0, a_0) - target)^2)`.
    pub critic_loss: f64,
    /// Semi-gradient of the critic loss with respect to the critic's weights
    /// (the target held fixed).
    pub critic_gradient: Vec<f64>,
}

impl RolloutOutcome {
    /// The estimated joint safe probability `m / M`.
    pub fn safe_probability(&self) -> f64 {
        self.safe_count as f64 / self.trajectories as f64
    }
}

/// What the forward phase measured, handed to the caller before it picks
/// which gradients to compute ([`CcacRollout::run_adaptive`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardSummary {
    /// Trajectories simulated.
    pub trajectories: usize,
    /// Trajectories safe for all N steps.
    pub safe_count: usize,
    /// Estimate of `J_r`.
    pub reward_objective: f64,
    /// Estimate of `J_c`.
    pub constraint_objective: f64,
}

impl ForwardSummary {
    /// The estimated joint safe probability `m / M`.
    pub fn safe_probability(&self) -> f64 {
        self.safe_count as f64 / self.trajectories as f64
    }

    fn of(safety: SafeCount, totals: &CcacTotals) -> Self {
        let total = safety.trajectories as f64;
        ForwardSummary {
            trajectories: safety.trajectories,
            safe_count: safety.safe,
            reward_objective: totals.reward_sum / total,
            constraint_objective: totals.cost_sum / total,
        }
    }
}

/// The rollout engine with CCAC's objective, for one system, initial
/// distribution and settings.
pub struct CcacRollout<'a, S: System> {
    engine: Rollout<'a, S, CcacChunk>,
    objective: ObjectiveSettings,
}

impl<'a, S: System> CcacRollout<'a, S> {
    /// An engine; fails when the settings or the initial distribution do not
    /// fit the system.
    pub fn new(
        system: &'a S,
        initial: &'a InitialDistribution,
        sizes: RolloutSettings,
        objective: ObjectiveSettings,
    ) -> Result<Self> {
        sizes.validate()?;
        objective.validate()?;
        Ok(Self { engine: Rollout::new(system, initial, sizes)?, objective })
    }

    /// The sizes.
    pub fn settings(&self) -> &RolloutSettings {
        self.engine.settings()
    }

    /// CCAC's constants.
    pub fn objective_settings(&self) -> &ObjectiveSettings {
        &self.objective
    }

    /// Chooses how the workspaces are kept ([`Storage`]); the results are
    /// the same bit for bit.
    pub fn set_storage(&mut self, storage: Storage) {
        self.engine.set_storage(storage);
    }

    /// About the bytes the workspaces of a run with these networks take
    /// when every chunk's is kept.
    pub fn workspace_bytes(&self, actor: &Actor, critic: &Critic) -> f64 {
        self.engine.workspace_bytes(actor, &CcacObjective::new(&self.objective, self.engine.settings(), critic))
    }

    /// Fails, naming the sizes to lower, when the workspaces do not fit.
    pub fn check_memory(&self, actor: &Actor, critic: &Critic) -> Result<()> {
        self.engine.check_memory(actor, &CcacObjective::new(&self.objective, self.engine.settings(), critic))
    }

    /// Runs iteration `iteration` of seed `seed`: simulates, estimates, and
    /// computes the requested gradients.
    pub fn run(
        &mut self,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        request: GradientRequest,
    ) -> Result<RolloutOutcome> {
        self.run_adaptive(actor, critic, seed, iteration, |_| request)
    }

    /// Like [`CcacRollout::run`], but the gradients to compute are chosen by
    /// `decide` after the forward phase, from what it measured (CCAC's
    /// penalty weight depends on this very rollout's safe probability).
    pub fn run_adaptive(
        &mut self,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        decide: impl FnOnce(&ForwardSummary) -> GradientRequest,
    ) -> Result<RolloutOutcome> {
        let (n, m) = (actor.net.input_dim(), actor.net.output_dim());
        Error::check_dim("critic input", n + m, critic.net.input_dim())?;
        Error::check_dim("critic output", 1, critic.net.output_dim())?;
        let objective = CcacObjective::new(&self.objective, self.engine.settings(), critic);
        let mut request = GradientRequest::None;
        let run = self.engine.run(actor, &objective, seed, iteration, |safety, totals| {
            request = decide(&ForwardSummary::of(safety, totals));
            request.heads()
        })?;
        let summary = ForwardSummary::of(run.safety, &run.totals);
        Ok(RolloutOutcome {
            trajectories: summary.trajectories,
            safe_count: summary.safe_count,
            reward_objective: summary.reward_objective,
            constraint_objective: summary.constraint_objective,
            actor_gradient: ActorGradient::of(request, run.gradients),
            critic_loss: run.totals.loss_sum / run.safety.trajectories as f64,
            critic_gradient: run.totals.critic_gradient,
        })
    }

    /// Compares the adjoint gradients of `J_r` and `J_c` with central
    /// differences of the fixed-noise objectives along `directions` random
    /// directions ([`check_directional_derivatives`]).
    pub fn check_gradients(
        &mut self,
        actor: &Actor,
        critic: &Critic,
        directions: usize,
        seed: u64,
    ) -> Result<Vec<CheckItem>> {
        let out = self.run(actor, critic, seed, 0, GradientRequest::Separate)?;
        let ActorGradient::Separate { reward, constraint } = out.actor_gradient else {
            unreachable!("separate gradients were requested")
        };
        let objectives = |a: &Actor| -> Result<Vec<f64>> {
            let o = self.run(a, critic, seed, 0, GradientRequest::None)?;
            Ok(vec![o.reward_objective, o.constraint_objective])
        };
        let gradients = [("grad J_r (rollout)", &reward[..]), ("grad J_c (rollout)", &constraint[..])];
        check_directional_derivatives(actor, &gradients, objectives, directions, seed)
    }
}
