//! The one tightening rule of the online controllers.
//!
//! A chance constraint `P(h(x_i) < 0 for all i) >= 1 - delta` over `R`
//! steps holds, by Boole's inequality, if each step keeps
//! `P(h(x_i) >= 0) <= delta / R`. Under the tube's Gaussian approximation
//! of `h(x_i)` (mean `h̄_i`, standard deviation `σ_i`) that is the
//! deterministic row `h̄_i + z σ_i <= 0` with `z = Φ⁻¹(1 - delta / R)`.
//!
//! **Default risk split:** `R` is the episode length `N`, the steps the
//! joint chance constraint is stated over. Every controller step protects
//! the next step in turn, so splitting over anything shorter (SMPC's
//! prediction horizon, the shield's look-ahead) lets every step spend the
//! per-step share again. A setting `risk_steps: Some(R)` overrides it.

use crate::{Error, Result};
use ccrl_core::noise::normal_quantile;

/// The risk split and the tightening factor `z = Φ⁻¹(1 - delta / R)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tightening {
    risk_steps: usize,
    z: f64,
}

impl Tightening {
    /// The tightening of risk `delta` split over `risk_steps`, or over the
    /// episode's `episode_steps` when `risk_steps` is `None` (the default).
    /// `field` names the settings in messages.
    pub fn new(delta: f64, risk_steps: Option<usize>, episode_steps: usize, field: &str) -> Result<Self> {
        Self::check(delta, risk_steps, field)?;
        if episode_steps == 0 {
            return Err(Error::out_of_range(format!("{field}.horizon"), "the episode length must be at least 1"));
        }
        let risk_steps = risk_steps.unwrap_or(episode_steps);
        Ok(Self { risk_steps, z: normal_quantile(1.0 - delta / risk_steps as f64) })
    }

    /// Checks that `delta` lies in (0, 1) and `risk_steps` is at least 1.
    pub fn check(delta: f64, risk_steps: Option<usize>, field: &str) -> Result<()> {
        if !(delta > 0.0 && delta < 1.0) {
            return Err(Error::out_of_range(format!("{field}.delta"), "must lie in (0, 1)"));
        }
        if risk_steps == Some(0) {
            return Err(Error::out_of_range(format!("{field}.risk_steps"), "must be at least 1"));
        }
        Ok(())
    }

    /// The tightening factor `z`.
    pub fn factor(&self) -> f64 {
        self.z
    }

    /// The steps `R` the risk is split over.
    pub fn risk_steps(&self) -> usize {
        self.risk_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_split_is_the_episode() {
        let t = Tightening::new(0.1, None, 80, "x").unwrap();
        assert_eq!(t.risk_steps(), 80);
        assert!((t.factor() - normal_quantile(1.0 - 0.1 / 80.0)).abs() < 1e-15);
        assert_eq!(Tightening::new(0.1, Some(20), 80, "x").unwrap().risk_steps(), 20);
    }

    #[test]
    fn bad_settings_are_errors() {
        assert!(Tightening::new(0.0, None, 80, "x").is_err());
        assert!(Tightening::new(0.1, Some(0), 80, "x").is_err());
        assert!(Tightening::new(0.1, None, 0, "x").is_err());
    }
}
