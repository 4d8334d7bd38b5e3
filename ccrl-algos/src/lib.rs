//! Trainers of ccrl.
//!
//! An algorithm says how one iteration goes ([`trainer::Trainer`]); the
//! [`executor::Executor`] owns the loop, the stopping rule and the
//! [`observer::Observer`]s that log, draw progress or keep checkpoints.
//!
//! - [`ccac`]: the chance-constrained actor-critic of the CCAC paper.
//! - [`penalty`]: its adaptive penalty weight, the fixed weight of the FWP
//!   baseline, and the three weightings.
//! - [`mfpd`]: the model-free primal-dual baseline (MF-PD).

pub mod ccac;
pub mod error;
pub mod executor;
pub mod mfpd;
pub mod network;
pub mod observer;
pub mod penalty;
pub mod record;
pub mod trainer;

pub use error::{Error, Result};
