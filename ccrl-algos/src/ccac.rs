//! CCAC: the chance-constrained actor-critic of Peng, Mu, Duan, Guan, Li
//! and Chen, "Model-Based Actor-Critic with Chance Constraint for
//! Stochastic System" (CDC 2021).
//!
//! Each iteration rolls out `M` trajectories of `N` steps through the
//! model, estimates the joint safe probability `p_s = m / M`, updates the
//! critic by its semi-gradient on the N-step target at `(s_0, a_0)`, and
//! moves the actor along
//! `grad J_r - max(1 - delta - p_s, 0) b_k grad J_c` combined by the chosen
//! [`Weighting`]; both gradients come exactly from the adjoint pass through
//! the dynamics ([`ccrl_core::rollout`], with [`crate::ccac_objective`]).
//!
//! # Requirements on the problem
//! A [`System`] whose `step`, `reward` and `constraint` are differentiable
//! almost everywhere in state and action (the gradients are taken through
//! them); an initial distribution of the system's state dimension.
//!
//! # Reference
//! Paper section III; the weightings and their known behaviour are
//! documented on [`Weighting`].

use crate::ccac_objective::{ConstraintCost, CriticStates, ObjectiveSettings};
use crate::ccac_rollout::{ActorGradient, CcacRollout, GradientRequest};
use crate::executor::StopRule;
use crate::lagrangian::SafetyAverage;
use crate::network::{InputScaling, NetworkConfig};
use crate::penalty::{PenaltyRule, Weighting};
use crate::record::{named, IterationRecord};
use crate::trainer::Trainer;
use crate::{Error, Result};
use ccrl_core::adam::Adam;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::input_map::InputMap;
use ccrl_core::phase_meter::{self, Phase};
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::{RolloutSettings, Storage};
use ccrl_core::scalar::Precision;
use ccrl_core::schedule::Schedule;
use ccrl_core::System;
use serde::{Deserialize, Serialize};

/// Every hyper-parameter of CCAC, as an experiment file gives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CcacConfig {
    /// Allowed failure probability: the target is `p_s >= 1 - delta`.
    pub delta: f64,
    /// Trajectories per iteration `M` (paper: 8192).
    pub trajectories: usize,
    /// Rollout length and constraint horizon `N` (paper: 80).
    pub horizon: usize,
    /// Trajectories per parallel chunk; results depend on it, not on the
    /// thread count.
    #[serde(default = "default_chunk_size")]
    pub chunk_size: usize,
    /// Discount factor (paper: 0.98).
    pub gamma: f64,
    /// Sigmoid sharpness of the smoothed cost (paper: 10), in `1 / h`.
    /// Ignored when `eta_distance` is set.
    pub eta: f64,
    /// The sharpness in the plant's own scale: when set to `c`, the trainer
    /// uses `eta = c / d`, with `d` the mean initial state's distance from
    /// the boundary or the spread of `h` over the starts, if larger
    /// ([`crate::sharpness`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta_distance: Option<f64>,
    /// Number type of the actor's batched passes in the rollout (`F32`
    /// about halves the time; the plant, adjoint and weights stay f64).
    #[serde(default)]
    pub precision: Precision,
    /// Weight on `grad J_c`: `Adaptive((initial, rate, max))` is CCAC
    /// (paper: b_k = min(1000 * 1.01^k, 10000)); `Fixed(w)` is the FWP
    /// baseline with constant weight `w`.
    #[serde(default)]
    pub penalty: PenaltyRule,
    /// How the two gradients are combined.
    pub weighting: Weighting,
    /// Actor hidden layers (paper: 2 x 64 ReLU).
    #[serde(default)]
    pub actor: NetworkConfig,
    /// Critic hidden layers (paper: 2 x 64 ReLU).
    #[serde(default)]
    pub critic: NetworkConfig,
    /// What the networks see: `Raw` (the paper) or `Standardized`.
    #[serde(default)]
    pub inputs: InputScaling,
    /// The critic's output: `Raw` (the paper) or `Standardized` by the
    /// scale of the reward over the initial states.
    #[serde(default)]
    pub critic_output: InputScaling,
    /// Where the critic is fitted: `Initial` (the paper) or `Every(k)`.
    #[serde(default)]
    pub critic_states: CriticStates,
    /// What the smoothed cost counts: `EveryStep` (the paper) or
    /// `WorstStep`.
    #[serde(default, skip_serializing_if = "is_every_step")]
    pub cost: ConstraintCost,
    /// How the rollout keeps what its reverse phase needs: `Auto` (every
    /// chunk's workspace when that fits in memory, one per thread with
    /// the forward passes recomputed otherwise), `Stored` or `Recompute`.
    /// The results are the same.
    #[serde(default, skip_serializing_if = "is_auto")]
    pub storage: Storage,
    /// Actor learning rate per iteration (paper: 3.6e-4 decaying to 2e-5).
    pub actor_lr: Schedule,
    /// Critic learning rate per iteration (paper: 2e-4).
    pub critic_lr: Schedule,
    /// When to stop.
    pub stop: StopRule,
    /// The policy a run returns is the mean of the actor's weights over
    /// this fraction of the iteration budget, at its end (0: the last
    /// iterate). Each late step, steered by a noisy estimate of `p_s`,
    /// moves the policy's safety a little; the mean of the last iterates
    /// has about their mean safety, where the last iterate has one draw.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub policy_average: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn default_chunk_size() -> usize {
    256
}

