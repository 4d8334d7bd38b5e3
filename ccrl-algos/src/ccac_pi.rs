//! CCAC-PI: CCAC with the changes that make it land on its target and earn
//! more on plants nobody tuned it for, as one preset.
//!
//! It is the paper's trainer ([`crate::ccac::Ccac`]) with seven settings
//! changed, each for a measured reason (`docs/ccac.md`):
//!
//! - **standardised inputs** ([`InputScaling::Standardized`]): the actor and
//!   the critic see the state shifted and scaled by the initial
//!   distribution, so no direction of the state is a small difference of
//!   large raw numbers;
//! - **a PI multiplier** ([`PenaltyRule::Lagrangian`]) in place of the
//!   proportional weight with a dead band, aiming a tenth of delta inside
//!   the threshold;
//! - **unit-norm weighting** ([`Weighting::Unit`]), which makes the
//!   balancing multiplier O(1) on any plant, so one set of gains fits all;
//! - **the critic fitted along the trajectories**
//!   ([`CriticStates::Every`]), so that its value at `s_N`, which the
//!   actor's objective reads, is fitted rather than extrapolated;
//! - **a larger actor learning rate** (1e-3 falling linearly to 5e-5): Adam
//!   moves each weight by about the learning rate per step, so the paper's
//!   schedule lets a weight travel only about 0.1 in 1000 iterations, too
//!   little for the stiff feedback a tight chance constraint needs; a
//!   linear fall travels about 1.05 and still ends with small, settling
//!   steps;
//! - **twice the iterations on half the trajectories** (2000 at M = 4096,
//!   the same number of simulated trajectories as the paper's 1000 at
//!   8192): the actor's steps, not the gradient's precision, limit how far
//!   it gets;
//! - **a sigmoid scaled to the plant** (`eta = 120 / |h(s̄_0)|`, at most
//!   4 over one step's noise in `h`; [`crate::sharpness`]): the paper's
//!   `eta = 10` is in the units of `1 / h`; scaled by the mean start's
//!   distance from the boundary it is the same on every plant and in
//!   every unit, and on car-following (4 m from the boundary) it is 30,
//!   where the per-step sigmoids of trajectories that keep a safe margin
//!   no longer outweigh `delta`; the cap keeps the sigmoid wide enough to
//!   see the steps that cross the boundary;
//! - **the returned policy is the mean of the last 10% of the iterates**
//!   (`policy_average`): each late step, steered by an estimate of `p_s`
//!   whose error is about half of `delta` at 99.9%, moves the last
//!   iterate's safety; their mean has about their mean safety.
//!
//! Every other setting defaults to the paper's, and every field can still
//! be set. An experiment file needs only `CcacPi((delta: 0.1))`.

use crate::ccac::CcacConfig;
use crate::ccac_objective::{ConstraintCost, CriticStates};
use crate::executor::StopRule;
use crate::lagrangian::PiLagrangian;
use crate::network::{InputScaling, NetworkConfig};
use crate::penalty::{PenaltyRule, Weighting};
use ccrl_core::rollout::Storage;
use ccrl_core::scalar::Precision;
use ccrl_core::schedule::Schedule;
use serde::{Deserialize, Serialize};

/// The CCAC-PI preset as an experiment file gives it: `delta` and any
/// settings that differ from the defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CcacPiConfig {
    /// Allowed failure probability.
    pub delta: f64,
    /// Trajectories per iteration (default 4096).
    #[serde(default = "defaults::trajectories")]
    pub trajectories: usize,
    /// Rollout length and constraint horizon (default 80).
    #[serde(default = "defaults::horizon")]
    pub horizon: usize,
    /// Trajectories per parallel chunk (default 256).
    #[serde(default = "defaults::chunk_size")]
    pub chunk_size: usize,
    /// Discount factor (default 0.98).
    #[serde(default = "defaults::gamma")]
    pub gamma: f64,
    /// Sigmoid sharpness of the smoothed cost in `1 / h`, when it is
    /// fixed; by default it is set from `eta_distance`.
    #[serde(default, with = "plain_option", skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    /// The sharpness times the mean initial state's distance from the
    /// boundary, `|h(s̄_0)|` (default 120; [`crate::sharpness`]), used when
    /// `eta` is not given.
    #[serde(default = "defaults::eta_distance")]
    pub eta_distance: f64,
    /// Number type of the actor's batched passes (default `F32`).
    #[serde(default = "defaults::precision")]
    pub precision: Precision,
    /// The multiplier's gains and aim.
    #[serde(default)]
    pub multiplier: PiLagrangian,
    /// Actor hidden layers (default 2 x 64 ReLU).
    #[serde(default)]
    pub actor: NetworkConfig,
    /// Critic hidden layers (default 2 x 64 ReLU).
    #[serde(default)]
    pub critic: NetworkConfig,
    /// What the smoothed cost counts (default `EveryStep`).
    #[serde(default)]
    pub cost: ConstraintCost,
    /// How the rollout keeps its workspaces (default `Auto`).
    #[serde(default)]
    pub storage: Storage,
    /// Stride of the critic's fitted states (default 8).
    #[serde(default = "defaults::critic_stride")]
    pub critic_stride: usize,
    /// Actor learning rate (default 1e-3 falling linearly to 5e-5 over 2000).
    #[serde(default = "defaults::actor_lr")]
    pub actor_lr: Schedule,
    /// Critic learning rate (default 2e-4).
    #[serde(default = "defaults::critic_lr")]
    pub critic_lr: Schedule,
    /// When to stop (default 2000 iterations).
    #[serde(default = "defaults::stop")]
    pub stop: StopRule,
    /// Fraction of the budget, at its end, over which the returned policy
    /// averages the actor's weights (default 0.1).
    #[serde(default = "defaults::policy_average")]
    pub policy_average: f64,
}

