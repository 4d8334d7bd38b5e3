//! The whole-rollout gradients of `J_r` and `J_c` against finite
//! differences, on a nonlinear plant defined here, and thread-count
//! determinism.

use ccrl_algos::ccac_objective::{ConstraintCost, CriticStates, ObjectiveSettings};
use ccrl_algos::ccac_rollout::{ActorGradient, CcacRollout, GradientRequest};
use ccrl_core::activation::Activation;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::input_map::InputMap;
use ccrl_core::mlp::Mlp;
use ccrl_core::noise::standard_normal;
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::{RolloutSettings, Storage};
use ccrl_core::scalar::Precision;
use ccrl_core::{Real, System};
use proptest::prelude::*;
use rand::{Rng, RngExt};

/// A nonlinear two-state plant: a damped oscillator with a sine spring,
/// a reward coupling state and action, and a curved constraint.
struct Wobbly {
    bounds: ActionBounds,
}

impl System for Wobbly {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn noise_dim(&self) -> usize {
        2
    }
    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        next[0] = s[0] + s[1] * 0.1 + xi[0] * 0.02;
        next[1] = s[1] * 0.97 - s[0].sin() * 0.1 + a[0] * s[0].cos() * 0.1 + xi[1] * 0.05;
    }
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        -(s[0] * s[0]) - (a[0] * s[1]) * 0.1 + s[1].tanh()
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[0] * s[0] + s[1] * 0.5 - 0.8
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        for x in xi {
            *x = standard_normal(rng);
        }
    }
}

fn setup(seed: u64, activation: Activation) -> (Wobbly, InitialDistribution, Actor, Critic) {
    let sys = Wobbly { bounds: ActionBounds::new(vec![-2.0], vec![1.5]).unwrap() };
    let init = InitialDistribution::UniformBox { low: vec![-0.5, -0.5], high: vec![0.5, 0.5] };
    let mut rng = stream(seed, Purpose::Init, 0, 0);
    let actor = Actor::new(Mlp::new(&[2, 8, 8, 1], activation, &mut rng).unwrap(), sys.bounds.clone()).unwrap();
    let critic = Critic::new(Mlp::new(&[3, 8, 1], activation, &mut rng).unwrap(), 2, 1).unwrap();
    (sys, init, actor, critic)
}

/// The rollout every test runs: 13 trajectories of 15 steps in chunks of 4.
fn engine<'a>(
    sys: &'a Wobbly,
    init: &'a InitialDistribution,
    precision: Precision,
    critic_states: CriticStates,
    cost: ConstraintCost,
) -> CcacRollout<'a, Wobbly> {
    let sizes = RolloutSettings { trajectories: 13, horizon: 15, chunk_size: 4, precision };
    CcacRollout::new(sys, init, sizes, ObjectiveSettings { gamma: 0.95, eta: 3.0, critic_states, cost }).unwrap()
}

/// The rollout in f64 with the critic fitted at the initial states.
fn engine_for<'a>(sys: &'a Wobbly, init: &'a InitialDistribution, cost: ConstraintCost) -> CcacRollout<'a, Wobbly> {
    engine(sys, init, Precision::F64, CriticStates::Initial, cost)
}

fn objectives(
    sys: &Wobbly,
    init: &InitialDistribution,
    actor: &Actor,
    critic: &Critic,
    cost: ConstraintCost,
) -> (f64, f64) {
    let mut r = engine_for(sys, init, cost);
    let out = r.run(actor, critic, 11, 4, GradientRequest::None).unwrap();
    (out.reward_objective, out.constraint_objective)
}

/// Both networks behind fixed input maps (standardised inputs).
fn mapped(seed: u64, activation: Activation) -> (Wobbly, InitialDistribution, Actor, Critic) {
    let (sys, init, mut actor, mut critic) = setup(seed, activation);
    let mut rng = stream(seed, Purpose::Other, 2, 0);
    let mut map = |dim: usize| {
        let shift = (0..dim).map(|_| rng.random::<f64>() - 0.5).collect();
        let scale = (0..dim).map(|_| 0.2 + rng.random::<f64>()).collect();
        Some(InputMap::new(shift, scale, dim).unwrap())
    };
    actor.net.set_input_map(map(2)).unwrap();
    critic.net.set_input_map(map(3)).unwrap();
    (sys, init, actor, critic)
}

