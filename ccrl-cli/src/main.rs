//! `ccrl-cli`: trains chance-constrained policies from RON experiment
//! files and evaluates them.

mod config;
mod metrics;
mod plot;
mod progress;
mod run;
mod summary;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "ccrl-cli", version, about = "Chance-constrained reinforcement learning on stochastic systems")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train on an experiment file, evaluate, and write the results.
    Run {
        /// The experiment (RON).
        experiment: PathBuf,
        /// Output folder [default: results/<experiment name>/].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite a folder that already holds a finished run.
        #[arg(long)]
        force: bool,
    },
    /// Re-evaluate the policy saved in a run folder and print the summary.
    Eval {
        /// A folder written by `run`.
        dir: PathBuf,
        /// Trajectories for the safe probability [default: the experiment's].
        #[arg(long)]
        trajectories: Option<usize>,
    },
}

/// Exit code of bad input (configuration, arguments).
const EXIT_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { experiment, out, force } => run::run(&experiment, out, force),
        Command::Eval { dir, trajectories } => run::eval(&dir, trajectories),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<run::InputError>().is_some() {
                ExitCode::from(EXIT_INPUT)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
