//! The rare-event estimators against failure probabilities known to high
//! accuracy: a scalar linear Gaussian plant under an affine policy, where
//! one step has a closed form and five steps are integrated numerically
//! (first-passage recursion on a grid, Simpson's rule), at true
//! probabilities from about 1e-3 down to 1e-6; and a nonlinear plant
//! against a large Monte Carlo sample at about 1e-3.

use ccrl_core::bounds::ActionBounds;
use ccrl_core::certify::{importance, monte_carlo, splitting, CertifySettings, FailureEstimate, StopRule};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::noise::{normal_cdf, normal_pdf, standard_normal, TruncatedNormal};
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::policy::Policy;
use ccrl_core::{Real, System};
use faer::MatRef;
use rand::Rng;

/// `s' = rho s + a + sigma xi (+ bend sin s)`, `h(s) = s - threshold`.
struct Scalar {
    rho: f64,
    bend: f64,
    sigma: f64,
    threshold: f64,
    noise: Option<TruncatedNormal>,
    bounds: ActionBounds,
}

impl Scalar {
    fn linear(threshold: f64, noise: Option<TruncatedNormal>) -> Self {
        let bounds = ActionBounds::new(vec![-100.0], vec![100.0]).unwrap();
        Self { rho: 1.0, bend: 0.0, sigma: 1.0, threshold, noise, bounds }
    }
}

impl System for Scalar {
    fn state_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn noise_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        next[0] = s[0] * self.rho + s[0].sin() * self.bend + a[0] + xi[0] * self.sigma;
    }
    fn reward<D: Real>(&self, s: &[D], _a: &[D]) -> D {
        -(s[0] * s[0])
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[0] - self.threshold
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = match &self.noise {
            Some(t) => t.sample(rng),
            None => standard_normal(rng),
        };
    }
    fn noise_density(&self) -> Option<NoiseDensity> {
        Some(self.noise.map_or(NoiseDensity::StandardNormal, NoiseDensity::Truncated))
    }
}

/// The affine policy `a = gain s + offset`.
struct Affine {
    gain: f64,
    offset: f64,
}

impl Policy for Affine {
    type Scratch = ();
    fn state_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn scratch(&self, _capacity: usize) {}
    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], _scratch: &mut ()) {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = self.gain * states[(i, 0)] + self.offset;
        }
    }
    fn act_one(&self, s: &[f64], a: &mut [f64], _scratch: &mut ()) {
        a[0] = self.gain * s[0] + self.offset;
    }
}

/// Closed loop `s' = 0.8 s + 0.5 + xi` from `s_0 = 0`.
const POLICY: Affine = Affine { gain: -0.2, offset: 0.5 };
const START: f64 = 0.0;

fn settings(horizon: usize, stop: StopRule, seed: u64) -> CertifySettings {
    CertifySettings { horizon, stop, confidence: 0.99, budget_steps: 1 << 40, seed }
}

fn fixed_start() -> InitialDistribution {
    InitialDistribution::Fixed { state: vec![START] }
}

/// `Pr{exists t <= horizon: s_t >= threshold}` for the linear loop with
/// untruncated noise, by the first-passage recursion: the density of
/// surviving paths on a grid of `(-lo, threshold]`, propagated by the
/// Gaussian kernel with Simpson weights, and the passage probability of
/// each step summed (no `1 - p_safe` cancellation).
fn integrated_truth(threshold: f64, horizon: usize) -> f64 {
    let (rho, shift) = (1.0 + POLICY.gain, POLICY.offset);
    let (lo, cells) = (-8.0, 1500usize);
    let h = (threshold - lo) / cells as f64;
    let x: Vec<f64> = (0..=cells).map(|i| lo + h * i as f64).collect();
    let simpson: Vec<f64> = (0..=cells)
        .map(|i| {
            h / 3.0
                * if i == 0 || i == cells {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                }
        })
        .collect();
    let mean1 = rho * START + shift;
    let mut p = normal_cdf(-(threshold - mean1));
    let mut density: Vec<f64> = x.iter().map(|&y| normal_pdf(y - mean1)).collect();
    for _ in 1..horizon {
        p += (0..=cells).map(|i| simpson[i] * density[i] * normal_cdf(-(threshold - rho * x[i] - shift))).sum::<f64>();
        let next: Vec<f64> = x
            .iter()
            .map(|&y| (0..=cells).map(|i| simpson[i] * density[i] * normal_pdf(y - rho * x[i] - shift)).sum())
            .collect();
        density = next;
    }
    p
}

/// Thresholds whose five-step failure probabilities are about 1e-3 ..
/// 1e-6.
const THRESHOLDS: [f64; 4] = [6.7, 7.62, 8.46, 9.22];
const HORIZON: usize = 5;

