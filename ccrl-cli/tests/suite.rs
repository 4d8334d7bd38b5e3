//! End-to-end: a tiny suite (CCAC, FWP and MF-PD at two seeds, SMPC and
//! shielding at one) runs, writes its tables and figures, lists independent
//! commands, `report` rebuilds the same tables from the run folders, and
//! `bench` times every method.

mod common;

use common::{bin, temp_dir};

fn model_based(name: &str, penalty: &str) -> String {
    format!(
        r#"(
    name: "{name}",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Ccac((
        delta: 0.1, trajectories: 128, horizon: 15, chunk_size: 64, gamma: 0.98, eta: 10.0,
        penalty: {penalty}, weighting: Relative,
        actor: (hidden: [8], activation: Relu), critic: (hidden: [8], activation: Relu),
        actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
        stop: (max_iterations: 12),
    )),
    evaluation: (trajectories: 500, reward_steps: 50, reward_trajectories: 100, chunk_size: 100),
)"#
    )
}

const MFPD: &str = r#"(
    name: "tiny_mfpd",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Mfpd((
        delta: 0.1, trajectories: 128, horizon: 15, chunk_size: 64, gamma: 0.98,
        actor: (hidden: [8], activation: Relu), value: (hidden: [8], activation: Relu),
        exploration_std: Constant(0.3), actor_lr: Constant(1e-3), value_lr: Constant(1e-3), dual_lr: 1.0,
        stop: (max_iterations: 12),
    )),
    evaluation: (trajectories: 500, reward_steps: 50, reward_trajectories: 100, chunk_size: 100),
)"#;

const SMPC: &str = r#"(
    name: "tiny_smpc",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Smpc((delta: 0.1, horizon: 15, gamma: 0.98, prediction_horizon: 10)),
    evaluation: (trajectories: 100, reward_steps: 20, reward_trajectories: 20, chunk_size: 25),
)"#;

const SHIELD: &str = r#"(
    name: "tiny_shield",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Shield((
        policy: (
            delta: 0.1, trajectories: 128, horizon: 15, chunk_size: 64, gamma: 0.98, eta: 10.0,
            penalty: Fixed(0.0), weighting: Relative,
            actor: (hidden: [8], activation: Relu), critic: (hidden: [8], activation: Relu),
            actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
            stop: (max_iterations: 5),
        ),
        shield: (look_ahead: 8),
    )),
    evaluation: (trajectories: 200, reward_steps: 20, reward_trajectories: 20, chunk_size: 50),
)"#;

const SUITE: &str = r#"(
    name: "tiny_suite",
    runs: [
        (experiment: "ccac.ron", seeds: [0, 1]),
        (experiment: "fwp.ron", seeds: [0, 1]),
        (experiment: "mfpd.ron", seeds: [0, 1]),
        (experiment: "smpc.ron", seeds: [0]),
        (experiment: "shield.ron", seeds: [0]),
    ],
    curve_methods: ["CCAC", "MF-PD", "FWP-20"],
    trajectory_plot: (state_index: 2, label: "gap (m)", limit: Some(2.0), start: [5.0, 6.0, 6.0], simulations: 4, steps: 30),
)"#;

