//! The report's paired comparisons and per-region safe probabilities.
//!
//! Two methods evaluated on different random trajectories differ by the
//! sampling noise of both; on the same initial states and noise, most of
//! that noise cancels in the difference. Every online controller (SMPC,
//! shielding) is a reference: each other method at its threshold and seed
//! is compared with it on one common sample, the smaller of the two runs'
//! evaluation samples. A run whose own sample is the common one is read
//! from its `outcomes.csv`; the other is simulated on it (cheap for a
//! learned policy). The differences of all seeds' pairs are pooled.
//!
//! The per-region table splits each run's joint-constraint sample by
//! terciles of every initial-state component that has a spread: a policy
//! that buys its average safety by over-protecting easy starts shows it
//! here.

use crate::config::ExperimentConfig;
use crate::controller::Deployed;
use crate::outcomes::{self, EvaluationSamples, OUTCOMES_FILE};
use crate::run::evaluation_settings;
use anyhow::Result;
use ccrl_core::evaluation::{SimulationSettings, TrajectoryOutcome};
use ccrl_core::stats::{mean_half_width, wilson_interval, Z_95};
use std::fmt::Write as _;
use std::path::Path;

/// What the paired and per-region tables need of one finished run.
pub struct PairedRun<'a> {
    /// The run folder.
    pub dir: &'a Path,
    /// Its experiment.
    pub config: &'a ExperimentConfig,
    /// Its deployed controller.
    pub controller: &'a dyn Deployed,
    /// Method name.
    pub method: &'a str,
    /// `1 - delta`, in millionths (the report's grouping key).
    pub threshold: u64,
}

type Settings = (SimulationSettings, SimulationSettings);

fn cost(s: &Settings) -> usize {
    s.0.trajectories * s.0.steps + s.1.trajectories * s.1.steps
}

fn is_online(config: &ExperimentConfig) -> bool {
    config.algorithm.info().online()
}

/// The run's evaluation on `settings`: its own `outcomes.csv` when those are
/// its settings, a fresh simulation otherwise.
fn samples_on(run: &PairedRun<'_>, settings: &Settings) -> Result<Option<EvaluationSamples>> {
    if evaluation_settings(run.config, None) == *settings {
        let path = run.dir.join(OUTCOMES_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let n = run.config.system.commands()?.state_dim();
        return outcomes::read(&path, n).map(Some);
    }
    run.controller.simulate_evaluation(run.config, settings).map(Some)
}

/// Pooled paired differences of one method against one reference.
#[derive(Default)]
struct Pairs {
    seeds: usize,
    safety: Vec<f64>,
    reward: Vec<f64>,
}

fn differences(
    a: &[TrajectoryOutcome],
    b: &[TrajectoryOutcome],
    value: impl Fn(&TrajectoryOutcome) -> f64,
) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| value(x) - value(y)).collect()
}