fn check(seed: u64, activation: Activation, tol: f64) {
    check_networks(setup(seed, activation), seed, activation, tol, ConstraintCost::EveryStep);
}

fn check_networks(
    (sys, init, actor, critic): (Wobbly, InitialDistribution, Actor, Critic),
    seed: u64,
    activation: Activation,
    tol: f64,
    cost: ConstraintCost,
) {
    // The worst step is a max over steps: a kink where two steps tie.
    let kinks = activation == Activation::Relu || cost == ConstraintCost::WorstStep;
    let mut rollout = engine_for(&sys, &init, cost);
    let out = rollout.run(&actor, &critic, 11, 4, GradientRequest::Separate).unwrap();
    let ActorGradient::Separate { reward, constraint } = out.actor_gradient else {
        panic!("asked for separate gradients")
    };
    let combined =
        rollout.run(&actor, &critic, 11, 4, GradientRequest::Combined { reward: 0.7, constraint: -2.0 }).unwrap();
    let ActorGradient::Combined(comb) = combined.actor_gradient else { panic!("asked for a combined gradient") };
    for ((c, r), k) in comb.iter().zip(&reward).zip(&constraint) {
        assert!((c - (0.7 * r - 2.0 * k)).abs() < 1e-12 * (1.0 + c.abs()));
    }

    let mut rng = stream(seed, Purpose::Other, 1, 0);
    for _ in 0..3 {
        let dir: Vec<f64> = (0..actor.net.num_params()).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let h = 1e-6;
        let at = |step: f64| {
            let mut a = actor.clone();
            for (p, d) in a.net.params_mut().iter_mut().zip(&dir) {
                *p += step * d;
            }
            objectives(&sys, &init, &a, &critic, cost)
        };
        let (r0, c0) = at(0.0);
        let (rp, cp) = at(h);
        let (rn, cn) = at(-h);
        let an_r: f64 = reward.iter().zip(&dir).map(|(g, d)| g * d).sum();
        let an_c: f64 = constraint.iter().zip(&dir).map(|(g, d)| g * d).sum();
        for (what, an, plus, zero, minus) in [("J_r", an_r, rp, r0, rn), ("J_c", an_c, cp, c0, cn)] {
            let central = (plus - minus) / (2.0 * h);
            // A ReLU kink inside (-h, h) spoils the central difference; the
            // adjoint is then the derivative of the linear piece theta lies
            // on, which the one-sided difference away from the kink matches.
            let forward = (plus - zero) / h;
            let backward = (zero - minus) / h;
            let ok = |fd: f64, tol: f64| (fd - an).abs() <= tol * (1.0 + fd.abs());
            assert!(
                ok(central, tol) || (kinks && (ok(forward, 1e-4) || ok(backward, 1e-4))),
                "{what}: central {central}, forward {forward}, backward {backward} vs adjoint {an}"
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Smooth networks: the adjoint gradient equals the derivative of the
    /// fixed-noise objective to finite-difference accuracy.
    #[test]
    fn rollout_gradients_match_finite_differences_tanh(seed in any::<u64>()) {
        check(seed, Activation::Tanh, 1e-6);
    }

    /// ReLU networks: same property, one-sided differences standing in
    /// where a kink falls inside the finite-difference step.
    #[test]
    fn rollout_gradients_match_finite_differences_relu(seed in any::<u64>()) {
        check(seed, Activation::Relu, 1e-6);
    }

    /// Standardised inputs: the input map enters `dpi/ds` and the critic's
    /// `dQ/ds`; the gradients still match.
    #[test]
    fn rollout_gradients_with_input_maps_match_finite_differences(seed in any::<u64>()) {
        check_networks(mapped(seed, Activation::Tanh), seed, Activation::Tanh, 1e-6, ConstraintCost::EveryStep);
    }

    /// The worst-step cost: its gradient flows through each trajectory's
    /// worst step only, and still matches.
    #[test]
    fn worst_step_cost_gradients_match_finite_differences(seed in any::<u64>()) {
        check_networks(setup(seed, Activation::Tanh), seed, Activation::Tanh, 1e-6, ConstraintCost::WorstStep);
    }
}

#[test]
fn one_and_two_threads_give_identical_results() {
    let (sys, init, actor, critic) = setup(3, Activation::Relu);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            engine_for(&sys, &init, ConstraintCost::EveryStep)
                .run(&actor, &critic, 5, 2, GradientRequest::Separate)
                .unwrap()
        })
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one, two);
    assert_eq!(one.trajectories, 13);
}

