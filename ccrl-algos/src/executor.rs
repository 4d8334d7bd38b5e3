//! The loop that runs a [`Trainer`] until a stopping rule fires.

use crate::observer::{Observer, StopReason};
use crate::record::IterationRecord;
use crate::trainer::Trainer;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// When training stops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StopRule {
    /// Iteration budget.
    pub max_iterations: u64,
    /// Optional convergence test (the paper's `|Q^{k+1} - Q^k| <= zeta` and
    /// `|pi^{k+1} - pi^k| <= zeta`, on relative parameter change): stop once
    /// [`IterationRecord::update_size`] stays at or below `tolerance` for
    /// `window` consecutive iterations.
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Consecutive iterations the tolerance must hold.
    #[serde(default = "default_window")]
    pub window: u64,
}

fn default_window() -> u64 {
    20
}

impl StopRule {
    /// A budget of `max_iterations` with no convergence test.
    pub fn iterations(max_iterations: u64) -> Self {
        Self { max_iterations, tolerance: None, window: default_window() }
    }

    /// Checks the budget and tolerance.
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.max_iterations == 0 {
            return Err(Error::config(format!("{field}.max_iterations"), "must be at least 1"));
        }
        if let Some(t) = self.tolerance {
            if !(t.is_finite() && t >= 0.0) {
                return Err(Error::config(format!("{field}.tolerance"), "must be non-negative"));
            }
        }
        if self.window == 0 {
            return Err(Error::config(format!("{field}.window"), "must be at least 1"));
        }
        Ok(())
    }
}

/// Runs a trainer with observers.
pub struct Executor<'o, T: Trainer> {
    trainer: T,
    stop: StopRule,
    observers: Vec<&'o mut dyn Observer>,
}

/// What a finished run returns.
pub struct RunOutcome<T> {
    /// The trainer in its final state.
    pub trainer: T,
    /// Every iteration's record.
    pub records: Vec<IterationRecord>,
    /// Why it stopped.
    pub reason: StopReason,
    /// Training time in seconds.
    pub wall_seconds: f64,
}

impl<'o, T: Trainer> Executor<'o, T> {
    /// An executor for `trainer` with stopping rule `stop`.
    pub fn new(trainer: T, stop: StopRule) -> Self {
        Self { trainer, stop, observers: Vec::new() }
    }

    /// Adds an observer; they are called in the order added.
    pub fn add_observer(mut self, observer: &'o mut dyn Observer) -> Self {
        self.observers.push(observer);
        self
    }

    /// Runs to the stopping rule. A failing iteration or observer stops the
    /// run with its error; what observers already wrote stays written.
    pub fn run(mut self) -> Result<RunOutcome<T>> {
        self.stop.validate("stop")?;
        let start = Instant::now();
        for o in &mut self.observers {
            o.observe_init(self.stop.max_iterations)?;
        }
        let mut records = Vec::new();
        let mut calm = 0;
        let mut reason = StopReason::MaxIterations;
        while self.trainer.iteration() < self.stop.max_iterations {
            let record = self.trainer.next_iter(start.elapsed().as_secs_f64())?;
            for o in &mut self.observers {
                o.observe_iter(&record)?;
            }
            let converged = match self.stop.tolerance {
                Some(tol) if record.update_size <= tol => {
                    calm += 1;
                    calm >= self.stop.window
                }
                _ => {
                    calm = 0;
                    false
                }
            };
            records.push(record);
            if converged {
                reason = StopReason::Converged;
                break;
            }
        }
        for o in &mut self.observers {
            o.observe_final(reason, &records)?;
        }
        Ok(RunOutcome { trainer: self.trainer, records, reason, wall_seconds: start.elapsed().as_secs_f64() })
    }
}
