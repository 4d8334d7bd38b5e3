//! The smooth map from a network's unbounded output into the action box.

use crate::bounds::ActionBounds;

/// `a = low + (high - low) * (tanh(z) + 1) / 2`, componentwise.
///
/// The derivative is recovered from `a` alone, so a reverse pass needs no
/// stored pre-activations.
#[derive(Debug, Clone, PartialEq)]
pub struct TanhSquash {
    center: Vec<f64>,
    half_width: Vec<f64>,
}

impl TanhSquash {
    /// The squash onto `bounds`.
    pub fn new(bounds: &ActionBounds) -> Self {
        let center = bounds.centre();
        let half_width = bounds.low().iter().zip(bounds.high()).map(|(l, h)| 0.5 * (h - l)).collect();
        Self { center, half_width }
    }

    /// The action for raw output `z` of component `k`.
    #[inline]
    pub fn apply(&self, k: usize, z: f64) -> f64 {
        self.center[k] + self.half_width[k] * z.tanh()
    }

    /// `da/dz` of component `k`, from the action `a`.
    #[inline]
    pub fn derivative_from_output(&self, k: usize, a: f64) -> f64 {
        let t = (a - self.center[k]) / self.half_width[k];
        self.half_width[k] * (1.0 - t * t)
    }
}
