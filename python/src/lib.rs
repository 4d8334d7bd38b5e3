//! The `ccrl._ccrl` extension module: ccrl's experiments, training, trained
//! policies, evaluation and plants, bound for Python. The Python package
//! `ccrl` wraps it (gymnasium classes, run folders); every computation
//! happens here, in the library crates, with the GIL released for training
//! and batched work.

mod arrays;
mod callable_policy;
mod env_core;
mod errors;
mod evaluation;
mod experiment;
mod policy;
mod training;

use pyo3::prelude::*;

/// The extension module.
#[pymodule]
fn _ccrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CcrlError", m.py().get_type::<errors::CcrlError>())?;
    m.add_class::<experiment::Experiment>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<evaluation::Evaluation>()?;
    m.add_class::<env_core::EnvCore>()?;
    m.add_function(wrap_pyfunction!(training::train_into, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::evaluate, m)?)?;
    Ok(())
}
