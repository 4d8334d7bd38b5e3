//! The sizes of a rollout and the number type of its actor passes.

use crate::scalar::Precision;
use crate::{Error, Result};

/// Sizes of a rollout.
///
/// What a method makes of the trajectories (discounting, costs, critics)
/// is its own [`Objective`](super::Objective)'s business.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSettings {
    /// Trajectories `M`.
    pub trajectories: usize,
    /// Steps `N` (the chance constraint's horizon).
    pub horizon: usize,
    /// Trajectories per parallel chunk.
    pub chunk_size: usize,
    /// Number type of the actor's batched passes.
    pub precision: Precision,
}

impl RolloutSettings {
    /// Checks that every size is at least 1.
    pub fn validate(&self) -> Result<()> {
        for (what, v) in
            [("trajectories", self.trajectories), ("horizon", self.horizon), ("chunk_size", self.chunk_size)]
        {
            if v == 0 {
                return Err(Error::out_of_range(what, "must be at least 1"));
            }
        }
        Ok(())
    }

    /// How many chunks the trajectories fill.
    pub fn chunks(&self) -> usize {
        self.trajectories.div_ceil(self.chunk_size)
    }

    /// The trajectories in chunk `c`: `chunk_size`, except in a short last
    /// chunk.
    pub fn rows(&self, c: usize) -> usize {
        self.chunk_size.min(self.trajectories - c * self.chunk_size)
    }
}