/// The paper's cost is left out of saved files, so that they read as
/// before the choice existed.
fn is_every_step(cost: &ConstraintCost) -> bool {
    *cost == ConstraintCost::EveryStep
}

/// Likewise for the storage.
fn is_auto(storage: &Storage) -> bool {
    *storage == Storage::Auto
}

impl CcacConfig {
    /// Checks every range; errors name the field under `field`.
    pub fn validate(&self, field: &str) -> Result<()> {
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return Err(Error::out_of_range(
                format!("{field}.delta"),
                format!("must lie in (0, 1), got {}", self.delta),
            ));
        }
        self.rollout_settings().validate().and_then(|_| self.objective_settings().validate()).map_err(|e| match e {
            ccrl_core::Error::Config(e) => Error::Config(e.within(field)),
            other => other.into(),
        })?;
        self.penalty.validate(&format!("{field}.penalty"))?;
        self.actor.validate(&format!("{field}.actor"))?;
        self.critic.validate(&format!("{field}.critic"))?;
        self.actor_lr
            .validate(&format!("{field}.actor_lr"))
            .and_then(|_| self.critic_lr.validate(&format!("{field}.critic_lr")))
            .map_err(|e| match e {
                ccrl_core::Error::Config(e) => Error::Config(e),
                other => other.into(),
            })?;
        if let Some(c) = self.eta_distance {
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::out_of_range(format!("{field}.eta_distance"), format!("must be positive, got {c}")));
            }
        }
        if !(0.0..1.0).contains(&self.policy_average) {
            return Err(Error::out_of_range(
                format!("{field}.policy_average"),
                format!("must lie in [0, 1), got {}", self.policy_average),
            ));
        }
        self.stop.validate(&format!("{field}.stop"))
    }

    /// The configuration with `eta` set from `eta_distance`, if that is set.
    fn with_plant_sharpness<S: System>(mut self, system: &S, initial: &InitialDistribution) -> Result<Self> {
        if let Some(c) = self.eta_distance {
            self.eta = crate::sharpness::eta_from_distance(c, system, initial, self.horizon)?;
        }
        Ok(self)
    }

    /// The first iteration whose weights enter the returned policy's mean.
    fn average_from(&self) -> u64 {
        let budget = self.stop.max_iterations as f64;
        (budget - (self.policy_average * budget).round()) as u64
    }

    /// The rollout's sizes.
    pub fn rollout_settings(&self) -> RolloutSettings {
        RolloutSettings {
            trajectories: self.trajectories,
            horizon: self.horizon,
            chunk_size: self.chunk_size,
            precision: self.precision,
        }
    }

    /// The constants of CCAC's objective on the rollout.
    pub fn objective_settings(&self) -> ObjectiveSettings {
        ObjectiveSettings { gamma: self.gamma, eta: self.eta, critic_states: self.critic_states, cost: self.cost }
    }
}

/// Everything that determines the rest of a CCAC run: what a checkpoint
/// stores. (Random draws are keyed by seed and iteration, so no generator
/// state is needed.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CcacState {
    /// The policy.
    pub actor: Actor,
    /// The critic.
    pub critic: Critic,
    /// The actor's optimiser moments.
    pub actor_opt: Adam,
    /// The critic's optimiser moments.
    pub critic_opt: Adam,
    /// Iterations done.
    pub iteration: u64,
    /// The Lagrange multiplier of the `Lagrangian` penalty (0 otherwise).
    #[serde(default)]
    pub multiplier: f64,
    /// The average of `p_s` that steers the multiplier, when it spans more
    /// than the latest iteration (`estimate_error`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyAverage>,
    /// The mean of the actor's weights so far over the averaging window
    /// (`policy_average`), and how many iterates it holds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<(Actor, u64)>,
}

