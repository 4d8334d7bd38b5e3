//! The library behind `ccrl-cli`: experiment files, every command, and the
//! files they write. [`App`] is the whole command-line application; the
//! shipped binary is `App::new().run()`, and a user's crate registers its
//! own plants on it (`App::new().plant::<Room>("Room").run()`).

pub mod app;
pub mod batch_plant;
pub mod bench;
pub mod bench_training;
pub mod bench_training_report;
pub mod certify;
pub mod certify_on;
pub mod check;
pub mod checkpoint;
pub mod completeness;
pub mod config;
pub mod controller;
pub mod error;
pub mod files;
pub mod host_steal;
pub mod memory_trip;
pub mod metrics;
pub mod outcomes;
pub mod paired;
pub mod pipeline;
pub mod plant_registry;
pub mod plot;
pub mod progress;
pub mod run;
pub mod run_table;
pub mod slurm;
pub mod suite;
pub mod summary;
pub mod together_floor;

pub use app::App;
