//! The result every estimator returns.

use crate::stats::Interval;
use serde::{Deserialize, Serialize};

/// Which estimator produced a [`FailureEstimate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Plain Monte Carlo with Clopper–Pearson bounds.
    MonteCarlo,
    /// Adaptive multilevel splitting.
    Splitting,
    /// Importance sampling around the design points.
    Importance,
}

impl Method {
    /// The name used on the command line and in certificates.
    pub fn name(self) -> &'static str {
        match self {
            Method::MonteCarlo => "mc",
            Method::Splitting => "splitting",
            Method::Importance => "importance",
        }
    }
}

/// An estimate of the failure probability `p_fail` over the horizon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailureEstimate {
    /// The estimator.
    pub method: Method,
    /// Point estimate of `p_fail`.
    pub estimate: f64,
    /// Two-sided 95% interval.
    pub interval: Interval,
    /// One-sided upper bound: `p_fail <= upper_bound` at `confidence`.
    pub upper_bound: f64,
    /// Confidence of `upper_bound`.
    pub confidence: f64,
    /// Half-width of `interval` over `estimate` (infinite at estimate 0).
    pub relative_error: f64,
    /// Plant steps simulated, design-point search included.
    pub simulated_steps: u64,
    /// Independent samples behind the estimate: trajectories for Monte
    /// Carlo and importance sampling, splitting runs for splitting.
    pub samples: u64,
    /// Trajectories on which the controller returned a non-finite action
    /// (or the plant a non-finite state); they are counted as failures.
    pub controller_failures: u64,
    /// The seed of the [`Purpose::Certify`](crate::rng::Purpose::Certify) streams.
    pub seed: u64,
}

/// Half-width of `interval` over `estimate`; infinite when the estimate is 0.
pub fn relative_error(estimate: f64, interval: Interval) -> f64 {
    if estimate > 0.0 {
        0.5 * (interval.high - interval.low) / estimate
    } else {
        f64::INFINITY
    }
}

/// A projected step count as an integer, saturating (infinite or NaN
/// projections become `u64::MAX`).
pub fn whole_steps(steps: f64) -> u64 {
    if steps.is_finite() {
        steps.ceil() as u64
    } else {
        u64::MAX
    }
}
