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
//!
//! At tight thresholds one iteration's estimate is too coarse to steer by:
//! at delta = 0.001 and M = 4096 an iteration sees about four failures, a
//! standard error of half a delta, so the weight jumps by half its size
//! from one iteration to the next. With `estimate_error` set, the error is
//! measured on an exponentially weighted average of recent iterations'
//! `p_s` ([`SafetyAverage`]), long enough that its standard error is that
//! fraction of delta; where one iteration already meets it (delta = 0.1 at
//! M = 4096) the average is this iteration's estimate, bit for bit.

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
    /// The standard error, in units of delta, that the estimate of `p_s`
    /// steering the multiplier should have: it averages as many recent
    /// iterations as that needs ([`PiLagrangian::averaging`]). `None`
    /// reads each iteration's own estimate.
    pub estimate_error: Option<f64>,
}

impl Default for PiLagrangian {
    fn default() -> Self {
        Self { kp: 1.0, ki: 0.05, margin: 0.1, max: 100.0, estimate_error: None }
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
        if let Some(e) = self.estimate_error {
            if !(e.is_finite() && e > 0.0) {
                return Err(Error::out_of_range(
                    format!("{field}.estimate_error"),
                    format!("must be positive, got {e}"),
                ));
            }
        }
        Ok(())
    }

    /// The weight `alpha` of the newest iteration in the average of `p_s`,
    /// for `trajectories` per iteration: one iteration's estimate has
    /// variance `delta (1 - delta) / M`, an average over about `1 / alpha`
    /// iterations that over `1 / alpha`, and `alpha` is the largest value
    /// (at most 1) whose average has standard error `estimate_error`
    /// deltas.
    pub fn averaging(&self, delta: f64, trajectories: usize) -> f64 {
        match self.estimate_error {
            None => 1.0,
            Some(e) => (trajectories as f64 * delta * e * e / (1.0 - delta)).min(1.0),
        }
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

/// An exponentially weighted average of the iterations' `p_s`, normalised
/// by the weight it has gathered so that the first iterations read their
/// own mean rather than a value pulled towards zero.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SafetyAverage {
    /// The weighted sum of the estimates.
    pub sum: f64,
    /// The sum of the weights.
    pub weight: f64,
}

impl SafetyAverage {
    /// The average after one more iteration's `p_s`, weighted `alpha`.
    pub fn with(self, alpha: f64, safe_probability: f64) -> Self {
        if alpha >= 1.0 {
            return Self { sum: safe_probability, weight: 1.0 };
        }
        Self { sum: (1.0 - alpha) * self.sum + alpha * safe_probability, weight: (1.0 - alpha) * self.weight + alpha }
    }

    /// The average itself.
    pub fn value(&self) -> f64 {
        self.sum / self.weight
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
    fn averaging_spans_as_many_iterations_as_the_error_needs() {
        let pi = PiLagrangian { estimate_error: Some(0.1), ..Default::default() };
        // delta = 0.1, M = 4096: one iteration's error is 0.047 delta.
        assert_eq!(pi.averaging(0.1, 4096), 1.0);
        // delta = 0.001, M = 4096: about 24 iterations.
        let alpha = pi.averaging(0.001, 4096);
        assert!((1.0 / alpha - 24.39).abs() < 0.01, "1 / alpha = {}", 1.0 / alpha);
        assert_eq!(PiLagrangian::default().averaging(0.001, 4096), 1.0);
    }

    #[test]
    fn the_average_is_exact_for_one_iteration_and_a_mean_early_on() {
        let p = 0.998_765_432_1;
        assert_eq!(SafetyAverage::default().with(1.0, p).value().to_bits(), p.to_bits());
        // Two iterations at alpha 0.5 read (1 - a) a x1 + a x2 over (1 - a) a + a.
        let avg = SafetyAverage::default().with(0.5, 0.9).with(0.5, 1.0);
        assert!((avg.value() - (0.25 * 0.9 + 0.5) / 0.75).abs() < 1e-15);
        // A constant input reads back unchanged whatever alpha.
        let steady = (0..50).fold(SafetyAverage::default(), |a, _| a.with(0.04, 0.999));
        assert!((steady.value() - 0.999).abs() < 1e-12);
    }

    #[test]
    fn validation_names_fields() {
        let bad = PiLagrangian { margin: 1.0, ..Default::default() };
        assert!(bad.validate("penalty").unwrap_err().to_string().contains("penalty.margin"));
        let bad = PiLagrangian { ki: 0.0, ..Default::default() };
        assert!(bad.validate("penalty").unwrap_err().to_string().contains("penalty.ki"));
    }
}
