//! The trait an algorithm implements to be run by the executor.

use crate::record::IterationRecord;
use crate::Result;

/// An iterative training algorithm.
pub trait Trainer {
    /// The algorithm's name as reports show it.
    fn name(&self) -> &str;
    /// Iterations done so far.
    fn iteration(&self) -> u64;
    /// Performs one iteration and reports it; `wall_seconds` is the time
    /// since training started, for the record.
    fn next_iter(&mut self, wall_seconds: f64) -> Result<IterationRecord>;
}