/// The CCAC trainer on system `S`.
pub struct Ccac<'a, S: System> {
    config: CcacConfig,
    seed: u64,
    rollout: CcacRollout<'a, S>,
    actor: Actor,
    critic: Critic,
    actor_opt: Adam,
    critic_opt: Adam,
    iteration: u64,
    multiplier: f64,
    safety: SafetyAverage,
    average: Option<(Actor, u64)>,
    step: Vec<f64>,
    previous: Vec<f64>,
    name: String,
}

impl<'a, S: System> Ccac<'a, S> {
    /// A trainer with freshly initialised networks (stream
    /// `(seed, Init, 0, 0)`).
    pub fn new(system: &'a S, initial: &'a InitialDistribution, config: CcacConfig, seed: u64) -> Result<Self> {
        config.validate("algorithm")?;
        let (n, m) = (system.state_dim(), system.action_dim());
        let mut rng = stream(seed, Purpose::Init, 0, 0);
        let mut actor_net = config.actor.build(n, m, &mut rng)?;
        actor_net.set_input_map(config.inputs.state_map(initial))?;
        let mut critic_net = config.critic.build(n + m, 1, &mut rng)?;
        critic_net.set_input_map(config.inputs.state_action_map(initial, system.action_bounds()))?;
        if config.critic_output == InputScaling::Standardized {
            critic_net.set_output_map(Some(value_map(system, initial, &config, seed)?))?;
        }
        let actor = Actor::new(actor_net, system.action_bounds().clone())?;
        let critic = Critic::new(critic_net, n, m)?;
        Self::from_parts(system, initial, config, seed, actor, critic)
    }

    /// A trainer starting from given networks.
    pub fn from_parts(
        system: &'a S,
        initial: &'a InitialDistribution,
        config: CcacConfig,
        seed: u64,
        actor: Actor,
        critic: Critic,
    ) -> Result<Self> {
        config.validate("algorithm")?;
        let config = config.with_plant_sharpness(system, initial)?;
        let mut rollout = CcacRollout::new(system, initial, config.rollout_settings(), config.objective_settings())?;
        rollout.set_storage(config.storage);
        rollout.check_memory(&actor, &critic)?;
        let (pa, pc) = (actor.net.num_params(), critic.net.num_params());
        let name = config.penalty.method_name();
        Ok(Self {
            config,
            seed,
            rollout,
            actor_opt: Adam::new(pa),
            critic_opt: Adam::new(pc),
            actor,
            critic,
            iteration: 0,
            multiplier: 0.0,
            safety: SafetyAverage::default(),
            average: None,
            step: vec![0.0; pa],
            previous: Vec::with_capacity(pa.max(pc)),
            name,
        })
    }

    /// Continues a run from a saved [`CcacState`], after checking that it
    /// fits the system and the configuration.
    pub fn from_state(
        system: &'a S,
        initial: &'a InitialDistribution,
        config: CcacConfig,
        seed: u64,
        state: CcacState,
    ) -> Result<Self> {
        let (n, m) = (system.state_dim(), system.action_dim());
        let actor = state.actor.validate()?;
        state.critic.net.validate()?;
        let critic = Critic::new(state.critic.net, n, m)?;
        let expected: Vec<usize> = std::iter::once(n).chain(config.actor.hidden.iter().copied()).chain([m]).collect();
        if actor.net.sizes() != expected || actor.net.activation() != config.actor.activation {
            return Err(Error::mismatch("checkpoint", "its actor does not match the experiment's actor settings"));
        }
        let wants_map = config.inputs != InputScaling::Raw;
        if actor.net.input_map().is_some() != wants_map || critic.net.input_map().is_some() != wants_map {
            return Err(Error::mismatch(
                "checkpoint",
                "its networks' input scaling differs from the experiment's `inputs`",
            ));
        }
        if critic.net.output_map().is_some() != (config.critic_output != InputScaling::Raw) {
            return Err(Error::mismatch("checkpoint", "its critic's output scaling differs from `critic_output`"));
        }
        if actor.bounds != *system.action_bounds() {
            return Err(Error::mismatch("checkpoint", "its action bounds differ from the system's"));
        }
        if state.actor_opt.len() != actor.net.num_params() || state.critic_opt.len() != critic.net.num_params() {
            return Err(Error::mismatch("checkpoint", "its optimiser state does not match the networks"));
        }
        if state.iteration > config.stop.max_iterations {
            return Err(Error::out_of_range(
                "checkpoint",
                format!("it is at iteration {}, past the budget of {}", state.iteration, config.stop.max_iterations),
            ));
        }
        let mut trainer = Self::from_parts(system, initial, config, seed, actor, critic)?;
        trainer.actor_opt = state.actor_opt;
        trainer.critic_opt = state.critic_opt;
        trainer.iteration = state.iteration;
        trainer.multiplier = state.multiplier;
        trainer.safety = state.safety.unwrap_or_default();
        if let Some((avg, count)) = state.average {
            let avg = avg.validate()?;
            if avg.net.sizes() != trainer.actor.net.sizes() {
                return Err(Error::mismatch("checkpoint", "its averaged policy does not match the actor"));
            }
            trainer.average = Some((avg, count));
        }
        Ok(trainer)
    }

