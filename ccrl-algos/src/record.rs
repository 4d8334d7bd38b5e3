//! What a trainer reports after each iteration.

use serde::{Deserialize, Serialize};

/// One row of the learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration index, from 0.
    pub iteration: u64,
    /// Seconds since training started.
    pub wall_seconds: f64,
    /// Estimated joint safe probability of this iteration's rollout.
    pub safe_probability: f64,
    /// Estimate of `J_r` (N-step return plus discounted critic value).
    pub reward_objective: f64,
    /// Estimate of `J_c` (sum of sigmoid-smoothed constraint costs).
    pub constraint_objective: f64,
    /// Penalty factor `b_k`.
    pub penalty_factor: f64,
    /// Effective weight `w_k` on `grad J_c` (0 while the constraint holds).
    pub penalty_weight: f64,
    /// Critic loss on the N-step target.
    pub critic_loss: f64,
    /// Actor learning rate used.
    pub actor_lr: f64,
    /// Critic learning rate used.
    pub critic_lr: f64,
    /// Relative size of the parameter update, `max(|d theta| / |theta|, |d w| / |w|)`.
    pub update_size: f64,
}
