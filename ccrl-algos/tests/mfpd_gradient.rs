//! MF-PD's score-function gradient is an unbiased estimate of the gradient
//! of the expected return: on a tiny linear-quadratic plant its mean over
//! independent rollouts matches the finite-difference gradient of the
//! expected return (with common random numbers) within a stated number of
//! standard errors.

use ccrl_algos::executor::StopRule;
use ccrl_algos::mfpd::{Mfpd, MfpdConfig};
use ccrl_algos::network::NetworkConfig;
use ccrl_core::activation::Activation;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::noise::standard_normal;
use ccrl_core::schedule::Schedule;
use ccrl_core::{Real, System};
use rand::Rng;

/// `s' = s + 0.1 a + 0.05 xi`, reward `-(s^2 + 0.1 a^2)`, never unsafe.
struct Lq {
    bounds: ActionBounds,
}

impl System for Lq {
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
        next[0] = s[0] + a[0] * 0.1 + xi[0] * 0.05;
    }
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        -(s[0] * s[0] + a[0] * a[0] * 0.1)
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[0] - 100.0
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = standard_normal(rng);
    }
}

#[test]
fn score_function_gradient_matches_finite_differences_in_expectation() {
    let plant = Lq { bounds: ActionBounds::new(vec![-3.0], vec![3.0]).unwrap() };
    let initial = InitialDistribution::UniformBox { low: vec![0.5], high: vec![1.5] };
    let config = MfpdConfig {
        delta: 0.1,
        trajectories: 4096,
        horizon: 10,
        chunk_size: 512,
        gamma: 0.9,
        actor: NetworkConfig { hidden: vec![], activation: Activation::Tanh },
        value: NetworkConfig { hidden: vec![4], activation: Activation::Tanh },
        exploration_std: Schedule::Constant(0.5),
        actor_lr: Schedule::Constant(1e-3),
        value_lr: Schedule::Constant(1e-3),
        dual_lr: 0.0,
        initial_multiplier: 0.0,
        stop: StopRule::iterations(1),
    };
    let mut mfpd = Mfpd::new(&plant, &initial, config, 1).unwrap();
    // A linear policy mu(s) = w s + b that is far from optimal, so the
    // gradient is large compared with its noise.
    mfpd.actor_mut().net.params_mut().copy_from_slice(&[0.3, 0.2]);

    // Mean and standard error of the score estimate over independent rollouts.
    let k = 24;
    let samples: Vec<Vec<f64>> = (0..k).map(|i| mfpd.estimate(100 + i).unwrap().actor_gradient).collect();
    let mean: Vec<f64> = (0..2).map(|j| samples.iter().map(|g| g[j]).sum::<f64>() / k as f64).collect();
    let se: Vec<f64> = (0..2)
        .map(|j| {
            let var = samples.iter().map(|g| (g[j] - mean[j]).powi(2)).sum::<f64>() / (k - 1) as f64;
            (var / k as f64).sqrt()
        })
        .collect();

    // Finite differences of the expected return: common random numbers (same
    // iterations, hence the same initial states, exploration and plant
    // noise) on both sides, averaged over several iterations.
    let h = 1e-4;
    for j in 0..2 {
        let mut fd = 0.0;
        for i in 0..8 {
            let mut value = |delta: f64| {
                let p = [0.3 + if j == 0 { delta } else { 0.0 }, 0.2 + if j == 1 { delta } else { 0.0 }];
                mfpd.actor_mut().net.params_mut().copy_from_slice(&p);
                mfpd.estimate(500 + i).unwrap().reward_objective
            };
            fd += (value(h) - value(-h)) / (2.0 * h) / 8.0;
        }
        // Five standard errors of the score estimate, plus 2% of the
        // gradient for the finite-difference estimate's own sampling error.
        let tol = 5.0 * se[j] + 0.02 * fd.abs();
        assert!(
            (mean[j] - fd).abs() <= tol,
            "parameter {j}: score {:.5} ± {:.5} vs finite difference {fd:.5}",
            mean[j],
            se[j]
        );
        assert!(fd.abs() > 10.0 * se[j], "the test needs a gradient well above its noise");
    }
}
