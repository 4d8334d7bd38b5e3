//! The `run` and `eval` commands.

use crate::checkpoint::{self, CheckpointFile};
use crate::config::{ExperimentConfig, MethodVisitor};
use crate::controller::{self, Deployed, POLICY_FILE};
use crate::files::{write_atomic, write_json};
use crate::metrics::MetricsCsv;
use crate::outcomes::{self, EvaluationSamples, OUTCOMES_FILE};
use crate::plot::{draw_panels, Panel, Series};
use crate::progress::Progress;
use crate::summary::Summary;
use anyhow::{Context, Result};
use ccrl_algos::executor::Executor;
use ccrl_algos::method::{Method, MethodTrainer};
use ccrl_algos::observer::StopReason;
use ccrl_algos::record::IterationRecord;
use ccrl_core::evaluation::{simulate_sample, RewardEstimate, SafetyEstimate, SimulationSettings};
use ccrl_core::policy::Policy;
use ccrl_core::rng::Purpose;
use ccrl_core::{Plant, System};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use crate::error::InputError;

const EXPERIMENT_FILE: &str = "experiment.ron";
const SUMMARY_FILE: &str = "summary.json";
const METRICS_FILE: &str = "metrics.csv";
const CHECKPOINT_FILE: &str = "checkpoint.json";

/// `ccrl-cli run`: a fresh run of the experiment at `path`.
pub fn run(path: &Path, out: Option<PathBuf>, force: bool) -> Result<()> {
    run_with(path, out, force, None)
}

/// `ccrl-cli run`, with the experiment's seed replaced by `seed` if given
/// (suites run one experiment at several seeds).
pub fn run_with(path: &Path, out: Option<PathBuf>, force: bool, seed: Option<u64>) -> Result<()> {
    let mut config = ExperimentConfig::load(path).map_err(InputError)?;
    if let Some(seed) = seed {
        config.seed = seed;
    }
    run_config(&config, out, force)
}

/// `ccrl-cli run` on an experiment already read: trains (or, for an online
/// controller, evaluates) into `out` [default: `results/<name>/`].
pub fn run_config(config: &ExperimentConfig, out: Option<PathBuf>, force: bool) -> Result<()> {
    let out = out.unwrap_or_else(|| Path::new("results").join(&config.name));
    if !force {
        if out.join(SUMMARY_FILE).exists() {
            return Err(InputError(anyhow::anyhow!(
                "{} already holds a finished run; pass --force to overwrite it or --out to choose another folder",
                out.display()
            ))
            .into());
        }
        if out.join(CHECKPOINT_FILE).exists() {
            return Err(InputError(anyhow::anyhow!(
                "{} holds an unfinished run; continue it with --resume {} or overwrite it with --force",
                out.display(),
                out.display()
            ))
            .into());
        }
    }
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    for stale in [SUMMARY_FILE, CHECKPOINT_FILE] {
        let _ = std::fs::remove_file(out.join(stale));
    }
    write_atomic(&out.join(EXPERIMENT_FILE), config.to_ron()?.as_bytes())?;
    for note in experiment_notes(config)? {
        eprintln!("warning: {note}");
    }
    if !config.algorithm.trains() {
        eprintln!("evaluating {} ({}, online, no training) -> {}", config.name, config.algorithm.name(), out.display());
        return evaluate_online(config, &out);
    }
    eprintln!("training {} ({}) -> {}", config.name, config.algorithm.name(), out.display());
    train(config, &out, false)
}

/// `ccrl-cli run --resume DIR`: continues the run in `dir` from its
/// checkpoint; the result is the same as that of an uninterrupted run.
pub fn resume(dir: &Path) -> Result<()> {
    let config = ExperimentConfig::load(&dir.join(EXPERIMENT_FILE)).map_err(InputError)?;
    if dir.join(SUMMARY_FILE).exists() {
        return Err(InputError(anyhow::anyhow!("{} holds a finished run: nothing to resume", dir.display())).into());
    }
    let data = checkpoint::load_header(&dir.join(CHECKPOINT_FILE)).map_err(InputError)?;
    if data.experiment != config.name || data.seed != config.seed {
        return Err(InputError(anyhow::anyhow!(
            "{}: checkpoint of {:?} (seed {}) does not belong to experiment {:?} (seed {})",
            dir.display(),
            data.experiment,
            data.seed,
            config.name,
            config.seed
        ))
        .into());
    }
    eprintln!("resuming {} at iteration {} -> {}", config.name, data.iteration(), dir.display());
    train(&config, dir, true)
}

