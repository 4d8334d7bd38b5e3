//! `ccrl-cli check`: what a user runs after writing a plant. It validates
//! the experiment, builds the plant and networks, and compares every
//! num-dual Jacobian and the whole-rollout gradient with finite
//! differences.

use crate::config::ExperimentConfig;
use crate::run::InputError;
use anyhow::Result;
use ccrl_algos::ccac_objective::{CriticStates, ObjectiveSettings};
use ccrl_algos::ccac_rollout::CcacRollout;
use ccrl_algos::method::CheckSetup;
use ccrl_algos::network::NetworkConfig;
use ccrl_algos::sharpness::{boundary_distance, eta_from_distance, noise_spread, NOISE_WIDTHS};
use ccrl_core::activation::Activation;
use ccrl_core::check::{check_affine, check_jacobians, sample_points, CheckItem};
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::RolloutSettings;
use ccrl_core::scalar::Precision;
use ccrl_core::Plant;
use std::path::Path;

/// Largest relative error accepted for plant Jacobians (central
/// differences with step 1e-6 are accurate to about 1e-9 on smooth code).
pub const JACOBIAN_TOLERANCE: f64 = 1e-6;
/// Largest relative difference accepted between a declared-affine part's
/// derivatives at a sample and at the origin: rounding only.
pub const AFFINE_TOLERANCE: f64 = 1e-12;
/// Largest relative error accepted for the rollout gradients (measured
/// about 1e-9 on the shipped plants with smooth networks in f64).
pub const ROLLOUT_TOLERANCE: f64 = 1e-6;

/// A compared derivative must be at least this large for the check to
/// prove something: a wrong derivative then shows an error a hundred times
/// the rollout tolerance.
pub const MIN_MAGNITUDE: f64 = 100.0 * ROLLOUT_TOLERANCE;

/// Whether every check passed.
pub struct CheckOutcome {
    /// Every item with its tolerance.
    pub items: Vec<(CheckItem, f64)>,
    /// What could not be checked, and why.
    pub notes: Vec<String>,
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
    let info = config.algorithm.info();
    let CheckSetup { actor: actor_net, critic: critic_net, trajectories, eta, eta_distance, cost } = info.check_setup();
    let (horizon, gamma) = (info.horizon(), info.gamma());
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

    let eta = match eta_distance {
        Some(c) => {
            let distance = boundary_distance(system, &config.initial)?;
            let eta = eta_from_distance(c, system, &config.initial, horizon)?;
            let noise = noise_spread(system, &config.initial, horizon)
                .map_or("the noise does not reach h".to_string(), |n| format!("one step's noise moves h by {n:.4}"));
            println!("sharpness: eta = {eta:.4} (the smaller of {c} / {distance:.4}, the starts' distance from h = 0, and {NOISE_WIDTHS} over the noise's move; {noise})");
            eta
        }
        None => eta,
    };
    let points = sample_points(system, &config.initial, &actor, samples, config.seed)?;
    let mut items: Vec<(CheckItem, f64)> =
        check_jacobians(system, &points).into_iter().map(|i| (i, JACOBIAN_TOLERANCE)).collect();
    // An affine part's derivatives are exact constants: they may differ
    // from the origin's only by rounding.
    items.extend(check_affine(system, &points).into_iter().map(|i| (i, AFFINE_TOLERANCE)));
    // A small rollout of the experiment's horizon, in f64, keeps the check
    // fast and free of single-precision rounding.
    let sizes =
        RolloutSettings { trajectories: 64.min(trajectories), horizon, chunk_size: 32, precision: Precision::F64 };
    let mut settings = ObjectiveSettings { gamma, eta, critic_states: CriticStates::Initial, cost };
    let mut notes = Vec::new();
    let rollout = loop {
        let rollout = CcacRollout::new(system, &config.initial, sizes.clone(), settings.clone())?.check_gradients(
            &actor,
            &critic,
            directions,
            config.seed,
        )?;
        let cost = rollout.iter().find(|i| i.name.starts_with("grad J_c")).map_or(0.0, |i| i.magnitude);
        if cost >= MIN_MAGNITUDE {
            break rollout;
        }
        // No sampled trajectory came near the boundary, so both sides of the
        // comparison are about zero. A wider sigmoid (smaller eta) gives
        // every step a visible share of the cost.
        if settings.eta <= eta * 1e-4 {
            notes.push(format!(
                "grad J_c could not be checked: it stays {cost:.1e} even with eta = {:.0e}, because the sampled trajectories stay far from the constraint boundary; the comparison above proves nothing about the constraint's gradient",
                settings.eta
            ));
            break rollout;
        }
        println!(
            "grad J_c is only {cost:.1e} at eta = {}: no sampled trajectory comes near the constraint boundary; retrying with eta = {}",
            settings.eta,
            settings.eta / 10.0
        );
        settings.eta /= 10.0;
    };
    for i in &rollout {
        if i.magnitude < MIN_MAGNITUDE && !i.name.starts_with("grad J_c") {
            notes.push(format!("{} is only {:.1e}: the comparison proves little", i.name, i.magnitude));
        }
    }
    items.extend(rollout.into_iter().map(|i| (i, ROLLOUT_TOLERANCE)));

    println!("{:<22} {:>12} {:>10} {:>10}", "derivative", "max error", "tolerance", "magnitude");
    for (item, tol) in &items {
        let verdict = if item.max_error <= *tol { "ok".to_string() } else { format!("FAIL at {}", item.worst) };
        println!("{:<22} {:>12.3e} {:>10.0e} {:>10.1e}  {}", item.name, item.max_error, tol, item.magnitude, verdict);
    }
    println!(
        "(error: |fd - exact| / max(|fd|, |exact|, 1) over {} sampled (state, action, noise) points, and along {directions} random parameter directions of a {}-trajectory rollout with tanh networks and eta = {}; magnitude: the largest |exact| compared)",
        points.len(),
        64.min(trajectories),
        settings.eta
    );
    for n in &notes {
        println!("warning: {n}");
    }
    Ok(CheckOutcome { items, notes })
}
