//! The registry path end to end: the example's binary runs `check`, `run`
//! and `eval` on its own plant, resumes a killed run to the same result,
//! and names its plant among the registered ones when a file misspells it.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_room-cli"))
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("room-cli-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Small enough for a test, long enough to be killed mid-way.
const EXPERIMENT: &str = r#"(
    name: "room_tiny",
    seed: 1,
    system: Room((price: 2.0)),
    initial: UniformBox(low: [19.5, -5.0], high: [22.0, 5.0]),
    algorithm: CcacPi((
        delta: 0.1, trajectories: 256, horizon: 20, chunk_size: 64, critic_stride: 4,
        actor: (hidden: [16, 16], activation: Relu), critic: (hidden: [16, 16], activation: Relu),
        stop: (max_iterations: 1000),
    )),
    evaluation: (trajectories: 2000, reward_steps: 60, reward_trajectories: 200, chunk_size: 250),
    checkpoint_every: 5,
)"#;

fn summary(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("wall_seconds");
    m.remove("eval_seconds");
    v
}

#[test]
fn a_registered_plant_runs_under_every_command_and_resumes_exactly() {
    let dir = temp_dir("all");
    let exp = dir.join("room.ron");
    std::fs::write(&exp, EXPERIMENT).unwrap();

    let check = bin().arg("check").arg(&exp).arg("--samples").arg("50").output().unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{text}{}", String::from_utf8_lossy(&check.stderr));
    assert!(text.contains("plant Room with 2 states, 1 actions, 2 noise inputs"), "{text}");

    let whole = dir.join("whole");
    let o = bin().arg("run").arg(&exp).arg("--out").arg(&whole).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&whole);
    assert_eq!(s["iterations"], 1000);
    // Trained on the room, the policy heats: p_s is far above that of a
    // heater left off (which lets the room cool below 19 °C in most starts).
    assert!(s["safe_probability"].as_f64().unwrap() > 0.8, "{s}");

    let e = bin().arg("eval").arg(&whole).output().unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let again: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(again["safe_probability"], s["safe_probability"], "eval repeats the run's evaluation");

    let broken = dir.join("broken");
    let mut child = bin()
        .arg("run")
        .arg(&exp)
        .arg("--out")
        .arg(&broken)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let rows = std::fs::read_to_string(broken.join("metrics.csv")).map(|t| t.lines().count()).unwrap_or(0);
        if rows > 60 {
            break;
        }
        assert!(Instant::now() < deadline, "the run made no progress");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!broken.join("summary.json").exists() && broken.join("checkpoint.json").exists());
    let r = bin().arg("run").arg("--resume").arg(&broken).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(summary(&broken), s, "the resumed run ends like the uninterrupted one");
    assert_eq!(std::fs::read(broken.join("policy.json")).unwrap(), std::fs::read(whole.join("policy.json")).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_misspelt_plant_lists_the_registered_ones_with_its_position() {
    let dir = temp_dir("typo");
    let exp = dir.join("typo.ron");
    std::fs::write(&exp, EXPERIMENT.replace("Room((price", "Rooms((price")).unwrap();
    let o = bin().arg("run").arg(&exp).arg("--out").arg(dir.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("typo.ron:4:13") && err.contains("unknown plant `Rooms`"), "{err}");
    assert!(err.contains("CarFollowing") && err.contains("Room"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
