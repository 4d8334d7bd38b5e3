//! The error type of the trainers.

use thiserror::Error;

/// What can stop a trainer.
#[derive(Debug, Error)]
pub enum Error {
    /// Invalid input found by the core crate.
    #[error(transparent)]
    Core(#[from] ccrl_core::Error),
    /// A configuration value is out of range.
    #[error("{field}: {message}")]
    Config {
        /// The offending field, as the experiment file names it.
        field: String,
        /// Why it is rejected.
        message: String,
    },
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
    /// Shorthand for [`Error::Config`].
    pub fn config(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Config { field: field.into(), message: message.into() }
    }
}

/// Result with the trainers' [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
