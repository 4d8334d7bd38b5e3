//! Every method's deployed controller behind one type, so evaluation, the
//! suite's figures and the timing benchmark treat learned policies, SMPC
//! and shielding alike: [`Controller`] on one plant type, and [`Deployed`],
//! a controller together with its plant, which the plant-independent parts
//! of the CLI hold.

use crate::config::{AlgorithmConfig, ExperimentConfig};
use crate::outcomes::EvaluationSamples;
use crate::suite::TrajectoryPlot;
use anyhow::{Context, Result};
use ccrl_algos::controller_stats::ControllerStats;
use ccrl_algos::shield::{ConstantBackup, Shield, ShieldScratch};
use ccrl_algos::smpc::{Smpc, SmpcScratch};
use ccrl_core::evaluation::SimulationSettings;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::{Actor, ActorScratch, Policy};
use ccrl_core::Plant;
use faer::MatRef;
use std::path::Path;

/// File a trained network is saved to in a run folder.
pub const POLICY_FILE: &str = "policy.json";

/// A method's controller on plant type `S`.
#[derive(Debug)]
pub enum Controller<S: Plant> {
    /// A trained network (CCAC, FWP, MF-PD's mean action).
    Learned(Actor),
    /// Stochastic-tube SMPC.
    Smpc(Box<Smpc<S>>),
    /// A trained unconstrained network behind a shield.
    Shield(Box<Shield<S, Actor, ConstantBackup>>),
}

/// Buffers of a [`Controller`].
#[derive(Debug)]
pub enum ControllerScratch {
    /// Of [`Controller::Learned`].
    Learned(ActorScratch),
    /// Of [`Controller::Smpc`].
    Smpc(Box<SmpcScratch>),
    /// Of [`Controller::Shield`].
    Shield(Box<ShieldScratch<ActorScratch>>),
}

/// The centre of the initial distribution (where the default backup is
/// chosen).
fn centre(initial: &InitialDistribution) -> Vec<f64> {
    match initial {
        InitialDistribution::Fixed { state } => state.clone(),
        InitialDistribution::UniformBox { low, high } => low.iter().zip(high).map(|(l, h)| 0.5 * (l + h)).collect(),
        InitialDistribution::Gaussian { mean, .. } => mean.clone(),
    }
}

impl<S: Plant> Controller<S> {
    /// The controller of `config`'s method on `system`; `actor` is the
    /// trained network (needed by all methods but SMPC).
    pub fn build(system: &S, config: &ExperimentConfig, actor: Option<Actor>) -> Result<Self> {
        let system = system.clone();
        let need = || anyhow::anyhow!("{}: a trained policy is needed", config.name);
        Ok(match &config.algorithm {
            AlgorithmConfig::Ccac(_) | AlgorithmConfig::Mfpd(_) => Controller::Learned(actor.ok_or_else(need)?),
            AlgorithmConfig::Smpc(c) => Controller::Smpc(Box::new(Smpc::new(system, c.clone())?)),
            AlgorithmConfig::Shield(c) => {
                let backup = match &c.backup {
                    Some(a) => ConstantBackup { action: a.clone() },
                    None => ConstantBackup::most_reducing_bound(&system, &centre(&config.initial), c.shield.look_ahead),
                };
                let actor = actor.ok_or_else(need)?;
                let shield = Shield::new(system, actor, backup, c.policy.delta, c.policy.horizon, c.shield.clone())?;
                Controller::Shield(Box::new(shield))
            }
        })
    }

    /// Step counts of an online controller (`None` for a plain network).
    pub fn stats(&self) -> Option<ControllerStats> {
        match self {
            Controller::Learned(_) => None,
            Controller::Smpc(c) => Some(c.stats()),
            Controller::Shield(c) => Some(c.stats()),
        }
    }

    /// Zeroes the step counts.
    pub fn reset_stats(&self) {
        match self {
            Controller::Learned(_) => {}
            Controller::Smpc(c) => c.reset_stats(),
            Controller::Shield(c) => c.reset_stats(),
        }
    }
}

impl<S: Plant> Policy for Controller<S> {
    type Scratch = ControllerScratch;

    fn state_dim(&self) -> usize {
        match self {
            Controller::Learned(p) => p.state_dim(),
            Controller::Smpc(p) => p.state_dim(),
            Controller::Shield(p) => p.state_dim(),
        }
    }

    fn action_dim(&self) -> usize {
        match self {
            Controller::Learned(p) => p.action_dim(),
            Controller::Smpc(p) => p.action_dim(),
            Controller::Shield(p) => p.action_dim(),
        }
    }

    fn scratch(&self, capacity: usize) -> ControllerScratch {
        match self {
            Controller::Learned(p) => ControllerScratch::Learned(p.scratch(capacity)),
            Controller::Smpc(p) => ControllerScratch::Smpc(Box::new(p.scratch(capacity))),
            Controller::Shield(p) => ControllerScratch::Shield(Box::new(p.scratch(capacity))),
        }
    }

