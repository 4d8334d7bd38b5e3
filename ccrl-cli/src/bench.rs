//! `ccrl-cli bench`: the one-step computation time of every method (the
//! CCAC paper's table IV), measured on states from closed-loop trajectories.
//!
//! Each controller drives its own noisy trajectories from the initial
//! distribution and every call is timed, so warm starts are as they are in
//! use. One untimed trajectory first builds the solvers. Medians and 99th
//! percentiles are reported: shared machines are noisy, and means hide it.

use crate::config::{AlgorithmConfig, ExperimentConfig};
use crate::controller::{self, Deployed};
use crate::run::InputError;
use crate::suite::SuiteConfig;
use anyhow::{Context, Result};
use ccrl_algos::method::Method;
use ccrl_algos::methods::smpc::SmpcMethod;
use ccrl_algos::smpc::SmpcConfig;
use ccrl_core::policy::Policy;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Timings of one controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// Method name, as in the tables.
    pub method: String,
    /// Threshold `1 - delta`.
    pub threshold: f64,
    /// Calls timed.
    pub calls: usize,
    /// Median, µs.
    pub median_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
}

/// Times `controller` on `system` along `trajectories` closed-loop
/// trajectories of the experiment's horizon; µs per call.
pub fn time_steps<S: System, P: Policy>(
    system: &S,
    controller: &P,
    config: &ExperimentConfig,
    trajectories: usize,
) -> Vec<f64> {
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    let steps = config.algorithm.horizon();
    let mut scratch = controller.scratch(1);
    let (mut s, mut a, mut xi, mut next) = (vec![0.0; n], vec![0.0; m], vec![0.0; q], vec![0.0; n]);
    let mut times = Vec::with_capacity(trajectories * steps);
    for k in 0..=trajectories {
        let mut rng = stream(config.seed, Purpose::Other, 7, k as u64);
        config.initial.sample(&mut rng, &mut s);
        controller.start_episodes(&mut scratch, 1);
        for _ in 0..steps {
            let start = Instant::now();
            controller.act_one(&s, &mut a, &mut scratch);
            let dt = start.elapsed().as_secs_f64() * 1e6;
            // Trajectory 0 only warms up (solver construction, caches).
            if k > 0 {
                times.push(dt);
            }
            system.sample_noise(&mut rng, &mut xi);
            system.step(&s[..], &a[..], &xi[..], &mut next[..]);
            s.copy_from_slice(&next);
        }
    }
    times
}

fn summarise(method: String, threshold: f64, mut times: Vec<f64>) -> Timing {
    times.sort_by(f64::total_cmp);
    let pick = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    Timing { method, threshold, calls: times.len(), median_us: pick(0.5), p99_us: pick(0.99), mean_us: mean }
}

/// One controller to time, with the experiment it belongs to.
struct Target {
    config: ExperimentConfig,
    controller: Box<dyn Deployed>,
    label: String,
}

