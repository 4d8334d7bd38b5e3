//! The Rust half of `ccrl.make_env` and `ccrl.make_vector_env`: `num_envs`
//! copies of a registered plant stepped together in one call, with
//! preallocated buffers, on one noise stream; and the plant's exact
//! Jacobians. The gymnasium classes in `ccrl/env.py` wrap it.

use crate::arrays::{clip_rows, float64_array, read_rows, RowCount};
use crate::errors::{core_to_py, CcrlError};
use crate::experiment::Experiment;
use ccrl_cli::batch_plant::{BatchPlant, StepOutputs};
use ccrl_cli::plant_registry::PlantSpec;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::jacobian::row_major;
use ccrl_core::rng::{stream, Purpose, StreamRng};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The `Purpose::Other` stream id of environments' own noise.
const ENV_STREAM: u64 = 12;
/// Most copies one environment holds.
const MAX_ENVS: usize = 1 << 22;
/// Batches at least this large are stepped with the GIL released.
const DETACH_ROWS: usize = 64;

/// What one step hands back: observations, rewards, terminated,
/// truncated, `h` of the new states, and whether an action was clipped.
type StepResult<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<f64>>,
    bool,
);

/// `num_envs` copies of a plant, their states and their noise stream.
#[pyclass(module = "ccrl._ccrl")]
pub struct EnvCore {
    spec: PlantSpec,
    initial: InitialDistribution,
    horizon: usize,
    num_envs: usize,
    stream: (Purpose, u64),
    autoreset: bool,
    rng: StreamRng,
    dims: (usize, usize, usize),
    bounds: (Vec<f64>, Vec<f64>),
    states: Vec<f64>,
    next: Vec<f64>,
    actions: Vec<f64>,
    reward: Vec<f64>,
    h: Vec<f64>,
    xi: Vec<f64>,
    steps: Vec<usize>,
    done: Vec<bool>,
    active: Vec<bool>,
    started: bool,
}

/// The stream key of a `noise` name.
fn stream_key(noise: &str) -> PyResult<(Purpose, u64)> {
    match noise {
        "env" => Ok((Purpose::Other, ENV_STREAM)),
        "eval_safety" => Ok((Purpose::EvalSafety, 0)),
        "eval_reward" => Ok((Purpose::EvalReward, 0)),
        other => Err(CcrlError::new_err(format!(
            "noise: expected \"env\", \"eval_safety\" or \"eval_reward\", got {other:?}"
        ))),
    }
}

/// RON text parsed as `T`, with the parser's line and column in the error.
fn parse_ron<T: serde::de::DeserializeOwned>(text: &str, what: &str) -> PyResult<T> {
    ron::Options::default()
        .from_str(text)
        .map_err(|e| CcrlError::new_err(format!("{what}:{}:{}: {}", e.span.start.line, e.span.start.col, e.code)))
}

impl EnvCore {
    fn plant(&self) -> &dyn BatchPlant {
        self.spec.commands().expect("validated when the environment was made").batch()
    }

    /// Draws a fresh initial state into row `i` and starts its episode.
    fn restart_row(&mut self, i: usize) {
        let n = self.dims.0;
        let row = &mut self.states[i * n..(i + 1) * n];
        let plant = self.spec.commands().expect("validated when the environment was made").batch();
        plant.sample_initial(&self.initial, &mut self.rng, row);
        plant.constraints(row, &mut self.h[i..i + 1]);
        self.steps[i] = 0;
        self.done[i] = false;
        self.reward[i] = 0.0;
    }

    fn advance(&mut self) {
        let n = self.dims.0;
        let plant = self.spec.commands().expect("validated when the environment was made").batch();
        let out = StepOutputs { next: &mut self.next, reward: &mut self.reward, constraint: &mut self.h };
        plant.step_batch(&mut self.rng, &self.states, &self.actions, &self.active, &mut self.xi, out);
        for i in (0..self.num_envs).filter(|&i| self.active[i]) {
            self.states[i * n..(i + 1) * n].copy_from_slice(&self.next[i * n..(i + 1) * n]);
            self.steps[i] += 1;
            self.done[i] = self.steps[i] >= self.horizon;
        }
    }
}

