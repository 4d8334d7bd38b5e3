//! End-to-end: `ccrl-cli certify` on a tiny trained run: a certificate that
//! parses and leaves `summary.json` alone, and clear errors (exit code 2)
//! for a run without a policy, a target beyond the budget and an
//! estimator that does not apply.

mod common;

use common::{bin, temp_dir, TINY};
use std::path::Path;

/// The shared tiny experiment, with a name, seed and sizes of its own.
fn tiny() -> String {
    TINY.replace("name: \"tiny\"", "name: \"tiny_certify\"")
        .replace("seed: 7", "seed: 3")
        .replace("iterations: 30", "iterations: 20")
        .replace("reward_steps: 100, reward_trajectories: 500", "reward_steps: 50, reward_trajectories: 200")
}

/// Trains the tiny run into `dir/out`.
fn trained(dir: &Path) -> std::path::PathBuf {
    let exp = dir.join("tiny.ron");
    std::fs::write(&exp, tiny()).unwrap();
    let out = dir.join("out");
    let run = bin().arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    assert!(run.status.success(), "run failed: {}", String::from_utf8_lossy(&run.stderr));
    out
}

#[test]
fn certify_writes_a_certificate_and_rejects_bad_input() {
    let dir = temp_dir("certify");
    let out = trained(&dir);
    let summary = std::fs::read(out.join("summary.json")).unwrap();

    // The tiny policy is very safe, which only importance sampling
    // resolves quickly; the other two are checked on their budget errors.
    let ok = bin().args(["certify", "--method", "importance", "--relative-error", "0.2"]).arg(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(ok.status.success(), "importance: {}", String::from_utf8_lossy(&ok.stderr));
    assert!(["CERTIFIED", "VIOLATED", "INCONCLUSIVE"].iter().any(|v| stdout.starts_with(v)), "{stdout}");
    let cert: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("certificate.json")).unwrap()).unwrap();
    let (p, low, high) = (
        cert["estimate"].as_f64().unwrap(),
        cert["interval_95"]["low"].as_f64().unwrap(),
        cert["interval_95"]["high"].as_f64().unwrap(),
    );
    assert!(low <= p && p <= high && cert["upper_bound"].as_f64().unwrap() >= p, "{cert}");
    assert!(cert["relative_error"].as_f64().unwrap() <= 0.2 && cert["simulated_steps"].as_u64().unwrap() > 0);
    assert_eq!(cert["seed"], 0);
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), summary, "summary.json changed");

    let over = bin()
        .args(["certify", "--method", "mc", "--relative-error", "0.01", "--budget", "10000"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&over.stderr);
    assert_eq!(over.status.code(), Some(2), "{err}");
    assert!(err.contains("needs about") && err.contains("budget of 10000"), "{err}");

    let bad = bin().args(["certify", "--confidence", "1.5"]).arg(&out).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("confidence"));

    std::fs::remove_file(out.join("policy.json")).unwrap();
    let missing = bin().arg("certify").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(missing.status.code(), Some(2), "{err}");
    assert!(err.contains("no policy.json"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