/// Trains (from scratch, or from the checkpoint in `out` if `resume`),
/// evaluates and writes every output into `out`, on the experiment's plant.
fn train(config: &ExperimentConfig, out: &Path, resume: bool) -> Result<()> {
    config.system.commands().map_err(|e| InputError(e.into()))?.train(config, out, resume)
}

/// [`train`] on plant type `S`: the experiment's method is trained by
/// [`TrainOn`].
pub(crate) fn train_on<S: Plant>(system: &S, config: &ExperimentConfig, out: &Path, resume: bool) -> Result<()> {
    config.algorithm.visit(TrainOn { system, config, out, resume })
}

/// Training a method of any type on plant `S`.
struct TrainOn<'a, S> {
    system: &'a S,
    config: &'a ExperimentConfig,
    out: &'a Path,
    resume: bool,
}

impl<S: Plant> MethodVisitor for TrainOn<'_, S> {
    type Output = Result<()>;

    fn visit<M: Method>(self, method: &M) -> Result<()> {
        let (config, out) = (self.config, self.out);
        let (records, elapsed, state) = if self.resume {
            let data = checkpoint::load::<M::State>(&out.join(CHECKPOINT_FILE)).map_err(InputError)?;
            (data.records, data.elapsed_seconds, Some(data.state.0))
        } else {
            (Vec::new(), 0.0, None)
        };
        let resumed = state.is_some();
        let trainer = method.trainer(self.system, &config.initial, config.seed, state).map_err(|e| {
            let e = anyhow::Error::from(e);
            InputError(if resumed { e.context("checkpoint does not fit the experiment") } else { e })
        })?;
        finish(self.system, method, config, out, trainer, records, elapsed)
    }
}