    fn start_episodes(&self, scratch: &mut ControllerScratch, rows: usize) {
        match (self, scratch) {
            (Controller::Learned(p), ControllerScratch::Learned(s)) => p.start_episodes(s, rows),
            (Controller::Smpc(p), ControllerScratch::Smpc(s)) => p.start_episodes(s, rows),
            (Controller::Shield(p), ControllerScratch::Shield(s)) => p.start_episodes(s, rows),
            _ => unreachable!("scratch made by another controller"),
        }
    }

    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut ControllerScratch) {
        match (self, scratch) {
            (Controller::Learned(p), ControllerScratch::Learned(x)) => Policy::act_one(p, s, a, x),
            (Controller::Smpc(p), ControllerScratch::Smpc(x)) => Policy::act_one(p.as_ref(), s, a, x),
            (Controller::Shield(p), ControllerScratch::Shield(x)) => Policy::act_one(p.as_ref(), s, a, x),
            _ => unreachable!("scratch made by another controller"),
        }
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut ControllerScratch) {
        match (self, scratch) {
            (Controller::Learned(p), ControllerScratch::Learned(s)) => p.act_batch(states, actions, s),
            (Controller::Smpc(p), ControllerScratch::Smpc(s)) => p.act_batch(states, actions, s),
            (Controller::Shield(p), ControllerScratch::Shield(s)) => p.act_batch(states, actions, s),
            _ => unreachable!("scratch made by another controller"),
        }
    }
}

/// A deployed controller with its plant: what evaluation, the report and
/// the timing benchmark need, without knowing the plant's type. Each call
/// runs a whole simulation in code compiled for that type.
pub trait Deployed {
    /// Simulates both evaluation samples (joint constraint, long-rollout
    /// reward) from `config`'s initial distribution with `settings`.
    fn simulate_evaluation(
        &self,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples>;
    /// The mean of `plot`'s state component over its noisy simulations.
    fn mean_path(&self, plot: &TrajectoryPlot, seed: u64) -> Result<Vec<f64>>;
    /// The time of every call along `trajectories` closed-loop trajectories
    /// of the experiment's horizon, µs.
    fn time_steps(&self, config: &ExperimentConfig, trajectories: usize) -> Result<Vec<f64>>;
    /// Step counts of an online controller (`None` for a plain network).
    fn stats(&self) -> Option<ControllerStats>;
    /// Zeroes the step counts.
    fn reset_stats(&self);
}

/// [`Deployed`] for plant type `S`.
pub struct OnPlant<S: Plant> {
    system: S,
    controller: Controller<S>,
}

impl<S: Plant> OnPlant<S> {
    /// The controller of `config`'s method on `system`.
    pub fn new(system: &S, config: &ExperimentConfig, actor: Option<Actor>) -> Result<Self> {
        Ok(Self { system: system.clone(), controller: Controller::build(system, config, actor)? })
    }
}

impl<S: Plant> Deployed for OnPlant<S> {
    fn simulate_evaluation(
        &self,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples> {
        crate::run::simulate_evaluation(&self.system, &self.controller, config, settings)
    }

    fn mean_path(&self, plot: &TrajectoryPlot, seed: u64) -> Result<Vec<f64>> {
        crate::suite::mean_path(&self.system, &self.controller, plot, seed)
    }

    fn time_steps(&self, config: &ExperimentConfig, trajectories: usize) -> Result<Vec<f64>> {
        Ok(crate::bench::time_steps(&self.system, &self.controller, config, trajectories))
    }

    fn stats(&self) -> Option<ControllerStats> {
        self.controller.stats()
    }

    fn reset_stats(&self) {
        self.controller.reset_stats()
    }
}

/// The trained network saved in the run folder `dir`, if `config`'s method
/// trains one.
pub fn load_actor(dir: &Path, config: &ExperimentConfig) -> Result<Option<Actor>> {
    if !config.algorithm.trains() {
        return Ok(None);
    }
    let path = dir.join(POLICY_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let actor: Actor = serde_json::from_str(&text).with_context(|| format!("{}: not a policy", path.display()))?;
    Ok(Some(actor.validate().with_context(|| format!("{}: invalid policy", path.display()))?))
}

/// The controller of the run saved in `dir` (its `experiment.ron` and, for
/// trained methods, its `policy.json`), on its plant.
pub fn load(dir: &Path, config: &ExperimentConfig) -> Result<Box<dyn Deployed>> {
    let actor = load_actor(dir, config)?;
    deploy(config, actor)
}

/// The controller of `config`'s method on its plant.
pub fn deploy(config: &ExperimentConfig, actor: Option<Actor>) -> Result<Box<dyn Deployed>> {
    config.system.commands()?.deploy(config, actor)
}
