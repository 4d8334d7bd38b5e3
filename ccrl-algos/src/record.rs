//! What a trainer reports after each iteration: the fields every method
//! has, and the method's own values under their own names.

use serde::{Deserialize, Serialize};

/// One row of the learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration index, from 0.
    pub iteration: u64,
    /// Seconds since training started; the executor stamps it.
    pub wall_seconds: f64,
    /// Estimated joint safe probability of this iteration's rollout.
    pub safe_probability: f64,
    /// Estimate of the reward objective `J_r`.
    pub reward_objective: f64,
    /// Estimate of the constraint objective `J_c`.
    pub constraint_objective: f64,
    /// The method's own values (multipliers, losses, learning rates), in
    /// the order the method lists them.
    pub values: Vec<NamedValue>,
    /// Relative size of the update: the largest `|d w| / |w|` over every
    /// network the method trains. The same for every method, so a stopping
    /// tolerance means the same.
    pub update_size: f64,
}

/// One of a method's own values in a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedValue {
    /// Column name in `metrics.csv`, in snake case.
    pub name: String,
    /// The value.
    pub value: f64,
}

impl IterationRecord {
    /// The method's value called `name`, if it reports one.
    pub fn value(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|v| v.name == name).map(|v| v.value)
    }
}

/// The relative change `|after - before| / |before|` of one network's
/// parameters (`|after|` if `before` is zero).
pub fn relative_change(before: &[f64], after: &[f64]) -> f64 {
    let change: f64 = after.iter().zip(before).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    let norm: f64 = before.iter().map(|b| b * b).sum::<f64>().sqrt();
    change / norm.max(f64::MIN_POSITIVE)
}

/// Builds the method values of a record from `(name, value)` pairs.
pub fn named(values: &[(&str, f64)]) -> Vec<NamedValue> {
    values.iter().map(|(name, value)| NamedValue { name: (*name).into(), value: *value }).collect()
}
