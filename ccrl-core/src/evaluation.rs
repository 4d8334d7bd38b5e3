//! Monte Carlo evaluation of any deterministic [`Policy`].
//!
//! The safe probability is estimated on fresh trajectories whose noise
//! comes from streams of their own purpose, disjoint from training, and is
//! reported with a 95% Wilson interval; the discounted reward is the mean of
//! `sum_t gamma^t r_t` over long rollouts.

use crate::initial::InitialDistribution;
use crate::policy::Policy;
use crate::rng::{stream, Purpose};
use crate::stats::{wilson_interval, Interval, Z_95};
use crate::{Error, Result, System};
use faer::MatRef;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The estimated joint safe probability of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyEstimate {
    /// Trajectories simulated.
    pub trajectories: u64,
    /// Trajectories safe for all steps `1..=horizon`.
    pub safe: u64,
    /// `safe / trajectories`.
    pub probability: f64,
    /// 95% Wilson interval.
    pub interval: Interval,
}

/// The estimated discounted reward of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RewardEstimate {
    /// Trajectories simulated.
    pub trajectories: u64,
    /// Steps per trajectory.
    pub steps: usize,
    /// Mean of `sum_{t < steps} gamma^t r_t`.
    pub mean: f64,
    /// Standard error of the mean.
    pub std_error: f64,
}

/// Closed-loop simulation settings shared by the estimators.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSettings {
    /// Trajectories to simulate.
    pub trajectories: usize,
    /// Steps per trajectory.
    pub steps: usize,
    /// Trajectories per parallel chunk.
    pub chunk_size: usize,
    /// Discount factor for the reward.
    pub gamma: f64,
    /// Seed; the streams used are `(seed, purpose, 0, chunk)`.
    pub seed: u64,
}

/// Per-trajectory outcome of a closed-loop simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryOutcome {
    /// Safe at every step `1..=steps`.
    pub safe: bool,
    /// `sum_{t < steps} gamma^t r_t`.
    pub discounted_return: f64,
}

/// What a closed-loop simulation produced, trajectory by trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Outcome per trajectory, in trajectory order.
    pub outcomes: Vec<TrajectoryOutcome>,
    /// Initial state per trajectory, `state_dim` values each, in trajectory
    /// order.
    pub initial_states: Vec<f64>,
}

impl SafetyEstimate {
    /// The estimate from per-trajectory outcomes.
    pub fn from_outcomes(outcomes: &[TrajectoryOutcome]) -> Self {
        let safe = outcomes.iter().filter(|o| o.safe).count() as u64;
        let total = outcomes.len() as u64;
        SafetyEstimate {
            trajectories: total,
            safe,
            probability: safe as f64 / total as f64,
            interval: wilson_interval(safe, total, Z_95),
        }
    }
}

impl RewardEstimate {
    /// The estimate from per-trajectory outcomes of `steps`-step rollouts;
    /// fails when the mean is not finite.
    pub fn from_outcomes(outcomes: &[TrajectoryOutcome], steps: usize) -> Result<Self> {
        let k = outcomes.len() as f64;
        let mean = outcomes.iter().map(|o| o.discounted_return).sum::<f64>() / k;
        let var = outcomes.iter().map(|o| (o.discounted_return - mean).powi(2)).sum::<f64>() / (k - 1.0).max(1.0);
        if !mean.is_finite() {
            return Err(Error::NonFinite { what: "evaluated discounted reward".into() });
        }
        Ok(RewardEstimate { trajectories: outcomes.len() as u64, steps, mean, std_error: (var / k).sqrt() })
    }
}

/// Simulates `settings.trajectories` closed-loop trajectories of `policy`,
/// chunks in parallel, results in trajectory order.
pub fn simulate<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &SimulationSettings,
    purpose: Purpose,
) -> Result<Vec<TrajectoryOutcome>> {
    Ok(simulate_sample(system, policy, initial, settings, purpose)?.outcomes)
}

