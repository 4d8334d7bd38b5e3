//! The shipped methods as checked values ([`crate::method::Method`]): each
//! module turns its experiment-file settings into the method, and says how
//! the method trains, what it saves and what it deploys.
//!
//! A new method is one more module here and one variant in a front end's
//! experiment schema.

pub mod ccac;
pub mod mfpd;
pub mod shield;
pub mod smpc;

/// The sigmoid sharpness `ccrl-cli check` smooths the cost with for methods
/// that have none of their own (the paper's CCAC value).
pub const CHECK_ETA: f64 = 10.0;
