//! `ccrl.evaluate`: the Monte Carlo evidence of `ccrl-cli eval` (safe
//! probability with its Wilson interval, discounted reward) for a loaded
//! policy or for any Python callable, on the same initial states and noise.

use crate::callable_policy::CallablePolicy;
use crate::errors::{to_py, CcrlError};
use crate::experiment::Experiment;
use crate::policy::Policy;
use ccrl_cli::config::ExperimentConfig;
use ccrl_cli::outcomes::EvaluationSamples;
use ccrl_cli::run::evaluation_settings;
use ccrl_core::evaluation::{RewardEstimate, SafetyEstimate, SimulationSettings};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The evidence about one policy, named as in `summary.json`.
#[pyclass(module = "ccrl._ccrl", frozen, get_all)]
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Share of trajectories safe at every step `1..=eval_horizon`.
    pub safe_probability: f64,
    /// 95% Wilson interval of the safe probability, `(low, high)`.
    pub safe_probability_ci: (f64, f64),
    /// Trajectories of the safety sample.
    pub eval_trajectories: u64,
    /// Unsafe trajectories among them.
    pub eval_failures: u64,
    /// Steps of the joint constraint.
    pub eval_horizon: usize,
    /// Mean discounted reward of the long rollouts.
    pub discounted_reward: f64,
    /// Its standard error.
    pub discounted_reward_std_error: f64,
    /// Steps of each long rollout.
    pub reward_steps: usize,
    /// Long rollouts.
    pub reward_trajectories: u64,
    /// The seed of the streams.
    pub seed: u64,
}

#[pymethods]
impl Evaluation {
    /// The fields as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("safe_probability", self.safe_probability)?;
        d.set_item("safe_probability_ci", self.safe_probability_ci)?;
        d.set_item("eval_trajectories", self.eval_trajectories)?;
        d.set_item("eval_failures", self.eval_failures)?;
        d.set_item("eval_horizon", self.eval_horizon)?;
        d.set_item("discounted_reward", self.discounted_reward)?;
        d.set_item("discounted_reward_std_error", self.discounted_reward_std_error)?;
        d.set_item("reward_steps", self.reward_steps)?;
        d.set_item("reward_trajectories", self.reward_trajectories)?;
        d.set_item("seed", self.seed)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let (low, high) = self.safe_probability_ci;
        format!(
            "Evaluation(safe_probability={:.5} [{low:.5}, {high:.5}] over {} trajectories, discounted_reward={:.4} ± {:.4})",
            self.safe_probability, self.eval_trajectories, self.discounted_reward, self.discounted_reward_std_error
        )
    }
}

impl Evaluation {
    /// The estimates from both samples, as `eval` computes them.
    fn from_samples(
        samples: &EvaluationSamples,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> PyResult<Self> {
        let safety = SafetyEstimate::from_outcomes(&samples.safety.outcomes);
        let reward = RewardEstimate::from_outcomes(&samples.reward.outcomes, settings.1.steps)
            .map_err(crate::errors::core_to_py)?;
        Ok(Self {
            safe_probability: safety.probability,
            safe_probability_ci: (safety.interval.low, safety.interval.high),
            eval_trajectories: safety.trajectories,
            eval_failures: safety.trajectories - safety.safe,
            eval_horizon: settings.0.steps,
            discounted_reward: reward.mean,
            discounted_reward_std_error: reward.std_error,
            reward_steps: reward.steps,
            reward_trajectories: reward.trajectories,
            seed: settings.0.seed,
        })
    }
}

/// Evaluates `policy` (a loaded [`Policy`] or a callable from `(B, n)`
/// states to `(B, m)` actions) on `experiment`'s evaluation samples, with
/// `trajectories` and `seed` replacing the experiment's if given.
#[pyfunction]
#[pyo3(signature = (policy, experiment = None, trajectories = None, seed = None))]
pub fn evaluate(
    py: Python<'_>,
    policy: &Bound<'_, PyAny>,
    experiment: Option<&Experiment>,
    trajectories: Option<usize>,
    seed: Option<u64>,
) -> PyResult<Evaluation> {
    if trajectories == Some(0) {
        return Err(CcrlError::new_err("trajectories: must be at least 1"));
    }
    let own = policy.cast::<Policy>().ok().map(|p| p.borrow());
    let mut config: ExperimentConfig = match (experiment, &own) {
        (Some(e), _) => e.config.clone(),
        (None, Some(p)) => p.experiment.config.clone(),
        (None, None) => return Err(CcrlError::new_err("evaluate: a callable policy needs an experiment")),
    };
    if let Some(seed) = seed {
        config.seed = seed;
    }
    let settings = evaluation_settings(&config, trajectories);
    let samples = match own {
        Some(p) => {
            let actor = p.actor.clone();
            drop(p);
            py.detach(|| {
                let deployed = ccrl_cli::controller::deploy(&config, Some(actor))?;
                deployed.simulate_evaluation(&config, &settings)
            })
            .map_err(to_py)?
        }
        None => evaluate_callable(py, policy, &config, &settings)?,
    };
    Evaluation::from_samples(&samples, &settings)
}

/// Both samples of a Python callable, run by the evaluator with the GIL
/// released between its calls.
fn evaluate_callable(
    py: Python<'_>,
    callable: &Bound<'_, PyAny>,
    config: &ExperimentConfig,
    settings: &(SimulationSettings, SimulationSettings),
) -> PyResult<EvaluationSamples> {
    if !callable.is_callable() {
        return Err(pyo3::exceptions::PyTypeError::new_err(format!(
            "evaluate: policy must be a ccrl.Policy or a callable, got {}",
            callable.get_type().name()?
        )));
    }
    let plant = config.system.commands().map_err(crate::errors::core_to_py)?;
    let wrapped = CallablePolicy::new(callable.clone().unbind(), plant.state_dim(), plant.action_bounds().clone());
    let samples = py.detach(|| plant.batch().simulate_evaluation(&wrapped, config, settings));
    if let Some(e) = wrapped.take_error() {
        return Err(e);
    }
    samples.map_err(to_py)
}