#[test]
fn a_tiny_suite_runs_reports_and_lists() {
    let dir = temp_dir("suite");
    std::fs::write(
        dir.join("ccac.ron"),
        model_based("tiny_ccac", "Adaptive((initial: 1000.0, rate: 1.01, max: 10000.0))"),
    )
    .unwrap();
    std::fs::write(dir.join("fwp.ron"), model_based("tiny_fwp", "Fixed(20.0)")).unwrap();
    std::fs::write(dir.join("mfpd.ron"), MFPD).unwrap();
    std::fs::write(dir.join("smpc.ron"), SMPC).unwrap();
    std::fs::write(dir.join("shield.ron"), SHIELD).unwrap();
    std::fs::write(dir.join("suite.ron"), SUITE).unwrap();
    let out = dir.join("out");

    let list = bin().arg("suite").arg(dir.join("suite.ron")).arg("--out").arg(&out).arg("--list").output().unwrap();
    assert!(list.status.success());
    let lines: Vec<String> = String::from_utf8_lossy(&list.stdout).lines().map(String::from).collect();
    assert_eq!(lines.len(), 9, "{lines:?}");
    assert!(
        lines[0].starts_with("ccrl-cli run ") && lines[0].contains("--seed 0") && lines[0].contains("tiny_ccac-seed0")
    );
    assert!(lines[8].starts_with("ccrl-cli report "));

    let run = bin().arg("suite").arg(dir.join("suite.ron")).arg("--out").arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for name in [
        "tiny_ccac-seed0",
        "tiny_ccac-seed1",
        "tiny_fwp-seed0",
        "tiny_fwp-seed1",
        "tiny_mfpd-seed0",
        "tiny_mfpd-seed1",
        "tiny_smpc-seed0",
        "tiny_shield-seed0",
    ] {
        assert!(out.join(name).join("summary.json").exists(), "{name}");
    }
    // The seed override took effect.
    let s1: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tiny_ccac-seed1/summary.json")).unwrap()).unwrap();
    assert_eq!(s1["seed"], 1);

    let csv = std::fs::read_to_string(out.join("tables.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv.lines().skip(1).map(|l| l.split(',').map(String::from).collect()).collect();
    let methods: Vec<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(methods, ["CCAC", "FWP-20", "MF-PD", "SMPC", "shielding"], "{csv}");
    for r in &rows {
        let seeds = if r[1] == "SMPC" || r[1] == "shielding" { "1" } else { "2" };
        assert_eq!(r[2], seeds, "{r:?}");
        let p: f64 = r[3].parse().unwrap();
        let (lo, hi): (f64, f64) = (r[6].parse().unwrap(), r[7].parse().unwrap());
        let pooled: f64 = r[5].parse().unwrap();
        assert!((0.0..=1.0).contains(&p) && lo <= pooled && pooled <= hi, "{r:?}");
        assert!(r[8].parse::<f64>().unwrap().is_finite());
    }
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(md.contains("| 90.0% | CCAC | 2 |"), "{md}");
    // SMPC trains nothing: no convergence figure in its row.
    assert!(md.lines().any(|l| l.starts_with("| 90.0% | SMPC | 1 |") && l.ends_with("| — |")), "{md}");
    // The online controllers report how often they had to relax the tube.
    for name in ["tiny_smpc-seed0", "tiny_shield-seed0"] {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(name).join("summary.json")).unwrap()).unwrap();
        let stats = &s["controller_stats"];
        assert!(stats["steps"].as_u64().unwrap() > 0 && stats["failed"].as_u64() == Some(0), "{name}: {stats}");
    }
    // The per-run table: a row for every finished run, with the online
    // controllers' step counts and none for the learned policies.
    let runs_csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let per_run: Vec<Vec<&str>> = runs_csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let total: usize = rows.iter().map(|r| r[2].parse::<usize>().unwrap()).sum();
    assert_eq!(per_run.len(), total, "{runs_csv}");
    assert!(per_run.iter().any(|r| r[1] == "shielding" && r[9].parse::<u64>().unwrap() > 0), "{runs_csv}");
    assert!(per_run.iter().filter(|r| r[1] == "CCAC").all(|r| r[9].is_empty()), "{runs_csv}");
    assert!(md.contains("\n## Per run\n"), "{md}");
    // Every run keeps its evaluation trajectories; runs with the same
    // evaluation settings and seed start from the same states.
    let starts = |name: &str| -> Vec<String> {
        let text = std::fs::read_to_string(out.join(name).join("outcomes.csv")).unwrap();
        text.lines().skip(1).map(|l| l.split(',').skip(4).collect::<Vec<_>>().join(",")).collect()
    };
    let ccac_starts = starts("tiny_ccac-seed0");
    assert_eq!(ccac_starts.len(), 500 + 100);
    assert_eq!(ccac_starts, starts("tiny_fwp-seed0"));
    assert_ne!(ccac_starts, starts("tiny_ccac-seed1"));
    // Paired differences against each online controller, on its sample.
    let paired = std::fs::read_to_string(out.join("paired.csv")).unwrap();
    let row = |method: &str, reference: &str| -> Vec<String> {
        let found = paired.lines().map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
        found.into_iter().find(|r| r[1] == method && r[2] == reference).unwrap_or_else(|| panic!("{paired}"))
    };
    let ccac_smpc = row("CCAC", "SMPC");
    assert_eq!(ccac_smpc[3..6], ["1", "100", "20"], "one seed, SMPC's 100 + 20 trajectories: {paired}");
    assert_eq!(row("CCAC", "shielding")[3..6], ["1", "200", "20"], "{paired}");
    // The two directions of one pair are exact opposites.
    let (a, b) = (row("SMPC", "shielding"), row("shielding", "SMPC"));
    let (da, db): (f64, f64) = (a[8].parse().unwrap(), b[8].parse().unwrap());
    assert!(da.is_finite() && da == -db, "{paired}");
    assert!(md.contains("## Paired differences against the online controllers"), "{md}");
    // Per-region safety: the three thirds of each component hold every trajectory.
    let regions = std::fs::read_to_string(out.join("regions.csv")).unwrap();
    let total: u64 = regions
        .lines()
        .filter(|l| l.contains(",CCAC,1,"))
        .map(|l| l.split(',').nth(5).unwrap().parse::<u64>().unwrap())
        .sum();
    assert_eq!(total, 2 * 500, "{regions}");
    for fig in ["learning_curves", "gap_trajectories"] {
        let png = std::fs::read(out.join(format!("{fig}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{fig}");
        assert!(std::fs::read_to_string(out.join(format!("{fig}.svg"))).unwrap().contains("<svg"));
    }

    // Running the suite again keeps finished runs; report rebuilds the same table.
    std::fs::remove_file(out.join("tables.csv")).unwrap();
    let rep = bin().arg("report").arg(&out).output().unwrap();
    assert!(rep.status.success(), "{}", String::from_utf8_lossy(&rep.stderr));
    assert_eq!(std::fs::read_to_string(out.join("tables.csv")).unwrap(), csv);

    // One-step timing of every method from the run folders.
    let bench = bin().arg("bench").arg(&out).arg("--trajectories").arg("2").output().unwrap();
    assert!(bench.status.success(), "{}", String::from_utf8_lossy(&bench.stderr));
    let timing = std::fs::read_to_string(out.join("compute_time.csv")).unwrap();
    let timed: Vec<&str> = timing.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    for method in ["CCAC", "FWP-20", "MF-PD", "SMPC (H = 10)", "SMPC (H = 20)", "shielding"] {
        assert!(timed.contains(&method), "{method} missing: {timing}");
    }
    for line in timing.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        assert_eq!(cols[2], "30", "2 trajectories of 15 steps: {line}");
        let (median, p99): (f64, f64) = (cols[3].parse().unwrap(), cols[4].parse().unwrap());
        assert!(median > 0.0 && median <= p99, "{line}");
    }
    assert!(std::fs::read_to_string(out.join("compute_time.md")).unwrap().contains("| SMPC (H = 20) |"));
    let _ = std::fs::remove_dir_all(&dir);
}