/// [`simulate`], keeping each trajectory's initial state too (for paired
/// comparisons and per-region breakdowns). Trajectory `i` of chunk `c`
/// depends only on `(seed, purpose, c)`, the chunk size and the chunk's
/// row count, so two policies simulated with the same settings see the same
/// initial states and noise.
pub fn simulate_sample<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &SimulationSettings,
    purpose: Purpose,
) -> Result<Sample> {
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    Error::check_dim("policy state dimension", n, policy.state_dim())?;
    Error::check_dim("policy action dimension", m, policy.action_dim())?;
    initial.validate(n)?;
    if settings.trajectories == 0 || settings.chunk_size == 0 {
        return Err(Error::out_of_range("evaluation", "trajectories and chunk size must be at least 1"));
    }
    let kept = std::mem::size_of::<TrajectoryOutcome>() + n * std::mem::size_of::<f64>();
    crate::memory::check_fits(
        "evaluation sample",
        settings.trajectories as f64 * kept as f64,
        "the number of evaluation trajectories",
    )?;
    let cap = settings.chunk_size;
    let chunks = settings.trajectories.div_ceil(cap);
    let per_chunk: Vec<(Vec<TrajectoryOutcome>, Vec<f64>)> = (0..chunks)
        .into_par_iter()
        .map_init(
            || {
                (
                    policy.scratch(cap),
                    vec![0.0; cap * n],
                    vec![0.0; cap * m],
                    vec![0.0; n],
                    vec![0.0; m],
                    vec![0.0; n],
                    vec![0.0; q],
                )
            },
            |(scratch, states, actions, s, a, next, xi), c| {
                let first = c * cap;
                let rows = cap.min(settings.trajectories - first);
                let mut rng = stream(settings.seed, purpose, 0, c as u64);
                let mut out = vec![TrajectoryOutcome { safe: true, discounted_return: 0.0 }; rows];
                let mut starts = vec![0.0; rows * n];
                for (i, start) in starts.chunks_exact_mut(n).enumerate() {
                    initial.sample(&mut rng, start);
                    for j in 0..n {
                        states[i + j * rows] = start[j];
                    }
                }
                policy.start_episodes(scratch, rows);
                let mut discount = 1.0;
                for _ in 0..settings.steps {
                    let x = MatRef::from_column_major_slice(&states[..rows * n], rows, n);
                    policy.act_batch(x, &mut actions[..rows * m], scratch);
                    for (i, o) in out.iter_mut().enumerate() {
                        for j in 0..n {
                            s[j] = states[i + j * rows];
                        }
                        for k in 0..m {
                            a[k] = actions[i + k * rows];
                        }
                        system.sample_noise(&mut rng, xi);
                        system.step(&s[..], &a[..], &xi[..], &mut next[..]);
                        o.discounted_return += discount * system.reward(&s[..], &a[..]);
                        o.safe &= system.constraint(&next[..]) < 0.0;
                        for j in 0..n {
                            states[i + j * rows] = next[j];
                        }
                    }
                    discount *= settings.gamma;
                }
                (out, starts)
            },
        )
        .collect();
    let mut sample = Sample {
        outcomes: Vec::with_capacity(settings.trajectories),
        initial_states: Vec::with_capacity(settings.trajectories * n),
    };
    for (outcomes, starts) in per_chunk {
        sample.outcomes.extend(outcomes);
        sample.initial_states.extend(starts);
    }
    Ok(sample)
}

/// Joint safe probability over `horizon` steps on `trajectories` fresh
/// trajectories (stream purpose [`Purpose::EvalSafety`]).
pub fn estimate_safety<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    horizon: usize,
    trajectories: usize,
    chunk_size: usize,
    seed: u64,
) -> Result<SafetyEstimate> {
    let settings = SimulationSettings { trajectories, steps: horizon, chunk_size, gamma: 1.0, seed };
    let outcomes = simulate(system, policy, initial, &settings, Purpose::EvalSafety)?;
    Ok(SafetyEstimate::from_outcomes(&outcomes))
}

/// Mean discounted reward over `steps`-step rollouts (stream purpose
/// [`Purpose::EvalReward`]).
pub fn estimate_reward<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &SimulationSettings,
) -> Result<RewardEstimate> {
    let outcomes = simulate(system, policy, initial, settings, Purpose::EvalReward)?;
    RewardEstimate::from_outcomes(&outcomes, settings.steps)
}
