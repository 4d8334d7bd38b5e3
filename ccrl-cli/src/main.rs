//! `ccrl-cli`: trains chance-constrained policies from RON experiment
//! files and evaluates them, on the shipped plants.

use std::process::ExitCode;

fn main() -> ExitCode {
    ccrl_cli::App::new().run()
}
