//! `summary.json`: the evaluated result of a run.

use serde::{Deserialize, Serialize};

/// What a finished (and evaluated) run reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Experiment name.
    pub experiment: String,
    /// Algorithm name.
    pub algorithm: String,
    /// Allowed failure probability.
    pub delta: f64,
    /// `1 - delta`.
    pub threshold: f64,
    /// Training iterations done.
    pub iterations: u64,
    /// Why training stopped.
    pub stop_reason: String,
    /// Training time, s.
    pub wall_seconds: f64,
    /// Evaluation time, s.
    pub eval_seconds: f64,
    /// Evaluated joint safe probability on fresh trajectories.
    pub safe_probability: f64,
    /// Its 95% Wilson interval.
    pub safe_probability_ci: [f64; 2],
    /// Trajectories behind the safe probability.
    pub eval_trajectories: u64,
    /// Of which unsafe.
    pub eval_failures: u64,
    /// Steps of the joint constraint in evaluation.
    pub eval_horizon: usize,
    /// Mean discounted reward over long rollouts.
    pub discounted_reward: f64,
    /// Its standard error.
    pub discounted_reward_std_error: f64,
    /// Steps of the reward rollouts.
    pub reward_steps: usize,
    /// Trajectories of the reward rollouts.
    pub reward_trajectories: u64,
    /// Safe probability estimated by the last training iteration.
    #[serde(default)]
    pub final_training_safe_probability: Option<f64>,
    /// Seed of the run.
    pub seed: u64,
    /// Caveats a reader should know (few failures in the sample, ...).
    pub notes: Vec<String>,
    /// Steps, relaxed steps and solver failures of an online controller
    /// over the whole evaluation (SMPC and shielding only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_stats: Option<ccrl_algos::controller_stats::ControllerStats>,
}
