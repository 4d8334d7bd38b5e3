//! Suites: many runs (method x threshold x seed) from one file, and the
//! report that compares them: tables like the CCAC paper's II and III,
//! learning curves with min-max bands over seeds (its Fig. 4) and closed-loop
//! state trajectories (its Fig. 5).

use crate::completeness::Completeness;
use crate::config::ExperimentConfig;
use crate::controller::{self, Deployed};
use crate::metrics;
use crate::paired::{self, PairedRun};
use crate::plot::{draw_panels, Band, Panel, Series};
use crate::run::{self, InputError};
use crate::run_table;
use crate::summary::Summary;
use anyhow::{Context, Result};
use ccrl_core::policy::Policy;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::stats::{wilson_interval, Z_95};
use ccrl_core::System;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A suite file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteConfig {
    /// Name; the default output folder is `results/<name>/`.
    pub name: String,
    /// The runs: each experiment file (relative to the suite file) with the
    /// seeds to run it at.
    pub runs: Vec<SuiteRun>,
    /// Methods drawn in the learning-curve figure (all when empty).
    #[serde(default)]
    pub curve_methods: Vec<String>,
    /// The closed-loop trajectory figure.
    pub trajectory_plot: TrajectoryPlot,
}

/// One experiment of a suite at several seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteRun {
    /// Experiment file, relative to the suite file.
    pub experiment: PathBuf,
    /// Seeds to run it at.
    pub seeds: Vec<u64>,
}

/// Which state component to draw over time, from where.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryPlot {
    /// Index of the state component drawn.
    pub state_index: usize,
    /// Its axis label.
    pub label: String,
    /// A limit drawn as a line (e.g. the 2 m minimum gap).
    pub limit: Option<f64>,
    /// Start state of every simulation.
    pub start: Vec<f64>,
    /// Noisy simulations averaged per method.
    pub simulations: usize,
    /// Steps simulated.
    pub steps: usize,
}

impl SuiteConfig {
    /// Reads a suite file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let s: Self = ron::Options::default().from_str(&text).map_err(|e| {
            anyhow::anyhow!("{}:{}:{}: {}", path.display(), e.span.start.line, e.span.start.col, e.code)
        })?;
        if s.runs.is_empty() {
            anyhow::bail!("{}: runs: at least one run is needed", path.display());
        }
        if s.trajectory_plot.simulations == 0 || s.trajectory_plot.steps == 0 {
            anyhow::bail!("{}: trajectory_plot: simulations and steps must be at least 1", path.display());
        }
        Ok(s)
    }
}

/// One planned run: the experiment with its seed and its folder.
pub(crate) struct Planned {
    pub(crate) experiment: PathBuf,
    pub(crate) seed: u64,
    pub(crate) out: PathBuf,
}

/// Every run of the suite at `path` with its folder under `out`, in the
/// order `suite`, `--list` and `--slurm` (its task ids) all use.
pub(crate) fn plan(path: &Path, suite: &SuiteConfig, out: &Path) -> Result<Vec<Planned>> {
    let base = path.parent().unwrap_or(Path::new("."));
    let mut planned = Vec::new();
    for (i, r) in suite.runs.iter().enumerate() {
        let experiment = base.join(&r.experiment);
        let config = ExperimentConfig::load(&experiment).with_context(|| format!("{}: runs[{i}]", path.display()))?;
        for (rank, &seed) in r.seeds.iter().enumerate() {
            let out = out.join(format!("{}-seed{seed}", config.name));
            planned.push((rank, i, Planned { experiment: experiment.clone(), seed, out }));
        }
    }
    // Seed-major order: every method's first seed before any second seed,
    // so a suite stopped early still compares all methods.
    planned.sort_by_key(|(rank, i, _)| (*rank, *i));
    Ok(planned.into_iter().map(|(_, _, p)| p).collect())
}

/// `ccrl-cli suite FILE [--out DIR] [--list]`.
pub fn suite(path: &Path, out: Option<PathBuf>, list: bool) -> Result<()> {
    let config = SuiteConfig::load(path).map_err(InputError)?;
    let out = out.unwrap_or_else(|| Path::new("results").join(&config.name));
    let planned = plan(path, &config, &out).map_err(InputError)?;
    if list {
        for p in &planned {
            println!("ccrl-cli run {} --seed {} --out {}", p.experiment.display(), p.seed, p.out.display());
        }
        println!("ccrl-cli report {} --suite {}", out.display(), path.display());
        return Ok(());
    }
    std::fs::create_dir_all(&out)?;
    for (i, p) in planned.iter().enumerate() {
        eprintln!("[{}/{}] {} seed {}", i + 1, planned.len(), p.experiment.display(), p.seed);
        if p.out.join("summary.json").exists() {
            eprintln!("  already finished, kept");
        } else if p.out.join("checkpoint.json").exists() {
            run::resume(&p.out)?;
        } else {
            run::run_with(&p.experiment, Some(p.out.clone()), false, Some(p.seed))?;
        }
    }
    report(&out, Some(path))
}

