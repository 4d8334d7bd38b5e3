//! Counters the online controllers keep: how often the QP had to relax the
//! tube (no action satisfied every tightened constraint) or failed.

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts of a controller's steps, shared by the threads that use it.
#[derive(Debug, Default)]
pub struct StepCounters {
    steps: AtomicU64,
    corrected: AtomicU64,
    softened: AtomicU64,
    failed: AtomicU64,
}

/// A snapshot of [`StepCounters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerStats {
    /// Actions computed.
    pub steps: u64,
    /// Steps whose action differs from the proposal (shielding only).
    pub corrected: u64,
    /// Steps where the tightened constraints could not all hold and the
    /// exact L1 penalty chose the least violation.
    pub softened: u64,
    /// Steps where the solver returned no solution; a fallback action was
    /// applied instead.
    pub failed: u64,
}

impl StepCounters {
    /// Records one step.
    pub fn record(&self, corrected: bool, softened: bool, failed: bool) {
        self.steps.fetch_add(1, Ordering::Relaxed);
        for (flag, counter) in [(corrected, &self.corrected), (softened, &self.softened), (failed, &self.failed)] {
            if flag {
                counter.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The counts so far.
    pub fn snapshot(&self) -> ControllerStats {
        ControllerStats {
            steps: self.steps.load(Ordering::Relaxed),
            corrected: self.corrected.load(Ordering::Relaxed),
            softened: self.softened.load(Ordering::Relaxed),
            failed: self.failed.load(Ordering::Relaxed),
        }
    }

    /// Sets every count to zero.
    pub fn reset(&self) {
        for c in [&self.steps, &self.corrected, &self.softened, &self.failed] {
            c.store(0, Ordering::Relaxed);
        }
    }
}
