//! `ccrl-cli check`: what a user runs after writing a plant. It validates
//! the experiment, builds the plant and networks, and compares every
//! num-dual Jacobian and the whole-rollout gradient with finite
//! differences.

use crate::config::{AlgorithmConfig, ExperimentConfig};
use crate::run::InputError;
use anyhow::Result;
use ccrl_algos::network::NetworkConfig;
use ccrl_core::activation::Activation;
use ccrl_core::check::{check_jacobians, check_rollout_gradients, sample_points, CheckItem};
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::{CriticStates, RolloutSettings};
use ccrl_core::scalar::Precision;
use ccrl_core::Plant;
use std::path::Path;

/// Largest relative error accepted for plant Jacobians (central
/// differences with step 1e-6 are accurate to about 1e-9 on smooth code).
pub const JACOBIAN_TOLERANCE: f64 = 1e-6;
/// Largest relative error accepted for the rollout gradients (measured
/// about 1e-9 on the shipped plants with smooth networks in f64).
pub const ROLLOUT_TOLERANCE: f64 = 1e-6;

/// Whether every check passed.
pub struct CheckOutcome {
    /// Every item with its tolerance.
    pub items: Vec<(CheckItem, f64)>,
}

impl CheckOutcome {
    /// True when every error is within its tolerance.
    pub fn passed(&self) -> bool {
        self.items.iter().all(|(i, tol)| i.max_error <= *tol)
    }
}

/// Runs the checks on `samples` sampled states and `directions` random
/// directions through a small rollout.
pub fn check(path: &Path, samples: usize, directions: usize) -> Result<CheckOutcome> {
    let config = ExperimentConfig::load(path).map_err(InputError)?;
    config.system.commands().map_err(|e| InputError(e.into()))?.check(&config, path, samples, directions)
}

/// [`check`] on plant type `S`.
pub(crate) fn check_on<S: Plant>(
    system: &S,
    config: &ExperimentConfig,
    path: &Path,
    samples: usize,
    directions: usize,
) -> Result<CheckOutcome> {
    let (actor_net, critic_net, trajectories, horizon, gamma, eta) = match &config.algorithm {
        AlgorithmConfig::Ccac(c) => (c.actor.clone(), c.critic.clone(), c.trajectories, c.horizon, c.gamma, c.eta),
        // A model-free experiment uses no model gradient, but its plant can be
        // checked all the same, with CCAC's smoothing constant.
        AlgorithmConfig::Mfpd(c) => (c.actor.clone(), c.value.clone(), c.trajectories, c.horizon, c.gamma, 10.0),
        AlgorithmConfig::Shield(s) => {
            let c = &s.policy;
            (c.actor.clone(), c.critic.clone(), c.trajectories, c.horizon, c.gamma, c.eta)
        }
        // SMPC uses the Jacobians through its tube; check them with
        // networks of the default shape.
        AlgorithmConfig::Smpc(c) => {
            let net = NetworkConfig { hidden: vec![64, 64], activation: Activation::Tanh };
            (net.clone(), net, 256, c.horizon, c.gamma, 10.0)
        }
    };
    let (n, m) = (system.state_dim(), system.action_dim());
    // Networks of the experiment's shapes but with tanh activations: the
    // rollout objective is then smooth, so finite differences measure the
    // plant's derivatives and not the kinks of ReLU units.
    let smooth = |c: &NetworkConfig| NetworkConfig { hidden: c.hidden.clone(), activation: Activation::Tanh };
    let mut rng = stream(config.seed, Purpose::Init, 0, 0);
    let actor = Actor::new(smooth(&actor_net).build(n, m, &mut rng)?, system.action_bounds().clone())?;
    let critic = Critic::new(smooth(&critic_net).build(n + m, 1, &mut rng)?, n, m)?;
    println!(
        "{}: experiment valid; plant {} with {n} states, {m} actions, {} noise inputs",
        path.display(),
        config.system.name(),
        system.noise_dim()
    );

    let points = sample_points(system, &config.initial, &actor, samples, config.seed)?;
    let mut items: Vec<(CheckItem, f64)> =
        check_jacobians(system, &points).into_iter().map(|i| (i, JACOBIAN_TOLERANCE)).collect();
    // A small rollout of the experiment's horizon, in f64, keeps the check
    // fast and free of single-precision rounding.
    let settings = RolloutSettings {
        trajectories: 64.min(trajectories),
        horizon,
        chunk_size: 32,
        gamma,
        eta,
        precision: Precision::F64,
        critic_states: CriticStates::Initial,
    };
    let rollout = check_rollout_gradients(system, &config.initial, &actor, &critic, settings, directions, config.seed)?;
    items.extend(rollout.into_iter().map(|i| (i, ROLLOUT_TOLERANCE)));

    println!("{:<22} {:>12} {:>10}", "derivative", "max error", "tolerance");
    for (item, tol) in &items {
        let verdict = if item.max_error <= *tol { "ok".to_string() } else { format!("FAIL at {}", item.worst) };
        println!("{:<22} {:>12.3e} {:>10.0e}  {}", item.name, item.max_error, tol, verdict);
    }
    println!(
        "(error: |fd - exact| / max(|fd|, |exact|, 1) over {} sampled (state, action, noise) points, and along {directions} random parameter directions of a {}-trajectory rollout with tanh networks)",
        points.len(),
        64.min(trajectories)
    );
    Ok(CheckOutcome { items })
}
