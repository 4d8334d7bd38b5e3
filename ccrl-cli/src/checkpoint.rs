//! `checkpoint.json`: the full training state, saved atomically every few
//! iterations and at the end, from which `run --resume` continues a run
//! exactly.

use crate::files::write_json;
use anyhow::{Context, Result};
use ccrl_algos::ccac::{Ccac, CcacState};
use ccrl_algos::executor::Checkpoint;
use ccrl_algos::mfpd::{Mfpd, MfpdState};
use ccrl_algos::record::IterationRecord;
use ccrl_algos::trainer::Trainer;
use ccrl_core::policy::Actor;
use ccrl_core::simulator::Simulator;
use ccrl_core::System;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the checkpoint layout; bumped on incompatible changes.
pub const FORMAT: u32 = 2;

/// What a checkpoint file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointData {
    /// [`FORMAT`] of the writer.
    pub format: u32,
    /// Name of the experiment it belongs to.
    pub experiment: String,
    /// Seed of the run.
    pub seed: u64,
    /// Training time spent up to this checkpoint, s.
    pub elapsed_seconds: f64,
    /// Trainer state.
    pub state: TrainerState,
    /// Every iteration's record so far.
    pub records: Vec<IterationRecord>,
}

/// The state of any trainer the CLI runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrainerState {
    /// CCAC or FWP.
    Ccac(CcacState),
    /// MF-PD.
    Mfpd(MfpdState),
}

impl TrainerState {
    /// Iterations done.
    pub fn iteration(&self) -> u64 {
        match self {
            TrainerState::Ccac(s) => s.iteration,
            TrainerState::Mfpd(s) => s.iteration,
        }
    }
}

/// What the CLI needs of a trainer beyond [`Trainer`]: its state for
/// checkpoints, the policy to evaluate, and the other networks to save.
pub trait Saveable: Trainer {
    /// The full state.
    fn saved_state(&self) -> TrainerState;
    /// The deterministic policy that is evaluated.
    fn policy(&self) -> &Actor;
    /// Other networks worth saving, as (file name, JSON).
    fn extras(&self) -> Result<Vec<(&'static str, String)>>;
}

impl<S: System> Saveable for Ccac<'_, S> {
    fn saved_state(&self) -> TrainerState {
        TrainerState::Ccac(self.state())
    }
    fn policy(&self) -> &Actor {
        self.actor()
    }
    fn extras(&self) -> Result<Vec<(&'static str, String)>> {
        Ok(vec![("critic.json", serde_json::to_string_pretty(self.critic())?)])
    }
}

impl<P: Simulator> Saveable for Mfpd<'_, P> {
    fn saved_state(&self) -> TrainerState {
        TrainerState::Mfpd(self.state().clone())
    }
    fn policy(&self) -> &Actor {
        self.actor()
    }
    fn extras(&self) -> Result<Vec<(&'static str, String)>> {
        let st = self.state();
        Ok(vec![
            ("reward_value.json", serde_json::to_string_pretty(&st.reward_value)?),
            ("cost_value.json", serde_json::to_string_pretty(&st.cost_value)?),
        ])
    }
}

/// Writes checkpoints to one file.
pub struct CheckpointFile {
    path: PathBuf,
    experiment: String,
    seed: u64,
}

impl CheckpointFile {
    /// Checkpoints of experiment `experiment` at `path`.
    pub fn new(path: &Path, experiment: &str, seed: u64) -> Self {
        Self { path: path.to_path_buf(), experiment: experiment.into(), seed }
    }
}

impl<T: Saveable> Checkpoint<T> for CheckpointFile {
    fn save(&mut self, trainer: &T, records: &[IterationRecord], elapsed_seconds: f64) -> ccrl_algos::Result<()> {
        let data = CheckpointData {
            format: FORMAT,
            experiment: self.experiment.clone(),
            seed: self.seed,
            elapsed_seconds,
            state: trainer.saved_state(),
            records: records.to_vec(),
        };
        write_json(&self.path, &data)
            .map_err(|e| ccrl_algos::Error::Observer(format!("checkpoint {}: {e:#}", self.path.display())))
    }
}

/// Reads a checkpoint; a truncated or corrupted file is an error naming it.
pub fn load(path: &Path) -> Result<CheckpointData> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    #[derive(Deserialize)]
    struct Format {
        format: u32,
    }
    // The format first, so an old checkpoint gets its own message.
    if let Ok(Format { format }) = serde_json::from_str::<Format>(&text) {
        if format != FORMAT {
            anyhow::bail!(
                "{}: checkpoint format {format} is not supported (expected {FORMAT}): it was written by another version of ccrl; run the experiment again with --force",
                path.display()
            );
        }
    }
    let data: CheckpointData = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid checkpoint (truncated or corrupted?)", path.display()))?;
    if data.records.len() as u64 != data.state.iteration() {
        anyhow::bail!(
            "{}: holds {} records for {} iterations (corrupted?)",
            path.display(),
            data.records.len(),
            data.state.iteration()
        );
    }
    Ok(data)
}