/// A seed whose finite-difference step crosses a ReLU kink (found by
/// proptest): the one-sided differences must carry it.
#[test]
fn relu_kink_inside_the_step_is_tolerated() {
    check(7_255_148_083_722_893_879, Activation::Relu, 1e-6);
}

/// Single-precision network passes give the same objectives and gradients
/// as double precision up to f32 rounding (relative 1e-4 on the gradient
/// norm of the difference).
#[test]
fn single_precision_networks_agree_with_double() {
    let (sys, init, actor, critic) = setup(9, Activation::Relu);
    let run = |precision| {
        let mut r = engine(&sys, &init, precision, CriticStates::Initial, ConstraintCost::EveryStep);
        r.run(&actor, &critic, 5, 2, GradientRequest::Separate).unwrap()
    };
    let (d, s) = (run(Precision::F64), run(Precision::F32));
    assert!((d.reward_objective - s.reward_objective).abs() < 1e-5 * (1.0 + d.reward_objective.abs()));
    assert!((d.constraint_objective - s.constraint_objective).abs() < 1e-5 * (1.0 + d.constraint_objective.abs()));
    let (
        ActorGradient::Separate { reward: dr, constraint: dc },
        ActorGradient::Separate { reward: sr, constraint: sc },
    ) = (d.actor_gradient, s.actor_gradient)
    else {
        panic!("asked for separate gradients")
    };
    for (a, b) in [(dr, sr), (dc, sc)] {
        let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
        let norm: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(diff <= 1e-4 * norm, "relative difference {}", diff / norm);
    }
}

/// Recomputing each chunk's forward pass in the reverse phase (bounded
/// memory) gives the stored form's results bit for bit, on any number of
/// threads, in both precisions, and over repeated iterations.
#[test]
fn recomputed_forward_passes_give_the_stored_results() {
    let (sys, init, actor, critic) = setup(4, Activation::Tanh);
    for precision in [Precision::F64, Precision::F32] {
        let run = |storage: Storage, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut r = engine(&sys, &init, precision, CriticStates::Every(4), ConstraintCost::EveryStep);
                r.set_storage(storage);
                (0..3).map(|k| r.run(&actor, &critic, 5, k, GradientRequest::Separate).unwrap()).collect::<Vec<_>>()
            })
        };
        let stored = run(Storage::Stored, 2);
        assert_ne!(stored[0].critic_gradient, stored[1].critic_gradient, "iterations draw new noise");
        assert_eq!(stored, run(Storage::Recompute, 1));
        assert_eq!(stored, run(Storage::Recompute, 2));
        assert_eq!(stored, run(Storage::Auto, 2));
    }
}

/// Wobbly with `setup`'s starts, and the CCAC-PI preset shrunk to 64
/// trajectories of 10 steps in chunks of 32.
fn small_preset() -> (Wobbly, InitialDistribution, ccrl_algos::ccac_pi::CcacPiConfig) {
    let (sys, init, _, _) = setup(0, Activation::Tanh);
    let mut preset = ccrl_algos::ccac_pi::CcacPiConfig::new(0.1);
    (preset.trajectories, preset.horizon, preset.chunk_size) = (64, 10, 32);
    (sys, init, preset)
}