/// A finished run as the report reads it.
struct RunResult {
    dir: PathBuf,
    summary: Summary,
    records: Vec<ccrl_algos::record::IterationRecord>,
    config: ExperimentConfig,
    controller: Box<dyn Deployed>,
}

fn load_run(dir: &Path) -> Result<RunResult> {
    let summary: Summary = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json"))?)
        .with_context(|| format!("{}: bad summary.json", dir.display()))?;
    let config = ExperimentConfig::load(&dir.join("experiment.ron"))?;
    // Online controllers (SMPC) train nothing and have no learning curve.
    let records = if config.algorithm.trains() { metrics::read(&dir.join("metrics.csv"))? } else { Vec::new() };
    let controller = controller::load(dir, &config)?;
    Ok(RunResult { dir: dir.to_path_buf(), summary, records, config, controller })
}

/// Iterations until the reward objective first covers 95% of its rise from
/// the first iteration to its final level (mean of the last 5%).
fn iterations_to_95(records: &[ccrl_algos::record::IterationRecord]) -> Option<usize> {
    let n = records.len();
    if n < 2 {
        return None;
    }
    let tail = (n / 20).max(1);
    let last: f64 = records[n - tail..].iter().map(|r| r.reward_objective).sum::<f64>() / tail as f64;
    let first = records[0].reward_objective;
    let target = first + 0.95 * (last - first);
    records.iter().position(|r| if last >= first { r.reward_objective >= target } else { r.reward_objective <= target })
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = if x.len() > 1 { x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, v.sqrt())
}

/// `ccrl-cli report DIR`: rebuilds tables and figures from every finished
/// run folder under `dir` (runs made elsewhere can be copied in).
pub fn report(dir: &Path, suite_file: Option<&Path>) -> Result<()> {
    report_checked(dir, suite_file, false)
}

