//! The model-free primal-dual baseline (MF-PD) as a checked method: the
//! trainer of [`crate::mfpd`], deploying its mean action.

use super::ccac::to_json;
use super::CHECK_ETA;
use crate::method::{CheckSetup, Method, MethodInfo, MethodTrainer, SavedState, Training};
use crate::mfpd::{Mfpd, MfpdConfig, MfpdState};
use crate::Result;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::Actor;
use ccrl_core::simulator::Simulator;
use ccrl_core::Plant;

/// MF-PD with checked settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MfpdMethod {
    config: MfpdConfig,
    training: Training,
}

serialize_as_config!(MfpdMethod);

impl MethodInfo for MfpdMethod {
    fn name(&self) -> String {
        "MF-PD".into()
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
    /// A model-free method uses no model gradient, but its plant can be
    /// checked all the same, with CCAC's smoothing.
    fn check_setup(&self) -> CheckSetup {
        CheckSetup {
            actor: self.config.actor.clone(),
            critic: self.config.value.clone(),
            trajectories: self.config.trajectories,
            eta: CHECK_ETA,
            eta_distance: None,
            cost: Default::default(),
        }
    }
}

impl Method for MfpdMethod {
    type Config = MfpdConfig;
    type State = MfpdState;
    type Trainer<'a, S: Plant> = Mfpd<'a, S>;
    type Controller<S: Plant> = Actor;

    fn check(config: MfpdConfig, field: &str) -> Result<Self> {
        config.validate(field)?;
        let training = Training { stop: config.stop.clone(), trajectories: config.trajectories, constrained: true };
        Ok(Self { config, training })
    }

    fn config(&self) -> &MfpdConfig {
        &self.config
    }

    fn trainer<'a, S: Plant>(
        &self,
        system: &'a S,
        initial: &'a InitialDistribution,
        seed: u64,
        resume: Option<MfpdState>,
    ) -> Result<Mfpd<'a, S>> {
        match resume {
            None => Mfpd::new(system, initial, self.config.clone(), seed),
            Some(state) => Mfpd::from_state(system, initial, self.config.clone(), seed, state),
        }
    }

    fn controller<S: Plant>(&self, _: &S, _: &InitialDistribution, actor: Option<Actor>) -> Result<Actor> {
        super::trained(actor)
    }
}

impl SavedState for MfpdState {
    const KIND: &'static str = "Mfpd";
    fn iteration(&self) -> u64 {
        self.iteration
    }
}

impl<P: Simulator> MethodTrainer for Mfpd<'_, P> {
    type State = MfpdState;
    fn saved_state(&self) -> MfpdState {
        self.state().clone()
    }
    fn policy(&self) -> &Actor {
        self.actor()
    }
    fn extras(&self) -> Result<Vec<(&'static str, String)>> {
        let st = self.state();
        Ok(vec![("reward_value.json", to_json(&st.reward_value)?), ("cost_value.json", to_json(&st.cost_value)?)])
    }
}
