//! Benchmark of the rare-event estimators against plain Monte Carlo on a
//! trained run, in one process: simulated steps and wall time for 10%
//! relative error (half-width of the 95% interval over the estimate).
//!
//! `cargo run --release -p ccrl-cli --example certify_bench -- RUN_DIR [MC_STEPS] [HORIZON]`
//!
//! Monte Carlo runs a fixed `MC_STEPS` (default 4e8) and its steps for 10%
//! are projected from its Clopper–Pearson interval at that size (the
//! interval's width scales as `1 / sqrt(n)`); the other two stop at 10%.
//! `HORIZON` overrides the evaluation horizon (shorter horizons give
//! smaller failure probabilities of the same controller).

use anyhow::{Context, Result};
use ccrl_cli::certify_on::CertifyRequest;
use ccrl_cli::config::ExperimentConfig;
use ccrl_cli::controller::load_actor;
use ccrl_core::certify::{CertifySettings, FailureEstimate, Method, StopRule};
use std::path::PathBuf;
use std::time::Instant;

const TARGET: f64 = 0.1;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).context("usage: certify_bench RUN_DIR [MC_STEPS] [HORIZON]")?);
    let mc_steps: u64 = args.get(2).map(|s| s.parse::<f64>()).transpose()?.map_or(4e8 as u64, |x| x as u64);
    let config = ExperimentConfig::load(&dir.join("experiment.ron"))?;
    let horizon = match args.get(3) {
        Some(h) => h.parse()?,
        None => config.evaluation.horizon.unwrap_or_else(|| config.algorithm.horizon()),
    };
    let commands = config.system.commands()?;
    let settings = |stop| CertifySettings { horizon, stop, confidence: 0.99, budget_steps: 1 << 40, seed: 0 };
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all cores".into());
    println!("{} over {horizon} steps, RAYON_NUM_THREADS {threads}", config.name);
    println!("| method | estimate | 95% interval | relative error | simulated steps | wall s | steps for 10% | ratio to MC |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut mc_needed = None;
    for (method, stop) in [
        (Method::MonteCarlo, StopRule::Samples(mc_steps / horizon as u64)),
        (Method::Splitting, StopRule::RelativeError(TARGET)),
        (Method::Importance, StopRule::RelativeError(TARGET)),
    ] {
        let request = CertifyRequest { method, settings: settings(stop) };
        let actor = load_actor(&dir, &config)?;
        let started = Instant::now();
        let e: FailureEstimate = commands.certify(&config, actor, &request)??;
        let wall = started.elapsed().as_secs_f64();
        let needed = if method == Method::MonteCarlo {
            let n = e.simulated_steps as f64 * (e.relative_error / TARGET).powi(2);
            mc_needed = Some(n);
            n
        } else {
            e.simulated_steps as f64
        };
        let ratio = mc_needed.map_or(String::from("-"), |m| format!("{:.0}", m / needed));
        println!(
            "| {} | {:.3e} | [{:.3e}, {:.3e}] | {:.3} | {:.3e} | {wall:.1} | {needed:.3e} | {ratio} |",
            method.name(),
            e.estimate,
            e.interval.low,
            e.interval.high,
            e.relative_error,
            e.simulated_steps as f64,
        );
    }
    Ok(())
}
