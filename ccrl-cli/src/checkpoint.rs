//! `checkpoint.json`: the full training state, saved atomically every few
//! iterations and at the end, from which `run --resume` continues a run
//! exactly.
//!
//! The state is the method's own ([`SavedState`]), filed under its kind
//! (`{"Ccac": ...}`), so a checkpoint of one trainer is never read as
//! another's. [`CheckpointHeader`] reads what every checkpoint shares
//! without knowing the method.

use crate::files::write_json;
use anyhow::{Context, Result};
use ccrl_algos::executor::Checkpoint;
use ccrl_algos::method::{MethodTrainer, SavedState};
use ccrl_algos::record::IterationRecord;
use serde::de::{self, IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

/// Version of the checkpoint layout; bumped on incompatible changes.
pub const FORMAT: u32 = 2;

/// What a checkpoint file holds, with the trainer state of type `St`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, bound = "St: SavedState")]
pub struct CheckpointData<St> {
    /// [`FORMAT`] of the writer.
    pub format: u32,
    /// Name of the experiment it belongs to.
    pub experiment: String,
    /// Seed of the run.
    pub seed: u64,
    /// Training time spent up to this checkpoint, s.
    pub elapsed_seconds: f64,
    /// Trainer state.
    pub state: Tagged<St>,
    /// Every iteration's record so far.
    pub records: Vec<IterationRecord>,
}

/// A trainer state filed under its [`SavedState::KIND`].
#[derive(Debug, Clone, PartialEq)]
pub struct Tagged<St>(pub St);

impl<St: SavedState> Serialize for Tagged<St> {
    fn serialize<Z: Serializer>(&self, serializer: Z) -> std::result::Result<Z::Ok, Z::Error> {
        serializer.serialize_newtype_variant("TrainerState", 0, St::KIND, &self.0)
    }
}

impl<'de, St: SavedState> Deserialize<'de> for Tagged<St> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        deserializer.deserialize_map(TaggedVisitor(PhantomData))
    }
}

struct TaggedVisitor<St>(PhantomData<St>);

impl<'de, St: SavedState> Visitor<'de> for TaggedVisitor<St> {
    type Value = Tagged<St>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "a trainer state filed under its kind ({:?})", St::KIND)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Tagged<St>, A::Error> {
        let kind: String = map.next_key()?.ok_or_else(|| de::Error::custom("the trainer state is empty"))?;
        if kind != St::KIND {
            return Err(de::Error::custom(format!(
                "checkpoint was written by another algorithm ({kind}) than the experiment's ({})",
                St::KIND
            )));
        }
        let state = map.next_value()?;
        if map.next_key::<IgnoredAny>()?.is_some() {
            return Err(de::Error::custom("the trainer state holds more than one kind"));
        }
        Ok(Tagged(state))
    }
}

/// What every checkpoint holds, whatever its method.
#[derive(Debug, Clone, Deserialize)]
pub struct CheckpointHeader {
    /// [`FORMAT`] of the writer.
    pub format: u32,
    /// Name of the experiment it belongs to.
    pub experiment: String,
    /// Seed of the run.
    pub seed: u64,
    records: Vec<IgnoredAny>,
}

impl CheckpointHeader {
    /// Iterations it holds.
    pub fn iteration(&self) -> u64 {
        self.records.len() as u64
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

impl<T: MethodTrainer> Checkpoint<T> for CheckpointFile {
    fn save(&mut self, trainer: &T, records: &[IterationRecord], elapsed_seconds: f64) -> ccrl_algos::Result<()> {
        let data = CheckpointData {
            format: FORMAT,
            experiment: self.experiment.clone(),
            seed: self.seed,
            elapsed_seconds,
            state: Tagged(trainer.saved_state()),
            records: records.to_vec(),
        };
        write_json(&self.path, &data)
            .map_err(|e| ccrl_algos::Error::Checkpoint(format!("{}: {e:#}", self.path.display())))
    }
}

/// Reads what every checkpoint shares; an old format, a truncated or a
/// corrupted file is an error naming it.
pub fn load_header(path: &Path) -> Result<CheckpointHeader> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    header_of(&text, path)
}

fn header_of(text: &str, path: &Path) -> Result<CheckpointHeader> {
    #[derive(Deserialize)]
    struct Format {
        format: u32,
    }
    // The format first, so an old checkpoint gets its own message.
    if let Ok(Format { format }) = serde_json::from_str::<Format>(text) {
        if format != FORMAT {
            anyhow::bail!(
                "{}: checkpoint format {format} is not supported (expected {FORMAT}): it was written by another version of ccrl; run the experiment again with --force",
                path.display()
            );
        }
    }
    serde_json::from_str(text)
        .with_context(|| format!("{} is not a valid checkpoint (truncated or corrupted?)", path.display()))
}

/// Reads a checkpoint whose trainer state is of type `St`.
pub fn load<St: SavedState>(path: &Path) -> Result<CheckpointData<St>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    header_of(&text, path)?;
    let data: CheckpointData<St> = serde_json::from_str(&text)
        .with_context(|| format!("{} does not hold a checkpoint of this experiment's method", path.display()))?;
    if data.records.len() as u64 != data.state.0.iteration() {
        anyhow::bail!(
            "{}: holds {} records for {} iterations (corrupted?)",
            path.display(),
            data.records.len(),
            data.state.0.iteration()
        );
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_algos::method::SavedState;
    use serde::{Deserialize, Serialize};

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Counter {
        iteration: u64,
    }

    impl SavedState for Counter {
        const KIND: &'static str = "Counter";
        fn iteration(&self) -> u64 {
            self.iteration
        }
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Other {
        iteration: u64,
    }

    impl SavedState for Other {
        const KIND: &'static str = "Other";
        fn iteration(&self) -> u64 {
            self.iteration
        }
    }

    #[test]
    fn a_state_is_filed_under_its_kind_and_read_only_as_that_kind() {
        let text = serde_json::to_string(&Tagged(Counter { iteration: 3 })).unwrap();
        assert_eq!(text, r#"{"Counter":{"iteration":3}}"#);
        let back: Tagged<Counter> = serde_json::from_str(&text).unwrap();
        assert_eq!(back.0.iteration, 3);
        let err = serde_json::from_str::<Tagged<Other>>(&text).unwrap_err().to_string();
        assert!(err.contains("another algorithm (Counter) than the experiment's (Other)"), "{err}");
        assert!(serde_json::from_str::<Tagged<Counter>>("{}").is_err());
    }
}
