//! Box bounds on the action.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Lower and upper bound of every action component (`low[i] < high[i]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionBounds {
    low: Vec<f64>,
    high: Vec<f64>,
}

impl ActionBounds {
    /// Bounds from two equally long vectors with `low < high` componentwise.
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Result<Self> {
        Error::check_dim("action bounds: high", low.len(), high.len())?;
        if low.is_empty() {
            return Err(Error::out_of_range("action bounds", "at least one action is needed"));
        }
        for (i, (l, h)) in low.iter().zip(&high).enumerate() {
            if !(l.is_finite() && h.is_finite() && l < h) {
                return Err(Error::out_of_range(
                    format!("action bounds[{i}]"),
                    format!("need finite low < high, got ({l}, {h})"),
                ));
            }
        }
        Ok(Self { low, high })
    }

    /// Number of action components.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Lower bounds.
    pub fn low(&self) -> &[f64] {
        &self.low
    }

    /// Upper bounds.
    pub fn high(&self) -> &[f64] {
        &self.high
    }

    /// The centre of the box, `(low + high) / 2` per component.
    pub fn centre(&self) -> Vec<f64> {
        self.low.iter().zip(&self.high).map(|(l, h)| 0.5 * (l + h)).collect()
    }

    /// Whether `a` lies inside the closed box.
    pub fn contains(&self, a: &[f64]) -> bool {
        a.len() == self.dim() && a.iter().zip(self.low.iter().zip(&self.high)).all(|(x, (l, h))| *x >= *l && *x <= *h)
    }
}
