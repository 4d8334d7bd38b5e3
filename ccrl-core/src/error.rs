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
    /// A setting was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A computed quantity became NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which quantity diverged.
        what: String,
    },
}

impl Error {
    /// A setting at `field` outside its allowed range; `message` says the
    /// range and the value.
    pub fn out_of_range(field: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::new(field, ConfigErrorKind::OutOfRange(message.into())).into()
    }

    /// A setting at `field` that disagrees with another setting, the plant
    /// or a checkpoint.
    pub fn mismatch(field: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::new(field, ConfigErrorKind::Mismatch(message.into())).into()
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

/// A rejected setting: where it sits and what is wrong with it. Both
/// library crates report bad settings with it, and the CLI prefixes the
/// part of the experiment file it came from ([`ConfigError::within`]).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{field}: {kind}")]
pub struct ConfigError {
    /// The setting's path, as an experiment file names it
    /// (`algorithm.multiplier.kp`).
    pub field: String,
    /// What is wrong.
    pub kind: ConfigErrorKind,
}

/// What is wrong with a setting.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigErrorKind {
    /// Outside its allowed range; the message gives the range and the value.
    #[error("{0}")]
    OutOfRange(String),
    /// Disagrees with another setting, the plant or a checkpoint.
    #[error("{0}")]
    Mismatch(String),
    /// Something the setting needs is not there.
    #[error("{0}")]
    Missing(String),
    /// Asks for something the method does not do.
    #[error("{0}")]
    Unsupported(String),
}

impl ConfigError {
    /// The error at `field`.
    pub fn new(field: impl Into<String>, kind: ConfigErrorKind) -> Self {
        Self { field: field.into(), kind }
    }

    /// The same error with its path inside `parent` (`parent.field`).
    pub fn within(self, parent: &str) -> Self {
        let field = match (parent.is_empty(), self.field.is_empty()) {
            (true, _) => self.field,
            (false, true) => parent.to_string(),
            (false, false) => format!("{parent}.{}", self.field),
        };
        Self { field, ..self }
    }
}

/// Result with the core [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_error_reads_as_its_path_and_message() {
        let e = ConfigError::new("kp", ConfigErrorKind::OutOfRange("must be non-negative, got -1".into()));
        let e = e.within("multiplier").within("algorithm");
        assert_eq!(e.field, "algorithm.multiplier.kp");
        assert_eq!(Error::from(e).to_string(), "algorithm.multiplier.kp: must be non-negative, got -1");
        assert_eq!(ConfigError::new("", ConfigErrorKind::Missing("x".into())).within("policy").field, "policy");
    }
}
