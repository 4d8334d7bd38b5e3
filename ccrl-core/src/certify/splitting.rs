//! Adaptive multilevel splitting on whole trajectories.
//!
//! One run keeps `n` particles, each a start and a whole noise sequence,
//! scored by `max_t h(s_t)`. At every level `L` (the lowest score) the
//! particles scoring `<= L` are killed (`K` of them, ties included), and
//! each is replaced by a branch of a random survivor: the survivor's start
//! and noise up to the first step whose running maximum exceeds `L`, fresh
//! noise after it. The run ends when every particle fails, and estimates
//! `p_fail` by `prod (1 - K_j / n)`, which is unbiased (Bréhier, Gazeau,
//! Goudenège, Lelièvre and Rousset, 2016, "Unbiasedness of some generalized
//! adaptive multilevel splitting algorithms").
//!
//! A branch is re-simulated from `t = 0` with its parent's noise, not
//! restarted from a stored state: that reproduces any deterministic
//! controller's memory (SMPC's warm starts, the shield's plan) exactly,
//! at the price of simulating the shared prefix again, which is counted.
//!
//! Assumptions: a deterministic controller (same start and noise, same
//! trajectory) and a score that rises towards failure in many small steps;
//! a score with a plateau (say a saturated constraint) stalls the levels,
//! which then end the run at zero. The interval is Student's t on the mean
//! of independent runs, so it relies on the central limit theorem over runs
//! (at least [`MIN_RUNS`] of them).

use super::closed_loop::{check_inputs, ClosedLoop};
use super::error::{CertifyError, Result};
use super::estimate::{relative_error, whole_steps, FailureEstimate, Method};
use super::{student, CertifySettings, StopRule};
use crate::initial::InitialDistribution;
use crate::policy::Policy;
use crate::rng::{stream, Purpose, StreamRng};
use crate::stats::Interval;
use crate::System;
use rand::RngExt;
use rayon::prelude::*;

/// Independent runs before the relative-error rule may stop.
pub const MIN_RUNS: u64 = 10;
/// Runs per round; run `r` draws from stream `(seed, Certify, 1, r)`.
const ROUND_RUNS: u64 = 8;
/// A run whose estimate falls below `exp(-MAX_LOG_DECADES)` stops and
/// reports zero: the failure probability is then negligible.
const MAX_LOG_DECADES: f64 = 50.0;
/// The `iteration` key of the splitting streams.
const SPLITTING_STREAM: u64 = 1;

/// What one splitting run produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunResult {
    /// The run's estimate of `p_fail`.
    pub estimate: f64,
    /// Plant steps simulated.
    pub steps: u64,
    /// Trajectories on which the controller broke down.
    pub breakdowns: u64,
}

/// Estimates `p_fail` by independent splitting runs of `particles`
/// particles each, until the rule of `settings` holds.
pub fn estimate<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &CertifySettings,
    particles: usize,
) -> Result<FailureEstimate> {
    check_inputs(system, policy, initial, settings)?;
    if particles < 2 {
        return Err(
            crate::Error::out_of_range("splitting.particles", format!("must be at least 2, got {particles}")).into()
        );
    }
    let wanted = match settings.stop {
        StopRule::Samples(k) => k,
        StopRule::RelativeError(_) => u64::MAX,
    };
    let mut runs: Vec<RunResult> = Vec::new();
    while (runs.len() as u64) < wanted {
        let done = runs.len() as u64;
        let size = ROUND_RUNS.min(wanted - done);
        let round: Vec<RunResult> = (done..done + size)
            .into_par_iter()
            .map(|r| {
                let mut rng = stream(settings.seed, Purpose::Certify, SPLITTING_STREAM, r);
                let mut sim = ClosedLoop::new(system, policy, settings.horizon);
                run(&mut sim, initial, &mut rng, particles)
            })
            .collect();
        runs.extend(round);
        let current = result(&runs, settings);
        let spent = current.simulated_steps;
        if let StopRule::RelativeError(target) = settings.stop {
            if runs.len() as u64 >= MIN_RUNS && current.relative_error <= target {
                return Ok(current);
            }
            let needed = projected_steps(&runs, &current, target);
            if (runs.len() as u64 >= MIN_RUNS && needed > settings.budget_steps) || spent >= settings.budget_steps {
                return Err(budget_error(current, target, needed, settings.budget_steps));
            }
        } else if spent >= settings.budget_steps && (runs.len() as u64) < wanted {
            let per_run = spent / runs.len() as u64;
            return Err(budget_error(current, f64::NAN, per_run.saturating_mul(wanted), settings.budget_steps));
        }
    }
    Ok(result(&runs, settings))
}

