//! The library behind `ccrl-cli`: experiment files, the `run` and `eval`
//! commands, and the files they write. The binary is a thin argument parser
//! over it; tests drive it directly.

pub mod bench;
pub mod check;
pub mod checkpoint;
pub mod completeness;
pub mod config;
pub mod controller;
pub mod files;
pub mod metrics;
pub mod outcomes;
pub mod paired;
pub mod plot;
pub mod progress;
pub mod run;
pub mod slurm;
pub mod suite;
pub mod summary;