/// Targets from an experiment file, a suite file, a run folder or a folder
/// of run folders, and the folder the tables go to by default.
fn targets(path: &Path) -> Result<(Vec<Target>, PathBuf)> {
    let mut out = Vec::new();
    if path.is_dir() {
        let mut dirs: Vec<PathBuf> = if path.join("summary.json").exists() {
            vec![path.to_path_buf()]
        } else {
            let mut d: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("cannot read {}", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.join("summary.json").exists())
                .collect();
            d.sort();
            d
        };
        dirs.dedup();
        let mut seen = Vec::new();
        for dir in dirs {
            let config = ExperimentConfig::load(&dir.join("experiment.ron"))?;
            // One run per experiment: seeds do not change the cost of a step.
            if seen.contains(&config.name) {
                continue;
            }
            seen.push(config.name.clone());
            let controller = controller::load(&dir, &config)?;
            out.push(Target { label: config.algorithm.name(), config, controller });
        }
        return Ok((out, path.to_path_buf()));
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    if is_suite(&text) {
        let suite = SuiteConfig::load(path)?;
        let folder = Path::new("results").join(&suite.name);
        let base = path.parent().unwrap_or(Path::new("."));
        for run in &suite.runs {
            let config = ExperimentConfig::load(&base.join(&run.experiment))?;
            let seed = run.seeds.first().copied().unwrap_or(config.seed);
            let dir = folder.join(format!("{}-seed{seed}", config.name));
            match locate(&config, &dir)? {
                Some(c) => out.push(Target { label: config.algorithm.name(), config, controller: c }),
                None => eprintln!("skipping {}: no trained policy in {} yet", config.name, dir.display()),
            }
        }
        return Ok((out, folder));
    }
    let config = ExperimentConfig::load(path).map_err(InputError)?;
    let dir = Path::new("results").join(&config.name);
    let controller = locate(&config, &dir)?.ok_or_else(|| {
        InputError(anyhow::anyhow!(
            "{}: no trained policy in {}; train it first with `ccrl-cli run {}`",
            config.name,
            dir.display(),
            path.display()
        ))
    })?;
    Ok((vec![Target { label: config.algorithm.name(), config, controller }], dir))
}

/// Whether RON `text` is a suite: a structure with a `runs` field. (An
/// experiment, whose plant and method are named variants, does not read as
/// a plain value at all.)
fn is_suite(text: &str) -> bool {
    match ron::from_str::<ron::Value>(text) {
        Ok(ron::Value::Map(fields)) => fields.keys().any(|k| *k == ron::Value::String("runs".into())),
        _ => false,
    }
}

/// The controller of `config`, from the run folder `dir` if it trains.
fn locate(config: &ExperimentConfig, dir: &Path) -> Result<Option<Box<dyn Deployed>>> {
    if !config.algorithm.trains() {
        return Ok(Some(controller::deploy(config, None)?));
    }
    if dir.join(controller::POLICY_FILE).exists() {
        return Ok(Some(controller::load(dir, config)?));
    }
    Ok(None)
}

/// `ccrl-cli bench TARGET [--out DIR] [--trajectories K] [--short-horizon H]`:
/// SMPC is also timed at prediction horizon `short_horizon` (the speed
/// goals name H = 20) when given and different from the experiment's.
pub fn bench(
    path: &Path,
    out: Option<PathBuf>,
    trajectories: usize,
    short_horizon: Option<usize>,
) -> Result<Vec<Timing>> {
    if trajectories == 0 {
        return Err(InputError(anyhow::anyhow!("--trajectories: must be at least 1")).into());
    }
    if short_horizon == Some(0) {
        return Err(InputError(anyhow::anyhow!("--short-horizon: must be at least 1")).into());
    }
    let (mut targets, default_out) = targets(path).map_err(InputError)?;
    if targets.is_empty() {
        return Err(InputError(anyhow::anyhow!("{}: nothing to time", path.display())).into());
    }
    let mut extra = Vec::new();
    for t in &targets {
        if let (AlgorithmConfig::Smpc(smpc), Some(h)) = (&t.config.algorithm, short_horizon) {
            if smpc.config().prediction_horizon != h {
                let short = SmpcConfig { prediction_horizon: h, ..smpc.config().clone() };
                let config = ExperimentConfig {
                    algorithm: AlgorithmConfig::Smpc(SmpcMethod::check(short, "--short-horizon")?),
                    ..t.config.clone()
                };
                let controller = controller::deploy(&config, None)?;
                extra.push(Target { label: String::new(), config, controller });
            }
        }
    }
    targets.extend(extra);
    let mut timings = Vec::new();
    for t in &targets {
        let label = match &t.config.algorithm {
            AlgorithmConfig::Smpc(c) => format!("SMPC (H = {})", c.config().prediction_horizon),
            _ => t.label.clone(),
        };
        eprintln!("timing {label} ({})", t.config.name);
        let times = t.controller.time_steps(&t.config, trajectories)?;
        timings.push(summarise(label, 1.0 - t.config.algorithm.delta(), times));
    }
    let out = out.unwrap_or(default_out);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut md = format!(
        "# One-step computation time\n\nWall-clock time of one call (state in, action out) on one thread, over {trajectories} closed-loop trajectories per method; medians and 99th percentiles in microseconds. The CCAC paper (Ipopt) reports 51 µs for the learned policies, 4936 µs for shielding and 8168 µs for SMPC.\n\n| method | threshold | calls | median (µs) | p99 (µs) | mean (µs) |\n|---|---|---|---|---|---|\n"
    );
    let mut csv = String::from("method,threshold,calls,median_us,p99_us,mean_us\n");
    for t in &timings {
        writeln!(
            md,
            "| {} | {:.1}% | {} | {:.2} | {:.2} | {:.2} |",
            t.method,
            t.threshold * 100.0,
            t.calls,
            t.median_us,
            t.p99_us,
            t.mean_us
        )?;
        writeln!(csv, "{},{},{},{},{},{}", t.method, t.threshold, t.calls, t.median_us, t.p99_us, t.mean_us)?;
    }
    crate::files::write_atomic(&out.join("compute_time.md"), md.as_bytes())?;
    crate::files::write_atomic(&out.join("compute_time.csv"), csv.as_bytes())?;
    print!("{md}");
    eprintln!("wrote compute_time.md and compute_time.csv to {}", out.display());
    Ok(timings)
}

#[cfg(test)]
mod tests {
    use super::is_suite;

    #[test]
    fn suites_are_told_from_experiments_by_structure_not_text() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments");
        assert!(is_suite(&std::fs::read_to_string(root.join("paper_suite.ron")).unwrap()));
        let experiment = std::fs::read_to_string(root.join("car_following_ccac_90.ron")).unwrap();
        assert!(!is_suite(&experiment));
        assert!(!is_suite(&format!("// runs: in a comment\n{experiment}")));
    }
}