    /// The state a checkpoint needs to continue this run exactly.
    pub fn state(&self) -> CcacState {
        CcacState {
            actor: self.actor.clone(),
            critic: self.critic.clone(),
            actor_opt: self.actor_opt.clone(),
            critic_opt: self.critic_opt.clone(),
            iteration: self.iteration,
            multiplier: self.multiplier,
            safety: self.averages().then_some(self.safety),
            average: self.average.clone(),
        }
    }

    /// Whether the multiplier reads an average over iterations rather
    /// than the latest estimate.
    fn averages(&self) -> bool {
        self.config.penalty.averaging(self.config.delta, self.config.trajectories) < 1.0
    }

    /// The current policy: the latest iterate.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The policy the run returns: the mean of the iterates over the
    /// averaging window once it has begun (`policy_average`), else the
    /// latest iterate.
    pub fn returned_policy(&self) -> &Actor {
        self.average.as_ref().map_or(&self.actor, |(avg, _)| avg)
    }

    /// Adds the latest iterate to the mean of the averaging window.
    fn accumulate_average(&mut self) {
        if self.config.policy_average == 0.0 || self.iteration <= self.config.average_from() {
            return;
        }
        let (avg, count) = self.average.get_or_insert_with(|| (self.actor.clone(), 0));
        *count += 1;
        let weight = 1.0 / *count as f64;
        for (a, p) in avg.net.params_mut().iter_mut().zip(self.actor.net.params()) {
            *a += weight * (p - *a);
        }
    }

    /// About the bytes of the rollout's workspaces when every chunk's is
    /// kept (the stored form): what an iteration writes on its way forward
    /// and reads back on its way in reverse.
    pub fn workspace_bytes(&self) -> f64 {
        self.rollout.workspace_bytes(&self.actor, &self.critic)
    }

    /// The current critic.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }

    /// The configuration.
    pub fn config(&self) -> &CcacConfig {
        &self.config
    }
}

fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

fn check_finite(iteration: u64, quantity: &str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::Diverged { iteration, quantity: quantity.into() })
    }
}

