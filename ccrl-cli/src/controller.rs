//! Every method's deployed controller behind one type, so evaluation, the
//! suite's figures and the timing benchmark treat learned policies, SMPC
//! and shielding alike: [`Deployed`], a method's controller
//! ([`Method::Controller`]) together with its plant, which the
//! plant-independent parts of the CLI hold.

use crate::config::{ExperimentConfig, MethodVisitor};
use crate::outcomes::EvaluationSamples;
use crate::suite::TrajectoryPlot;
use anyhow::{Context, Result};
use ccrl_algos::controller_stats::ControllerStats;
use ccrl_algos::method::{DeployedPolicy, Method};
use ccrl_core::evaluation::SimulationSettings;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::Actor;
use ccrl_core::Plant;
use std::path::Path;

/// File a trained network is saved to in a run folder.
pub const POLICY_FILE: &str = "policy.json";

/// A deployed controller with its plant: what evaluation, the report and
/// the timing benchmark need, without knowing the plant's type. Each call
/// runs a whole simulation in code compiled for that type.
pub trait Deployed {
    /// Simulates both evaluation samples (joint constraint, long-rollout
    /// reward) from `config`'s initial distribution with `settings`.
    fn simulate_evaluation(
        &self,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples>;
    /// The mean of `plot`'s state component over its noisy simulations.
    fn mean_path(&self, plot: &TrajectoryPlot, seed: u64) -> Result<Vec<f64>>;
    /// The time of every call along `trajectories` closed-loop trajectories
    /// of the experiment's horizon, µs.
    fn time_steps(&self, config: &ExperimentConfig, trajectories: usize) -> Result<Vec<f64>>;
    /// Step counts of an online controller (`None` for a plain network).
    fn stats(&self) -> Option<ControllerStats>;
    /// Zeroes the step counts.
    fn reset_stats(&self);
}

/// [`Deployed`] for plant type `S` and controller type `C`.
pub struct OnPlant<S: Plant, C> {
    system: S,
    controller: C,
}

impl<S: Plant, C: DeployedPolicy> OnPlant<S, C> {
    /// `method`'s controller on `system`, which starts from `initial`;
    /// `actor` is the trained network of a method that trains.
    pub fn new<M: Method<Controller<S> = C>>(
        system: &S,
        method: &M,
        initial: &InitialDistribution,
        actor: Option<Actor>,
    ) -> Result<Self> {
        Ok(Self { system: system.clone(), controller: method.controller(system, initial, actor)? })
    }
}

/// Deploying a method of any type on plant `S`.
pub(crate) struct DeployOn<'a, S> {
    /// The plant.
    pub system: &'a S,
    /// Where it starts.
    pub initial: &'a InitialDistribution,
    /// The trained network, for a method that trains.
    pub actor: Option<Actor>,
}

impl<S: Plant> MethodVisitor for DeployOn<'_, S> {
    type Output = Result<Box<dyn Deployed>>;

    fn visit<M: Method>(self, method: &M) -> Self::Output {
        Ok(Box::new(OnPlant::new(self.system, method, self.initial, self.actor)?))
    }
}

impl<S: Plant, C: DeployedPolicy + 'static> Deployed for OnPlant<S, C> {
    fn simulate_evaluation(
        &self,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples> {
        crate::run::simulate_evaluation(&self.system, &self.controller, config, settings)
    }

    fn mean_path(&self, plot: &TrajectoryPlot, seed: u64) -> Result<Vec<f64>> {
        crate::suite::mean_path(&self.system, &self.controller, plot, seed)
    }

    fn time_steps(&self, config: &ExperimentConfig, trajectories: usize) -> Result<Vec<f64>> {
        Ok(crate::bench::time_steps(&self.system, &self.controller, config, trajectories))
    }

    fn stats(&self) -> Option<ControllerStats> {
        self.controller.stats()
    }

    fn reset_stats(&self) {
        self.controller.reset_stats()
    }
}

/// The trained network saved in the run folder `dir`, if `config`'s method
/// trains one.
pub fn load_actor(dir: &Path, config: &ExperimentConfig) -> Result<Option<Actor>> {
    if !config.algorithm.trains() {
        return Ok(None);
    }
    let path = dir.join(POLICY_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let actor: Actor = serde_json::from_str(&text).with_context(|| format!("{}: not a policy", path.display()))?;
    Ok(Some(actor.validate().with_context(|| format!("{}: invalid policy", path.display()))?))
}

/// The controller of the run saved in `dir` (its `experiment.ron` and, for
/// trained methods, its `policy.json`), on its plant.
pub fn load(dir: &Path, config: &ExperimentConfig) -> Result<Box<dyn Deployed>> {
    let actor = load_actor(dir, config)?;
    deploy(config, actor)
}

/// The controller of `config`'s method on its plant.
pub fn deploy(config: &ExperimentConfig, actor: Option<Actor>) -> Result<Box<dyn Deployed>> {
    config.system.commands()?.deploy(config, actor)
}
