//! Rare-event estimation of a controller's failure probability
//! `p_fail = Pr{exists t in 1..=N: h(s_t) >= 0}`, for any [`System`](crate::System),
//! initial distribution and [`Policy`](crate::policy::Policy).
//!
//! Three estimators share one result type, [`FailureEstimate`]: the
//! estimate, a 95% interval, a one-sided upper bound at a chosen
//! confidence, and the cost in simulated plant steps.
//!
//! - [`monte_carlo`]: plain sampling with exact Clopper–Pearson bounds.
//!   Assumes nothing; costs about `400 / p_fail` trajectories for 10%
//!   relative error.
//! - [`splitting`]: adaptive multilevel splitting on whole trajectories,
//!   scored by `max_t h(s_t)`. Needs only simulation, so it works for every
//!   controller, online ones included (a branch replays its parent's noise
//!   from `t = 0`, so controller memory is reproduced exactly). Assumes a
//!   deterministic controller and a score that rises gradually towards
//!   failure.
//! - [`importance`]: importance sampling around the design points of the
//!   noise sequence. Needs the plant's noise density
//!   ([`System::noise_density`](crate::System::noise_density)) and refuses
//!   a plant without one.
//!
//! Every draw comes from streams of purpose
//! [`Purpose::Certify`](crate::rng::Purpose::Certify), so certifying changes
//! no other result, and work is split into fixed chunks reduced in order, so
//! a seed gives the same certificate on any number of threads.

pub mod beta_quantile;
pub mod chunks;
pub mod clopper_pearson;
pub mod closed_loop;
pub mod design_point;
pub mod error;
pub mod estimate;
pub mod importance;
pub mod monte_carlo;
pub mod settings;
pub mod splitting;
pub mod student;

pub use error::CertifyError;
pub use estimate::{FailureEstimate, Method};
pub use settings::{CertifySettings, StopRule};
