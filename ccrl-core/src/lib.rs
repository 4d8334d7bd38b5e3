//! Core traits and numerics of ccrl, the chance-constrained reinforcement
//! learning framework.
//!
//! A plant is a [`System`]: dynamics, reward and constraint written once,
//! generic over [`Real`] numbers, so that the same code runs on `f64` for
//! simulation and on dual numbers for exact Jacobians ([`jacobian`]).
//! Policies and critics are batched multi-layer perceptrons ([`mlp`]) whose
//! forward and reverse passes are dense matrix products. The [`rollout`]
//! engine simulates many trajectories in parallel and back-propagates a
//! method's objective, given as per-step and terminal cotangents, through
//! the dynamics with an adjoint recursion.
//!
//! This crate does no I/O: configuration files, logging and plotting live in
//! the crates that use it.

pub mod activation;
pub mod adam;
pub mod affine;
pub mod bounds;
pub mod certify;
pub mod check;
pub mod dual_seed;
pub mod elementwise;
mod elementwise_x86;
pub mod error;
pub mod evaluation;
pub mod initial;
pub mod input_map;
pub mod jacobian;
pub mod memory;
pub mod mlp;
pub mod noise;
pub mod noise_density;
pub mod phase_meter;
pub mod plant;
pub mod policy;
pub mod product_meter;
pub mod real;
pub mod rng;
pub mod rollout;
pub mod scalar;
pub mod schedule;
pub mod simulator;
pub mod squash;
pub mod stats;
pub mod stream_copy;
pub mod system;

pub use error::{Error, Result};
pub use plant::Plant;
pub use real::Real;
pub use system::System;
