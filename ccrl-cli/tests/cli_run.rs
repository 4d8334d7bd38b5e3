//! End-to-end: `ccrl-cli run` and `ccrl-cli eval` on a tiny experiment,
//! checking that every output parses and agrees with the others.

mod common;

use common::{bin, temp_dir, TINY};

use std::path::Path;

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn run_writes_consistent_outputs_and_eval_reproduces_them() {
    let dir = temp_dir("run");
    let exp = dir.join("tiny.ron");
    std::fs::write(&exp, TINY).unwrap();
    let out = dir.join("out");
    let status = bin().arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    assert!(status.status.success(), "run failed: {}", String::from_utf8_lossy(&status.stderr));

    // metrics.csv: a header and one row per iteration, all numbers.
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "iteration",
        "wall_seconds",
        "safe_probability",
        "reward_objective",
        "constraint_objective",
        "penalty_weight",
        "critic_loss",
        "actor_lr",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|f| f.parse::<f64>().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 30);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i as f64);
        assert!((0.0..=1.0).contains(&r[2]));
        assert!(r.iter().all(|v| v.is_finite()));
    }
    // The penalty weight is zero exactly when the training p_s meets the threshold.
    let (ps_col, w_col) = (2, header.iter().position(|c| *c == "penalty_weight").unwrap());
    for r in &rows {
        assert_eq!(r[w_col] == 0.0, r[ps_col] >= 0.9, "row {r:?}");
    }

    // summary.json: required keys, consistent with metrics and itself.
    let s = read_json(&out.join("summary.json"));
    for key in [
        "experiment",
        "algorithm",
        "delta",
        "iterations",
        "wall_seconds",
        "safe_probability",
        "safe_probability_ci",
        "eval_trajectories",
        "discounted_reward",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(s["experiment"], "tiny");
    assert_eq!(s["algorithm"], "CCAC");
    assert_eq!(s["iterations"], 30);
    assert_eq!(s["eval_trajectories"], 2000);
    let p = s["safe_probability"].as_f64().unwrap();
    let ci: Vec<f64> = s["safe_probability_ci"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(ci[0] <= p && p <= ci[1] && ci[1] - ci[0] < 0.1, "{p} {ci:?}");
    let last_ps = rows.last().unwrap()[ps_col];
    assert_eq!(s["final_training_safe_probability"].as_f64().unwrap(), last_ps);
    assert!(s["wall_seconds"].as_f64().unwrap() >= rows.last().unwrap()[1]);
    assert!(s["discounted_reward"].as_f64().unwrap().is_finite());

    // The policy loads back, and the plots are real PNG and SVG files.
    let policy = read_json(&out.join("policy.json"));
    assert!(policy.get("net").is_some() && policy.get("bounds").is_some());
    let png = std::fs::read(out.join("learning_curves.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(out.join("learning_curves.svg")).unwrap();
    assert!(svg.contains("<svg"));

    // eval re-evaluates the saved policy: same seed, same sample, same answer.
    let ev = bin().arg("eval").arg(&out).output().unwrap();
    assert!(ev.status.success(), "eval failed: {}", String::from_utf8_lossy(&ev.stderr));
    let e: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(e["safe_probability"], s["safe_probability"]);
    assert_eq!(e["discounted_reward"], s["discounted_reward"]);
    let ev = bin().arg("eval").arg(&out).args(["--trajectories", "500"]).output().unwrap();
    let e: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(e["eval_trajectories"], 500);

    // A finished run is not overwritten without --force.
    let again = bin().arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_exits_with_code_2_and_names_the_problem() {
    let dir = temp_dir("bad");
    let cases = [
        (TINY.replace("delta: 0.1", "delta: 1.5"), "algorithm.delta"),
        (TINY.replace("trajectories: 256", "trajectories: 0"), "trajectories"),
        (TINY.replace("eta: 10.0,", "eta: 10.0, colour: 3,"), "colour"),
        (TINY.replace("CarFollowing(())", "Bicycle(())"), "Bicycle"),
        (
            TINY.replace(
                "hidden: [16, 16], activation: Relu),\n        critic",
                "hidden: [16, 0], activation: Relu),\n        critic",
            ),
            "actor.hidden[1]",
        ),
        (TINY.replace("low: [4.0, 5.0, 5.0]", "low: [4.0, 5.0]"), "initial"),
        (TINY.replace("start: 1e-3", "start: -1e-3"), "actor_lr.start"),
        (TINY[..200].to_string(), "tiny.ron:"),
        (TINY.replace("trajectories: 256", "trajectories: \"many\""), "tiny.ron:10:22: Expected integer"),
        (TINY.replace("        gamma: 0.98,\n", ""), "gamma"),
        (TINY.replace("gamma: 0.98", "gamma: 1.5"), "gamma"),
        (TINY.replace("horizon: 20", "horizon: 0"), "horizon"),
        (TINY.replace("stop: (max_iterations: 30)", "stop: (max_iterations: 0)"), "max_iterations"),
        (TINY.replace("CarFollowing(())", "CarFollowing((min_accel: 3.0, max_accel: -4.0))"), "accel"),
        (TINY.replace("critic_lr: Constant(1e-3)", "critic_lr: Constant(0.0)"), "critic_lr"),
        (TINY.replace("evaluation: (trajectories: 2000", "evaluation: (trajectories: 0"), "evaluation.trajectories"),
        // Sizes no machine holds are refused before anything is allocated.
        // (Memory does not grow with M alone, so the chunk grows with it.)
        (
            TINY.replace("trajectories: 256", "trajectories: 10000000000000")
                .replace("chunk_size: 64", "chunk_size: 10000000000000"),
            "trajectories (M), horizon (N) or chunk_size",
        ),
        (TINY.replace("horizon: 20", "horizon: 4000000000"), "GiB of memory"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let exp = dir.join("tiny.ron");
        std::fs::write(&exp, text).unwrap();
        let out = bin().arg("run").arg(&exp).arg("--out").arg(dir.join(format!("o{i}"))).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(needle), "case {i}: {needle:?} not in {err}");
        assert!(!err.contains("panicked"), "case {i}: {err}");
        if std::env::var_os("CCRL_SHOW_ERRORS").is_some() {
            eprintln!("case {i}: {}", err.trim());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

const TINY_SMPC: &str = r#"(
    name: "tiny_smpc",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Smpc((delta: 0.1, horizon: 20, gamma: 0.98, prediction_horizon: 10)),
    evaluation: (trajectories: 60, reward_steps: 20, reward_trajectories: 10, chunk_size: 20),
)"#;

#[test]
fn smpc_runs_without_training_and_rejects_bad_settings() {
    let dir = temp_dir("smpc");
    let exp = dir.join("smpc.ron");
    std::fs::write(&exp, TINY_SMPC).unwrap();
    let out = dir.join("run");
    let run = bin().arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["algorithm"], "SMPC");
    assert_eq!(s["iterations"], 0);
    assert_eq!(s["eval_trajectories"], 60);
    assert_eq!(s["controller_stats"]["steps"], 60 * 20 + 10 * 20);
    assert!(!out.join("policy.json").exists() && !out.join("checkpoint.json").exists());
    // eval rebuilds the controller from experiment.ron alone and agrees.
    let eval = bin().arg("eval").arg(&out).output().unwrap();
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    let again: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(again["safe_probability"], s["safe_probability"]);
    assert_eq!(again["discounted_reward"], s["discounted_reward"]);

    let cases = [
        (TINY_SMPC.replace("prediction_horizon: 10", "prediction_horizon: 0"), "algorithm.prediction_horizon"),
        (TINY_SMPC.replace("delta: 0.1", "delta: 0.0"), "algorithm.delta"),
        (TINY_SMPC.replace("prediction_horizon: 10", "prediction_horizon: 10, smoothness: -1.0"), "smoothness"),
        (TINY_SMPC.replace("prediction_horizon: 10", "prediction_horizon: 10, solver: (tol_feas: 2.0)"), "tol_feas"),
        (TINY_SMPC.replace("prediction_horizon: 10", "prediction_horizon: 10, horizont: 3"), "horizont"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        std::fs::write(&exp, text).unwrap();
        let out = bin().arg("run").arg(&exp).arg("--out").arg(dir.join(format!("bad{i}"))).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "case {i}: {needle:?} not in {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shield_needs_an_unconstrained_policy_and_a_valid_backup() {
    let dir = temp_dir("shield");
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/car_following_shield_90.ron"),
    )
    .unwrap();
    let cases = [
        (shipped.replace("penalty: Fixed(0.0)", "penalty: Fixed(1.0)"), "algorithm.policy.penalty"),
        (shipped.replace("look_ahead: 20", "look_ahead: 0"), "algorithm.shield.look_ahead"),
        (shipped.replace("violation_penalty: 1000.0)", "violation_penalty: 1000.0), backup: Some([9.0])"), "backup"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let exp = dir.join("shield.ron");
        std::fs::write(&exp, text).unwrap();
        let out = bin().arg("run").arg(&exp).arg("--out").arg(dir.join(format!("bad{i}"))).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "case {i}: {needle:?} not in {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn check_passes_on_the_shipped_plants() {
    for file in
        ["car_following_ccac_90.ron", "car_following_linear_90.ron", "car_following_drag_90.ron", "pendulum_90.ron"]
    {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments").join(file);
        let out = bin().arg("check").arg(&path).args(["--samples", "50", "--directions", "2"]).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{file}: {text} {}", String::from_utf8_lossy(&out.stderr));
        for name in ["df/ds", "df/da", "dr/ds", "dh/ds", "grad J_r (rollout)", "grad J_c (rollout)"] {
            assert!(
                text.lines().any(|l| l.starts_with(name) && l.trim_end().ends_with("ok")),
                "{file}: {name} in {text}"
            );
        }
    }
}

/// The magnitude column of `name`'s row in `check`'s table.
fn magnitude(text: &str, name: &str) -> f64 {
    let row = text.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("no {name} row in {text}"));
    let cols: Vec<&str> = row[name.len()..].split_whitespace().collect();
    cols[2].parse().unwrap()
}

#[test]
fn check_never_passes_a_vacuous_constraint_gradient_silently() {
    let dir = temp_dir("vacuous");
    // Car-following starts 3-5 m from its 2 m limit: at the shipped eta no
    // sampled trajectory comes near it, and check widens the sigmoid.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/car_following_ccac_90.ron");
    let out = bin().arg("check").arg(&path).args(["--samples", "20", "--directions", "2"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("retrying with eta = 1"), "{text}");
    assert!(magnitude(&text, "grad J_c (rollout)") >= ccrl_cli::check::MIN_MAGNITUDE, "{text}");
    assert!(!text.contains("warning:"), "{text}");

    // A constraint no state can touch (h = -1 everywhere) has no gradient
    // at any eta: check says so.
    let far = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/wall_approach_ccac_pi_90.ron"),
    )
    .unwrap()
    .replace("constraint: (c: [1.0, 0.0], d: 1.0)", "constraint: (c: [0.0, 0.0], d: 1.0)");
    let exp = dir.join("far.ron");
    std::fs::write(&exp, far).unwrap();
    let out = bin().arg("check").arg(&exp).args(["--samples", "20", "--directions", "2"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(magnitude(&text, "grad J_c (rollout)") < ccrl_cli::check::MIN_MAGNITUDE, "{text}");
    assert!(text.contains("warning: grad J_c could not be checked"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unsafe_starts_and_a_thin_failure_sample_are_reported_before_training() {
    let dir = temp_dir("warnings");
    // Every start sits inside the 2 m limit, and 256 trajectories at
    // delta = 0.01 hold about 2.6 failures per iteration.
    let exp = dir.join("unsafe.ron");
    let text = TINY
        .replace("high: [6.0, 7.0, 7.0]", "high: [6.0, 7.0, 1.5]")
        .replace("low: [4.0, 5.0, 5.0]", "low: [4.0, 5.0, 1.0]")
        .replace("delta: 0.1", "delta: 0.01");
    std::fs::write(&exp, text).unwrap();
    let out = dir.join("out");
    let o = bin().arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("warning: 100.00% of 10000 sampled initial states are already unsafe"), "{err}");
    assert!(err.contains("out of reach"), "{err}");
    assert!(err.contains("about 2.6 failures"), "{err}");
    let notes = read_json(&out.join("summary.json"))["notes"].clone();
    let notes: Vec<String> = serde_json::from_value(notes).unwrap();
    assert!(notes.iter().any(|n| n.starts_with("100.00% of 10000 sampled initial states")), "{notes:?}");
    assert!(notes.iter().any(|n| n.contains("about 2.6 failures")), "{notes:?}");

    // The shipped starts are all safe, and 256 trajectories at delta = 0.1
    // expect 25.6 failures: no warning.
    let exp = dir.join("fine.ron");
    std::fs::write(&exp, TINY).unwrap();
    let o = bin().arg("run").arg(&exp).arg("--out").arg(dir.join("fine")).output().unwrap();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning:"));
    let _ = std::fs::remove_dir_all(&dir);
}