impl<S: System> Trainer for Ccac<'_, S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn headline(&self) -> Option<(&'static str, &'static str)> {
        Some(("penalty_weight", "w"))
    }

    fn iteration(&self) -> u64 {
        self.iteration
    }

    fn next_iter(&mut self) -> Result<IterationRecord> {
        let k = self.iteration;
        let (delta, weighting, penalty) = (self.config.delta, self.config.weighting, self.config.penalty.clone());
        let lambda = self.multiplier;
        let (alpha, average) = (penalty.averaging(delta, self.config.trajectories), self.safety);
        let estimate = |p_s: f64| average.with(alpha, p_s).value();
        let outcome = self.rollout.run_adaptive(&self.actor, &self.critic, self.seed, k, |fwd| {
            let w = penalty.weight(k, lambda, delta, estimate(fwd.safe_probability()));
            if w > 0.0 && weighting.needs_separate() {
                GradientRequest::Separate
            } else {
                let (reward, constraint) = weighting.coefficients(w);
                GradientRequest::Combined { reward, constraint }
            }
        })?;
        let p_s = outcome.safe_probability();
        let w = penalty.weight(k, lambda, delta, estimate(p_s));
        check_finite(k, "reward objective J_r", &[outcome.reward_objective])?;
        check_finite(k, "critic loss", &[outcome.critic_loss])?;
        check_finite(k, "critic gradient", &outcome.critic_gradient)?;

        match &outcome.actor_gradient {
            ActorGradient::Separate { reward, constraint } => weighting.combine(w, reward, constraint, &mut self.step),
            ActorGradient::Combined(g) => {
                let scale = if weighting == Weighting::Unit { 1.0 / norm(g).max(f64::MIN_POSITIVE) } else { 1.0 };
                for (s, v) in self.step.iter_mut().zip(g) {
                    *s = scale * v;
                }
            }
            ActorGradient::None => unreachable!("a gradient is always requested"),
        }
        check_finite(k, "actor gradient", &self.step)?;
        // Adam descends; the actor ascends its direction.
        self.step.iter_mut().for_each(|s| *s = -*s);

        let actor_lr = self.config.actor_lr.at(k);
        let critic_lr = self.config.critic_lr.at(k);
        let optimiser = phase_meter::span(Phase::Optimiser);
        let actor_change = update(&mut self.previous, self.actor.net.params_mut(), |p| {
            self.actor_opt.descend(p, &self.step, actor_lr)
        });
        let critic_change = update(&mut self.previous, self.critic.net.params_mut(), |p| {
            self.critic_opt.descend(p, &outcome.critic_gradient, critic_lr)
        });
        drop(optimiser);
        check_finite(k, "actor parameters", self.actor.net.params())?;
        check_finite(k, "critic parameters", self.critic.net.params())?;
        self.iteration += 1;
        self.accumulate_average();
        self.multiplier = penalty.advance(lambda, delta, estimate(p_s));
        self.safety = average.with(alpha, p_s);
        let mut values = named(&[
            ("penalty_factor", penalty.factor(k, lambda)),
            ("penalty_weight", w),
            ("critic_loss", outcome.critic_loss),
            ("actor_lr", actor_lr),
            ("critic_lr", critic_lr),
        ]);
        if alpha < 1.0 {
            values.extend(named(&[("safe_estimate", self.safety.value())]));
        }
        Ok(IterationRecord {
            iteration: k,
            wall_seconds: 0.0,
            safe_probability: p_s,
            reward_objective: outcome.reward_objective,
            constraint_objective: outcome.constraint_objective,
            values,
            update_size: actor_change.max(critic_change),
        })
    }
}

/// States sampled for the critic's output map.
const VALUE_SAMPLES: usize = 4096;

/// The critic's output map: the mean and spread of the one-step reward
/// `r(s_0, a_c)` over initial states (stream `(seed, Init, 1, 0)`) at the
/// centre `a_c` of the action box, times the discounted horizon
/// `1 / (1 - gamma)` (at most ten rollout horizons). It depends on the
/// plant and the initial distribution, not on the untrained actor: a
/// scale taken from the first rollout's returns followed whatever that
/// random policy did (3.7 times larger on one seed, whose critic then
/// diverged). A spread below a thousandth of the mean is raised to that.
fn value_map<S: System>(system: &S, initial: &InitialDistribution, config: &CcacConfig, seed: u64) -> Result<InputMap> {
    let centre = system.action_bounds().centre();
    let mut rng = stream(seed, Purpose::Init, 1, 0);
    let mut s = vec![0.0; system.state_dim()];
    let rewards: Vec<f64> = (0..VALUE_SAMPLES)
        .map(|_| {
            initial.sample(&mut rng, &mut s);
            system.reward(&s[..], &centre[..])
        })
        .collect();
    let cap = 10.0 * config.horizon as f64;
    let tail = if config.gamma < 1.0 { (1.0 / (1.0 - config.gamma)).min(cap) } else { cap };
    let k = rewards.len() as f64;
    let mean = rewards.iter().sum::<f64>() / k;
    let std = (rewards.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / k).sqrt();
    let spread = std.max(1e-3 * mean.abs());
    let scale = if spread > 0.0 { spread * tail } else { 1.0 };
    check_finite(0, "rewards at the initial states", &[mean * tail, scale])?;
    Ok(InputMap::new(vec![mean * tail], vec![scale], 1)?)
}

/// Applies `apply` to `params` and returns the relative size of the change.
fn update(previous: &mut Vec<f64>, params: &mut [f64], apply: impl FnOnce(&mut [f64])) -> f64 {
    previous.clear();
    previous.extend_from_slice(params);
    apply(params);
    let diff: f64 = params.iter().zip(previous.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    diff / norm(previous).max(f64::MIN_POSITIVE)
}
