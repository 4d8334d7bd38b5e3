//! The certification pipeline for one plant type: the run's controller on
//! its plant, handed to the chosen rare-event estimator of
//! [`ccrl_core::certify`]. Reached through
//! [`PlantCommands::certify`](crate::pipeline::PlantCommands::certify), so
//! plants registered by users get it too.

use crate::config::{ExperimentConfig, MethodVisitor};
use ccrl_algos::method::Method as TrainingMethod;
use ccrl_core::certify::{self, CertifyError, CertifySettings, FailureEstimate, Method};
use ccrl_core::policy::Actor;
use ccrl_core::Plant;

/// Particles per splitting run: with fewer, the ties of the score
/// `max_t h` (a branch often keeps its parent's maximum) make runs
/// heavy-tailed and the interval undercovers.
pub const SPLITTING_PARTICLES: usize = 1000;

/// What to certify and how.
#[derive(Debug, Clone, PartialEq)]
pub struct CertifyRequest {
    /// The estimator.
    pub method: Method,
    /// Horizon, stop rule, confidence, budget and seed.
    pub settings: CertifySettings,
}

/// What an estimator returns, or why it gave no estimate.
type Outcome = std::result::Result<FailureEstimate, CertifyError>;

/// Estimates the failure probability of `config`'s controller (with the
/// trained `actor`, for methods that train one) on `plant`.
pub fn certify_on<S: Plant>(
    plant: &S,
    config: &ExperimentConfig,
    actor: Option<Actor>,
    request: &CertifyRequest,
) -> anyhow::Result<Outcome> {
    config.algorithm.visit(CertifyWith { plant, config, actor, request })
}

/// Certifying the deployed controller of a method of any type on plant `S`.
struct CertifyWith<'a, S> {
    plant: &'a S,
    config: &'a ExperimentConfig,
    actor: Option<Actor>,
    request: &'a CertifyRequest,
}

impl<S: Plant> MethodVisitor for CertifyWith<'_, S> {
    type Output = anyhow::Result<Outcome>;

    fn visit<M: TrainingMethod>(self, method: &M) -> Self::Output {
        let (plant, initial, settings) = (self.plant, &self.config.initial, &self.request.settings);
        let controller = method.controller(plant, initial, self.actor)?;
        Ok(match self.request.method {
            Method::MonteCarlo => certify::monte_carlo::estimate(plant, &controller, initial, settings),
            Method::Splitting => {
                certify::splitting::estimate(plant, &controller, initial, settings, SPLITTING_PARTICLES)
            }
            Method::Importance => certify::importance::estimate(plant, &controller, initial, settings),
        })
    }
}
