//! Helpers shared by the CLI's end-to-end tests.

use std::path::PathBuf;
use std::process::Command;

/// The `ccrl-cli` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ccrl-cli"))
}

/// A fresh, empty temporary folder unique to this test process and `tag`.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ccrl-cli-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