/// [`report`], which with a suite file also lists the suite's runs that have
/// not finished (in the tables and on stdout), and with `require_complete`
/// fails when there are any.
pub fn report_checked(dir: &Path, suite_file: Option<&Path>, require_complete: bool) -> Result<()> {
    let status = match suite_file {
        Some(f) => Some(Completeness::check(dir, f, &SuiteConfig::load(f).map_err(InputError)?).map_err(InputError)?),
        None => None,
    };
    let mut runs = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("summary.json").exists())
        .collect();
    entries.sort();
    for p in &entries {
        runs.push(load_run(p)?);
    }
    if runs.is_empty() {
        if let Some(s) = &status {
            eprint!("{}", s.markdown());
        }
        return Err(InputError(anyhow::anyhow!(
            "{}: no finished run folders (with summary.json) found",
            dir.display()
        ))
        .into());
    }
    let suite = match suite_file {
        Some(f) => Some(SuiteConfig::load(f)?),
        None => SuiteConfig::load(&dir.join("suite.ron")).ok(),
    };
    if let (Some(s), Some(_)) = (&suite, suite_file) {
        std::fs::write(dir.join("suite.ron"), ron::ser::to_string_pretty(s, ron::ser::PrettyConfig::default())?)?;
    }

    // Group by (threshold, method), keeping a stable method order.
    let mut groups: BTreeMap<(u64, String), Vec<&RunResult>> = BTreeMap::new();
    for r in &runs {
        let key = ((r.summary.threshold * 1e6).round() as u64, r.summary.algorithm.clone());
        groups.entry(key).or_default().push(r);
    }
    let mut md = String::from("# Results\n\nEvaluated on fresh trajectories after training; mean ± standard deviation over seeds. The pooled interval is the 95% Wilson interval of all seeds' evaluation trajectories together. `iters to 95%`: iterations until the reward objective covers 95% of its rise to its final level.\n\n| threshold | method | seeds | p_s mean ± sd | pooled p_s (95% CI) | discounted reward mean ± sd | iters to 95% |\n|---|---|---|---|---|---|---|\n");
    let mut csv = String::from("threshold,method,seeds,safe_probability_mean,safe_probability_std,pooled_safe_probability,pooled_ci_low,pooled_ci_high,reward_mean,reward_std,iterations_to_95\n");
    for ((_, method), rs) in &groups {
        let threshold = rs[0].summary.threshold;
        let ps: Vec<f64> = rs.iter().map(|r| r.summary.safe_probability).collect();
        let rw: Vec<f64> = rs.iter().map(|r| r.summary.discounted_reward).collect();
        let trials: u64 = rs.iter().map(|r| r.summary.eval_trajectories).sum();
        let fails: u64 = rs.iter().map(|r| r.summary.eval_failures).sum();
        let ci = wilson_interval(trials - fails, trials, Z_95);
        let pooled = (trials - fails) as f64 / trials as f64;
        let its: Vec<f64> = rs.iter().filter_map(|r| iterations_to_95(&r.records)).map(|v| v as f64).collect();
        let ((pm, psd), (rm, rsd)) = (mean_std(&ps), mean_std(&rw));
        let it = if its.is_empty() { f64::NAN } else { mean_std(&its).0 };
        writeln!(
            md,
            "| {:.1}% | {method} | {} | {:.2}% ± {:.2} | {:.3}% ({:.3}, {:.3}) | {rm:.2} ± {rsd:.2} | {} |",
            threshold * 100.0,
            rs.len(),
            pm * 100.0,
            psd * 100.0,
            pooled * 100.0,
            ci.low * 100.0,
            ci.high * 100.0,
            if it.is_nan() { "—".to_string() } else { format!("{it:.0}") }
        )?;
        writeln!(csv, "{threshold},{method},{},{pm},{psd},{pooled},{},{},{rm},{rsd},{it}", rs.len(), ci.low, ci.high)?;
    }
    let paired_runs: Vec<PairedRun<'_>> = runs
        .iter()
        .map(|r| PairedRun {
            dir: &r.dir,
            config: &r.config,
            controller: r.controller.as_ref(),
            method: &r.summary.algorithm,
            threshold: (r.summary.threshold * 1e6).round() as u64,
        })
        .collect();
    for (table, file) in
        [(paired::paired_tables(&paired_runs)?, "paired.csv"), (paired::region_tables(&paired_runs)?, "regions.csv")]
    {
        if let Some((more_md, more_csv)) = table {
            md.push_str(&more_md);
            std::fs::write(dir.join(file), more_csv)?;
        }
    }
    let summaries: Vec<&Summary> = runs.iter().map(|r| &r.summary).collect();
    let (runs_md, runs_csv) = run_table::run_tables(&summaries)?;
    md.push_str(&runs_md);
    std::fs::write(dir.join("runs.csv"), runs_csv)?;
    if let Some(s) = &status {
        md.push_str(&s.markdown());
    }
    std::fs::write(dir.join("tables.md"), &md)?;
    std::fs::write(dir.join("tables.csv"), &csv)?;

    draw_curves(dir, &groups, suite.as_ref())?;
    if let Some(s) = &suite {
        draw_trajectories(dir, &groups, &s.trajectory_plot)?;
    }
    print!("{md}");
    eprintln!("wrote tables.md, tables.csv and the figures to {}", dir.display());
    match status {
        Some(s) if require_complete && !s.is_complete() => anyhow::bail!("--require-complete: {}", s.headline()),
        Some(s) => eprintln!("{}", s.headline()),
        None => {}
    }
    Ok(())
}

type Groups<'a> = BTreeMap<(u64, String), Vec<&'a RunResult>>;

fn thresholds(groups: &Groups<'_>) -> Vec<u64> {
    let mut t: Vec<u64> = groups.keys().map(|k| k.0).collect();
    t.dedup();
    t
}

