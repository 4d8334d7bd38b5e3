//! Plants for ccrl.
//!
//! - [`car_following::CarFollowing`]: the stochastic car-following task of
//!   the CCAC paper (section IV), the reference workload.
//! - [`pendulum::Pendulum`]: a nonlinear inverted pendulum with torque noise
//!   and a chance constraint on the angle.
//!
//! [`registry::SystemSpec`] names every plant so that an experiment file can
//! pick one with its parameters; [`registry::AnySystem`] is the built plant.

pub mod car_following;
pub mod pendulum;
pub mod registry;

pub use car_following::CarFollowing;
pub use pendulum::Pendulum;
pub use registry::{AnySystem, SystemSpec};
