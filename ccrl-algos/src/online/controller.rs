//! What every online controller holds: the plant, its tightening, the
//! noise covariance the tube propagates, and the step counters.

use super::tightening::Tightening;
use crate::controller_stats::{ControllerStats, StepCounters};
use crate::tube::{noise_covariance, Tube};
use ccrl_core::System;
use faer::Mat;

/// The shared state of an online controller of plant `S`.
#[derive(Debug)]
pub struct OnlineCore<S> {
    system: S,
    tightening: Tightening,
    noise_cov: Mat<f64>,
    counters: StepCounters,
}

/// What one step of an online controller found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// The action differs from the proposal (filters such as the shield).
    pub corrected: bool,
    /// Some tightened constraint could not hold (least violation chosen).
    pub softened: bool,
    /// The solver failed and a fallback action was applied.
    pub failed: bool,
    /// Solver iterations of the last QP (0 when none was solved).
    pub iterations: u32,
    /// The active-set route (`solver: (method: ActiveSet)`) could not settle
    /// the step, and Clarabel solved it.
    pub clarabel_fallback: bool,
}

impl<S: System> OnlineCore<S> {
    /// The core of a controller of `system` with `tightening`; estimates
    /// the noise covariance if the plant does not state it.
    pub fn new(system: S, tightening: Tightening) -> Self {
        let noise_cov = noise_covariance(&system);
        Self { system, tightening, noise_cov, counters: StepCounters::default() }
    }

    /// The plant.
    pub fn system(&self) -> &S {
        &self.system
    }

    /// The risk split and tightening factor.
    pub fn tightening(&self) -> &Tightening {
        &self.tightening
    }

    /// A tube of `steps` steps for this plant's noise.
    pub fn tube(&self, steps: usize) -> Tube {
        Tube::new(&self.system, steps, self.noise_cov.clone())
    }

    /// Counts one step.
    pub fn record(&self, report: &StepReport) {
        self.counters.record(report.corrected, report.softened, report.failed);
    }

    /// Counts of corrected, relaxed and failed steps so far.
    pub fn stats(&self) -> ControllerStats {
        self.counters.snapshot()
    }

    /// Sets the counts to zero.
    pub fn reset_stats(&self) {
        self.counters.reset();
    }
}

/// An online controller built on [`OnlineCore`]: the accessors every one
/// has come with it.
pub trait OnlineController {
    /// The plant type.
    type Plant: System;

    /// The shared state.
    fn core(&self) -> &OnlineCore<Self::Plant>;

    /// The plant.
    fn system(&self) -> &Self::Plant {
        self.core().system()
    }

    /// The tightening factor `z` of every tightened row.
    fn tightening(&self) -> f64 {
        self.core().tightening().factor()
    }

    /// Counts of corrected, relaxed and failed steps so far.
    fn stats(&self) -> ControllerStats {
        self.core().stats()
    }

    /// Sets the counts to zero.
    fn reset_stats(&self) {
        self.core().reset_stats()
    }
}
