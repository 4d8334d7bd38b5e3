//! The error type of the core crate.

use thiserror::Error;

/// Everything that can go wrong in `ccrl-core` on bad input.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A dimension did not match what the other parts expect.
    #[error("{what}: expected dimension {expected}, got {got}")]
    Dimension {
        /// Which quantity has the wrong size.
        what: String,
        /// The size the other parts need.
        expected: usize,
        /// The size that was given.
        got: usize,
    },
    /// A numeric setting was outside its allowed range.
    #[error("{what}: {message}")]
    Invalid {
        /// Which setting is wrong.
        what: String,
        /// Why it is rejected.
        message: String,
    },
    /// A computed quantity became NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which quantity diverged.
        what: String,
    },
}

impl Error {
    /// Shorthand for an [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid { what: what.into(), message: message.into() }
    }

    /// Shorthand for an [`Error::Dimension`], or `Ok` when the sizes agree.
    pub fn check_dim(what: impl Into<String>, expected: usize, got: usize) -> Result<()> {
        if expected == got {
            Ok(())
        } else {
            Err(Error::Dimension { what: what.into(), expected, got })
        }
    }
}

/// Result with the core [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
