//! Network architecture settings shared by the trainers.

use ccrl_core::activation::Activation;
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
            return Err(Error::config(format!("{field}.hidden[{i}]"), "hidden sizes must be at least 1"));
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
