//! The command-line application as a library: [`App`] registers plants and
//! runs every `ccrl-cli` command on them. The shipped binary is
//! `App::new().run()`; a user's binary adds its own plants:
//!
//! ```no_run
//! # use ccrl_cli::App;
//! # type Room = ccrl_systems::CarFollowing;
//! fn main() -> std::process::ExitCode {
//!     App::new().plant::<Room>("Room").run()
//! }
//! ```
//!
//! Its experiment files then say `system: Room((...))`, and `run`, `eval`,
//! `check`, `suite`, `report` and `bench` work on them as on the shipped
//! plants.

use crate::bench_training::TrainingBenchPlan;
use crate::error::EXIT_INPUT;
use crate::plant_registry::{self, PlantRegistry, RegistryError};
use crate::run;
use ccrl_core::scalar::Precision;
use ccrl_core::Plant;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

/// The `ccrl-cli` application with its registered plants.
#[derive(Debug)]
pub struct App {
    registry: PlantRegistry,
    refused: Vec<RegistryError>,
    name: &'static str,
}

impl Default for App {
    fn default() -> Self {
        Self::new()
    }
}

impl App {
    /// The application with the shipped plants registered.
    pub fn new() -> Self {
        Self { registry: PlantRegistry::shipped(), refused: Vec::new(), name: "ccrl-cli" }
    }

    /// The application with no plants registered.
    pub fn empty() -> Self {
        Self { registry: PlantRegistry::empty(), ..Self::new() }
    }

    /// Registers plant type `P` under `name` (what experiment files write
    /// as `system: name((...))`). A refused name is reported when the
    /// application runs.
    pub fn plant<P: Plant>(mut self, name: &'static str) -> Self {
        if let Err(e) = self.registry.register::<P>(name) {
            self.refused.push(e);
        }
        self
    }

    /// The program name shown in help and usage lines.
    pub fn name(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }

    /// Parses the process's arguments and runs the command.
    pub fn run(self) -> ExitCode {
        self.run_with(std::env::args_os())
    }

    /// Parses `args` (the first is the program) and runs the command.
    pub fn run_with<I: IntoIterator<Item = T>, T: Into<OsString> + Clone>(self, args: I) -> ExitCode {
        if let Some(e) = self.refused.first() {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INPUT);
        }
        let matches = Cli::command().name(self.name).bin_name(self.name).get_matches_from(args);
        let cli = match Cli::from_arg_matches(&matches) {
            Ok(cli) => cli,
            Err(e) => e.exit(),
        };
        if plant_registry::install(self.registry).is_err() {
            eprintln!("error: the plant registry was already in use before the application started");
            return ExitCode::FAILURE;
        }
        execute(cli.command)
    }
}