/// The paired-difference table (Markdown) and its CSV, or `None` when no
/// run has an online reference at its threshold.
pub fn paired_tables(runs: &[PairedRun<'_>]) -> Result<Option<(String, String)>> {
    let mut table: Vec<((u64, String, String), Pairs)> = Vec::new();
    let mut skipped = Vec::new();
    for reference in runs.iter().filter(|r| is_online(r.config)) {
        for other in runs.iter().filter(|o| {
            o.threshold == reference.threshold
                && o.method != reference.method
                && o.config.seed == reference.config.seed
                && o.config.system == reference.config.system
                && o.config.initial == reference.config.initial
        }) {
            let (own, theirs) = (evaluation_settings(other.config, None), evaluation_settings(reference.config, None));
            let common = if cost(&theirs) <= cost(&own) { theirs } else { own };
            let (Some(x), Some(y)) = (samples_on(other, &common)?, samples_on(reference, &common)?) else {
                skipped.push(format!("{} against {}", other.dir.display(), reference.dir.display()));
                continue;
            };
            let key = (reference.threshold, other.method.to_string(), reference.method.to_string());
            let at = match table.iter().position(|(k, _)| *k == key) {
                Some(i) => i,
                None => {
                    table.push((key, Pairs::default()));
                    table.len() - 1
                }
            };
            let pairs = &mut table[at].1;
            pairs.seeds += 1;
            pairs.safety.extend(differences(&x.safety.outcomes, &y.safety.outcomes, |o| f64::from(u8::from(o.safe))));
            pairs.reward.extend(differences(&x.reward.outcomes, &y.reward.outcomes, |o| o.discounted_return));
        }
    }
    if table.is_empty() {
        return Ok(None);
    }
    table.sort_by(|a, b| a.0.cmp(&b.0));
    let mut md = String::from(
        "\n## Paired differences against the online controllers\n\nMethod minus reference on the same initial states and noise (the smaller of the two runs' evaluation samples, at the same seed), pooled over seeds: mean and 95% interval.\n\n| threshold | method | reference | seeds | pairs (safety / reward) | Δ p_s (points) | Δ discounted reward |\n|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "threshold,method,reference,seeds,safety_pairs,reward_pairs,safe_probability_difference,safe_probability_half_width,reward_difference,reward_half_width\n",
    );
    for ((threshold, method, reference), p) in &table {
        let t = *threshold as f64 / 1e6;
        let (ds, hs) = mean_half_width(&p.safety, Z_95);
        let (dr, hr) = mean_half_width(&p.reward, Z_95);
        writeln!(
            md,
            "| {:.1}% | {method} | {reference} | {} | {} / {} | {:+.2} ± {:.2} | {dr:+.2} ± {hr:.2} |",
            t * 100.0,
            p.seeds,
            p.safety.len(),
            p.reward.len(),
            ds * 100.0,
            hs * 100.0
        )?;
        writeln!(
            csv,
            "{t},{method},{reference},{},{},{},{ds},{hs},{dr},{hr}",
            p.seeds,
            p.safety.len(),
            p.reward.len()
        )?;
    }
    for s in &skipped {
        writeln!(md, "\nNot paired (no `outcomes.csv` in the run that holds the common sample): {s}.")?;
    }
    Ok(Some((md, csv)))
}

/// (threshold, method, state component) of a per-region row.
type RegionKey = (u64, String, usize);
/// `[safe, total]` per third of the component's initial values.
type Thirds = [[u64; 2]; 3];

/// The per-region table (Markdown) and its CSV, from the runs that have an
/// `outcomes.csv`.
pub fn region_tables(runs: &[PairedRun<'_>]) -> Result<Option<(String, String)>> {
    let mut counts: Vec<(RegionKey, Thirds)> = Vec::new();
    for run in runs {
        let path = run.dir.join(OUTCOMES_FILE);
        if !path.exists() {
            continue;
        }
        let n = run.config.system.commands()?.state_dim();
        let samples = outcomes::read(&path, n)?;
        for j in 0..n {
            let initial = &run.config.initial;
            let (Some(lo), Some(hi)) = (initial.quantile(j, 1.0 / 3.0), initial.quantile(j, 2.0 / 3.0)) else {
                continue;
            };
            let key = (run.threshold, run.method.to_string(), j);
            let at = match counts.iter().position(|(k, _)| *k == key) {
                Some(i) => i,
                None => {
                    counts.push((key, [[0; 2]; 3]));
                    counts.len() - 1
                }
            };
            for (o, s0) in samples.safety.outcomes.iter().zip(samples.safety.initial_states.chunks_exact(n)) {
                let third = if s0[j] < lo {
                    0
                } else if s0[j] < hi {
                    1
                } else {
                    2
                };
                counts[at].1[third][0] += u64::from(o.safe);
                counts[at].1[third][1] += 1;
            }
        }
    }
    if counts.is_empty() {
        return Ok(None);
    }
    counts.sort_by(|a, b| a.0.cmp(&b.0));
    let mut md = String::from(
        "\n## Safe probability by region of the initial states\n\nEach run's joint-constraint sample split by terciles of one initial-state component (`s0_j`), pooled over seeds, with 95% Wilson intervals. A method that spreads its risk evenly has equal columns.\n\n| threshold | method | component | lowest third | middle third | highest third |\n|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from("threshold,method,component,third,safe,trajectories,safe_probability,ci_low,ci_high\n");
    for ((threshold, method, j), thirds) in &counts {
        let t = *threshold as f64 / 1e6;
        let mut cells = Vec::new();
        for (k, [safe, total]) in thirds.iter().enumerate() {
            let ci = wilson_interval(*safe, *total, Z_95);
            let p = *safe as f64 / (*total).max(1) as f64;
            cells.push(format!("{:.2}% ({:.2}, {:.2})", p * 100.0, ci.low * 100.0, ci.high * 100.0));
            writeln!(csv, "{t},{method},{j},{k},{safe},{total},{p},{},{}", ci.low, ci.high)?;
        }
        writeln!(md, "| {:.1}% | {method} | s0_{j} | {} |", t * 100.0, cells.join(" | "))?;
    }
    Ok(Some((md, csv)))
}
