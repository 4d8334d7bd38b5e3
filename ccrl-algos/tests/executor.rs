//! The executor's loop: stopping rules, checkpoints and failures.

use ccrl_algos::executor::{Checkpoint, Executor, StopRule};
use ccrl_algos::observer::{Observer, StopReason};
use ccrl_algos::record::IterationRecord;
use ccrl_algos::trainer::Trainer;
use ccrl_algos::{Error, Result};

/// A trainer whose update shrinks geometrically and which can be told to
/// diverge at a given iteration.
struct Scripted {
    k: u64,
    diverge_at: Option<u64>,
}

impl Trainer for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }
    fn iteration(&self) -> u64 {
        self.k
    }
    fn next_iter(&mut self) -> Result<IterationRecord> {
        if Some(self.k) == self.diverge_at {
            return Err(Error::Diverged { iteration: self.k, quantity: "actor gradient".into() });
        }
        let r = IterationRecord {
            iteration: self.k,
            wall_seconds: 0.0,
            safe_probability: 0.9,
            reward_objective: 1.0,
            constraint_objective: 0.1,
            values: ccrl_algos::record::named(&[("penalty_weight", 0.0)]),
            update_size: 0.5f64.powi(self.k as i32),
        };
        self.k += 1;
        Ok(r)
    }
}

#[derive(Default)]
struct Saves(Vec<u64>);

impl Checkpoint<Scripted> for Saves {
    fn save(&mut self, trainer: &Scripted, records: &[IterationRecord], _elapsed: f64) -> Result<()> {
        assert_eq!(records.len() as u64, trainer.k);
        self.0.push(trainer.k);
        Ok(())
    }
}

#[derive(Default)]
struct Count(u64, Option<StopReason>);

impl Observer for Count {
    fn observe_iter(&mut self, _: &IterationRecord) -> Result<()> {
        self.0 += 1;
        Ok(())
    }
    fn observe_final(&mut self, reason: StopReason, _: &[IterationRecord]) -> Result<()> {
        self.1 = Some(reason);
        Ok(())
    }
}

#[test]
fn budget_checkpoints_and_observers() {
    let (mut saves, mut count) = (Saves::default(), Count::default());
    let out = Executor::new(Scripted { k: 0, diverge_at: None }, StopRule::iterations(12))
        .add_observer(&mut count)
        .checkpointing(5, &mut saves)
        .run()
        .unwrap();
    assert_eq!(out.records.len(), 12);
    assert_eq!(out.reason, StopReason::MaxIterations);
    assert_eq!(saves.0, vec![5, 10, 12]);
    assert_eq!(count.0, 12);
    assert_eq!(count.1, Some(StopReason::MaxIterations));
}

#[test]
fn divergence_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let mut saves = Saves::default();
    let err = Executor::new(Scripted { k: 0, diverge_at: Some(7) }, StopRule::iterations(100))
        .checkpointing(5, &mut saves)
        .run()
        .err()
        .expect("the run diverges");
    assert_eq!(err.to_string(), "training diverged at iteration 7: actor gradient is not finite");
    assert_eq!(saves.0, vec![5], "no checkpoint after the last good one");
}

#[test]
fn tolerance_stops_once_updates_stay_small() {
    // update_size = 0.5^k is at most 1e-3 from k = 10 on; a window of 3
    // fires after iteration 12.
    let rule = StopRule { max_iterations: 100, tolerance: Some(1e-3), window: 3 };
    let out = Executor::new(Scripted { k: 0, diverge_at: None }, rule.clone()).run().unwrap();
    assert_eq!(out.reason, StopReason::Converged);
    assert_eq!(out.records.len(), 13);
    // Resuming mid-window carries the window over.
    let first = Executor::new(Scripted { k: 0, diverge_at: None }, StopRule { max_iterations: 11, ..rule.clone() })
        .run()
        .unwrap();
    let resumed = Executor::new(Scripted { k: 11, diverge_at: None }, rule)
        .resume(first.records, first.wall_seconds)
        .run()
        .unwrap();
    assert_eq!(resumed.reason, StopReason::Converged);
    assert_eq!(resumed.records.len(), 13);
}