#[test]
fn integration_matches_the_one_step_closed_form() {
    // One step from s_0 = 0: Pr{0.5 + xi >= c} = Phi(0.5 - c).
    for c in [3.0, 5.0] {
        let p = integrated_truth(c, 1);
        assert!((p / normal_cdf(0.5 - c) - 1.0).abs() < 1e-12);
    }
    // Two steps: compare with a 4e6-trajectory Monte Carlo at c = 3.
    let truth = integrated_truth(3.0, 2);
    let est = monte_carlo::estimate(
        &Scalar::linear(3.0, None),
        &POLICY,
        &fixed_start(),
        &settings(2, StopRule::Samples(4_000_000), 1),
    )
    .unwrap();
    assert!(est.interval.low <= truth && truth <= est.interval.high, "{truth} vs {est:?}");
}

/// Runs `estimator` at every threshold for `seeds` seeds and checks that
/// the 95% intervals cover the integrated truth at least `min_rate` of the
/// time and that the estimates average within `bias` of it.
fn check_coverage(
    name: &str,
    seeds: u64,
    min_rate: f64,
    bias: f64,
    estimator: impl Fn(&Scalar, u64) -> FailureEstimate,
) {
    let (mut covered, mut total) = (0, 0);
    for &c in &THRESHOLDS {
        let truth = integrated_truth(c, HORIZON);
        let plant = Scalar::linear(c, None);
        let estimates: Vec<FailureEstimate> = (0..seeds).map(|seed| estimator(&plant, seed)).collect();
        covered += estimates.iter().filter(|e| e.interval.low <= truth && truth <= e.interval.high).count();
        total += estimates.len();
        let mean = estimates.iter().map(|e| e.estimate).sum::<f64>() / seeds as f64;
        assert!((mean / truth - 1.0).abs() < bias, "{name} at p = {truth:.3e}: mean estimate {mean:.3e}");
        assert!(estimates.iter().all(|e| e.upper_bound >= e.estimate && e.simulated_steps > 0));
    }
    let rate = covered as f64 / total as f64;
    assert!(rate >= min_rate, "{name}: 95% intervals covered the truth {covered} of {total} times");
}

#[test]
fn truths_span_1e3_to_1e6() {
    let p: Vec<f64> = THRESHOLDS.iter().map(|&c| integrated_truth(c, HORIZON)).collect();
    for (p, decade) in p.iter().zip([1e-3, 1e-4, 1e-5, 1e-6]) {
        assert!(*p > 0.4 * decade && *p < 2.5 * decade, "{p:.3e} is not near {decade:e}");
    }
}

/// Nominal rate 95%. Over 4 x 20 intervals the binomial spread of the
/// observed rate is 2.4 points; 85% is four of those below nominal. An
/// estimator off by 30% (intervals of about ±15%) covers far less often,
/// and its mean estimate fails the 8% bias check.
#[test]
fn importance_sampling_covers_the_truth() {
    check_coverage("importance", 20, 0.85, 0.08, |plant, seed| {
        importance::estimate(plant, &POLICY, &fixed_start(), &settings(HORIZON, StopRule::Samples(4000), seed)).unwrap()
    });
}

/// As for importance sampling, with 10 runs of 1000 particles (about
/// ±25% per interval at 1e-6, so the mean of 20 is checked to 20%). With
/// 100 particles the score's ties (a branch often keeps its parent's
/// maximum) make single runs heavy-tailed and coverage falls to about 80%.
#[test]
fn splitting_covers_the_truth() {
    check_coverage("splitting", 20, 0.85, 0.2, |plant, seed| {
        splitting::estimate(plant, &POLICY, &fixed_start(), &settings(HORIZON, StopRule::Samples(10), seed), 1000)
            .unwrap()
    });
}

/// Clopper–Pearson is conservative: at least 95% coverage for any n, so
/// 20 intervals at 1e-3 miss at most a few times.
#[test]
fn monte_carlo_covers_the_truth_at_1e3() {
    let c = THRESHOLDS[0];
    let truth = integrated_truth(c, HORIZON);
    let plant = Scalar::linear(c, None);
    let covered = (0..20)
        .filter(|&seed| {
            let e = monte_carlo::estimate(
                &plant,
                &POLICY,
                &fixed_start(),
                &settings(HORIZON, StopRule::Samples(20_000), seed),
            )
            .unwrap();
            e.interval.low <= truth && truth <= e.interval.high
        })
        .count();
    assert!(covered >= 17, "covered {covered} of 20");
}

