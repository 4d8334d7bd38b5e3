//! CCAC and the fixed-weight baseline (FWP) as a checked method: the
//! model-based trainer of [`crate::ccac`], deploying its actor.

use crate::ccac::{Ccac, CcacConfig, CcacState};
use crate::method::{CheckSetup, Method, MethodInfo, MethodTrainer, SavedState, Training};
use crate::Result;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::Actor;
use ccrl_core::{Plant, System};

/// CCAC (or FWP, with a fixed penalty) with checked settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CcacMethod {
    config: CcacConfig,
    training: Training,
}

serialize_as_config!(CcacMethod);

impl CcacMethod {
    /// How `config` trains (also that of the policy a shield wraps).
    pub(crate) fn training(config: &CcacConfig, constrained: bool) -> Training {
        Training { stop: config.stop.clone(), trajectories: config.trajectories, constrained }
    }

    /// What `ccrl-cli check` builds for `config`.
    pub(crate) fn check_setup(config: &CcacConfig) -> CheckSetup {
        CheckSetup {
            actor: config.actor.clone(),
            critic: config.critic.clone(),
            trajectories: config.trajectories,
            eta: config.eta,
            eta_distance: config.eta_distance,
            cost: config.cost,
        }
    }

    /// The trainer of `config`, fresh or from `resume`.
    pub(crate) fn build_trainer<'a, S: System>(
        config: &CcacConfig,
        system: &'a S,
        initial: &'a InitialDistribution,
        seed: u64,
        resume: Option<CcacState>,
    ) -> Result<Ccac<'a, S>> {
        match resume {
            None => Ccac::new(system, initial, config.clone(), seed),
            Some(state) => Ccac::from_state(system, initial, config.clone(), seed, state),
        }
    }
}

impl MethodInfo for CcacMethod {
    fn name(&self) -> String {
        self.config.penalty.method_name()
    }
    fn delta(&self) -> f64 {
        self.config.delta
    }
    fn horizon(&self) -> usize {
        self.config.horizon
    }
    fn gamma(&self) -> f64 {
        self.config.gamma
    }
    fn training(&self) -> Option<&Training> {
        Some(&self.training)
    }
    fn online(&self) -> bool {
        false
    }
    fn check_setup(&self) -> CheckSetup {
        Self::check_setup(&self.config)
    }
}

impl Method for CcacMethod {
    type Config = CcacConfig;
    type State = CcacState;
    type Trainer<'a, S: Plant> = Ccac<'a, S>;
    type Controller<S: Plant> = Actor;

    fn check(config: CcacConfig, field: &str) -> Result<Self> {
        config.validate(field)?;
        Ok(Self { training: Self::training(&config, true), config })
    }

    fn config(&self) -> &CcacConfig {
        &self.config
    }

    fn trainer<'a, S: Plant>(
        &self,
        system: &'a S,
        initial: &'a InitialDistribution,
        seed: u64,
        resume: Option<CcacState>,
    ) -> Result<Ccac<'a, S>> {
        Self::build_trainer(&self.config, system, initial, seed, resume)
    }

    fn controller<S: Plant>(&self, _: &S, _: &InitialDistribution, actor: Option<Actor>) -> Result<Actor> {
        super::trained(actor)
    }
}

impl SavedState for CcacState {
    const KIND: &'static str = "Ccac";
    fn iteration(&self) -> u64 {
        self.iteration
    }
}

impl<S: System> MethodTrainer for Ccac<'_, S> {
    type State = CcacState;
    fn saved_state(&self) -> CcacState {
        self.state()
    }
    fn policy(&self) -> &Actor {
        self.returned_policy()
    }
    fn extras(&self) -> Result<Vec<(&'static str, String)>> {
        Ok(vec![("critic.json", to_json(self.critic())?)])
    }
}

/// `value` as pretty JSON, the form every saved network takes.
pub(crate) fn to_json<T: serde::Serialize>(value: &T) -> Result<String> {
    serde_json::to_string_pretty(value).map_err(|e| crate::Error::Observer(format!("cannot encode a network: {e}")))
}
