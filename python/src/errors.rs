//! How library errors reach Python: the message the CLI prints after
//! `error: `, as `ccrl.CcrlError` (a `ValueError`), or `FileNotFoundError`
//! when a file or folder is missing.

use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::{create_exception, PyErr};

create_exception!(
    _ccrl,
    CcrlError,
    PyValueError,
    "An error of ccrl itself: a bad experiment, a run folder that does not fit, a failed training."
);

/// The Python exception for a library error, with the CLI's message.
pub fn to_py(e: anyhow::Error) -> PyErr {
    let message = format!("{e:#}");
    let missing = e
        .chain()
        .any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::NotFound));
    if missing {
        PyFileNotFoundError::new_err(message)
    } else {
        CcrlError::new_err(message)
    }
}

/// [`to_py`] for the core crate's errors.
pub fn core_to_py(e: ccrl_core::Error) -> PyErr {
    CcrlError::new_err(e.to_string())
}
