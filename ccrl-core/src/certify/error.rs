//! What can go wrong when certifying.

use super::estimate::FailureEstimate;
use thiserror::Error;

/// Why an estimator gave no certificate.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CertifyError {
    /// Bad dimensions or settings.
    #[error(transparent)]
    Core(#[from] crate::Error),
    /// The estimator does not apply to this plant or controller.
    #[error("{method} does not apply: {reason}")]
    NotApplicable {
        /// The estimator.
        method: &'static str,
        /// Why not.
        reason: String,
    },
    /// The target relative error needs more simulated steps than allowed;
    /// `partial` is what the allowed steps gave.
    #[error(
        "{method}: reaching relative error {target} needs about {needed_steps} simulated steps, more than the budget of {budget} (so far: estimate {:.3e}, 95% interval [{:.3e}, {:.3e}], relative error {:.3})",
        partial.estimate, partial.interval.low, partial.interval.high, partial.relative_error
    )]
    Budget {
        /// The estimator.
        method: &'static str,
        /// The target relative error.
        target: f64,
        /// Projected steps for the target.
        needed_steps: u64,
        /// The allowed steps.
        budget: u64,
        /// The estimate at the point the estimator stopped.
        partial: Box<FailureEstimate>,
    },
}

impl CertifyError {
    /// A [`CertifyError::Budget`] of `method`, with what the steps spent gave.
    pub fn budget(method: &'static str, partial: FailureEstimate, target: f64, needed_steps: u64, budget: u64) -> Self {
        CertifyError::Budget { method, target, needed_steps, budget, partial: Box::new(partial) }
    }
}

/// Result of the certification estimators.
pub type Result<T> = std::result::Result<T, CertifyError>;
