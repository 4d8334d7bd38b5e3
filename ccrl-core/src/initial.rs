//! Distributions of the initial state `s_0`.

use crate::noise::standard_normal;
use crate::{Error, Result};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Where trajectories start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum InitialDistribution {
    /// Always the same state.
    Fixed {
        /// The state.
        state: Vec<f64>,
    },
    /// Uniform on the box `[low, high]`, independently per component.
    UniformBox {
        /// Lower corner.
        low: Vec<f64>,
        /// Upper corner.
        high: Vec<f64>,
    },
    /// Independent Gaussians per component.
    Gaussian {
        /// Mean state.
        mean: Vec<f64>,
        /// Standard deviation per component (non-negative).
        std: Vec<f64>,
    },
}

impl InitialDistribution {
    /// Checks that every vector has `state_dim` finite entries and that the
    /// box and spreads are well formed.
    pub fn validate(&self, state_dim: usize) -> Result<()> {
        let finite = |what: &str, v: &[f64]| -> Result<()> {
            Error::check_dim(format!("initial distribution: {what}"), state_dim, v.len())?;
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::out_of_range(format!("initial distribution: {what}[{i}]"), "must be finite"));
            }
            Ok(())
        };
        match self {
            Self::Fixed { state } => finite("state", state),
            Self::UniformBox { low, high } => {
                finite("low", low)?;
                finite("high", high)?;
                if let Some(i) = low.iter().zip(high).position(|(l, h)| l > h) {
                    return Err(Error::out_of_range(
                        format!("initial distribution: low[{i}]"),
                        format!("must not exceed high[{i}] ({} > {})", low[i], high[i]),
                    ));
                }
                Ok(())
            }
            Self::Gaussian { mean, std } => {
                finite("mean", mean)?;
                finite("std", std)?;
                if let Some(i) = std.iter().position(|s| *s < 0.0) {
                    return Err(Error::out_of_range(format!("initial distribution: std[{i}]"), "must be non-negative"));
                }
                Ok(())
            }
        }
    }

    /// Dimension of the states this distribution produces.
    pub fn dim(&self) -> usize {
        match self {
            Self::Fixed { state } => state.len(),
            Self::UniformBox { low, .. } => low.len(),
            Self::Gaussian { mean, .. } => mean.len(),
        }
    }

    /// Mean and standard deviation of each component.
    pub fn moments(&self) -> (Vec<f64>, Vec<f64>) {
        match self {
            Self::Fixed { state } => (state.clone(), vec![0.0; state.len()]),
            Self::UniformBox { low, high } => (
                low.iter().zip(high).map(|(l, h)| 0.5 * (l + h)).collect(),
                low.iter().zip(high).map(|(l, h)| (h - l) / 12f64.sqrt()).collect(),
            ),
            Self::Gaussian { mean, std } => (mean.clone(), std.clone()),
        }
    }

    /// The `q`-quantile of component `j` (`0 < q < 1`), or `None` when the
    /// component has no spread (a fixed start, a zero width or deviation).
    pub fn quantile(&self, j: usize, q: f64) -> Option<f64> {
        let (mean, std) = self.moments();
        if std.get(j).is_none_or(|s| *s <= 0.0) {
            return None;
        }
        match self {
            Self::Fixed { .. } => None,
            Self::UniformBox { low, high } => Some(low[j] + q * (high[j] - low[j])),
            Self::Gaussian { .. } => Some(mean[j] + std[j] * crate::noise::normal_quantile(q)),
        }
    }

    /// Draws one state into `out`.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
        match self {
            Self::Fixed { state } => out.copy_from_slice(state),
            Self::UniformBox { low, high } => {
                for ((x, l), h) in out.iter_mut().zip(low).zip(high) {
                    let u: f64 = rng.random();
                    *x = l + (h - l) * u;
                }
            }
            Self::Gaussian { mean, std } => {
                for ((x, m), s) in out.iter_mut().zip(mean).zip(std) {
                    *x = m + s * standard_normal(rng);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Purpose};

    #[test]
    fn uniform_box_stays_inside() {
        let d = InitialDistribution::UniformBox { low: vec![0.0, 5.0], high: vec![1.0, 5.0] };
        d.validate(2).unwrap();
        let mut rng = stream(0, Purpose::Other, 0, 0);
        let mut s = [0.0; 2];
        for _ in 0..1000 {
            d.sample(&mut rng, &mut s);
            assert!((0.0..=1.0).contains(&s[0]) && s[1] == 5.0);
        }
    }

    #[test]
    fn quantiles_and_moments_follow_the_distribution() {
        let d = InitialDistribution::UniformBox { low: vec![4.0, 1.0], high: vec![7.0, 1.0] };
        assert_eq!(d.quantile(0, 1.0 / 3.0), Some(5.0));
        assert_eq!(d.quantile(1, 0.5), None, "no spread, no quantile");
        let g = InitialDistribution::Gaussian { mean: vec![2.0], std: vec![0.5] };
        // The upper quartile of N(2, 0.25) is 2 + 0.5 * 0.6745.
        assert!((g.quantile(0, 0.75).unwrap() - (2.0 + 0.5 * 0.674_489_75)).abs() < 1e-6);
        assert_eq!(g.moments(), (vec![2.0], vec![0.5]));
        assert_eq!(InitialDistribution::Fixed { state: vec![3.0] }.quantile(0, 0.5), None);
    }

    #[test]
    fn validation_names_the_field() {
        let d = InitialDistribution::UniformBox { low: vec![1.0], high: vec![0.0] };
        let msg = d.validate(1).unwrap_err().to_string();
        assert!(msg.contains("low[0]"), "{msg}");
        let g = InitialDistribution::Gaussian { mean: vec![0.0; 2], std: vec![1.0; 3] };
        assert!(g.validate(2).unwrap_err().to_string().contains("std"));
    }
}
