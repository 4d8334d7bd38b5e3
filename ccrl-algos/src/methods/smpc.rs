//! Stochastic-tube SMPC as a checked method: nothing to train, a QP per
//! step ([`crate::smpc`]).

use super::CHECK_ETA;
use crate::controller_stats::ControllerStats;
use crate::method::{CheckSetup, DeployedPolicy, Method, MethodInfo, Training, Untrained};
use crate::network::NetworkConfig;
use crate::online::OnlineController;
use crate::smpc::{Smpc, SmpcConfig};
use crate::{Error, Result};
use ccrl_core::activation::Activation;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::Actor;
use ccrl_core::{Plant, System};

/// SMPC with checked settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SmpcMethod {
    config: SmpcConfig,
}

serialize_as_config!(SmpcMethod);

impl MethodInfo for SmpcMethod {
    fn name(&self) -> String {
        "SMPC".into()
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
        None
    }
    fn online(&self) -> bool {
        true
    }
    /// SMPC uses the plant's Jacobians through its tube: they are checked
    /// with networks of the default shape.
    fn check_setup(&self) -> CheckSetup {
        let net = NetworkConfig { hidden: vec![64, 64], activation: Activation::Tanh };
        CheckSetup {
            actor: net.clone(),
            critic: net,
            trajectories: 256,
            eta: CHECK_ETA,
            eta_distance: None,
            cost: Default::default(),
        }
    }
}

impl Method for SmpcMethod {
    type Config = SmpcConfig;
    type State = Untrained;
    type Trainer<'a, S: Plant> = Untrained;
    type Controller<S: Plant> = Smpc<S>;

    fn check(config: SmpcConfig, field: &str) -> Result<Self> {
        config.validate(field)?;
        Ok(Self { config })
    }

    fn config(&self) -> &SmpcConfig {
        &self.config
    }

    fn trainer<S: Plant>(&self, _: &S, _: &InitialDistribution, _: u64, _: Option<Untrained>) -> Result<Untrained> {
        Err(Error::unsupported("algorithm", "SMPC does not train: nothing to resume"))
    }

    fn controller<S: Plant>(&self, system: &S, _: &InitialDistribution, _: Option<Actor>) -> Result<Smpc<S>> {
        Smpc::new(system.clone(), self.config.clone())
    }
}

impl<S: System> DeployedPolicy for Smpc<S> {
    fn stats(&self) -> Option<ControllerStats> {
        Some(OnlineController::stats(self))
    }
    fn reset_stats(&self) {
        OnlineController::reset_stats(self)
    }
}