/// An online controller with nothing to train: evaluates it and writes the
/// summary.
fn evaluate_online(config: &ExperimentConfig, out: &Path) -> Result<()> {
    let controller = controller::deploy(config, None).map_err(InputError)?;
    let (summary, samples) = evaluate(config, controller.as_ref(), &[], "online controller (no training)", 0.0, None)?;
    write_outcomes(config, out, &samples)?;
    write_json(&out.join(SUMMARY_FILE), &summary)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

/// Runs `trainer` to its stopping rule with progress, metrics and
/// checkpoints, then saves, evaluates and plots.
fn finish<S: Plant, M: Method, T: MethodTrainer>(
    system: &S,
    method: &M,
    config: &ExperimentConfig,
    out: &Path,
    trainer: T,
    records: Vec<IterationRecord>,
    elapsed: f64,
) -> Result<()> {
    // The metrics file restarts from what the checkpoint holds (the
    // executor replays those records to it): rows of iterations after it
    // are redone.
    let mut csv = MetricsCsv::create(&out.join(METRICS_FILE))?;
    let mut saver = CheckpointFile::new(&out.join(CHECKPOINT_FILE), &config.name, config.seed);
    let mut progress = Progress::new(config.algorithm.delta(), trainer.headline());
    let stop = match method.training() {
        Some(t) => t.stop.clone(),
        None => return Err(InputError(anyhow::anyhow!("{} does not train", method.name())).into()),
    };
    let outcome = Executor::new(trainer, stop)
        .resume(records, elapsed)
        .add_observer(&mut progress)
        .add_observer(&mut csv)
        .checkpointing(config.checkpoint_every, &mut saver)
        .run()
        .context("training failed; the last good checkpoint is kept")?;
    let actor = outcome.trainer.policy().clone();
    write_json(&out.join(POLICY_FILE), &actor)?;
    for (name, json) in outcome.trainer.extras()? {
        write_atomic(&out.join(name), json.as_bytes())?;
    }

    let reason = match outcome.reason {
        StopReason::MaxIterations => "max_iterations",
        StopReason::Converged => "converged",
    };
    let controller = crate::controller::OnPlant::new(system, method, &config.initial, Some(actor))?;
    let (summary, samples) = evaluate(config, &controller, &outcome.records, reason, outcome.wall_seconds, None)?;
    write_outcomes(config, out, &samples)?;
    plot_run(config, &outcome.records, out)?;
    // The summary goes last: its presence marks a finished run.
    write_json(&out.join(SUMMARY_FILE), &summary)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

/// `ccrl-cli eval`: re-evaluates the run in `dir` and prints the summary;
/// with the experiment's own sample size it also rewrites `outcomes.csv`.
pub fn eval(dir: &Path, trajectories: Option<usize>) -> Result<()> {
    let config = ExperimentConfig::load(&dir.join(EXPERIMENT_FILE)).map_err(InputError)?;
    let controller = controller::load(dir, &config)?;
    let records = crate::metrics::read(&dir.join(METRICS_FILE)).unwrap_or_default();
    let previous: Option<Summary> =
        std::fs::read_to_string(dir.join(SUMMARY_FILE)).ok().and_then(|t| serde_json::from_str(&t).ok());
    let (reason, wall) = previous.map(|s| (s.stop_reason, s.wall_seconds)).unwrap_or(("unknown".into(), 0.0));
    let (summary, samples) = evaluate(&config, controller.as_ref(), &records, &reason, wall, trajectories)?;
    // The experiment's own sample (no --trajectories) is the run's: keep its
    // trajectories for `report`, which a run made before outcomes.csv
    // existed lacks.
    if trajectories.is_none() {
        write_outcomes(&config, dir, &samples)?;
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

/// Writes every evaluation trajectory of the run to `outcomes.csv`.
fn write_outcomes(config: &ExperimentConfig, out: &Path, samples: &EvaluationSamples) -> Result<()> {
    let n = config.system.commands()?.state_dim();
    outcomes::write(&out.join(OUTCOMES_FILE), samples, n)
}

/// Initial states sampled to find the share that starts unsafe.
const START_SAMPLES: usize = 10_000;
/// Fewer expected failures per training iteration than this make the
/// training estimate of `p_s` coarse.
const MIN_EXPECTED_FAILURES: f64 = 10.0;

/// What a user needs to know about an experiment before training: starts
/// that are already unsafe, and a training sample too small to see the
/// failures the threshold allows. Printed when a run starts and kept in the
/// summary's notes.
pub fn experiment_notes(config: &ExperimentConfig) -> Result<Vec<String>> {
    let mut notes = Vec::new();
    let plant = config.system.commands()?;
    let share = plant.unsafe_start_share(&config.initial, START_SAMPLES, config.seed);
    let delta = config.algorithm.delta();
    if share > 0.0 {
        let mut note = format!(
            "{:.2}% of {START_SAMPLES} sampled initial states are already unsafe (h(s0) >= 0); they fail unless the first step brings them back",
            share * 100.0
        );
        if share > delta {
            note.push_str(&format!(
                ", so the threshold {} is out of reach for most policies: check the initial distribution and h",
                1.0 - delta
            ));
        }
        notes.push(note);
    }
    // A policy trained without the constraint (the shield's) is not
    // steered by its failures.
    if let Some(m) = config.algorithm.info().training().filter(|t| t.constrained).map(|t| t.trajectories) {
        let expected = m as f64 * delta;
        if expected < MIN_EXPECTED_FAILURES {
            notes.push(format!(
                "at the threshold, a training iteration's {m} trajectories hold about {expected:.1} failures (fewer than {MIN_EXPECTED_FAILURES:.0}): the training estimate of p_s is coarse; more trajectories per iteration (about {:.0}) make it sharper",
                (MIN_EXPECTED_FAILURES / delta).ceil()
            ));
        }
    }
    Ok(notes)
}

/// The two evaluation samples' settings of an experiment: the
/// joint-constraint sample (with `trajectories` replacing the experiment's
/// count if given) and the long-rollout reward sample. Two runs with equal
/// settings see the same initial states and noise.
pub fn evaluation_settings(
    config: &ExperimentConfig,
    trajectories: Option<usize>,
) -> (SimulationSettings, SimulationSettings) {
    let e = &config.evaluation;
    let safety = SimulationSettings {
        trajectories: trajectories.unwrap_or(e.trajectories),
        steps: e.horizon.unwrap_or(config.algorithm.horizon()),
        chunk_size: e.chunk_size,
        gamma: 1.0,
        seed: config.seed,
    };
    let reward = SimulationSettings {
        trajectories: e.reward_trajectories,
        steps: e.reward_steps,
        chunk_size: e.chunk_size,
        gamma: config.algorithm.gamma(),
        seed: config.seed,
    };
    (safety, reward)
}

/// Simulates both evaluation samples of `controller` on `system` from
/// `config`'s initial distribution with the given settings.
pub fn simulate_evaluation<S: System, P: Policy>(
    system: &S,
    controller: &P,
    config: &ExperimentConfig,
    settings: &(SimulationSettings, SimulationSettings),
) -> Result<EvaluationSamples> {
    let safety = simulate_sample(system, controller, &config.initial, &settings.0, Purpose::EvalSafety)?;
    let reward = simulate_sample(system, controller, &config.initial, &settings.1, Purpose::EvalReward)?;
    Ok(EvaluationSamples { safety, reward })
}

fn evaluate(
    config: &ExperimentConfig,
    controller: &dyn Deployed,
    records: &[IterationRecord],
    reason: &str,
    wall_seconds: f64,
    trajectories: Option<usize>,
) -> Result<(Summary, EvaluationSamples)> {
    if trajectories == Some(0) {
        return Err(InputError(anyhow::anyhow!("--trajectories: must be at least 1")).into());
    }
    let settings = evaluation_settings(config, trajectories);
    let horizon = settings.0.steps;
    let start = Instant::now();
    controller.reset_stats();
    let samples = controller.simulate_evaluation(config, &settings)?;
    let safety = SafetyEstimate::from_outcomes(&samples.safety.outcomes);
    let reward = RewardEstimate::from_outcomes(&samples.reward.outcomes, settings.1.steps)?;
    let delta = config.algorithm.delta();
    let failures = safety.trajectories - safety.safe;
    let mut notes = experiment_notes(config)?;
    let controller_stats = controller.stats();
    if let Some(c) = &controller_stats {
        if c.softened > 0 || c.failed > 0 {
            notes.push(format!(
                "{} of {} controller steps relaxed a tightened constraint (no action met them all), {} solver failures",
                c.softened, c.steps, c.failed
            ));
        }
    }
    if (failures as f64) < 100.0 {
        notes.push(format!(
            "only {failures} unsafe trajectories in {}: the interval is wide relative to delta = {delta}; evaluate with more trajectories (--trajectories) for a sharper estimate",
            safety.trajectories
        ));
    }
    let summary = Summary {
        experiment: config.name.clone(),
        algorithm: config.algorithm.name(),
        delta,
        threshold: 1.0 - delta,
        iterations: records.len() as u64,
        stop_reason: reason.into(),
        wall_seconds,
        eval_seconds: start.elapsed().as_secs_f64(),
        safe_probability: safety.probability,
        safe_probability_ci: [safety.interval.low, safety.interval.high],
        eval_trajectories: safety.trajectories,
        eval_failures: failures,
        eval_horizon: horizon,
        discounted_reward: reward.mean,
        discounted_reward_std_error: reward.std_error,
        reward_steps: reward.steps,
        reward_trajectories: reward.trajectories,
        final_training_safe_probability: records.last().map(|r| r.safe_probability),
        seed: config.seed,
        notes,
        controller_stats,
    };
    Ok((summary, samples))
}

fn plot_run(config: &ExperimentConfig, records: &[IterationRecord], out: &Path) -> Result<()> {
    let x: Vec<f64> = records.iter().map(|r| r.iteration as f64).collect();
    let reward: Vec<f64> = records.iter().map(|r| r.reward_objective).collect();
    let safe: Vec<f64> = records.iter().map(|r| r.safe_probability).collect();
    let threshold = 1.0 - config.algorithm.delta();
    let method = config.algorithm.name();
    let panels = [
        Panel {
            title: "Reward objective J_r",
            x_label: "iteration",
            y_label: "J_r (N-step return + critic)",
            series: vec![Series { label: &method, x: &x, y: &reward }],
            bands: vec![],
            reference: None,
        },
        Panel {
            title: "Safe probability (training rollouts)",
            x_label: "iteration",
            y_label: "p_s",
            series: vec![Series { label: &method, x: &x, y: &safe }],
            bands: vec![],
            reference: Some((threshold, "threshold 1 - delta")),
        },
    ];
    draw_panels(&panels, &config.name, &out.join("learning_curves.png"), &out.join("learning_curves.svg"))?;
    Ok(())
}
