//! `room-cli`: every `ccrl-cli` command, with the heated room registered
//! next to the shipped plants. Experiment files say `system: Room((...))`.

mod room;

use std::process::ExitCode;

fn main() -> ExitCode {
    ccrl_cli::App::new().name("room-cli").plant::<room::Room>("Room").run()
}