/// Per iteration: mean, min and max over seeds (up to the shortest run).
fn band(
    rs: &[&RunResult],
    value: impl Fn(&ccrl_algos::record::IterationRecord) -> f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let len = rs.iter().map(|r| r.records.len()).min().unwrap_or(0);
    let mut out = (Vec::with_capacity(len), Vec::with_capacity(len), Vec::with_capacity(len), Vec::with_capacity(len));
    for k in 0..len {
        let v: Vec<f64> = rs.iter().map(|r| value(&r.records[k])).collect();
        out.0.push(k as f64);
        out.1.push(v.iter().sum::<f64>() / v.len() as f64);
        out.2.push(v.iter().copied().fold(f64::INFINITY, f64::min));
        out.3.push(v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    }
    out
}

fn draw_curves(dir: &Path, groups: &Groups<'_>, suite: Option<&SuiteConfig>) -> Result<()> {
    let wanted = |m: &str| suite.is_none_or(|s| s.curve_methods.is_empty() || s.curve_methods.iter().any(|c| c == m));
    let mut data = Vec::new();
    for t in thresholds(groups) {
        let trained = |rs: &Vec<&RunResult>| rs.iter().all(|r| !r.records.is_empty());
        for ((th, method), rs) in groups.iter().filter(|(k, rs)| k.0 == t && wanted(&k.1) && trained(rs)) {
            let reward = band(rs, |r| r.reward_objective);
            let safe = band(rs, |r| r.safe_probability);
            data.push((*th, method.clone(), reward, safe));
        }
    }
    let titles: Vec<(u64, String, String)> = thresholds(groups)
        .into_iter()
        .map(|t| {
            (
                t,
                format!("Reward objective, {:.1}% threshold", t as f64 / 1e4),
                format!("Safe probability (training), {:.1}% threshold", t as f64 / 1e4),
            )
        })
        .collect();
    let mut panels = Vec::new();
    for (t, reward_title, safe_title) in &titles {
        let mine: Vec<_> = data.iter().filter(|d| d.0 == *t).collect();
        panels.push(Panel {
            title: reward_title,
            x_label: "iteration",
            y_label: "J_r",
            series: mine.iter().map(|d| Series { label: &d.1, x: &d.2 .0, y: &d.2 .1 }).collect(),
            bands: mine.iter().map(|d| Band { label: "", x: &d.2 .0, low: &d.2 .2, high: &d.2 .3 }).collect(),
            reference: None,
        });
        panels.push(Panel {
            title: safe_title,
            x_label: "iteration",
            y_label: "p_s",
            series: mine.iter().map(|d| Series { label: &d.1, x: &d.3 .0, y: &d.3 .1 }).collect(),
            bands: mine.iter().map(|d| Band { label: "", x: &d.3 .0, low: &d.3 .2, high: &d.3 .3 }).collect(),
            reference: Some((*t as f64 / 1e6, "threshold")),
        });
    }
    draw_panels(
        &panels,
        "Learning curves: mean and min-max over seeds",
        &dir.join("learning_curves.png"),
        &dir.join("learning_curves.svg"),
    )?;
    Ok(())
}

fn draw_trajectories(dir: &Path, groups: &Groups<'_>, plot: &TrajectoryPlot) -> Result<()> {
    let mut data = Vec::new();
    for ((t, method), rs) in groups {
        let r = rs[0];
        let mean = r.controller.mean_path(plot, r.summary.seed)?;
        let x: Vec<f64> = (0..=plot.steps).map(|k| k as f64).collect();
        data.push((*t, method.clone(), x, mean));
    }
    let titles: Vec<(u64, String)> =
        thresholds(groups).into_iter().map(|t| (t, format!("{:.1}% threshold", t as f64 / 1e4))).collect();
    let panels: Vec<Panel<'_>> = titles
        .iter()
        .map(|(t, title)| Panel {
            title,
            x_label: "step",
            y_label: &plot.label,
            series: data.iter().filter(|d| d.0 == *t).map(|d| Series { label: &d.1, x: &d.2, y: &d.3 }).collect(),
            bands: vec![],
            reference: plot.limit.map(|l| (l, "limit")),
        })
        .collect();
    let caption = format!("Mean of {} noisy closed-loop runs from {:?}", plot.simulations, plot.start);
    draw_panels(&panels, &caption, &dir.join("gap_trajectories.png"), &dir.join("gap_trajectories.svg"))?;
    Ok(())
}

/// The mean over `plot.simulations` noisy closed-loop runs of `controller`
/// on `system` from `plot.start` of the plotted state component, at every
/// step.
pub fn mean_path<S: System, P: Policy>(
    system: &S,
    controller: &P,
    plot: &TrajectoryPlot,
    seed: u64,
) -> Result<Vec<f64>> {
    if plot.start.len() != system.state_dim() || plot.state_index >= system.state_dim() {
        anyhow::bail!("trajectory_plot: start and state_index must fit the plant's {} states", system.state_dim());
    }
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    let mut mean = vec![0.0; plot.steps + 1];
    let mut scratch = controller.scratch(1);
    let (mut a, mut xi, mut next) = (vec![0.0; m], vec![0.0; q], vec![0.0; n]);
    for sim in 0..plot.simulations {
        controller.start_episodes(&mut scratch, 1);
        let mut rng = stream(seed, Purpose::Other, 5, sim as u64);
        let mut s = plot.start.clone();
        mean[0] += s[plot.state_index];
        for slot in &mut mean[1..] {
            controller.act_one(&s, &mut a, &mut scratch);
            system.sample_noise(&mut rng, &mut xi);
            system.step(&s[..], &a[..], &xi[..], &mut next[..]);
            s.copy_from_slice(&next);
            *slot += s[plot.state_index];
        }
    }
    mean.iter_mut().for_each(|v| *v /= plot.simulations as f64);
    Ok(mean)
}