/// With `policy_average`, the policy a run returns is the mean of the
/// iterates in the window at the end of the budget, and the latest
/// iterate before the window opens.
#[test]
fn the_returned_policy_is_the_mean_of_the_last_iterates() {
    use ccrl_algos::ccac::Ccac;
    use ccrl_algos::executor::StopRule;
    use ccrl_algos::trainer::Trainer;
    let (sys, init, mut preset) = small_preset();
    preset.stop = StopRule::iterations(6);
    preset.policy_average = 0.5;
    let mut trainer = Ccac::new(&sys, &init, preset.into(), 3).unwrap();
    let mut iterates = Vec::new();
    for k in 1..=6 {
        trainer.next_iter().unwrap();
        iterates.push(trainer.actor().net.params().to_vec());
        if k <= 3 {
            assert_eq!(trainer.returned_policy().net.params(), trainer.actor().net.params(), "iteration {k}");
        }
    }
    let returned = trainer.returned_policy().net.params();
    let mut moved = 0.0f64;
    for (j, r) in returned.iter().enumerate() {
        let mean = (iterates[3][j] + iterates[4][j] + iterates[5][j]) / 3.0;
        assert!((r - mean).abs() < 1e-12 * mean.abs().max(1.0), "weight {j}: {r} against {mean}");
        moved = moved.max((iterates[5][j] - iterates[3][j]).abs());
    }
    assert!(moved > 1e-5, "the iterates differ, so the mean is not trivially the last one");
}

/// CCAC-PI's default sharpness is `120 / |h(s̄_0)|`, capped by the noise:
/// Wobbly's mean start is the origin, where `h = -0.8`, so `eta = 150`
/// before the cap; starts around a mean
/// on the boundary take the spread of `h`, a single start on it is refused
/// with the setting's name, and a given `eta` is kept as it is.
#[test]
fn the_presets_sharpness_is_read_from_the_plant() {
    use ccrl_algos::ccac::Ccac;
    use ccrl_algos::sharpness::{noise_spread, NOISE_WIDTHS};
    let (sys, init, mut preset) = small_preset();
    let trainer = Ccac::new(&sys, &init, preset.clone().into(), 3).unwrap();
    // One step's noise moves h by about 0.0275 (0.5 * 0.05 from the
    // velocity, 2 x * 0.02 from the position), so the cap, 4 / 0.0275,
    // is just below the distance's 150 and binds.
    let noise = noise_spread(&sys, &init, 10).unwrap();
    assert!((noise / 0.0275 - 1.0).abs() < 0.05, "noise {noise}");
    let expected = 150f64.min(NOISE_WIDTHS / noise);
    assert!(expected < 150.0 && (trainer.config().eta - expected).abs() < 1e-12, "eta {}", trainer.config().eta);

    // Starts around a mean on the boundary, h(0, 1.6) = 0.8 - 0.8 = 0, take
    // the spread of h over them; a single start there has none.
    let around = InitialDistribution::UniformBox { low: vec![-0.5, 1.5], high: vec![0.5, 1.7] };
    let eta = Ccac::new(&sys, &around, preset.clone().into(), 3).unwrap().config().eta;
    let cap = NOISE_WIDTHS / noise_spread(&sys, &around, 10).unwrap();
    assert!(eta.is_finite() && eta > 0.5 * cap && eta <= cap, "eta {eta}, cap {cap}");
    let on_boundary = InitialDistribution::Fixed { state: vec![0.0, 1.6] };
    let err = Ccac::new(&sys, &on_boundary, preset.clone().into(), 3).err().expect("a start on the boundary");
    assert!(err.to_string().contains("eta_distance"), "{err}");

    preset.eta = Some(7.0);
    let fixed = Ccac::new(&sys, &on_boundary, preset.into(), 3).unwrap();
    assert_eq!(fixed.config().eta, 7.0);
}
