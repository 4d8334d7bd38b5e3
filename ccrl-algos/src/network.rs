//! Network architecture settings shared by the trainers.

use ccrl_core::activation::Activation;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::input_map::InputMap;
use ccrl_core::mlp::Mlp;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Hidden layers and activation of a network; input and output sizes come
/// from the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Width of every hidden layer, input side first.
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
}

impl Default for NetworkConfig {
    /// The paper's 2 x 64 ReLU.
    fn default() -> Self {
        Self { hidden: vec![64, 64], activation: Activation::Relu }
    }
}

impl NetworkConfig {
    /// Checks the widths; `field` names the setting in messages.
    pub fn validate(&self, field: &str) -> Result<()> {
        if let Some(i) = self.hidden.iter().position(|&w| w == 0) {
            return Err(Error::out_of_range(format!("{field}.hidden[{i}]"), "hidden sizes must be at least 1"));
        }
        Ok(())
    }

    /// A freshly initialised network from `inputs` to `outputs`.
    pub fn build<R: Rng + ?Sized>(&self, inputs: usize, outputs: usize, rng: &mut R) -> Result<Mlp> {
        let mut sizes = vec![inputs];
        sizes.extend(&self.hidden);
        sizes.push(outputs);
        Ok(Mlp::new(&sizes, self.activation, rng)?)
    }
}

/// What the actor and the critic see of the state (and the critic of the
/// action), or how the critic's output is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum InputScaling {
    /// The raw values, as in the paper.
    #[default]
    Raw,
    /// Standardised by a fixed [`InputMap`]: states by the mean and spread
    /// of the initial distribution, actions (critic) by the centre and
    /// spread of the action box; the critic's output by the scale of the
    /// reward over the initial states.
    Standardized,
}

impl InputScaling {
    /// The map of a state input, if any.
    pub fn state_map(self, initial: &InitialDistribution) -> Option<InputMap> {
        match self {
            InputScaling::Raw => None,
            InputScaling::Standardized => Some(InputMap::standardize(initial)),
        }
    }

    /// The map of a `[state, action]` input, if any: the action as if
    /// uniform on its box.
    pub fn state_action_map(self, initial: &InitialDistribution, bounds: &ActionBounds) -> Option<InputMap> {
        let state = self.state_map(initial)?;
        let action = InputMap::standardize(&InitialDistribution::UniformBox {
            low: bounds.low().to_vec(),
            high: bounds.high().to_vec(),
        });
        Some(state.concat(action))
    }
}
