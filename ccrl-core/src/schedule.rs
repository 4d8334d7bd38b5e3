//! Learning-rate schedules.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The learning rate as a function of the iteration `k`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Schedule {
    /// The same rate at every iteration.
    Constant(f64),
    /// Straight line from `start` to `end` over `iterations`, then `end`.
    Linear {
        /// Rate at iteration 0.
        start: f64,
        /// Rate from iteration `iterations` on.
        end: f64,
        /// Length of the ramp.
        iterations: u64,
    },
    /// Geometric decay from `start` to `end` over `iterations`, then `end`.
    Exponential {
        /// Rate at iteration 0.
        start: f64,
        /// Rate from iteration `iterations` on.
        end: f64,
        /// Length of the decay.
        iterations: u64,
    },
}

impl Schedule {
    /// Checks that every rate is positive and finite and ramps are non-empty;
    /// `what` names the setting in the message.
    pub fn validate(&self, what: &str) -> Result<()> {
        let positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                let field = if name.is_empty() { what.to_string() } else { format!("{what}.{name}") };
                Err(Error::out_of_range(field, format!("learning rate must be positive, got {x}")))
            }
        };
        match *self {
            Schedule::Constant(lr) => positive("", lr),
            Schedule::Linear { start, end, iterations } | Schedule::Exponential { start, end, iterations } => {
                positive("start", start)?;
                positive("end", end)?;
                if iterations == 0 {
                    return Err(Error::out_of_range(format!("{what}.iterations"), "must be at least 1"));
                }
                Ok(())
            }
        }
    }

    /// The rate at iteration `k`.
    pub fn at(&self, k: u64) -> f64 {
        match *self {
            Schedule::Constant(lr) => lr,
            Schedule::Linear { start, end, iterations } => {
                let f = (k as f64 / iterations as f64).min(1.0);
                start + (end - start) * f
            }
            Schedule::Exponential { start, end, iterations } => {
                let f = (k as f64 / iterations as f64).min(1.0);
                start * (end / start).powf(f)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_hit_their_end_points() {
        let lin = Schedule::Linear { start: 1.0, end: 0.5, iterations: 10 };
        assert_eq!(lin.at(0), 1.0);
        assert!((lin.at(5) - 0.75).abs() < 1e-15);
        assert_eq!(lin.at(100), 0.5);
        let exp = Schedule::Exponential { start: 3.6e-4, end: 2e-5, iterations: 1000 };
        assert!((exp.at(0) - 3.6e-4).abs() < 1e-18);
        assert!((exp.at(1000) - 2e-5).abs() < 1e-18);
        assert!((exp.at(500) - (3.6e-4f64 * 2e-5).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rejects_non_positive_rates() {
        assert!(Schedule::Constant(0.0).validate("lr").is_err());
        let e = Schedule::Linear { start: 1.0, end: -1.0, iterations: 5 }.validate("actor_lr").unwrap_err();
        assert!(e.to_string().contains("actor_lr.end"));
    }
}
