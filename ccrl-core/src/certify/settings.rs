//! Settings shared by the estimators.

use crate::{Error, Result};

/// When an estimator stops sampling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopRule {
    /// When the 95% interval's half-width over the estimate falls to this
    /// value (checked after every round of samples).
    RelativeError(f64),
    /// After exactly this many samples (trajectories, or splitting runs):
    /// what coverage studies use, since a fixed size keeps the interval's
    /// nominal level.
    Samples(u64),
}

/// What every estimator needs besides the plant and controller.
#[derive(Debug, Clone, PartialEq)]
pub struct CertifySettings {
    /// Steps `N` per trajectory; failure is `h(s_t) >= 0` for some `t in 1..=N`.
    pub horizon: usize,
    /// When to stop.
    pub stop: StopRule,
    /// Confidence of the one-sided upper bound, in `(0.5, 1)`.
    pub confidence: f64,
    /// Most plant steps to simulate; beyond it the estimator stops with
    /// [`CertifyError::Budget`](super::CertifyError::Budget).
    pub budget_steps: u64,
    /// Seed of the certification streams.
    pub seed: u64,
}

impl CertifySettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 {
            return Err(Error::out_of_range("certify.horizon", "must be at least 1"));
        }
        if !(self.confidence > 0.5 && self.confidence < 1.0) {
            return Err(Error::out_of_range(
                "certify.confidence",
                format!("must lie in (0.5, 1), got {}", self.confidence),
            ));
        }
        match self.stop {
            StopRule::RelativeError(e) if !(e > 0.0 && e.is_finite()) => {
                Err(Error::out_of_range("certify.relative_error", format!("must be positive, got {e}")))
            }
            StopRule::Samples(0) => Err(Error::out_of_range("certify.samples", "must be at least 1")),
            _ if self.budget_steps == 0 => Err(Error::out_of_range("certify.budget_steps", "must be at least 1")),
            _ => Ok(()),
        }
    }
}
