//! `ccrl.train`: the CLI's `run` on an experiment from Python, writing the
//! same run folder.

use crate::errors::to_py;
use crate::experiment::Experiment;
use pyo3::prelude::*;
use std::path::PathBuf;

/// Trains `experiment` (or evaluates an online controller) into `out`,
/// with the GIL released; `force` overwrites a folder holding a run.
#[pyfunction]
#[pyo3(signature = (experiment, out, progress = true, force = false))]
pub fn train_into(py: Python<'_>, experiment: &Experiment, out: PathBuf, progress: bool, force: bool) -> PyResult<()> {
    ccrl_cli::progress::set_shown(progress);
    let config = experiment.config.clone();
    py.detach(move || ccrl_cli::run::run_config(&config, Some(out), force)).map_err(to_py)
}
