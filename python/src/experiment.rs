//! `ccrl.Experiment`: an experiment file, read and validated exactly as the
//! CLI reads it.

use crate::errors::to_py;
use ccrl_cli::config::ExperimentConfig;
use ccrl_cli::pipeline::PlantCommands;
use pyo3::prelude::*;
use std::path::PathBuf;

/// An experiment: plant, initial distribution, method, evaluation, seed.
#[pyclass(module = "ccrl._ccrl", frozen)]
#[derive(Clone)]
pub struct Experiment {
    /// The validated experiment.
    pub config: ExperimentConfig,
}

impl Experiment {
    /// The experiment's built plant.
    pub fn plant(&self) -> PyResult<&dyn PlantCommands> {
        self.config.system.commands().map_err(crate::errors::core_to_py)
    }
}

#[pymethods]
impl Experiment {
    /// Reads and validates the experiment file at `path`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self { config: ExperimentConfig::load(&path).map_err(to_py)? })
    }

    /// Parses and validates RON text; `origin` names it in messages.
    #[staticmethod]
    #[pyo3(signature = (text, origin = "<string>"))]
    fn from_str(text: &str, origin: &str) -> PyResult<Self> {
        Ok(Self { config: ExperimentConfig::parse(text, origin).map_err(to_py)? })
    }

    /// The experiment's name.
    #[getter]
    fn name(&self) -> &str {
        &self.config.name
    }

    /// The seed of every random stream.
    #[getter]
    fn seed(&self) -> u64 {
        self.config.seed
    }

    /// The method's name as reports show it.
    #[getter]
    fn algorithm(&self) -> String {
        self.config.algorithm.name()
    }

    /// Steps of the joint chance constraint that evaluation checks.
    #[getter]
    fn horizon(&self) -> usize {
        self.config.evaluation.horizon.unwrap_or(self.config.algorithm.horizon())
    }

    /// `delta` of the chance constraint.
    #[getter]
    fn delta(&self) -> f64 {
        self.config.algorithm.delta()
    }

    /// Discount factor.
    #[getter]
    fn gamma(&self) -> f64 {
        self.config.algorithm.gamma()
    }

    /// Dimension of the plant's state.
    #[getter]
    fn state_dim(&self) -> PyResult<usize> {
        Ok(self.plant()?.state_dim())
    }

    /// Dimension of the plant's action.
    #[getter]
    fn action_dim(&self) -> PyResult<usize> {
        Ok(self.plant()?.action_dim())
    }

    /// The same experiment with another seed.
    fn with_seed(&self, seed: u64) -> Self {
        let mut config = self.config.clone();
        config.seed = seed;
        Self { config }
    }

    /// The experiment as RON text, defaults filled in (what a run saves).
    fn to_ron(&self) -> PyResult<String> {
        self.config.to_ron().map_err(to_py)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.config == other.config
    }

    fn __repr__(&self) -> String {
        format!(
            "Experiment(name={:?}, system={:?}, algorithm={:?})",
            self.config.name,
            self.config.system.name(),
            self.algorithm()
        )
    }
}
