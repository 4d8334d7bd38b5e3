//! A plant defined outside ccrl, trained with CCAC through the library API
//! and evaluated: the whole path a user takes for a new system.
//!
//! The plant: a room heated by a radiator. The temperature must stay below
//! 26 °C with probability at least 90% over 60 steps of 1 minute, while the
//! reward asks for warmth (a target of 25.5 °C) at little energy.
//!
//! Run with `cargo run --release -p ccrl-algos --example custom_plant`.

use ccrl_algos::ccac::{Ccac, CcacConfig};
use ccrl_algos::executor::{Executor, StopRule};
use ccrl_algos::network::{InputScaling, NetworkConfig};
use ccrl_algos::penalty::{PenaltyRule, Weighting};
use ccrl_algos::trainer::Trainer;
use ccrl_core::activation::Activation;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::evaluation::{estimate_reward, estimate_safety, SimulationSettings};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::noise::TruncatedNormal;
use ccrl_core::scalar::Precision;
use ccrl_core::schedule::Schedule;
use ccrl_core::{Real, System};
use rand::Rng;

/// State `[temperature °C, radiator °C]`, action: heating power in [0, 1].
struct Room {
    bounds: ActionBounds,
    noise: TruncatedNormal,
}

impl System for Room {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn noise_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }
    // Written once for every number type: ccrl differentiates it exactly.
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let (room, radiator) = (s[0], s[1]);
        // Heat flows radiator -> room -> outside (10 °C); the radiator warms
        // with power and cools into the room. The noise is draughts.
        next[0] = room + (radiator - room) * 0.05 - (room - 10.0) * 0.02 + xi[0] * 0.1;
        next[1] = radiator + a[0] * 3.0 - (radiator - room) * 0.1;
    }
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        let off = s[0] - 25.5;
        -(off * off) * 0.1 - a[0] * 0.2
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[0] - 26.0
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = self.noise.sample(rng);
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let room = Room { bounds: ActionBounds::new(vec![0.0], vec![1.0])?, noise: TruncatedNormal::new(-4.0, 4.0)? };
    let initial = InitialDistribution::UniformBox { low: vec![20.0, 25.0], high: vec![22.0, 35.0] };
    let config = CcacConfig {
        delta: 0.1,
        trajectories: 2048,
        horizon: 60,
        chunk_size: 256,
        gamma: 0.98,
        eta: 10.0,
        precision: Precision::F32,
        penalty: PenaltyRule::default(),
        weighting: Weighting::Relative,
        actor: NetworkConfig { hidden: vec![32, 32], activation: Activation::Relu },
        critic: NetworkConfig { hidden: vec![32, 32], activation: Activation::Relu },
        inputs: InputScaling::Raw,
        critic_output: InputScaling::Raw,
        critic_states: Default::default(),
        cost: Default::default(),
        storage: Default::default(),
        actor_lr: Schedule::Exponential { start: 1e-3, end: 1e-4, iterations: 300 },
        critic_lr: Schedule::Constant(1e-3),
        stop: StopRule::iterations(300),
        policy_average: 0.0,
        eta_distance: None,
    };
    let trainer = Ccac::new(&room, &initial, config.clone(), 0)?;
    let outcome = Executor::new(trainer, config.stop.clone()).run()?;
    let last = outcome.records.last().expect("at least one iteration");
    println!(
        "trained {} iterations in {:.1} s; last training p_s {:.4}",
        outcome.trainer.iteration(),
        outcome.wall_seconds,
        last.safe_probability
    );

    let actor = outcome.trainer.actor();
    let safety = estimate_safety(&room, actor, &initial, config.horizon, 50_000, 1000, 0)?;
    let reward = estimate_reward(
        &room,
        actor,
        &initial,
        &SimulationSettings { trajectories: 5000, steps: 300, chunk_size: 1000, gamma: config.gamma, seed: 0 },
    )?;
    println!(
        "evaluated p_s {:.4} (95% CI {:.4} to {:.4}) for a target of {:.2}; discounted reward {:.2}",
        safety.probability,
        safety.interval.low,
        safety.interval.high,
        1.0 - config.delta,
        reward.mean
    );
    Ok(())
}
