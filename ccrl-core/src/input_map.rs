//! A fixed affine map applied to a network's inputs: `x' = (x - shift) / scale`.
//!
//! Plant states are rarely centred or of unit size (car-following speeds sit
//! near 6 m/s, a gap near 6 m). With raw inputs every first-layer unit sees a
//! large common offset, and the directions that matter, such as the
//! difference of two speeds, are small differences of large numbers: badly
//! conditioned for gradient steps. Standardising the inputs by the spread
//! of the states the policy will see removes the offset without changing
//! what the network can represent. The map is fixed (not trained) and is
//! stored with the network, so a saved policy carries it.

use crate::initial::InitialDistribution;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// `x' = (x - shift) / scale`, per input component.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputMap {
    /// Subtracted from each component.
    pub shift: Vec<f64>,
    /// Each shifted component is divided by this (positive, finite).
    pub scale: Vec<f64>,
}

impl InputMap {
    /// A map with the given shift and scale; fails unless both have `dim`
    /// finite entries and every scale is positive.
    pub fn new(shift: Vec<f64>, scale: Vec<f64>, dim: usize) -> Result<Self> {
        let map = Self { shift, scale };
        map.validate(dim)?;
        Ok(map)
    }

    /// Standardisation by the mean and standard deviation of `initial`.
    /// A component without spread (a fixed start) is shifted only.
    pub fn standardize(initial: &InitialDistribution) -> Self {
        let (mean, std) = initial.moments();
        let scale = std.into_iter().map(|s| if s > 1e-12 { s } else { 1.0 }).collect();
        Self { shift: mean, scale }
    }

    /// This map followed by `other`'s components: the map of a concatenated
    /// input `[x, y]`.
    pub fn concat(mut self, other: InputMap) -> Self {
        self.shift.extend(other.shift);
        self.scale.extend(other.scale);
        self
    }

    /// Checks sizes and values against an input of `dim` components.
    pub fn validate(&self, dim: usize) -> Result<()> {
        Error::check_dim("input map shift", dim, self.shift.len())?;
        Error::check_dim("input map scale", dim, self.scale.len())?;
        if let Some(i) = self.shift.iter().position(|v| !v.is_finite()) {
            return Err(Error::out_of_range(format!("input map shift[{i}]"), "must be finite"));
        }
        if let Some(i) = self.scale.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(Error::out_of_range(format!("input map scale[{i}]"), "must be positive and finite"));
        }
        Ok(())
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.shift.len()
    }

    /// Maps one component `j`.
    #[inline]
    pub fn apply(&self, j: usize, x: f64) -> f64 {
        (x - self.shift[j]) / self.scale[j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardizes_a_box_to_zero_mean_unit_spread() {
        let box_ = InitialDistribution::UniformBox { low: vec![4.0, 1.0], high: vec![6.0, 1.0] };
        let map = InputMap::standardize(&box_);
        assert_eq!(map.shift, vec![5.0, 1.0]);
        assert!((map.scale[0] - 2.0 / 12f64.sqrt()).abs() < 1e-15);
        assert_eq!(map.scale[1], 1.0, "a component without spread is only shifted");
        assert!((map.apply(0, 6.0) - 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_scales() {
        assert!(InputMap::new(vec![0.0], vec![0.0], 1).unwrap_err().to_string().contains("scale[0]"));
        assert!(InputMap::new(vec![0.0], vec![1.0], 2).is_err());
    }
}
