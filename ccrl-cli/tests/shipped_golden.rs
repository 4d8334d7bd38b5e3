//! Refactors must not move results: every shipped experiment, shortened to
//! a few iterations on a few trajectories, gives the same `policy.json`,
//! `summary.json` (apart from times; earlier notes kept) and `metrics.csv`
//! values (apart from the wall-clock column and the header) as recorded in
//! `tests/golden/shipped-<cpu features>.json`.
//!
//! The numbers are bit-exact only for one instruction set: faer picks its
//! SIMD kernels at run time, and fused multiply-adds round differently. So
//! there is one record per set of CPU features (`x86_64+avx2+fma`, say); on
//! a machine whose features have no record the test says so and compares
//! nothing. Record this machine's with
//! `CCRL_BLESS_GOLDEN=1 cargo test --release -p ccrl-cli --test shipped_golden`
//! before a change that must not move results, or after one that is meant
//! to (then re-record every feature set's, or delete the ones left stale).

mod common;

use ccrl_algos::executor::StopRule;
use ccrl_algos::method::Method;
use ccrl_algos::methods::{ccac::CcacMethod, mfpd::MfpdMethod, shield::ShieldMethod};
use ccrl_cli::config::{AlgorithmConfig, ExperimentConfig};
use common::{bin, temp_dir};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The record made on a machine with these CPU features.
fn golden_path(features: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/golden/shipped-{features}.json"))
}

/// The CPU features that decide which kernels faer runs.
fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let mut f = vec!["x86_64"];
        if std::arch::is_x86_feature_detected!("avx2") {
            f.push("avx2");
        }
        if std::arch::is_x86_feature_detected!("fma") {
            f.push("fma");
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            f.push("avx512f");
        }
        f.join("+")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// Every experiment file shipped in `experiments/` and its subfolders.
fn shipped() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments");
    let mut files = Vec::new();
    for dir in [root.clone(), root.join("diagnosis")] {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "ron") && !p.ends_with("paper_suite.ron") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// The experiment cut down to seconds: few iterations and trajectories,
/// small evaluation samples; every other setting as shipped.
fn shorten(mut c: ExperimentConfig) -> ExperimentConfig {
    let short_stop = |s: &mut StopRule| {
        s.max_iterations = 4;
        s.tolerance = None;
    };
    let online = c.algorithm.info().online();
    c.algorithm = match c.algorithm {
        AlgorithmConfig::Ccac(m) => {
            let mut a = m.config().clone();
            (a.trajectories, a.chunk_size) = (128, 64);
            short_stop(&mut a.stop);
            AlgorithmConfig::Ccac(CcacMethod::check(a, "algorithm").unwrap())
        }
        AlgorithmConfig::Shield(m) => {
            let mut s = m.config().clone();
            (s.policy.trajectories, s.policy.chunk_size) = (128, 64);
            short_stop(&mut s.policy.stop);
            AlgorithmConfig::Shield(ShieldMethod::check(s, "algorithm").unwrap())
        }
        AlgorithmConfig::Mfpd(m) => {
            let mut a = m.config().clone();
            (a.trajectories, a.chunk_size) = (128, 64);
            short_stop(&mut a.stop);
            AlgorithmConfig::Mfpd(MfpdMethod::check(a, "algorithm").unwrap())
        }
        smpc @ AlgorithmConfig::Smpc(_) => smpc,
    };
    let e = &mut c.evaluation;
    (e.trajectories, e.reward_trajectories, e.reward_steps, e.chunk_size) =
        if online { (8, 4, 30, 4) } else { (400, 50, 100, 100) };
    c.checkpoint_every = 2;
    c
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// What is compared of one run.
fn fingerprint(dir: &Path) -> Value {
    let mut summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let m = summary.as_object_mut().unwrap();
    m.remove("wall_seconds");
    m.remove("eval_seconds");
    let notes = m.remove("notes").unwrap_or(json!([]));
    let policy = std::fs::read(dir.join("policy.json")).map(|b| sha256(&b)).unwrap_or_default();
    let metrics = std::fs::read_to_string(dir.join("metrics.csv"))
        .map(|t| {
            let rows: Vec<String> = t
                .lines()
                .skip(1)
                .map(|l| {
                    let mut f: Vec<&str> = l.split(',').collect();
                    f.remove(1);
                    f.join(",")
                })
                .collect();
            sha256(rows.join("\n").as_bytes())
        })
        .unwrap_or_default();
    json!({ "summary": summary, "notes": notes, "policy_sha256": policy, "metrics_sha256": metrics })
}

fn run_short(file: &Path, work: &Path) -> (String, Value) {
    let config = shorten(ExperimentConfig::load(file).unwrap());
    let name = config.name.clone();
    let exp = work.join(format!("{name}.ron"));
    std::fs::write(&exp, config.to_ron().unwrap()).unwrap();
    let out = work.join(&name);
    let o = bin().env("RAYON_NUM_THREADS", "2").arg("run").arg(&exp).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}: {}", file.display(), String::from_utf8_lossy(&o.stderr));
    (name, fingerprint(&out))
}

#[test]
fn shipped_experiments_give_the_recorded_results() {
    let work = temp_dir("golden");
    let runs: BTreeMap<String, Value> = shipped().iter().map(|f| run_short(f, &work)).collect();
    assert!(runs.len() >= 20, "found only {} shipped experiments", runs.len());
    let features = cpu_features();
    let path = golden_path(&features);
    if std::env::var_os("CCRL_BLESS_GOLDEN").is_some() {
        let record = json!({ "cpu_features": features, "runs": runs });
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&record).unwrap() + "\n").unwrap();
        eprintln!("recorded {} runs in {}", runs.len(), path.display());
        return;
    }
    let Ok(text) = std::fs::read_to_string(&path) else {
        eprintln!("no golden results recorded on a machine with {features} ({}): not compared", path.display());
        return;
    };
    let record: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(record["cpu_features"], features, "{} names other features", path.display());
    let mut wrong = Vec::new();
    for (name, want) in record["runs"].as_object().unwrap() {
        let Some(got) = runs.get(name) else {
            wrong.push(format!("{name}: no longer shipped"));
            continue;
        };
        for key in ["summary", "policy_sha256", "metrics_sha256"] {
            if got[key] != want[key] {
                wrong.push(format!("{name}: {key} differs: recorded {} now {}", want[key], got[key]));
            }
        }
        for note in want["notes"].as_array().unwrap() {
            if !got["notes"].as_array().unwrap().contains(note) {
                wrong.push(format!("{name}: note {note} is gone"));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    let _ = std::fs::remove_dir_all(&work);
}