#[derive(Parser)]
#[command(version, about = "Chance-constrained reinforcement learning on stochastic systems")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train on an experiment file, evaluate, and write the results.
    Run {
        /// The experiment (RON); with --resume, taken from the run folder.
        #[arg(required_unless_present = "resume")]
        experiment: Option<PathBuf>,
        /// Output folder [default: results/<experiment name>/].
        #[arg(long, conflicts_with = "resume")]
        out: Option<PathBuf>,
        /// Overwrite a folder that already holds a run.
        #[arg(long, conflicts_with = "resume")]
        force: bool,
        /// Continue the interrupted run in this folder from its checkpoint.
        #[arg(long, value_name = "DIR")]
        resume: Option<PathBuf>,
        /// Replace the experiment's seed.
        #[arg(long, conflicts_with = "resume")]
        seed: Option<u64>,
    },
    /// Run every run of a suite file (method x threshold x seed), then report.
    Suite {
        /// The suite (RON).
        suite: PathBuf,
        /// Output folder [default: results/<suite name>/].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one independent `ccrl-cli run` command per run instead (for
        /// GNU parallel or a job array), then the `report` command.
        #[arg(long)]
        list: bool,
        #[command(flatten)]
        slurm: crate::slurm::SlurmArgs,
    },
    /// Rebuild tables and figures from the finished run folders in DIR.
    Report {
        /// A folder of run folders.
        dir: PathBuf,
        /// The suite file, for the trajectory figure and curve selection
        /// [default: DIR/suite.ron if present].
        #[arg(long)]
        suite: Option<PathBuf>,
        /// Exit non-zero unless every run of the suite has finished.
        #[arg(long, requires = "suite")]
        require_complete: bool,
    },
    /// Check a plant: every num-dual Jacobian and the whole-rollout gradient
    /// against finite differences; exits non-zero above tolerance.
    Check {
        /// The experiment (RON) naming the plant.
        experiment: PathBuf,
        /// Sampled (state, action, noise) points.
        #[arg(long, default_value_t = 200)]
        samples: usize,
        /// Random directions for the rollout gradient.
        #[arg(long, default_value_t = 3)]
        directions: usize,
    },
    /// Time one step of every method (the paper's table IV): writes
    /// compute_time.md and compute_time.csv.
    Bench {
        /// An experiment file, a suite file, a run folder or a folder of run
        /// folders. Trained methods need their run folder (results/<name>/,
        /// or the suite's folders).
        target: PathBuf,
        /// Output folder [default: the run or suite folder].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Closed-loop trajectories timed per method.
        #[arg(long, default_value_t = 20)]
        trajectories: usize,
        /// Also time SMPC at this prediction horizon.
        #[arg(long, default_value_t = 20)]
        short_horizon: usize,
        /// Time whole training iterations of the CCAC experiment TARGET
        /// instead, against their matrix-product floor: writes
        /// training_time.md, training_time.csv and training_rounds.csv.
        #[arg(long)]
        training: bool,
        /// With --training: timed iterations per variant.
        #[arg(long, default_value_t = 12)]
        iterations: usize,
        /// With --training: untimed iterations per variant first.
        #[arg(long, default_value_t = 2)]
        warmup: usize,
        /// With --training: thread counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// With --training: number types of the actor's passes,
        /// comma-separated (f32, f64).
        #[arg(long, value_delimiter = ',', default_value = "f32,f64", value_parser = parse_precision)]
        precision: Vec<Precision>,
    },
    /// Re-evaluate the policy saved in a run folder and print the summary
    /// (and, at the experiment's own sample size, rewrite outcomes.csv).
    Eval {
        /// A folder written by `run`.
        dir: PathBuf,
        /// Trajectories for the safe probability [default: the experiment's].
        #[arg(long)]
        trajectories: Option<usize>,
    },
    /// Estimate the failure probability of the run in RUN_DIR by a rare-event method (down to 1e-6 and below); writes certificate.json and prints a verdict against the run's 1 - delta
    Certify {
        /// The run folder
        dir: PathBuf,
        #[command(flatten)]
        args: crate::certify::CertifyArgs,
    },
}

fn execute(command: Command) -> ExitCode {
    let result = match command {
        Command::Run { resume: Some(dir), .. } => run::resume(&dir),
        Command::Run { experiment, out, force, resume: None, seed } => {
            run::run_with(&experiment.expect("clap requires it without --resume"), out, force, seed)
        }
        Command::Suite { suite, out, slurm, .. } if slurm.slurm => crate::slurm::write_suite(&suite, out, &slurm),
        Command::Suite { suite, out, list, .. } => crate::suite::suite(&suite, out, list),
        Command::Report { dir, suite, require_complete } => {
            crate::suite::report_checked(&dir, suite.as_deref(), require_complete)
        }
        Command::Eval { dir, trajectories } => run::eval(&dir, trajectories),
        Command::Certify { dir, args } => crate::certify::certify(&dir, &args),
        Command::Bench { target, out, training: true, iterations, warmup, threads, precision, .. } => {
            let plan = TrainingBenchPlan { iterations, warmup, threads, precisions: precision };
            crate::bench_training::bench_training(&target, out, &plan).map(|_| ())
        }
        Command::Bench { target, out, trajectories, short_horizon, .. } => {
            crate::bench::bench(&target, out, trajectories, Some(short_horizon)).map(|_| ())
        }
        Command::Check { experiment, samples, directions } => {
            match crate::check::check(&experiment, samples, directions) {
                Ok(outcome) if outcome.passed() => Ok(()),
                Ok(_) => {
                    eprintln!("error: some derivatives disagree with finite differences (see FAIL above)");
                    return ExitCode::FAILURE;
                }
                Err(e) => Err(e),
            }
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => crate::error::report(&e),
    }
}

/// Reads `f32` or `f64`.
fn parse_precision(text: &str) -> std::result::Result<Precision, String> {
    match text {
        "f32" => Ok(Precision::F32),
        "f64" => Ok(Precision::F64),
        other => Err(format!("{other:?}: expected f32 or f64")),
    }
}
