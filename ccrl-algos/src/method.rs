//! Methods as a front end sees them: a configuration checked once into a
//! value that knows its name, threshold, horizon, discount and stopping
//! rule, builds its trainer and its deployed controller, and owns what its
//! checkpoints hold.
//!
//! The split is linfa's: an experiment file gives a method's settings
//! (`CcacConfig`, `SmpcConfig`, ...), and `check` turns them into the
//! method value ([`crate::methods`]) or says which field is wrong. Nothing
//! downstream validates again. A front end asks plant-independent questions
//! through [`MethodInfo`], and runs the generic pipeline through
//! [`Method`], compiled for the plant's type.

use crate::ccac_objective::ConstraintCost;
use crate::controller_stats::ControllerStats;
use crate::executor::StopRule;
use crate::network::NetworkConfig;
use crate::trainer::Trainer;
use crate::Result;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::policy::{Actor, Policy};
use ccrl_core::Plant;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::fmt::Debug;

/// How a method trains, for the methods that do.
#[derive(Debug, Clone, PartialEq)]
pub struct Training {
    /// When training stops.
    pub stop: StopRule,
    /// Trajectories per iteration.
    pub trajectories: usize,
    /// Whether the chance constraint steers training (false for a policy
    /// trained without it, such as the one a shield wraps).
    pub constrained: bool,
}

/// What a gradient check builds for a method: networks of its shapes, a
/// rollout of at most `trajectories`, and the smoothed cost's sharpness.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckSetup {
    /// The actor's hidden layers.
    pub actor: NetworkConfig,
    /// The critic's (or value function's) hidden layers.
    pub critic: NetworkConfig,
    /// Trajectories of the method's rollout.
    pub trajectories: usize,
    /// Sigmoid sharpness of the smoothed cost.
    pub eta: f64,
    /// When set, `eta` is this multiple of one over the spread of `h`
    /// ([`crate::sharpness`]) instead.
    pub eta_distance: Option<f64>,
    /// What the smoothed cost counts.
    pub cost: ConstraintCost,
}

/// The plant-independent facts of a checked method.
pub trait MethodInfo: Debug + Send + Sync {
    /// The name reports use (`CCAC`, `FWP-20`, `MF-PD`, `SMPC`).
    fn name(&self) -> String;
    /// Allowed failure probability of the chance constraint.
    fn delta(&self) -> f64;
    /// Constraint horizon `N`.
    fn horizon(&self) -> usize;
    /// Discount factor.
    fn gamma(&self) -> f64;
    /// How it trains; `None` for an online method with nothing to train.
    fn training(&self) -> Option<&Training>;
    /// Whether it decides online, each step, around a learned or no policy
    /// (SMPC, shielding): reports pair the other methods against these.
    fn online(&self) -> bool;
    /// What `ccrl-cli check` builds to test a plant under this method.
    fn check_setup(&self) -> CheckSetup;
    /// The checks that need the plant's shape; `field` names the method in
    /// messages.
    fn check_plant(&self, _bounds: &ActionBounds, _field: &str) -> Result<()> {
        Ok(())
    }
}

/// A checked method, with the parts that depend on the plant's type.
pub trait Method: MethodInfo + Clone + Serialize + 'static {
    /// The settings an experiment file gives it.
    type Config: Clone + Debug + PartialEq + Serialize + DeserializeOwned;
    /// What its checkpoints hold.
    type State: SavedState;
    /// Its trainer on plant `S`.
    type Trainer<'a, S: Plant>: MethodTrainer<State = Self::State>;
    /// Its controller on plant `S`, as deployed.
    type Controller<S: Plant>: DeployedPolicy;

    /// Checks `config`; `field` names it in messages.
    fn check(config: Self::Config, field: &str) -> Result<Self>;
    /// The settings it was checked from.
    fn config(&self) -> &Self::Config;
    /// A trainer on `system` from `initial`: fresh, or continuing `resume`.
    fn trainer<'a, S: Plant>(
        &self,
        system: &'a S,
        initial: &'a InitialDistribution,
        seed: u64,
        resume: Option<Self::State>,
    ) -> Result<Self::Trainer<'a, S>>;
    /// The controller that is deployed and evaluated; `actor` is the
    /// trained network, needed by every method that trains.
    fn controller<S: Plant>(
        &self,
        system: &S,
        initial: &InitialDistribution,
        actor: Option<Actor>,
    ) -> Result<Self::Controller<S>>;
}

/// A trainer as a front end runs it: the executor's [`Trainer`] plus what
/// is saved of it.
pub trait MethodTrainer: Trainer {
    /// What its checkpoints hold.
    type State: SavedState;
    /// Its full state.
    fn saved_state(&self) -> Self::State;
    /// The deterministic policy that is deployed.
    fn policy(&self) -> &Actor;
    /// Other networks worth saving, as (file name, JSON).
    fn extras(&self) -> Result<Vec<(&'static str, String)>>;
}

/// A trainer's checkpointed state, under a name of its own so that a
/// checkpoint of one trainer is not read as another's.
pub trait SavedState: Clone + Debug + PartialEq + Serialize + DeserializeOwned {
    /// The name a checkpoint files it under.
    const KIND: &'static str;
    /// Iterations done.
    fn iteration(&self) -> u64;
}

/// A policy as deployed and evaluated, with the step counts of an online
/// controller.
pub trait DeployedPolicy: Policy {
    /// Step counts (`None` for a plain network).
    fn stats(&self) -> Option<ControllerStats> {
        None
    }
    /// Zeroes the step counts.
    fn reset_stats(&self) {}
}

impl DeployedPolicy for Actor {}

/// The trainer and state of a method with nothing to train: no value of
/// either exists.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub enum Untrained {}

impl SavedState for Untrained {
    const KIND: &'static str = "Untrained";
    fn iteration(&self) -> u64 {
        match *self {}
    }
}

impl Trainer for Untrained {
    fn name(&self) -> &str {
        match *self {}
    }
    fn iteration(&self) -> u64 {
        match *self {}
    }
    fn next_iter(&mut self) -> Result<crate::record::IterationRecord> {
        match *self {}
    }
}

impl MethodTrainer for Untrained {
    type State = Untrained;
    fn saved_state(&self) -> Untrained {
        match *self {}
    }
    fn policy(&self) -> &Actor {
        match *self {}
    }
    fn extras(&self) -> Result<Vec<(&'static str, String)>> {
        match *self {}
    }
}
