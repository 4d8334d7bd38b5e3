//! Whether every chunk's workspace is kept from the forward to the reverse
//! phase, or one per thread with the forward passes recomputed, and the
//! memory check that decides it before anything is allocated.

use super::settings::RolloutSettings;
use crate::Result;
use serde::{Deserialize, Serialize};

/// How a rollout keeps what its reverse phase needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Storage {
    /// `Stored` when every chunk's workspace fits in the available memory,
    /// `Recompute` otherwise.
    #[default]
    Auto,
    /// Every chunk's workspace is kept from the forward to the reverse
    /// phase: memory grows with `M N`.
    Stored,
    /// One workspace per thread; the reverse phase runs each chunk's
    /// forward pass again from its own random stream. Memory no longer
    /// grows with `M`, and each forward pass is done twice.
    Recompute,
}

impl Storage {
    /// Whether the reverse phase recomputes each chunk's forward pass, when
    /// one chunk's workspace takes `chunk` bytes (in either form); fails,
    /// naming the sizes to lower, when the chosen form does not fit.
    pub(super) fn recomputes(self, settings: &RolloutSettings, chunk: f64) -> Result<bool> {
        let fields = "trajectories (M), horizon (N) or chunk_size";
        let stored = chunk * settings.chunks() as f64;
        let check_stored = || crate::memory::check_fits("rollout workspaces", stored, fields);
        let check_pool = || {
            let pool = chunk * pool_width(settings) as f64;
            crate::memory::check_fits("rollout workspaces (recomputed)", pool, fields)
        };
        match self {
            Storage::Stored => check_stored().map(|_| false),
            Storage::Recompute => check_pool().map(|_| true),
            Storage::Auto => match check_stored() {
                Ok(()) => Ok(false),
                Err(_) => check_pool().map(|_| true),
            },
        }
    }
}

/// Workspaces kept when recomputing: one chunk per thread at a time.
pub(super) fn pool_width(settings: &RolloutSettings) -> usize {
    rayon::current_num_threads().clamp(1, settings.chunks())
}
