//! `ccrl.Policy`: a trained network loaded from a run folder, called on one
//! observation or a batch from Python.

use crate::arrays::{float64_array, read_rows, to_column_major, to_row_major, RowCount};
use crate::errors::{to_py, CcrlError};
use crate::experiment::Experiment;
use ccrl_cli::config::{AlgorithmConfig, ExperimentConfig};
use ccrl_core::policy::{Actor, ActorScratch, Policy as _};
use faer::MatRef;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use rayon::prelude::*;
use std::path::PathBuf;

/// Rows one network pass takes at most: bounds the tape's memory whatever
/// the batch.
const MAX_PASS_ROWS: usize = 16_384;
/// Batches at least this large are split over the threads.
const PARALLEL_ROWS: usize = 2_048;

/// A trained policy network `a = pi(s)`, squashed into the action bounds.
#[pyclass(module = "ccrl._ccrl")]
pub struct Policy {
    /// The network.
    pub actor: Actor,
    /// The experiment the run was trained on.
    pub experiment: Experiment,
    dir: PathBuf,
    /// Per-pass buffers with the rows each holds.
    scratches: Vec<(usize, ActorScratch)>,
    rows: Vec<f64>,
    cols: Vec<f64>,
    actions: Vec<f64>,
}

/// Loads the trained network of the run folder `run_dir`.
#[pyfunction]
pub fn load_policy(run_dir: PathBuf) -> PyResult<Policy> {
    if !run_dir.is_dir() {
        return Err(PyFileNotFoundError::new_err(format!("run folder {} does not exist", run_dir.display())));
    }
    let config = ExperimentConfig::load(&run_dir.join("experiment.ron")).map_err(to_py)?;
    if !matches!(config.algorithm, AlgorithmConfig::Ccac(_) | AlgorithmConfig::Mfpd(_)) {
        return Err(CcrlError::new_err(format!(
            "{}: {} is deployed as an online controller, not a network alone; load_policy loads the networks of CCAC, FWP and MF-PD (evaluate the run with `ccrl-cli eval`)",
            run_dir.display(),
            config.algorithm.name()
        )));
    }
    let actor = ccrl_cli::controller::load_actor(&run_dir, &config).map_err(to_py)?.expect("trained methods");
    Ok(Policy::new(actor, Experiment { config }, run_dir))
}

impl Policy {
    fn new(actor: Actor, experiment: Experiment, dir: PathBuf) -> Self {
        let scratches = vec![(1, actor.scratch(1))];
        Self { actor, experiment, dir, scratches, rows: Vec::new(), cols: Vec::new(), actions: Vec::new() }
    }

    /// Actions of the column-major batch `self.cols` into `self.actions`,
    /// in passes of at most [`MAX_PASS_ROWS`] rows, on every thread when the
    /// batch is large.
    fn act_columns(&mut self, rows: usize) {
        let (n, m) = (self.actor.state_dim(), self.actor.action_dim());
        let parts = if rows >= PARALLEL_ROWS { rayon::current_num_threads().max(1) } else { 1 };
        let pass = rows.div_ceil(parts).min(MAX_PASS_ROWS);
        let passes = rows.div_ceil(pass);
        while self.scratches.len() < passes {
            self.scratches.push((0, self.actor.scratch(0)));
        }
        self.actions.resize(rows * m, 0.0);
        let actor = &self.actor;
        let cols = &self.cols;
        let per_pass: Vec<(usize, Vec<f64>)> = self.scratches[..passes]
            .par_iter_mut()
            .enumerate()
            .map(|(p, (capacity, scratch))| {
                let first = p * pass;
                let len = pass.min(rows - first);
                // A pass reads its rows out of every column of the batch.
                let mut x = vec![0.0; len * n];
                for j in 0..n {
                    x[j * len..(j + 1) * len].copy_from_slice(&cols[j * rows + first..j * rows + first + len]);
                }
                if *capacity < len {
                    *scratch = actor.scratch(pass);
                    *capacity = pass;
                }
                let mut a = vec![0.0; len * m];
                actor.act_batch(MatRef::from_column_major_slice(&x, len, n), &mut a, scratch);
                (first, a)
            })
            .collect();
        for (first, a) in per_pass {
            let len = a.len() / m;
            for k in 0..m {
                self.actions[k * rows + first..k * rows + first + len].copy_from_slice(&a[k * len..(k + 1) * len]);
            }
        }
    }
}

#[pymethods]
impl Policy {
    /// The actions for `obs`, one observation `(n,)` or a batch `(B, n)` of
    /// float64: an array `(m,)` or `(B, m)`.
    fn __call__<'py>(&mut self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (n, m) = (self.actor.state_dim(), self.actor.action_dim());
        let (rows, single) = read_rows(&float64_array(obs, "obs")?, "obs", n, RowCount::Any, &mut self.rows)?;
        if single {
            self.actions.resize(m, 0.0);
            ccrl_core::policy::Policy::act_one(
                &self.actor,
                &self.rows,
                &mut self.actions[..m],
                &mut self.scratches[0].1,
            );
            return Ok(PyArray1::from_slice(py, &self.actions[..m]).into_any());
        }
        to_column_major(&self.rows, rows, n, &mut self.cols);
        py.detach(|| self.act_columns(rows));
        let out = PyArray2::<f64>::zeros(py, [rows, m], false);
        {
            let mut w = out.readwrite();
            to_row_major(&self.actions[..rows * m], rows, m, w.as_slice_mut().expect("a new array is contiguous"));
        }
        Ok(out.into_any())
    }

    /// Dimension of the observation (the plant's state).
    #[getter]
    fn state_dim(&self) -> usize {
        self.actor.state_dim()
    }

    /// Dimension of the action.
    #[getter]
    fn action_dim(&self) -> usize {
        self.actor.action_dim()
    }

    /// The lower action bounds.
    #[getter]
    fn action_low<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.actor.bounds.low())
    }

    /// The upper action bounds.
    #[getter]
    fn action_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.actor.bounds.high())
    }

    /// The experiment the policy was trained on.
    #[getter]
    fn experiment(&self) -> Experiment {
        self.experiment.clone()
    }

    /// The run folder it was loaded from.
    #[getter]
    fn run_dir(&self) -> PathBuf {
        self.dir.clone()
    }

    fn __repr__(&self) -> String {
        format!("Policy(run_dir={:?}, state_dim={}, action_dim={})", self.dir, self.state_dim(), self.action_dim())
    }
}
