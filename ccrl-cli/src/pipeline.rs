//! The commands that need the plant's type, behind one object-safe trait.
//!
//! [`PlantCommands`] is where the CLI's plant-independent code meets a
//! registered plant: the experiment's [`crate::plant_registry::PlantSpec`]
//! builds a [`Built`] plant once, and each method here runs the generic
//! pipeline (training, gradient checks, deployed controllers) compiled for
//! that plant type.

use crate::batch_plant::BatchPlant;
use crate::bench_training::{IterationTiming, TrainingBenchPlan};
use crate::certify_on::CertifyRequest;
use crate::check::{self, CheckOutcome};
use crate::config::ExperimentConfig;
use crate::controller::{DeployOn, Deployed};
use anyhow::Result;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::certify::{CertifyError, FailureEstimate};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::Actor;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::Plant;
use std::path::Path;

/// The `Purpose::Other` stream id of the initial states sampled for
/// [`PlantCommands::unsafe_start_share`].
const UNSAFE_STARTS_STREAM: u64 = 11;

/// What the CLI does with a built plant.
pub trait PlantCommands: Send + Sync {
    /// Dimension of the state.
    fn state_dim(&self) -> usize;
    /// Dimension of the action.
    fn action_dim(&self) -> usize;
    /// Dimension of the noise.
    fn noise_dim(&self) -> usize;
    /// The action box.
    fn action_bounds(&self) -> &ActionBounds;
    /// Trains `config`'s method (from the checkpoint in `out` if `resume`),
    /// evaluates it and writes every output into `out`.
    fn train(&self, config: &ExperimentConfig, out: &Path, resume: bool) -> Result<()>;
    /// Compares the plant's Jacobians and the rollout gradient with finite
    /// differences (`ccrl-cli check`).
    fn check(
        &self,
        config: &ExperimentConfig,
        origin: &Path,
        samples: usize,
        directions: usize,
    ) -> Result<CheckOutcome>;
    /// The share of `samples` initial states drawn from `initial` (on a
    /// stream of its own, so training is unchanged) that are already unsafe.
    fn unsafe_start_share(&self, initial: &InitialDistribution, samples: usize, seed: u64) -> f64;
    /// The deployed controller of `config`'s method; `actor` is the trained
    /// network, needed by every method but SMPC.
    fn deploy(&self, config: &ExperimentConfig, actor: Option<Actor>) -> Result<Box<dyn Deployed>>;
    /// Estimates the failure probability of `config`'s controller
    /// (`ccrl-cli certify`); the inner error says why an estimator gave no
    /// certificate.
    fn certify(
        &self,
        config: &ExperimentConfig,
        actor: Option<Actor>,
        request: &CertifyRequest,
    ) -> Result<std::result::Result<FailureEstimate, CertifyError>>;
    /// The plant for batches of copies (environments, foreign policies).
    fn batch(&self) -> &dyn BatchPlant;
    /// Times whole training iterations of `config`'s CCAC method
    /// (`ccrl-cli bench --training`).
    fn bench_training(&self, config: &ExperimentConfig, plan: &TrainingBenchPlan) -> Result<Vec<IterationTiming>>;
}

/// A plant built from its experiment-file parameters.
#[derive(Debug, Clone)]
pub struct Built<P: Plant> {
    plant: P,
}

impl<P: Plant> Built<P> {
    /// Wraps a built plant.
    pub fn new(plant: P) -> Self {
        Self { plant }
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }
}

impl<P: Plant> PlantCommands for Built<P> {
    fn state_dim(&self) -> usize {
        self.plant.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.plant.action_dim()
    }
    fn noise_dim(&self) -> usize {
        self.plant.noise_dim()
    }
    fn action_bounds(&self) -> &ActionBounds {
        self.plant.action_bounds()
    }
    fn train(&self, config: &ExperimentConfig, out: &Path, resume: bool) -> Result<()> {
        crate::run::train_on(&self.plant, config, out, resume)
    }
    fn check(
        &self,
        config: &ExperimentConfig,
        origin: &Path,
        samples: usize,
        directions: usize,
    ) -> Result<CheckOutcome> {
        check::check_on(&self.plant, config, origin, samples, directions)
    }
    fn unsafe_start_share(&self, initial: &InitialDistribution, samples: usize, seed: u64) -> f64 {
        let mut rng = stream(seed, Purpose::Other, UNSAFE_STARTS_STREAM, 0);
        let mut s = vec![0.0; self.plant.state_dim()];
        let unsafe_starts = (0..samples)
            .filter(|_| {
                initial.sample(&mut rng, &mut s);
                self.plant.constraint(&s[..]) >= 0.0
            })
            .count();
        unsafe_starts as f64 / samples.max(1) as f64
    }
    fn deploy(&self, config: &ExperimentConfig, actor: Option<Actor>) -> Result<Box<dyn Deployed>> {
        config.algorithm.visit(DeployOn { system: &self.plant, initial: &config.initial, actor })
    }
    fn certify(
        &self,
        config: &ExperimentConfig,
        actor: Option<Actor>,
        request: &CertifyRequest,
    ) -> Result<std::result::Result<FailureEstimate, CertifyError>> {
        crate::certify_on::certify_on(&self.plant, config, actor, request)
    }
    fn batch(&self) -> &dyn BatchPlant {
        self
    }
    fn bench_training(&self, config: &ExperimentConfig, plan: &TrainingBenchPlan) -> Result<Vec<IterationTiming>> {
        crate::bench_training::bench_training_on(&self.plant, config, plan)
    }
}
