//! Every method's deployed controller behind one type, so evaluation, the
//! suite's figures and the timing benchmark treat learned policies, SMPC
//! and shielding alike.

use crate::config::{AlgorithmConfig, ExperimentConfig};
use anyhow::{Context, Result};
use ccrl_algos::controller_stats::ControllerStats;
use ccrl_algos::shield::{ConstantBackup, Shield, ShieldScratch};
use ccrl_algos::smpc::{Smpc, SmpcScratch};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::{Actor, ActorScratch, Policy};
use ccrl_systems::AnySystem;
use faer::MatRef;
use std::path::Path;

/// File a trained network is saved to in a run folder.
pub const POLICY_FILE: &str = "policy.json";

/// A method's controller on a built-in plant.
#[derive(Debug)]
pub enum Controller {
    /// A trained network (CCAC, FWP, MF-PD's mean action).
    Learned(Actor),
    /// Stochastic-tube SMPC.
    Smpc(Box<Smpc<AnySystem>>),
    /// A trained unconstrained network behind a shield.
    Shield(Box<Shield<AnySystem, Actor, ConstantBackup>>),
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

impl Controller {
    /// The controller of `config`'s method; `actor` is the trained network
    /// (needed by all methods but SMPC).
    pub fn build(config: &ExperimentConfig, actor: Option<Actor>) -> Result<Self> {
        let system = config.system.build()?;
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

    /// The controller of the run saved in `dir` (its `experiment.ron` and,
    /// for trained methods, its `policy.json`).
    pub fn load(dir: &Path, config: &ExperimentConfig) -> Result<Self> {
        let actor = if config.algorithm.trains() {
            let path = dir.join(POLICY_FILE);
            let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
            let actor: Actor =
                serde_json::from_str(&text).with_context(|| format!("{}: not a policy", path.display()))?;
            Some(actor.validate().with_context(|| format!("{}: invalid policy", path.display()))?)
        } else {
            None
        };
        Self::build(config, actor)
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

impl Policy for Controller {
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
