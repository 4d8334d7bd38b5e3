//! `ccrl.Policy`: a trained network loaded from a run folder, called on one
//! observation or a batch from Python.

use crate::arrays::{float64_array, read_rows, to_column_major, to_row_major, RowCount};
use crate::errors::{to_py, CcrlError};
use crate::experiment::Experiment;
use ccrl_cli::config::ExperimentConfig;
use ccrl_core::mlp::MlpTape;
use ccrl_core::policy::{Actor, ActorScratch, Policy as _};
use faer::MatRef;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use rayon::prelude::*;
use std::path::PathBuf;

/// Rows of one network pass: the tape of a pass this size stays in cache,
/// which makes large batches several times faster than one pass of all rows.
const PASS_ROWS: usize = 256;
/// Batches at least this large are split over the threads.
const PARALLEL_ROWS: usize = 2_048;

/// The buffers one thread uses for its share of a batch.
struct Part {
    scratch: ActorScratch,
    /// One pass's states, column-major.
    x: Vec<f64>,
    /// One pass's actions, column-major.
    a: Vec<f64>,
    /// The part's actions, column-major over its rows.
    out: Vec<f64>,
    /// One single-precision pass's states and tape (made on first use).
    x32: Vec<f32>,
    tape32: Option<MlpTape<f32>>,
}

impl Part {
    fn new(actor: &Actor) -> Self {
        let (n, m) = (actor.state_dim(), actor.action_dim());
        Self {
            scratch: actor.scratch(PASS_ROWS),
            x: vec![0.0; PASS_ROWS * n],
            a: vec![0.0; PASS_ROWS * m],
            out: Vec::new(),
            x32: Vec::new(),
            tape32: None,
        }
    }

    /// Actions of rows `first..first + len` of the column-major batch
    /// `cols` (`rows` rows) into `self.out`, pass by pass; with `params32`
    /// (the weights in single precision) the network runs in f32.
    fn act(&mut self, actor: &Actor, params32: Option<&[f32]>, cols: &[f64], rows: usize, first: usize, len: usize) {
        let (n, m) = (actor.state_dim(), actor.action_dim());
        self.out.resize(len * m, 0.0);
        for start in (0..len).step_by(PASS_ROWS) {
            let pass = PASS_ROWS.min(len - start);
            match params32 {
                None => {
                    for j in 0..n {
                        let from = j * rows + first + start;
                        self.x[j * pass..(j + 1) * pass].copy_from_slice(&cols[from..from + pass]);
                    }
                    let x = MatRef::from_column_major_slice(&self.x[..pass * n], pass, n);
                    actor.act_batch(x, &mut self.a[..pass * m], &mut self.scratch);
                }
                Some(params) => self.act_f32(actor, params, cols, rows, first + start, pass),
            }
            for k in 0..m {
                self.out[k * len + start..k * len + start + pass].copy_from_slice(&self.a[k * pass..(k + 1) * pass]);
            }
        }
    }
}

impl Part {
    /// One single-precision pass over rows `first..first + pass` into
    /// `self.a`: the number type the training rollouts run the actor in.
    fn act_f32(&mut self, actor: &Actor, params: &[f32], cols: &[f64], rows: usize, first: usize, pass: usize) {
        let (n, m) = (actor.state_dim(), actor.action_dim());
        self.x32.resize(PASS_ROWS * n, 0.0);
        for j in 0..n {
            let from = j * rows + first;
            for (dst, src) in self.x32[j * pass..(j + 1) * pass].iter_mut().zip(&cols[from..from + pass]) {
                *dst = *src as f32;
            }
        }
        let x = MatRef::from_column_major_slice(&self.x32[..pass * n], pass, n);
        let tape = self.tape32.get_or_insert_with(|| actor.net.new_tape(PASS_ROWS));
        actor.net.forward_with(params, x, tape);
        actor.squash_outputs(tape, &mut self.a[..pass * m]);
    }
}

/// A trained policy network `a = pi(s)`, squashed into the action bounds.
#[pyclass(module = "ccrl._ccrl")]
pub struct Policy {
    /// The network.
    pub actor: Actor,
    /// The experiment the run was trained on.
    pub experiment: Experiment,
    dir: PathBuf,
    /// The network's weights in single precision, for `precision="f32"`.
    params32: Vec<f32>,
    /// One set of buffers per thread working on a batch.
    parts: Vec<Part>,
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
    if config.algorithm.info().online() || !config.algorithm.trains() {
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
        let parts = vec![Part::new(&actor)];
        let params32 = actor.net.params().iter().map(|&p| p as f32).collect();
        Self { actor, params32, experiment, dir, parts, rows: Vec::new(), cols: Vec::new(), actions: Vec::new() }
    }

    /// Actions of the column-major batch `self.cols` into `self.actions`,
    /// split over the threads when the batch is large.
    fn act_columns(&mut self, rows: usize, single_precision: bool) {
        let m = self.actor.action_dim();
        let threads = if rows >= PARALLEL_ROWS { rayon::current_num_threads().max(1) } else { 1 };
        let span = rows.div_ceil(threads);
        let parts = rows.div_ceil(span);
        while self.parts.len() < parts {
            self.parts.push(Part::new(&self.actor));
        }
        let (actor, cols) = (&self.actor, &self.cols);
        let params32 = single_precision.then_some(&self.params32[..]);
        self.parts[..parts].par_iter_mut().enumerate().for_each(|(p, part)| {
            let first = p * span;
            part.act(actor, params32, cols, rows, first, span.min(rows - first));
        });
        self.actions.resize(rows * m, 0.0);
        for (p, part) in self.parts[..parts].iter().enumerate() {
            let (first, len) = (p * span, span.min(rows - p * span));
            for k in 0..m {
                self.actions[k * rows + first..k * rows + first + len]
                    .copy_from_slice(&part.out[k * len..(k + 1) * len]);
            }
        }
    }
}

#[pymethods]
impl Policy {
    /// The actions for `obs`, one observation `(n,)` or a batch `(B, n)` of
    /// float64: an array `(m,)` or `(B, m)`. `precision="f32"` runs a
    /// batch's network passes in single precision, as training does (the
    /// actions then differ from f64's by about 1e-6 of their range); a
    /// single observation is always computed in f64.
    #[pyo3(signature = (obs, *, precision = "f64"))]
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        precision: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let single_precision = match precision {
            "f64" => false,
            "f32" => true,
            other => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "precision: expected \"f64\" or \"f32\", got {other:?}"
                )))
            }
        };
        let (n, m) = (self.actor.state_dim(), self.actor.action_dim());
        let (rows, single) = read_rows(&float64_array(obs, "obs")?, "obs", n, RowCount::Any, &mut self.rows)?;
        if single {
            self.actions.resize(m, 0.0);
            ccrl_core::policy::Policy::act_one(
                &self.actor,
                &self.rows,
                &mut self.actions[..m],
                &mut self.parts[0].scratch,
            );
            return Ok(PyArray1::from_slice(py, &self.actions[..m]).into_any());
        }
        to_column_major(&self.rows, rows, n, &mut self.cols);
        py.detach(|| self.act_columns(rows, single_precision));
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