/// With noise cut at ±4.5 the one-step failure probability is
/// `(Phi(4.5) - Phi(c - 0.5)) / (Phi(4.5) - Phi(-4.5))`; an importance
/// weight that ignored the truncation would be off by the cut mass.
#[test]
fn importance_sampling_uses_the_truncated_density() {
    let cut = TruncatedNormal::new(-4.5, 4.5).unwrap();
    let c = 4.6;
    let truth = (normal_cdf(4.5) - normal_cdf(c - 0.5)) / (normal_cdf(4.5) - normal_cdf(-4.5));
    let plant = Scalar::linear(c, Some(cut));
    let e = importance::estimate(&plant, &POLICY, &fixed_start(), &settings(1, StopRule::Samples(20_000), 3)).unwrap();
    assert!(e.interval.low <= truth && truth <= e.interval.high, "truth {truth:.4e}, {e:?}");
    assert!(e.relative_error < 0.05, "{e:?}");
}

/// A nonlinear plant, `s' = 0.8 s + 0.15 sin s + 0.5 + 0.7 xi` with noise
/// cut at ±5, over ten steps from a uniform start, against 4e6 plain
/// trajectories (about 4000 failures, ±3%).
#[test]
fn nonlinear_plant_agrees_with_large_monte_carlo() {
    let mut plant = Scalar::linear(6.0, Some(TruncatedNormal::new(-5.0, 5.0).unwrap()));
    plant.bend = 0.15;
    plant.sigma = 0.7;
    let start = InitialDistribution::UniformBox { low: vec![-0.5], high: vec![0.5] };
    let horizon = 10;
    let reference =
        monte_carlo::estimate(&plant, &POLICY, &start, &settings(horizon, StopRule::Samples(4_000_000), 9)).unwrap();
    assert!(reference.estimate > 3e-4 && reference.estimate < 3e-3, "{reference:?}");
    let is = importance::estimate(&plant, &POLICY, &start, &settings(horizon, StopRule::Samples(20_000), 1)).unwrap();
    let ams = splitting::estimate(&plant, &POLICY, &start, &settings(horizon, StopRule::Samples(10), 1), 1000).unwrap();
    // Splitting's runs spread more here (the uniform start and the cut
    // noise make ties of the score common), hence its looser width.
    for (e, width) in [(is, 0.15), (ams, 0.3)] {
        let sd = ((e.interval.high - e.interval.low) / 3.92)
            .hypot((reference.interval.high - reference.interval.low) / 3.92);
        assert!((e.estimate - reference.estimate).abs() < 3.0 * sd, "{e:?} vs {reference:?}");
        assert!(e.relative_error < width, "{e:?}");
    }
}

/// A plant that does not declare its density cannot be importance-sampled.
#[test]
fn importance_sampling_refuses_an_unknown_density() {
    struct Opaque(Scalar);
    impl System for Opaque {
        fn state_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn noise_dim(&self) -> usize {
            1
        }
        fn action_bounds(&self) -> &ActionBounds {
            &self.0.bounds
        }
        fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
            self.0.step(s, a, xi, next)
        }
        fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
            self.0.reward(s, a)
        }
        fn constraint<D: Real>(&self, s: &[D]) -> D {
            self.0.constraint(s)
        }
        fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
            self.0.sample_noise(rng, xi)
        }
    }
    let plant = Opaque(Scalar::linear(5.0, None));
    let err =
        importance::estimate(&plant, &POLICY, &fixed_start(), &settings(3, StopRule::Samples(10), 0)).unwrap_err();
    assert!(err.to_string().contains("noise density is unknown"), "{err}");
}

/// A target beyond the budget is an error that says how many steps it
/// would take, with the partial estimate.
#[test]
fn budget_errors_name_the_steps_needed() {
    let plant = Scalar::linear(THRESHOLDS[2], None);
    let mut s = settings(HORIZON, StopRule::RelativeError(0.1), 0);
    s.budget_steps = 1_000_000;
    let err = monte_carlo::estimate(&plant, &POLICY, &fixed_start(), &s).unwrap_err();
    match &err {
        ccrl_core::certify::CertifyError::Budget { needed_steps, .. } => assert!(*needed_steps > 100_000_000, "{err}"),
        other => panic!("expected a budget error, got {other}"),
    }
    assert!(err.to_string().contains("simulated steps"), "{err}");
}

/// A controller that breaks down (a non-finite action) is reported and
/// counted as failing, never as safe.
#[test]
fn controller_breakdowns_count_as_failures() {
    struct Broken;
    impl Policy for Broken {
        type Scratch = ();
        fn state_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn scratch(&self, _capacity: usize) {}
        fn act_batch(&self, _states: MatRef<'_, f64>, actions: &mut [f64], _scratch: &mut ()) {
            actions.fill(f64::NAN);
        }
    }
    let plant = Scalar::linear(100.0, None);
    let e = monte_carlo::estimate(&plant, &Broken, &fixed_start(), &settings(3, StopRule::Samples(100), 0)).unwrap();
    assert_eq!((e.controller_failures, e.estimate), (100, 1.0));
    let e = splitting::estimate(&plant, &Broken, &fixed_start(), &settings(3, StopRule::Samples(2), 0), 10).unwrap();
    assert_eq!((e.controller_failures, e.estimate), (20, 1.0));
}
