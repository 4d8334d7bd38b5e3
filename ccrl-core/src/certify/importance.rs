//! Importance sampling around the design points of the noise sequence.
//!
//! The proposal is a mixture: one component per failure time `t`, whose
//! noise law is the plant's own with its mean moved to that time's design
//! point ([`super::design_point`]), weighted by the first-order failure
//! probability `Phi(-beta_t)`, plus a defensive share of the plain law,
//! which caps every weight at `1 / DEFENSIVE`. The start `s_0` is always
//! drawn from the initial distribution itself. Each sample is weighted by
//! the true density over the mixture density, truncation included
//! ([`NoiseDensity::log_ratio`]), so the estimate is unbiased for any
//! design points, however well or badly they were found.
//!
//! Assumptions: the plant declares its noise density
//! ([`System::noise_density`]); without one this estimator returns
//! [`CertifyError::NotApplicable`]. Failure is most likely near a few
//! design points (one per failure time); a failure region with several
//! distant modes at one time is still estimated without bias, but with a
//! large variance that the interval may not show until enough samples hit
//! the missed mode. The interval is the normal one on the weighted mean.

use super::chunks::map_chunks;
use super::closed_loop::check_inputs;
use super::design_point::{self, DesignPoints};
use super::error::{CertifyError, Result};
use super::estimate::{whole_steps, FailureEstimate, Method};
use super::{student, CertifySettings, StopRule};
use crate::initial::InitialDistribution;
use crate::noise_density::NoiseDensity;
use crate::policy::Policy;
use crate::rng::StreamRng;
use crate::stats::Interval;
use crate::System;
use rand::RngExt;

/// Share of the mixture given to the plain noise law.
pub const DEFENSIVE: f64 = 0.05;
/// Components whose first-order probability is below this share of the
/// largest are left out.
const NEGLIGIBLE: f64 = 1e-4;
/// Samples per chunk; chunk `c` draws from stream `(seed, Certify, 2, c)`.
const CHUNK: u64 = 256;
/// Chunks per round; the stop rule is checked between rounds.
const ROUND_CHUNKS: u64 = 16;
/// Failing samples needed before the relative-error rule may stop.
const MIN_FAILURES: u64 = 50;
/// The `iteration` key of the importance-sampling streams.
const IMPORTANCE_STREAM: u64 = 2;

/// The mixture proposal over the noise sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal {
    density: NoiseDensity,
    /// Mixture weights: the components, then the plain law last.
    weights: Vec<f64>,
    /// Mean shift of each component, `horizon * q` values.
    shifts: Vec<Vec<f64>>,
    /// `sum_j ln(Z / Z(mu_kj)) - mu_kj^2 / 2` per component.
    offsets: Vec<f64>,
    /// The design points behind the components.
    pub design: DesignPoints,
}

impl Proposal {
    /// The proposal around `design`.
    pub fn new(design: DesignPoints, density: NoiseDensity) -> Result<Self> {
        let best = (0..design.times.len()).map(|i| design.log_tail(i)).fold(f64::NEG_INFINITY, f64::max);
        if !best.is_finite() {
            return Err(not_applicable("no noise sequence within the noise's support reaches h >= 0 (design-point search did not converge at any failure time); use splitting"));
        }
        let keep: Vec<usize> =
            (0..design.times.len()).filter(|&i| design.log_tail(i) - best >= NEGLIGIBLE.ln()).collect();
        let raw: Vec<f64> = keep.iter().map(|&i| (design.log_tail(i) - best).exp()).collect();
        let total: f64 = raw.iter().sum();
        let mut weights: Vec<f64> = raw.iter().map(|w| (1.0 - DEFENSIVE) * w / total).collect();
        weights.push(DEFENSIVE);
        let shifts: Vec<Vec<f64>> = keep.iter().map(|&i| design.points[i].clone()).collect();
        let offsets =
            shifts.iter().map(|mu| mu.iter().map(|&m| density.log_normaliser_ratio(m) - 0.5 * m * m).sum()).collect();
        Ok(Self { density, weights, shifts, offsets, design })
    }

    /// Mixture components besides the plain law.
    pub fn components(&self) -> usize {
        self.shifts.len()
    }

    /// Draws a noise sequence into `noise`.
    fn sample(&self, rng: &mut StreamRng, noise: &mut [f64]) {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let k = self.weights.iter().position(|w| {
            acc += w;
            u < acc
        });
        match k.filter(|&k| k < self.shifts.len()) {
            Some(k) => {
                noise.iter_mut().zip(&self.shifts[k]).for_each(|(x, &m)| *x = self.density.sample_shifted(rng, m))
            }
            None => noise.iter_mut().for_each(|x| *x = self.density.sample_shifted(rng, 0.0)),
        }
    }

    /// `p(noise) / q(noise)`, the true density over the mixture's.
    pub fn weight(&self, noise: &[f64]) -> f64 {
        let logs = self
            .shifts
            .iter()
            .zip(&self.offsets)
            .map(|(mu, c)| c + noise.iter().zip(mu).map(|(x, m)| x * m).sum::<f64>());
        let terms: Vec<f64> = logs.chain(std::iter::once(0.0)).collect();
        let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mix: f64 = terms.iter().zip(&self.weights).map(|(l, w)| w * (l - top).exp()).sum();
        (-top).exp() / mix
    }
}

