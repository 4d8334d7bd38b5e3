//! Reliability end to end: a run killed with SIGKILL and resumed ends
//! exactly like an uninterrupted one; the thread count does not change
//! results; a diverging plant stops with a clear error and keeps its last
//! good checkpoint; corrupted checkpoints are refused.

mod common;

use common::{bin, temp_dir};

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Long enough to be killed mid-way, small enough for a test.
const EXPERIMENT: &str = r#"(
    name: "resumable",
    seed: 3,
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Ccac((
        delta: 0.1,
        trajectories: 512,
        horizon: 30,
        chunk_size: 64,
        gamma: 0.98,
        eta: 10.0,
        weighting: Unit,
        actor: (hidden: [32, 32], activation: Relu),
        critic: (hidden: [32, 32], activation: Relu),
        actor_lr: Exponential(start: 1e-3, end: 1e-4, iterations: 400),
        critic_lr: Constant(1e-3),
        stop: (max_iterations: 400),
    )),
    evaluation: (trajectories: 2000, reward_steps: 100, reward_trajectories: 500, chunk_size: 250),
    checkpoint_every: 7,
)"#;

/// The same run with CCAC-PI, whose multiplier, its average of `p_s`
/// (about seven iterations at this `estimate_error`), the mean of its last
/// 300 iterates (`policy_average`) and standardised networks must survive
/// a checkpoint too.
const PRESET: &str = r#"(
    name: "resumable_pi",
    seed: 3,
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: CcacPi((
        delta: 0.1, trajectories: 512, horizon: 30, chunk_size: 64, critic_stride: 5,
        multiplier: (estimate_error: Some(0.05)),
        policy_average: 0.75,
        actor: (hidden: [32, 32], activation: Relu), critic: (hidden: [32, 32], activation: Relu),
        actor_lr: Exponential(start: 1e-3, end: 1e-4, iterations: 400),
        stop: (max_iterations: 400),
    )),
    evaluation: (trajectories: 2000, reward_steps: 100, reward_trajectories: 500, chunk_size: 250),
    checkpoint_every: 7,
)"#;

/// metrics.csv without the wall-clock column, which measures time and so
/// cannot repeat.
fn metrics_without_time(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    text.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(1);
            f.join(",")
        })
        .collect()
}

/// summary.json without its timings.
fn summary_without_time(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("wall_seconds");
    m.remove("eval_seconds");
    v
}

fn run_to_end(exp: &Path, out: &Path, threads: &str) {
    let o = bin().env("RAYON_NUM_THREADS", threads).arg("run").arg(exp).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn killed_and_resumed_run_matches_an_uninterrupted_one_and_threads_do_not_matter() {
    let whole = check_resume(EXPERIMENT, "resume");
    let _ = std::fs::remove_dir_all(whole.parent().unwrap());
}

#[test]
fn a_killed_and_resumed_ccac_pi_run_matches_an_uninterrupted_one() {
    let whole = check_resume(PRESET, "resume-pi");
    // The multiplier moved, so the resumed run had to restore it.
    let metrics = std::fs::read_to_string(whole.join("metrics.csv")).unwrap();
    assert!(metrics.lines().skip(1).any(|l| l.split(',').nth(5).unwrap().parse::<f64>().unwrap() > 0.0));
    assert!(metrics.lines().next().unwrap().contains("safe_estimate"), "the averaged estimate is recorded");
    let _ = std::fs::remove_dir_all(whole.parent().unwrap());
}

/// Runs `experiment` whole on two and on one thread, and killed then
/// resumed; all three must agree. Returns the whole run's folder.
fn check_resume(experiment: &str, tag: &str) -> std::path::PathBuf {
    let dir = temp_dir(tag);
    let exp = dir.join("resumable.ron");
    std::fs::write(&exp, experiment).unwrap();

    let whole = dir.join("whole");
    run_to_end(&exp, &whole, "2");
    let one_thread = dir.join("one-thread");
    run_to_end(&exp, &one_thread, "1");
    assert_eq!(metrics_without_time(&whole), metrics_without_time(&one_thread), "1 vs 2 threads");
    assert_eq!(summary_without_time(&whole), summary_without_time(&one_thread));

    // Kill a run once it is well past a checkpoint, then resume it.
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
        if rows > 120 {
            break;
        }
        assert!(Instant::now() < deadline, "the run made no progress");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on Unix.
    child.wait().unwrap();
    assert!(!broken.join("summary.json").exists(), "killed before the end");
    assert!(broken.join("checkpoint.json").exists());

    // A plain `run` refuses the unfinished folder and points at --resume.
    let again = bin().arg("run").arg(&exp).arg("--out").arg(&broken).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));

    let resumed = bin().arg("run").arg("--resume").arg(&broken).output().unwrap();
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert_eq!(metrics_without_time(&whole), metrics_without_time(&broken), "resumed metrics differ");
    assert_eq!(summary_without_time(&whole), summary_without_time(&broken), "resumed summary differs");
    assert_eq!(
        std::fs::read(whole.join("policy.json")).unwrap(),
        std::fs::read(broken.join("policy.json")).unwrap(),
        "resumed policy differs"
    );
    whole
}

#[test]
fn corrupted_checkpoints_are_refused_without_panic() {
    let dir = temp_dir("corrupt");
    let exp = dir.join("e.ron");
    std::fs::write(&exp, EXPERIMENT.replace("max_iterations: 400", "max_iterations: 10")).unwrap();
    let out = dir.join("out");
    run_to_end(&exp, &out, "2");
    std::fs::remove_file(out.join("summary.json")).unwrap();
    let good = std::fs::read(out.join("checkpoint.json")).unwrap();
    let half = good[..good.len() / 2].to_vec();
    let mut flipped = good.clone();
    let at = flipped.iter().position(|b| *b == b'[').unwrap();
    flipped[at] = b'{';
    let wrong_count =
        String::from_utf8(good.clone()).unwrap().replacen("\"iteration\": 10", "\"iteration\": 9", 1).into_bytes();
    for (i, bytes) in [half, flipped, b"\x00\xff garbage".to_vec(), Vec::new(), wrong_count].iter().enumerate() {
        std::fs::write(out.join("checkpoint.json"), bytes).unwrap();
        let o = bin().arg("run").arg("--resume").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains("checkpoint"), "case {i}: {err}");
        assert!(!err.contains("panicked"), "case {i}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_diverging_plant_stops_with_the_iteration_and_quantity_named() {
    let dir = temp_dir("diverge");
    // Gravity of 1e300 sends the pendulum's state to infinity within a few steps.
    let exp_text = r#"(
        name: "blowup",
        system: Pendulum((gravity: 1e300)),
        initial: UniformBox(low: [0.1, 0.0], high: [0.2, 0.0]),
        algorithm: Ccac((
            delta: 0.1, trajectories: 64, horizon: 20, chunk_size: 32, gamma: 0.98, eta: 10.0,
            weighting: Relative,
            actor: (hidden: [8], activation: Tanh), critic: (hidden: [8], activation: Tanh),
            actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
            stop: (max_iterations: 20),
        )),
        checkpoint_every: 1,
    )"#;
    let exp = dir.join("blowup.ron");
    std::fs::write(&exp, exp_text).unwrap();
    let o = bin().arg("run").arg(&exp).arg("--out").arg(dir.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("diverged at iteration 0") && err.contains("not finite"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("out").join("summary.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
