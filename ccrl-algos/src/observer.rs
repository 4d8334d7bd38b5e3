//! Observers: everything that watches a run (logs, progress bars,
//! checkpoints) without being part of the algorithm.

use crate::record::IterationRecord;
use crate::Result;

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The iteration budget was used up.
    MaxIterations,
    /// Parameter updates stayed below the tolerance.
    Converged,
}

/// Watches a run; every method has a no-op default.
pub trait Observer {
    /// Before the first iteration, with the budget.
    fn observe_init(&mut self, _max_iterations: u64) -> Result<()> {
        Ok(())
    }
    /// After every iteration.
    fn observe_iter(&mut self, _record: &IterationRecord) -> Result<()> {
        Ok(())
    }
    /// After the last iteration.
    fn observe_final(&mut self, _reason: StopReason, _records: &[IterationRecord]) -> Result<()> {
        Ok(())
    }
}