/// One splitting run of `n` particles.
pub fn run<S: System, P: Policy>(
    sim: &mut ClosedLoop<'_, S, P>,
    initial: &InitialDistribution,
    rng: &mut StreamRng,
    n: usize,
) -> RunResult {
    let (dim, q, horizon) = (sim.system().state_dim(), sim.system().noise_dim(), sim.horizon());
    let mut swarm = Swarm::new(n, dim, horizon * q, horizon);
    let mut out = RunResult { estimate: 1.0, steps: 0, breakdowns: 0 };
    for i in 0..n {
        initial.sample(rng, swarm.start_mut(i));
        draw_noise(sim.system(), rng, swarm.noise_mut(i), 0);
        out.record(swarm.simulate(sim, i), horizon);
    }
    let mut log_p = 0.0;
    let mut killed = Vec::with_capacity(n);
    let mut survivors = Vec::with_capacity(n);
    loop {
        let level = swarm.scores.iter().copied().fold(f64::INFINITY, f64::min);
        if level >= 0.0 {
            break;
        }
        killed.clear();
        survivors.clear();
        for (i, &s) in swarm.scores.iter().enumerate() {
            if s <= level {
                killed.push(i)
            } else {
                survivors.push(i)
            }
        }
        log_p += (1.0 - killed.len() as f64 / n as f64).ln();
        if survivors.is_empty() || log_p < -MAX_LOG_DECADES {
            out.estimate = 0.0;
            return out;
        }
        for &i in &killed {
            let parent = survivors[rng.random_range(0..survivors.len())];
            let branch = swarm.branch_step(parent, level);
            swarm.copy_prefix(parent, i, (branch + 1) * q);
            draw_noise(sim.system(), rng, swarm.noise_mut(i), (branch + 1) * q);
            out.record(swarm.simulate(sim, i), horizon);
        }
    }
    out.estimate = log_p.exp();
    out
}

impl RunResult {
    /// Counts one simulated trajectory.
    fn record(&mut self, broke_down: bool, horizon: usize) {
        self.steps += horizon as u64;
        self.breakdowns += u64::from(broke_down);
    }
}

/// Fresh noise into `noise[from..]`.
fn draw_noise<S: System>(system: &S, rng: &mut StreamRng, noise: &mut [f64], from: usize) {
    let q = system.noise_dim();
    if q > 0 {
        for xi in noise[from..].chunks_exact_mut(q) {
            system.sample_noise(rng, xi);
        }
    }
}

/// The particles of one run, stored flat.
struct Swarm {
    dim: usize,
    len: usize,
    horizon: usize,
    starts: Vec<f64>,
    noise: Vec<f64>,
    running: Vec<f64>,
    scores: Vec<f64>,
}

impl Swarm {
    fn new(n: usize, dim: usize, len: usize, horizon: usize) -> Self {
        Self {
            dim,
            len,
            horizon,
            starts: vec![0.0; n * dim],
            noise: vec![0.0; n * len],
            running: vec![0.0; n * horizon],
            scores: vec![0.0; n],
        }
    }

    fn start_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.starts[i * self.dim..(i + 1) * self.dim]
    }

    fn noise_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.noise[i * self.len..(i + 1) * self.len]
    }

    /// Simulates particle `i`, storing its running maximum and score;
    /// returns whether the controller broke down.
    fn simulate<S: System, P: Policy>(&mut self, sim: &mut ClosedLoop<'_, S, P>, i: usize) -> bool {
        let start = &self.starts[i * self.dim..(i + 1) * self.dim];
        let noise = &self.noise[i * self.len..(i + 1) * self.len];
        let running = &mut self.running[i * self.horizon..(i + 1) * self.horizon];
        let score = sim.run(start, noise, Some(running));
        self.scores[i] = score.max_h;
        score.broke_down
    }

    /// The first step at which `parent`'s running maximum exceeds `level`
    /// (one exists: the parent survived the level).
    fn branch_step(&self, parent: usize, level: f64) -> usize {
        let running = &self.running[parent * self.horizon..(parent + 1) * self.horizon];
        running.iter().position(|&m| m > level).unwrap_or(self.horizon - 1)
    }

    /// Copies `parent`'s start and first `values` noise values into `child`.
    fn copy_prefix(&mut self, parent: usize, child: usize, values: usize) {
        let d = self.dim;
        self.starts.copy_within(parent * d..(parent + 1) * d, child * d);
        let l = self.len;
        self.noise.copy_within(parent * l..parent * l + values, child * l);
    }
}

/// Mean of the runs with a Student-t interval.
fn result(runs: &[RunResult], settings: &CertifySettings) -> FailureEstimate {
    let r = runs.len() as f64;
    let mean = runs.iter().map(|x| x.estimate).sum::<f64>() / r;
    let var = runs.iter().map(|x| (x.estimate - mean).powi(2)).sum::<f64>() / (r - 1.0).max(1.0);
    let se = (var / r).sqrt();
    let nu = (r - 1.0).max(1.0);
    let half = student::two_sided(0.05, nu) * se;
    let interval = Interval { low: (mean - half).max(0.0), high: (mean + half).min(1.0) };
    FailureEstimate {
        method: Method::Splitting,
        estimate: mean,
        interval,
        upper_bound: (mean + student::one_sided(settings.confidence, nu) * se).min(1.0),
        confidence: settings.confidence,
        relative_error: if mean > 0.0 { half / mean } else { relative_error(mean, interval) },
        simulated_steps: runs.iter().map(|x| x.steps).sum(),
        samples: runs.len() as u64,
        controller_failures: runs.iter().map(|x| x.breakdowns).sum(),
        seed: settings.seed,
    }
}

/// Steps the target takes, projected from the spread of the runs so far.
fn projected_steps(runs: &[RunResult], current: &FailureEstimate, target: f64) -> u64 {
    let r = runs.len() as f64;
    let per_run = current.simulated_steps as f64 / r;
    let needed_runs = (r * (current.relative_error / target).powi(2)).max(MIN_RUNS as f64);
    whole_steps(needed_runs * per_run)
}

/// A budget error with the partial estimate.
fn budget_error(partial: FailureEstimate, target: f64, needed: u64, budget: u64) -> CertifyError {
    CertifyError::budget(Method::Splitting.name(), partial, target, needed, budget)
}
