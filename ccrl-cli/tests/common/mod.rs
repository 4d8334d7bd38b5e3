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

/// A tiny CCAC experiment: seconds to train, the shape of the shipped
/// files. Tests derive variants by replacing parts of its text.
#[allow(dead_code)]
pub const TINY: &str = r#"
// A tiny CCAC run: small enough for a test, same shape as the shipped files.
(
    name: "tiny",
    seed: 7,
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Ccac((
        delta: 0.1,
        trajectories: 256,
        horizon: 20,
        chunk_size: 64,
        gamma: 0.98,
        eta: 10.0,
        weighting: Relative,
        actor: (hidden: [16, 16], activation: Relu),
        critic: (hidden: [16, 16], activation: Relu),
        actor_lr: Exponential(start: 1e-3, end: 1e-4, iterations: 30),
        critic_lr: Constant(1e-3),
        stop: (max_iterations: 30),
    )),
    evaluation: (trajectories: 2000, reward_steps: 100, reward_trajectories: 500, chunk_size: 250),
)
"#;
