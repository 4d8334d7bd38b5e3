//! Plain Monte Carlo with exact Clopper–Pearson bounds.
//!
//! Assumptions: none beyond independent trajectories. The 95% interval and
//! the one-sided bound are exact (conservative) for any sample size. The
//! cost is what limits it: 10% relative error takes about
//! `1.96^2 / (0.01 p_fail)` trajectories, 3.8e7 at `p_fail = 1e-5`.

use super::chunks::map_chunks;
use super::closed_loop::check_inputs;
use super::error::{CertifyError, Result};
use super::estimate::{relative_error, whole_steps, FailureEstimate, Method};
use super::{clopper_pearson, CertifySettings, StopRule};
use crate::initial::InitialDistribution;
use crate::policy::Policy;
use crate::stats::Z_95;
use crate::System;

/// Trajectories per chunk; chunk `c` draws from stream `(seed, Certify, 0, c)`.
const CHUNK: u64 = 1024;
/// Chunks per round; the stop rule is checked between rounds.
const ROUND_CHUNKS: u64 = 64;
/// Failures seen before a projected cost is trusted enough to stop early.
const PROJECTION_FAILURES: u64 = 10;

/// Failures, breakdowns and trajectories so far.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    trajectories: u64,
    failures: u64,
    breakdowns: u64,
}

/// Estimates `p_fail` by plain sampling. Stops at the rule of `settings`,
/// or with [`CertifyError::Budget`] when the target cannot be met within
/// the budget.
pub fn estimate<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &CertifySettings,
) -> Result<FailureEstimate> {
    check_inputs(system, policy, initial, settings)?;
    let n = settings.horizon as u64;
    let wanted = match settings.stop {
        StopRule::Samples(k) => k,
        StopRule::RelativeError(_) => u64::MAX,
    };
    let mut tally = Tally::default();
    let mut next_chunk = 0u64;
    while tally.trajectories < wanted {
        let affordable = (settings.budget_steps / n).saturating_sub(tally.trajectories);
        let size = (ROUND_CHUNKS * CHUNK).min(wanted - tally.trajectories).min(affordable);
        if size == 0 {
            break;
        }
        let round = run_round(system, policy, initial, settings, next_chunk, size);
        next_chunk += size.div_ceil(CHUNK);
        tally.trajectories += round.trajectories;
        tally.failures += round.failures;
        tally.breakdowns += round.breakdowns;
        if let StopRule::RelativeError(target) = settings.stop {
            let current = result(&tally, settings);
            if current.relative_error <= target {
                return Ok(current);
            }
            let needed = needed_trajectories(&tally, target).saturating_mul(n);
            let projection_trusted = tally.failures >= PROJECTION_FAILURES || tally.failures == 0;
            if projection_trusted && needed > settings.budget_steps {
                return Err(budget_error(current, target, needed, settings.budget_steps));
            }
        }
    }
    let current = result(&tally, settings);
    match settings.stop {
        StopRule::RelativeError(target) if current.relative_error > target => {
            let needed = needed_trajectories(&tally, target).saturating_mul(n);
            Err(budget_error(current, target, needed, settings.budget_steps))
        }
        StopRule::Samples(k) if tally.trajectories < k => {
            Err(budget_error(current, f64::NAN, k.saturating_mul(n), settings.budget_steps))
        }
        _ => Ok(current),
    }
}

/// `size` trajectories in chunks from `first_chunk` on, in parallel,
/// summed in chunk order.
fn run_round<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &CertifySettings,
    first_chunk: u64,
    size: u64,
) -> Tally {
    let per_chunk = map_chunks(system, policy, settings, MC_STREAM, first_chunk, size, CHUNK, |w, rows| {
        let mut tally = Tally { trajectories: rows, ..Tally::default() };
        for _ in 0..rows {
            initial.sample(&mut w.rng, &mut w.start);
            for xi in w.noise.chunks_exact_mut(system.noise_dim().max(1)) {
                system.sample_noise(&mut w.rng, xi);
            }
            let score = w.sim.run(&w.start, &w.noise, None);
            tally.failures += u64::from(score.failed());
            tally.breakdowns += u64::from(score.broke_down);
        }
        tally
    });
    per_chunk.iter().fold(Tally::default(), |acc, t| Tally {
        trajectories: acc.trajectories + t.trajectories,
        failures: acc.failures + t.failures,
        breakdowns: acc.breakdowns + t.breakdowns,
    })
}

/// The `iteration` key of the Monte Carlo streams.
const MC_STREAM: u64 = 0;

/// The estimate from a tally.
fn result(tally: &Tally, settings: &CertifySettings) -> FailureEstimate {
    let (k, n) = (tally.failures, tally.trajectories);
    let interval = clopper_pearson::interval(k, n, 0.95);
    let estimate = if n == 0 { 0.0 } else { k as f64 / n as f64 };
    FailureEstimate {
        method: Method::MonteCarlo,
        estimate,
        interval,
        upper_bound: clopper_pearson::upper_bound(k, n, settings.confidence),
        confidence: settings.confidence,
        relative_error: relative_error(estimate, interval),
        simulated_steps: n * settings.horizon as u64,
        samples: n,
        controller_failures: tally.breakdowns,
        seed: settings.seed,
    }
}

/// Trajectories that 95% relative error `target` takes: from the estimate
/// when failures were seen, else at least what the 95% upper bound implies.
fn needed_trajectories(tally: &Tally, target: f64) -> u64 {
    let p = if tally.failures > 0 {
        tally.failures as f64 / tally.trajectories as f64
    } else {
        clopper_pearson::upper_bound(0, tally.trajectories, 0.95)
    };
    whole_steps((Z_95 / target).powi(2) * (1.0 - p) / p)
}

/// A budget error with the partial estimate.
fn budget_error(partial: FailureEstimate, target: f64, needed: u64, budget: u64) -> CertifyError {
    CertifyError::budget(Method::MonteCarlo.name(), partial, target, needed, budget)
}
