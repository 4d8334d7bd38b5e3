//! `ccrl-cli certify RUN_DIR`: a rare-event estimate of the run's failure
//! probability over its evaluation horizon, written to `certificate.json`
//! with a one-line verdict against the run's `1 - delta`. The run's own
//! files (`summary.json` included) are left as they are.

use crate::certify_on::CertifyRequest;
use crate::config::ExperimentConfig;
use crate::controller::{load_actor, POLICY_FILE};
use crate::files::write_json;
use crate::run::InputError;
use anyhow::{Context, Result};
use ccrl_core::certify::{CertifySettings, FailureEstimate, Method, StopRule};
use ccrl_core::stats::Interval;
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File the certificate is written to in the run folder.
pub const CERTIFICATE_FILE: &str = "certificate.json";

/// The estimators on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Plain Monte Carlo, exact Clopper–Pearson bounds.
    Mc,
    /// Adaptive multilevel splitting (any controller).
    Splitting,
    /// Importance sampling around the design points (needs the noise density).
    Importance,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Mc => Method::MonteCarlo,
            MethodArg::Splitting => Method::Splitting,
            MethodArg::Importance => Method::Importance,
        }
    }
}

/// Options of `ccrl-cli certify`.
#[derive(Debug, Clone, Args)]
pub struct CertifyArgs {
    /// The estimator.
    #[arg(long, value_enum, default_value = "importance")]
    pub method: MethodArg,
    /// Stop when the 95% interval's half-width over the estimate is this.
    #[arg(long, default_value_t = 0.1)]
    pub relative_error: f64,
    /// Confidence of the one-sided upper bound.
    #[arg(long, default_value_t = 0.99)]
    pub confidence: f64,
    /// Most plant steps to simulate.
    #[arg(long, default_value_t = 2_000_000_000)]
    pub budget: u64,
    /// Seed of the certification streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where to write the certificate [default: RUN_DIR/certificate.json].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What `certificate.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Certificate {
    /// The experiment's name.
    pub experiment: String,
    /// The estimator.
    pub method: Method,
    /// Steps per trajectory.
    pub horizon: usize,
    /// Point estimate of the failure probability.
    pub estimate: f64,
    /// Two-sided 95% interval.
    pub interval_95: Interval,
    /// `p_fail <= upper_bound` at `confidence`.
    pub upper_bound: f64,
    /// Confidence of the upper bound.
    pub confidence: f64,
    /// Half-width of the 95% interval over the estimate.
    pub relative_error: f64,
    /// The relative error asked for.
    pub target_relative_error: f64,
    /// Plant steps simulated.
    pub simulated_steps: u64,
    /// Trajectories (or splitting runs) behind the estimate.
    pub samples: u64,
    /// Trajectories on which the controller broke down (counted as failures).
    pub controller_failures: u64,
    /// Seed of the certification streams.
    pub seed: u64,
    /// The run's `delta`.
    pub delta: f64,
    /// `certified`, `violated` or `inconclusive`.
    pub verdict: String,
    /// Wall-clock time of the estimation, s.
    pub wall_seconds: f64,
}

/// Runs `ccrl-cli certify` on the run folder `dir`.
pub fn certify(dir: &Path, args: &CertifyArgs) -> Result<()> {
    let config = ExperimentConfig::load(&dir.join("experiment.ron")).map_err(InputError)?;
    if config.algorithm.trains() && !dir.join(POLICY_FILE).exists() {
        return Err(InputError(anyhow::anyhow!(
            "{} has no {POLICY_FILE}: the run has not finished training (resume it with `ccrl-cli run --resume {}`)",
            dir.display(),
            dir.display()
        ))
        .into());
    }
    let actor = load_actor(dir, &config).map_err(InputError)?;
    let request = request(&config, args);
    request.settings.validate().map_err(|e| InputError(e.into()))?;
    let started = Instant::now();
    // Every estimator error (not applicable, over budget) is about what
    // was asked, hence an input error.
    let estimate = config.system.commands()?.certify(&config, actor, &request)?.map_err(|e| InputError(e.into()))?;
    let certificate = certificate(&config, args, estimate, started.elapsed().as_secs_f64());
    let path = args.out.clone().unwrap_or_else(|| dir.join(CERTIFICATE_FILE));
    write_json(&path, &certificate).with_context(|| format!("cannot write {}", path.display()))?;
    println!("{}", verdict_line(&certificate));
    Ok(())
}

/// The estimator request from the run's experiment and the options.
fn request(config: &ExperimentConfig, args: &CertifyArgs) -> CertifyRequest {
    let horizon = config.evaluation.horizon.unwrap_or_else(|| config.algorithm.horizon());
    CertifyRequest {
        method: args.method.into(),
        settings: CertifySettings {
            horizon,
            stop: StopRule::RelativeError(args.relative_error),
            confidence: args.confidence,
            budget_steps: args.budget,
            seed: args.seed,
        },
    }
}

/// The certificate of `estimate` for the run of `config`.
fn certificate(config: &ExperimentConfig, args: &CertifyArgs, e: FailureEstimate, wall: f64) -> Certificate {
    let delta = config.algorithm.delta();
    let verdict = if e.upper_bound <= delta {
        "certified"
    } else if e.interval.low > delta {
        "violated"
    } else {
        "inconclusive"
    };
    Certificate {
        experiment: config.name.clone(),
        method: e.method,
        horizon: config.evaluation.horizon.unwrap_or_else(|| config.algorithm.horizon()),
        estimate: e.estimate,
        interval_95: e.interval,
        upper_bound: e.upper_bound,
        confidence: e.confidence,
        relative_error: e.relative_error,
        target_relative_error: args.relative_error,
        simulated_steps: e.simulated_steps,
        samples: e.samples,
        controller_failures: e.controller_failures,
        seed: e.seed,
        delta,
        verdict: verdict.into(),
        wall_seconds: wall,
    }
}

/// The one-line verdict printed after certifying.
pub fn verdict_line(c: &Certificate) -> String {
    let target = 1.0 - c.delta;
    let confidence = format!("{:.0}%", 100.0 * c.confidence);
    let head = match c.verdict.as_str() {
        "certified" => {
            format!("CERTIFIED: p_s >= {:.7} >= target {target} with {confidence} confidence", 1.0 - c.upper_bound)
        }
        "violated" => format!("VIOLATED: p_s <= {:.7} < target {target} (95% interval)", 1.0 - c.interval_95.low),
        _ => format!("INCONCLUSIVE: p_s >= {:.7} with {confidence} confidence, target {target}", 1.0 - c.upper_bound),
    };
    let broke = if c.controller_failures > 0 {
        format!("; {} trajectories where the controller broke down, counted as failures", c.controller_failures)
    } else {
        String::new()
    };
    format!(
        "{head}; p_fail = {:.3e} [{:.3e}, {:.3e}] (95%), {} by {}, {} simulated steps{broke}",
        c.estimate,
        c.interval_95.low,
        c.interval_95.high,
        c.experiment,
        c.method.name(),
        c.simulated_steps
    )
}
