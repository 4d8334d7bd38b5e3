//! The trait an algorithm implements to be run by the executor.

use crate::record::IterationRecord;
use crate::Result;

/// An iterative training algorithm.
pub trait Trainer {
    /// The algorithm's name as reports show it.
    fn name(&self) -> &str;
    /// Iterations done so far.
    fn iteration(&self) -> u64;
    /// Performs one iteration and reports it. The executor stamps the
    /// record's `wall_seconds`.
    fn next_iter(&mut self) -> Result<IterationRecord>;
    /// The one method value a progress display shows next to `p_s` and
    /// `J_r`: its column name and a short label (CCAC's penalty weight
    /// `w`, MF-PD's multiplier `lambda`).
    fn headline(&self) -> Option<(&'static str, &'static str)> {
        None
    }
}
