//! Trainers of ccrl.
//!
//! An algorithm says how one iteration goes ([`trainer::Trainer`]); the
//! [`executor::Executor`] owns the loop, the stopping rule and the
//! [`observer::Observer`]s that log, draw progress or keep checkpoints.
//!
//! - [`ccac`]: the chance-constrained actor-critic of the CCAC paper;
//!   [`ccac_objective`] is what it makes of a rollout (the smoothed cost
//!   and the critic's targets) and [`ccac_rollout`] the rollout engine
//!   with that objective.
//! - [`ccac_pi`]: CCAC-PI, the preset that changes four of its settings.
//! - [`penalty`]: its adaptive penalty weight, the fixed weight of the FWP
//!   baseline, and the three weightings;
//! - [`lagrangian`]: the PI-controlled multiplier of CCAC-PI.
//! - [`mfpd`]: the model-free primal-dual baseline (MF-PD).
//!
//! [`method`] is how a front end sees any of them: settings checked once
//! into a value that builds its trainer and its deployed controller and
//! owns its checkpoint state; [`methods`] holds the shipped ones.
//!
//! Online safety controllers, behind the same [`ccrl_core::policy::Policy`]
//! interface as a learned policy:
//!
//! - [`smpc`]: stochastic-tube model predictive control;
//! - [`shield`]: a policy's action projected onto the actions a backup
//!   controller can keep safe;
//! - [`condensed`]: SMPC's QP condensed into its actions (active-set route);
//! - [`online`]: the base both stand on: the one tightening rule, the row
//!   builder, the soft QP, the shared state, counters and batching;
//! - [`qp`] (Clarabel), [`tube`] and [`reward_model`]: the QPs, the
//!   linearised noise propagation and the local reward model they share.

pub mod ccac;
pub mod ccac_objective;
pub mod ccac_pi;
pub mod ccac_rollout;
pub mod condensed;
pub mod controller_stats;
pub mod error;
pub mod executor;
pub mod lagrangian;
pub mod method;
pub mod methods;
pub mod mfpd;
pub mod network;
pub mod observer;
pub mod online;
pub mod penalty;
pub mod qp;
pub mod record;
pub mod reward_model;
pub mod sharpness;
pub mod shield;
pub mod smpc;
pub mod trainer;
pub mod tube;

pub use error::{Error, Result};