/// Estimates `p_fail` by importance sampling: finds the design points,
/// then samples the mixture until the rule of `settings` holds.
pub fn estimate<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &CertifySettings,
) -> Result<FailureEstimate> {
    check_inputs(system, policy, initial, settings)?;
    let density = system.noise_density().ok_or_else(|| {
        not_applicable("the plant's noise density is unknown (System::noise_density returns None); use splitting or mc")
    })?;
    let design = design_point::find(system, policy, initial, settings.horizon, density);
    let proposal = Proposal::new(design, density)?;
    estimate_with(system, policy, initial, settings, &proposal)
}

/// Sums of weighted indicators over a set of samples.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    samples: u64,
    failures: u64,
    breakdowns: u64,
    sum: f64,
    sum_sq: f64,
}

/// [`estimate`] with a given proposal.
pub fn estimate_with<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    settings: &CertifySettings,
    proposal: &Proposal,
) -> Result<FailureEstimate> {
    let n = settings.horizon as u64;
    let search = proposal.design.steps;
    let wanted = match settings.stop {
        StopRule::Samples(k) => k,
        StopRule::RelativeError(_) => u64::MAX,
    };
    let mut sums = Sums::default();
    let mut next_chunk = 0;
    while sums.samples < wanted {
        let affordable = (settings.budget_steps.saturating_sub(search) / n).saturating_sub(sums.samples);
        let size = (ROUND_CHUNKS * CHUNK).min(wanted - sums.samples).min(affordable);
        if size == 0 {
            break;
        }
        let round = run_round(system, policy, initial, (settings, proposal), next_chunk, size);
        next_chunk += size.div_ceil(CHUNK);
        sums = add(sums, round);
        if let StopRule::RelativeError(target) = settings.stop {
            let current = result(&sums, settings, search);
            if sums.failures >= MIN_FAILURES && current.relative_error <= target {
                return Ok(current);
            }
            if sums.failures >= MIN_FAILURES {
                let needed = projected_steps(&sums, &current, target, search, n);
                if needed > settings.budget_steps {
                    return Err(budget_error(current, target, needed, settings.budget_steps));
                }
            }
        }
    }
    let current = result(&sums, settings, search);
    match settings.stop {
        StopRule::RelativeError(target) => {
            let needed = projected_steps(&sums, &current, target, search, n);
            Err(budget_error(current, target, needed, settings.budget_steps))
        }
        StopRule::Samples(k) if sums.samples < k => {
            Err(budget_error(current, f64::NAN, search + k.saturating_mul(n), settings.budget_steps))
        }
        StopRule::Samples(_) => Ok(current),
    }
}

/// `size` samples in chunks from `first_chunk` on, in parallel, summed in
/// chunk order.
fn run_round<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    (settings, proposal): (&CertifySettings, &Proposal),
    first_chunk: u64,
    size: u64,
) -> Sums {
    let per_chunk = map_chunks(system, policy, settings, IMPORTANCE_STREAM, first_chunk, size, CHUNK, |w, rows| {
        let mut sums = Sums { samples: rows, ..Sums::default() };
        for _ in 0..rows {
            initial.sample(&mut w.rng, &mut w.start);
            proposal.sample(&mut w.rng, &mut w.noise);
            let score = w.sim.run(&w.start, &w.noise, None);
            if score.failed() {
                let weight = proposal.weight(&w.noise);
                sums.failures += 1;
                sums.breakdowns += u64::from(score.broke_down);
                sums.sum += weight;
                sums.sum_sq += weight * weight;
            }
        }
        sums
    });
    per_chunk.into_iter().fold(Sums::default(), add)
}

/// The sum of two tallies.
fn add(a: Sums, b: Sums) -> Sums {
    Sums {
        samples: a.samples + b.samples,
        failures: a.failures + b.failures,
        breakdowns: a.breakdowns + b.breakdowns,
        sum: a.sum + b.sum,
        sum_sq: a.sum_sq + b.sum_sq,
    }
}

/// The weighted mean with its normal interval.
fn result(sums: &Sums, settings: &CertifySettings, search: u64) -> FailureEstimate {
    let n = sums.samples.max(1) as f64;
    let mean = sums.sum / n;
    let var = ((sums.sum_sq / n - mean * mean) * n / (n - 1.0).max(1.0)).max(0.0);
    let se = (var / n).sqrt();
    let nu = (n - 1.0).max(1.0);
    let half = student::two_sided(0.05, nu) * se;
    FailureEstimate {
        method: Method::Importance,
        estimate: mean,
        interval: Interval { low: (mean - half).max(0.0), high: (mean + half).min(1.0) },
        upper_bound: (mean + student::one_sided(settings.confidence, nu) * se).min(1.0),
        confidence: settings.confidence,
        relative_error: if mean > 0.0 { half / mean } else { f64::INFINITY },
        simulated_steps: search + sums.samples * settings.horizon as u64,
        samples: sums.samples,
        controller_failures: sums.breakdowns,
        seed: settings.seed,
    }
}

/// Steps the target takes, projected from the weights' spread so far.
fn projected_steps(sums: &Sums, current: &FailureEstimate, target: f64, search: u64, horizon: u64) -> u64 {
    let needed = sums.samples as f64 * (current.relative_error / target).powi(2);
    whole_steps(search as f64 + needed * horizon as f64)
}

/// The estimator does not apply, and why.
fn not_applicable(reason: &str) -> CertifyError {
    CertifyError::NotApplicable { method: Method::Importance.name(), reason: reason.to_string() }
}

/// A budget error with the partial estimate.
fn budget_error(partial: FailureEstimate, target: f64, needed: u64, budget: u64) -> CertifyError {
    CertifyError::budget(Method::Importance.name(), partial, target, needed, budget)
}
