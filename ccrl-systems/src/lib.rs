//! Plants for ccrl.
//!
//! - [`car_following::CarFollowing`]: the stochastic car-following task of
//!   the CCAC paper (section IV), the reference workload.
//! - [`car_following_drag::CarFollowingDrag`]: the same task with quadratic
//!   drag and a front car whose speed wanders (nonlinear).
//! - [`pendulum::Pendulum`]: a nonlinear inverted pendulum with torque noise
//!   and a chance constraint on the angle.
//! - [`linear::LinearGaussian`]: any linear Gaussian plant, its matrices
//!   given in the experiment file.
//! - [`two_tanks::TwoTanks`]: two cascaded tanks with Torricelli outflow and
//!   an overflow limit on the lower one (nonlinear).
//!
//! Every plant implements [`ccrl_core::Plant`], so that the command-line
//! tool can register it under a name and experiment files can choose it.

pub mod car_following;
pub mod car_following_drag;
pub mod linear;
pub mod pendulum;
pub mod two_tanks;

pub use car_following::CarFollowing;
pub use car_following_drag::CarFollowingDrag;
pub use linear::LinearGaussian;
pub use pendulum::Pendulum;
pub use two_tanks::TwoTanks;
