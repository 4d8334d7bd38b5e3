//! The error type of the trainers.

use ccrl_core::error::{ConfigError, ConfigErrorKind};
use thiserror::Error;

/// What can stop a trainer.
#[derive(Debug, Error)]
pub enum Error {
    /// Invalid input found by the core crate.
    #[error(transparent)]
    Core(#[from] ccrl_core::Error),
    /// A setting was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Training diverged: a quantity became NaN or infinite.
    #[error("training diverged at iteration {iteration}: {quantity} is not finite")]
    Diverged {
        /// The iteration at which it happened.
        iteration: u64,
        /// Which quantity.
        quantity: String,
    },
    /// An observer failed (for example, it could not write its file).
    #[error("observer failed: {0}")]
    Observer(String),
    /// A checkpoint could not be saved; the previous one is kept.
    #[error("checkpoint failed: {0}")]
    Checkpoint(String),
}

impl Error {
    /// A setting at `field` outside its allowed range.
    pub fn out_of_range(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::kind(field, ConfigErrorKind::OutOfRange(message.into()))
    }

    /// A setting at `field` that disagrees with another setting, the plant
    /// or a checkpoint.
    pub fn mismatch(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::kind(field, ConfigErrorKind::Mismatch(message.into()))
    }

    /// Something the setting at `field` needs is not there.
    pub fn missing(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::kind(field, ConfigErrorKind::Missing(message.into()))
    }

    /// The setting at `field` asks for something the method does not do.
    pub fn unsupported(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::kind(field, ConfigErrorKind::Unsupported(message.into()))
    }

    fn kind(field: impl Into<String>, kind: ConfigErrorKind) -> Self {
        Error::Config(ConfigError::new(field, kind))
    }
}

/// Result with the trainers' [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