#[pymethods]
impl EnvCore {
    /// `num_envs` copies of the plant of `experiment` or of the `system`
    /// RON text (`CarFollowing(())`), starting from `initial` (RON text;
    /// the experiment's by default), with episodes of `horizon` steps (the
    /// experiment's evaluation horizon by default). `noise` picks the
    /// stream: the environment's own, or the first chunk of evaluation's.
    #[new]
    #[pyo3(signature = (experiment = None, system = None, initial = None, horizon = None, num_envs = 1, seed = 0, autoreset = true, noise = "env"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        experiment: Option<&Experiment>,
        system: Option<&str>,
        initial: Option<&str>,
        horizon: Option<usize>,
        num_envs: usize,
        seed: u64,
        autoreset: bool,
        noise: &str,
    ) -> PyResult<Self> {
        let spec: PlantSpec = match (experiment, system) {
            (Some(e), None) => e.config.system.clone(),
            (None, Some(text)) => parse_ron(text, "system")?,
            _ => return Err(CcrlError::new_err("give an experiment or a system, not both")),
        };
        let plant = spec.commands().map_err(core_to_py)?;
        let initial: InitialDistribution = match (initial, experiment) {
            (Some(text), _) => parse_ron(text, "initial")?,
            (None, Some(e)) => e.config.initial.clone(),
            (None, None) => return Err(CcrlError::new_err("initial: a system alone needs an initial distribution")),
        };
        let (n, m, q) = (plant.state_dim(), plant.action_dim(), plant.noise_dim());
        initial.validate(n).map_err(core_to_py)?;
        let horizon = match (horizon, experiment) {
            (Some(h), _) => h,
            (None, Some(e)) => e.config.evaluation.horizon.unwrap_or(e.config.algorithm.horizon()),
            (None, None) => return Err(CcrlError::new_err("horizon: a system alone needs a horizon")),
        };
        if horizon == 0 {
            return Err(CcrlError::new_err("horizon: must be at least 1"));
        }
        if num_envs == 0 || num_envs > MAX_ENVS {
            return Err(CcrlError::new_err(format!("num_envs: must be 1 to {MAX_ENVS}, got {num_envs}")));
        }
        let stream_id = stream_key(noise)?;
        let bounds = (plant.action_bounds().low().to_vec(), plant.action_bounds().high().to_vec());
        Ok(Self {
            rng: stream(seed, stream_id.0, stream_id.1, 0),
            spec,
            initial,
            horizon,
            num_envs,
            stream: stream_id,
            autoreset,
            dims: (n, m, q),
            bounds,
            states: vec![0.0; num_envs * n],
            next: vec![0.0; num_envs * n],
            actions: vec![0.0; num_envs * m],
            reward: vec![0.0; num_envs],
            h: vec![0.0; num_envs],
            xi: vec![0.0; q],
            steps: vec![0; num_envs],
            done: vec![false; num_envs],
            active: vec![true; num_envs],
            started: false,
        })
    }

    /// Starts every copy's episode: a new stream from `seed` if given (the
    /// current one continues otherwise). Returns the observations `(B, n)`
    /// and `h` of them.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        if let Some(seed) = seed {
            self.rng = stream(seed, self.stream.0, self.stream.1, 0);
        }
        for i in 0..self.num_envs {
            self.restart_row(i);
        }
        self.started = true;
        (self.observations(py), PyArray1::from_slice(py, &self.h))
    }

    /// Steps every copy with `actions` `(B, m)` float64 (clipped into the
    /// bounds). A copy whose episode ended restarts instead, with reward 0
    /// (gymnasium's next-step autoreset), or, without autoreset, the call
    /// fails.
    fn step<'py>(&mut self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        if !self.started {
            return Err(CcrlError::new_err("step before reset: call reset() first"));
        }
        let (_, m, _) = self.dims;
        read_rows(
            &float64_array(actions, "action")?,
            "action",
            m,
            RowCount::Exactly(self.num_envs),
            &mut self.actions,
        )?;
        if !self.autoreset {
            if let Some(i) = self.done.iter().position(|d| *d) {
                return Err(CcrlError::new_err(format!(
                    "episode {i} ended after {} steps: call reset() first",
                    self.horizon
                )));
            }
        }
        let clipped = clip_rows(&mut self.actions, &self.bounds.0, &self.bounds.1);
        for i in 0..self.num_envs {
            self.active[i] = !self.done[i];
            if self.done[i] {
                self.restart_row(i);
            }
        }
        if self.num_envs >= DETACH_ROWS {
            py.detach(|| self.advance());
        } else {
            self.advance();
        }
        let truncated: Vec<bool> = (0..self.num_envs).map(|i| self.active[i] && self.done[i]).collect();
        Ok((
            self.observations(py),
            PyArray1::from_slice(py, &self.reward),
            PyArray1::from_vec(py, vec![false; self.num_envs]),
            PyArray1::from_vec(py, truncated),
            PyArray1::from_slice(py, &self.h),
            clipped,
        ))
    }

    /// `f`, `r`, `h` and their exact derivatives (dual numbers) at state
    /// `obs` `(n,)`, action `action` `(m,)` (not clipped) and noise `noise`
    /// `(q,)` (zero by default): a dict of `next`, `df_ds` `(n, n)`,
    /// `df_da` `(n, m)`, `reward`, `dr_ds`, `dr_da`, `h` (of `obs`) and
    /// `dh_ds`.
    #[pyo3(signature = (obs, action, noise = None))]
    fn model_jacobians<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        action: &Bound<'py, PyAny>,
        noise: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (n, m, q) = self.dims;
        let (mut s, mut a, mut xi) = (Vec::new(), Vec::new(), vec![0.0; q]);
        read_rows(&float64_array(obs, "obs")?, "obs", n, RowCount::Exactly(1), &mut s)?;
        read_rows(&float64_array(action, "action")?, "action", m, RowCount::Exactly(1), &mut a)?;
        if let Some(noise) = noise {
            read_rows(&float64_array(noise, "noise")?, "noise", q, RowCount::Exactly(1), &mut xi)?;
        }
        let d = self.plant().local_derivatives(&s, &a, &xi);
        let out = PyDict::new(py);
        out.set_item("next", PyArray1::from_slice(py, &d.next))?;
        out.set_item("df_ds", PyArray1::from_slice(py, &row_major(d.fs.as_ref())).reshape([n, n])?)?;
        out.set_item("df_da", PyArray1::from_slice(py, &row_major(d.fa.as_ref())).reshape([n, m])?)?;
        out.set_item("reward", d.reward)?;
        out.set_item("dr_ds", PyArray1::from_slice(py, &d.rs))?;
        out.set_item("dr_da", PyArray1::from_slice(py, &d.ra))?;
        out.set_item("h", d.constraint)?;
        out.set_item("dh_ds", PyArray1::from_slice(py, &d.hs))?;
        Ok(out)
    }

    /// The current observations `(B, n)`, a copy.
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n = self.dims.0;
        let obs = PyArray2::<f64>::zeros(py, [self.num_envs, n], false);
        obs.readwrite().as_slice_mut().expect("a new array is contiguous").copy_from_slice(&self.states);
        obs
    }

    /// Copies stepped together.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Steps per episode.
    #[getter]
    fn horizon(&self) -> usize {
        self.horizon
    }

    /// Dimension of the state (the observation).
    #[getter]
    fn state_dim(&self) -> usize {
        self.dims.0
    }

    /// Dimension of the action.
    #[getter]
    fn action_dim(&self) -> usize {
        self.dims.1
    }

    /// Dimension of the noise.
    #[getter]
    fn noise_dim(&self) -> usize {
        self.dims.2
    }

    /// Lower action bounds.
    #[getter]
    fn action_low<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.bounds.0)
    }

    /// Upper action bounds.
    #[getter]
    fn action_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.bounds.1)
    }

    /// The registered name of the plant.
    #[getter]
    fn system_name(&self) -> &'static str {
        self.spec.name()
    }
}
