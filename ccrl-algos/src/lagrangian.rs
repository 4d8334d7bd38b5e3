//! A PI-controlled Lagrange multiplier on the chance constraint.
//!
//! CCAC's weight `max(1 - delta - p_s, 0) b_k` is a proportional controller
//! with a dead band: it is zero whenever the estimate meets the threshold,
//! so training settles where the push only just balances the reward
//! gradient, below the threshold by an offset that depends on the plant.
//! An integral term removes that offset (Stooke, Achiam and Abbeel,
//! "Responsive Safety in Reinforcement Learning by PID Lagrangian
//! Methods", ICML 2020; the separated PI-Lagrangian of Peng et al. 2021 is
//! the same idea for this actor-critic).
//!
//! The error is measured in units of delta, against an aim a fraction
//! `margin` of delta inside the threshold:
//!
//! ```text
//! aim   = 1 - delta (1 - margin)
//! e_k   = clamp((aim - p_s) / delta, -1, 1)
//! w_k   = clamp(lambda_k + kp e_k, 0, max)          the weight used at k
//! lambda_{k+1} = clamp(lambda_k + ki e_k, 0, max)
//! ```
//!
//! Measuring in units of delta makes the same gains fit every threshold;
//! clamping keeps a terrible first policy (most trajectories unsafe) from
//! winding the integral up. Paired with the `Unit` weighting the
//! balancing multiplier is O(1) on any plant, which is what lets one set
//! of gains serve plants nobody tuned them for. The margin keeps the
//! training estimate's noise (its standard error at M = 8192 is about
//! 0.03 delta at delta = 0.1) from landing the policy below the threshold.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Gains and aim of the PI multiplier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PiLagrangian {
    /// Proportional gain on the error (in units of delta).
    pub kp: f64,
    /// Integral gain: the multiplier's change per iteration at an error of
    /// one delta.
    pub ki: f64,
    /// Aim `1 - delta (1 - margin)`: this fraction of delta inside the
    /// threshold.
    pub margin: f64,
    /// Upper bound of the multiplier and the weight.
    pub max: f64,
}

impl Default for PiLagrangian {
    fn default() -> Self {
        Self { kp: 1.0, ki: 0.05, margin: 0.1, max: 100.0 }
    }
}

impl PiLagrangian {
    /// Checks the gains (finite, non-negative, `ki > 0`), `0 <= margin < 1`
    /// and `max > 0`.
    pub fn validate(&self, field: &str) -> Result<()> {
        for (name, v) in [("kp", self.kp), ("ki", self.ki)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::out_of_range(format!("{field}.{name}"), format!("must be non-negative, got {v}")));
            }
        }
        if self.ki == 0.0 {
            return Err(Error::out_of_range(
                format!("{field}.ki"),
                "must be positive (use Fixed or Adaptive without it)",
            ));
        }
        if !(self.margin >= 0.0 && self.margin < 1.0) {
            return Err(Error::out_of_range(
                format!("{field}.margin"),
                format!("must lie in [0, 1), got {}", self.margin),
            ));
        }
        if !(self.max.is_finite() && self.max > 0.0) {
            return Err(Error::out_of_range(format!("{field}.max"), format!("must be positive, got {}", self.max)));
        }
        Ok(())
    }

    /// The error `e_k` for this iteration's safe probability.
    pub fn error(&self, delta: f64, safe_probability: f64) -> f64 {
        let aim = 1.0 - delta * (1.0 - self.margin);
        ((aim - safe_probability) / delta).clamp(-1.0, 1.0)
    }

    /// The weight used at an iteration with multiplier `lambda`.
    pub fn weight(&self, lambda: f64, delta: f64, safe_probability: f64) -> f64 {
        (lambda + self.kp * self.error(delta, safe_probability)).clamp(0.0, self.max)
    }

    /// The multiplier of the next iteration.
    pub fn advance(&self, lambda: f64, delta: f64, safe_probability: f64) -> f64 {
        (lambda + self.ki * self.error(delta, safe_probability)).clamp(0.0, self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integral_grows_below_the_aim_and_shrinks_above() {
        let pi = PiLagrangian::default();
        // Aim at delta = 0.1 is 0.91.
        assert!((pi.error(0.1, 0.86) - 0.5).abs() < 1e-12);
        assert!((pi.advance(1.0, 0.1, 0.86) - 1.025).abs() < 1e-12);
        assert!((pi.advance(1.0, 0.1, 0.96) - 0.975).abs() < 1e-12);
        assert_eq!(pi.advance(0.0, 0.1, 1.0), 0.0, "the multiplier stays non-negative");
        // Far below the aim the error saturates at one delta.
        assert_eq!(pi.error(0.001, 0.5), 1.0);
    }

    #[test]
    fn weight_adds_the_proportional_term() {
        let pi = PiLagrangian::default();
        assert!((pi.weight(0.5, 0.1, 0.86) - 1.0).abs() < 1e-12);
        assert_eq!(pi.weight(0.0, 0.1, 0.99), 0.0);
        assert_eq!(pi.weight(1000.0, 0.1, 0.5), 100.0);
    }

    #[test]
    fn validation_names_fields() {
        let bad = PiLagrangian { margin: 1.0, ..Default::default() };
        assert!(bad.validate("penalty").unwrap_err().to_string().contains("penalty.margin"));
        let bad = PiLagrangian { ki: 0.0, ..Default::default() };
        assert!(bad.validate("penalty").unwrap_err().to_string().contains("penalty.ki"));
    }
}
