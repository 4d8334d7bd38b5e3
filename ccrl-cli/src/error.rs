//! The CLI's errors: which failures are the user's input, and the exit
//! code each kind ends the process with.

use std::process::ExitCode;

/// Exit code of an error in the user's input (a bad file, flag or folder).
pub const EXIT_INPUT: u8 = 2;

/// Marks an error caused by the user's input (exit code [`EXIT_INPUT`]).
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct InputError(pub anyhow::Error);

/// Prints `error` and gives the exit code of its kind: [`EXIT_INPUT`] for
/// an [`InputError`] anywhere in its chain, 1 otherwise.
pub fn report(error: &anyhow::Error) -> ExitCode {
    eprintln!("error: {error:#}");
    if error.chain().any(|e| e.downcast_ref::<InputError>().is_some()) {
        ExitCode::from(EXIT_INPUT)
    } else {
        ExitCode::FAILURE
    }
}