mod defaults {
    use super::*;

    pub fn trajectories() -> usize {
        4096
    }
    pub fn horizon() -> usize {
        80
    }
    pub fn chunk_size() -> usize {
        256
    }
    pub fn gamma() -> f64 {
        0.98
    }
    pub fn eta_distance() -> f64 {
        120.0
    }
    pub fn policy_average() -> f64 {
        0.1
    }
    pub fn precision() -> Precision {
        Precision::F32
    }
    pub fn critic_stride() -> usize {
        8
    }
    pub fn actor_lr() -> Schedule {
        Schedule::Linear { start: 1e-3, end: 5e-5, iterations: 2000 }
    }
    pub fn critic_lr() -> Schedule {
        Schedule::Constant(2e-4)
    }
    pub fn stop() -> StopRule {
        StopRule::iterations(2000)
    }
}

impl CcacPiConfig {
    /// The preset with `delta` and every other setting at its default.
    pub fn new(delta: f64) -> Self {
        Self {
            delta,
            trajectories: defaults::trajectories(),
            horizon: defaults::horizon(),
            chunk_size: defaults::chunk_size(),
            gamma: defaults::gamma(),
            eta: None,
            eta_distance: defaults::eta_distance(),
            precision: defaults::precision(),
            multiplier: PiLagrangian::default(),
            actor: NetworkConfig::default(),
            critic: NetworkConfig::default(),
            critic_stride: defaults::critic_stride(),
            cost: ConstraintCost::default(),
            storage: Storage::default(),
            actor_lr: defaults::actor_lr(),
            critic_lr: defaults::critic_lr(),
            stop: defaults::stop(),
            policy_average: defaults::policy_average(),
        }
    }
}

impl From<CcacPiConfig> for CcacConfig {
    /// The full CCAC configuration the preset stands for.
    fn from(p: CcacPiConfig) -> Self {
        CcacConfig {
            delta: p.delta,
            trajectories: p.trajectories,
            horizon: p.horizon,
            chunk_size: p.chunk_size,
            gamma: p.gamma,
            // The paper's eta stands in the full form when the preset's is
            // measured from the plant; `eta_distance` then overrides it.
            eta: p.eta.unwrap_or(10.0),
            eta_distance: if p.eta.is_some() { None } else { Some(p.eta_distance) },
            precision: p.precision,
            penalty: PenaltyRule::Lagrangian(p.multiplier),
            weighting: Weighting::Unit,
            actor: p.actor,
            critic: p.critic,
            inputs: InputScaling::Standardized,
            critic_output: InputScaling::Standardized,
            critic_states: CriticStates::Every(p.critic_stride),
            cost: p.cost,
            storage: p.storage,
            actor_lr: p.actor_lr,
            critic_lr: p.critic_lr,
            stop: p.stop,
            policy_average: p.policy_average,
        }
    }
}

/// `eta` as a plain number in experiment files (`eta: 30.0`), not as
/// RON's `Some(30.0)`.
mod plain_option {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match value {
            Some(v) => s.serialize_f64(*v),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        f64::deserialize(d).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_needs_only_delta() {
        let p: CcacPiConfig = ron::from_str("(delta: 0.1)").unwrap();
        assert_eq!(p, CcacPiConfig::new(0.1));
        let full = CcacConfig::from(p);
        assert_eq!(full.penalty.method_name(), "CCAC-PI");
        assert_eq!(full.critic_states, CriticStates::Every(8));
        full.validate("algorithm").unwrap();
        let p: CcacPiConfig = ron::from_str("(delta: 0.01, horizon: 40, critic_stride: 4)").unwrap();
        assert_eq!((p.horizon, p.critic_stride, p.trajectories), (40, 4, 4096));
        assert!(ron::from_str::<CcacPiConfig>("(delta: 0.1, weighting: Raw)").is_err());
    }

    #[test]
    fn eta_is_measured_from_the_plant_unless_it_is_given() {
        let measured = CcacConfig::from(CcacPiConfig::new(0.1));
        assert_eq!(measured.eta_distance, Some(120.0));
        let p: CcacPiConfig = ron::from_str("(delta: 0.1, eta: 30.0)").unwrap();
        assert_eq!(p.eta, Some(30.0));
        let fixed = CcacConfig::from(p.clone());
        assert_eq!((fixed.eta, fixed.eta_distance), (30.0, None));
        // A saved preset reads back as it was written.
        let text = ron::to_string(&p).unwrap();
        assert!(text.contains("eta:30.0"), "{text}");
        assert_eq!(ron::from_str::<CcacPiConfig>(&text).unwrap(), p);
        let default = CcacPiConfig::new(0.1);
        assert_eq!(ron::from_str::<CcacPiConfig>(&ron::to_string(&default).unwrap()).unwrap(), default);
    }
}
