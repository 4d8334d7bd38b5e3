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
            return Err(Error::out_of_range(format!("{field}.max_iterations"), "must be at least 1"));
        }
        if let Some(t) = self.tolerance {
            if !(t.is_finite() && t >= 0.0) {
                return Err(Error::out_of_range(format!("{field}.tolerance"), "must be non-negative"));
            }
        }
        if self.window == 0 {
            return Err(Error::out_of_range(format!("{field}.window"), "must be at least 1"));
        }
        Ok(())
    }
}

/// Saves a trainer's full state so a run can continue after a crash.
pub trait Checkpoint<T> {
    /// Persists `trainer` with the records so far and the training time
    /// spent; must leave either the previous checkpoint or the new one
    /// complete, never a half-written file.
    fn save(&mut self, trainer: &T, records: &[IterationRecord], elapsed_seconds: f64) -> Result<()>;
}

/// Runs a trainer with observers.
pub struct Executor<'o, T: Trainer> {
    trainer: T,
    stop: StopRule,
    observers: Vec<&'o mut dyn Observer>,
    checkpoint: Option<(u64, &'o mut dyn Checkpoint<T>)>,
    prior_records: Vec<IterationRecord>,
    prior_seconds: f64,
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
        Self { trainer, stop, observers: Vec::new(), checkpoint: None, prior_records: Vec::new(), prior_seconds: 0.0 }
    }

    /// Saves a checkpoint every `every` iterations and at the end.
    pub fn checkpointing(mut self, every: u64, saver: &'o mut dyn Checkpoint<T>) -> Self {
        self.checkpoint = Some((every.max(1), saver));
        self
    }

    /// Continues a run whose trainer was restored from a checkpoint: the
    /// records and training time before it count as part of this run.
    pub fn resume(mut self, records: Vec<IterationRecord>, elapsed_seconds: f64) -> Self {
        self.prior_records = records;
        self.prior_seconds = elapsed_seconds;
        self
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
        let offset = self.prior_seconds;
        for o in &mut self.observers {
            o.observe_init(self.stop.max_iterations)?;
        }
        let mut records = std::mem::take(&mut self.prior_records);
        // The convergence window continues across a resume.
        let mut calm = match self.stop.tolerance {
            Some(tol) => records.iter().rev().take_while(|r| r.update_size <= tol).count() as u64,
            None => 0,
        };
        let mut reason = StopReason::MaxIterations;
        if calm >= self.stop.window {
            reason = StopReason::Converged;
        }
        // Observers see a resumed run whole, as if it had not stopped.
        for r in &records {
            for o in &mut self.observers {
                o.observe_iter(r)?;
            }
        }
        while reason != StopReason::Converged && self.trainer.iteration() < self.stop.max_iterations {
            let mut record = self.trainer.next_iter()?;
            record.wall_seconds = offset + start.elapsed().as_secs_f64();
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
            }
            if let Some((every, saver)) = self.checkpoint.as_mut() {
                if self.trainer.iteration().is_multiple_of(*every) || reason == StopReason::Converged {
                    saver.save(&self.trainer, &records, offset + start.elapsed().as_secs_f64())?;
                }
            }
        }
        let wall_seconds = offset + start.elapsed().as_secs_f64();
        if let Some((_, saver)) = self.checkpoint.as_mut() {
            saver.save(&self.trainer, &records, wall_seconds)?;
        }
        for o in &mut self.observers {
            o.observe_final(reason, &records)?;
        }
        Ok(RunOutcome { trainer: self.trainer, records, reason, wall_seconds })
    }
}
