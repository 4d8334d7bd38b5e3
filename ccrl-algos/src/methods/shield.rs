//! Safety shielding as a checked method: an unconstrained policy trained by
//! the model-based trainer, projected each step onto the actions a backup
//! keeps safe ([`crate::shield`]).

use super::ccac::CcacMethod;
use crate::ccac::{Ccac, CcacConfig, CcacState};
use crate::controller_stats::ControllerStats;
use crate::method::{CheckSetup, DeployedPolicy, Method, MethodInfo, Training};
use crate::online::OnlineController;
use crate::penalty::PenaltyRule;
use crate::shield::{Backup, ConstantBackup, Shield, ShieldConfig};
use crate::{Error, Result};
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::{Actor, Policy};
use ccrl_core::{Plant, System};
use serde::{Deserialize, Serialize};

/// The shielding method as an experiment file gives it: how its
/// unconstrained policy is trained and how it is shielded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShieldMethodConfig {
    /// The model-based trainer's settings; its penalty must be `Fixed(0.0)`
    /// (the policy ignores the constraint, the shield enforces it). Its
    /// `delta` is the shield's risk.
    pub policy: CcacConfig,
    /// The projection.
    #[serde(default)]
    pub shield: ShieldConfig,
    /// A constant backup action; by default the action bound that most
    /// reduces `h` from the centre of the initial distribution (full
    /// braking on car-following).
    #[serde(default)]
    pub backup: Option<Vec<f64>>,
}

/// Shielding with checked settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ShieldMethod {
    config: ShieldMethodConfig,
    training: Training,
}

serialize_as_config!(ShieldMethod);

impl MethodInfo for ShieldMethod {
    fn name(&self) -> String {
        "shielding".into()
    }
    fn delta(&self) -> f64 {
        self.config.policy.delta
    }
    fn horizon(&self) -> usize {
        self.config.policy.horizon
    }
    fn gamma(&self) -> f64 {
        self.config.policy.gamma
    }
    fn training(&self) -> Option<&Training> {
        Some(&self.training)
    }
    fn online(&self) -> bool {
        true
    }
    fn check_setup(&self) -> CheckSetup {
        CcacMethod::check_setup(&self.config.policy)
    }
    fn check_plant(&self, bounds: &ActionBounds, field: &str) -> Result<()> {
        match &self.config.backup {
            Some(b) if !bounds.contains(b) => Err(Error::mismatch(
                format!("{field}.backup"),
                format!("{b:?} must have {} components inside the action bounds", bounds.dim()),
            )),
            _ => Ok(()),
        }
    }
}

impl Method for ShieldMethod {
    type Config = ShieldMethodConfig;
    type State = CcacState;
    type Trainer<'a, S: Plant> = Ccac<'a, S>;
    type Controller<S: Plant> = Shield<S, Actor, ConstantBackup>;

    fn check(config: ShieldMethodConfig, field: &str) -> Result<Self> {
        config.policy.validate(&format!("{field}.policy"))?;
        if config.policy.penalty != PenaltyRule::Fixed(0.0) {
            return Err(Error::out_of_range(
                format!("{field}.policy.penalty"),
                "the shielded policy is trained without the constraint; use Fixed(0.0)",
            ));
        }
        config.shield.validate(&format!("{field}.shield"))?;
        Ok(Self { training: CcacMethod::training(&config.policy, false), config })
    }

    fn config(&self) -> &ShieldMethodConfig {
        &self.config
    }

    fn trainer<'a, S: Plant>(
        &self,
        system: &'a S,
        initial: &'a InitialDistribution,
        seed: u64,
        resume: Option<CcacState>,
    ) -> Result<Ccac<'a, S>> {
        CcacMethod::build_trainer(&self.config.policy, system, initial, seed, resume)
    }

    fn controller<S: Plant>(
        &self,
        system: &S,
        initial: &InitialDistribution,
        actor: Option<Actor>,
    ) -> Result<Shield<S, Actor, ConstantBackup>> {
        let c = &self.config;
        let backup = match &c.backup {
            Some(a) => ConstantBackup { action: a.clone() },
            None => ConstantBackup::most_reducing_bound(system, &initial.moments().0, c.shield.look_ahead),
        };
        let actor = super::trained(actor)?;
        Shield::new(system.clone(), actor, backup, c.policy.delta, c.policy.horizon, c.shield.clone())
    }
}

impl<S: System, P: Policy, B: Backup> DeployedPolicy for Shield<S, P, B> {
    fn stats(&self) -> Option<ControllerStats> {
        Some(OnlineController::stats(self))
    }
    fn reset_stats(&self) {
        OnlineController::reset_stats(self)
    }
}
