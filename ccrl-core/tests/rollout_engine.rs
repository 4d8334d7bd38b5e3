//! The rollout engine with a method-neutral objective defined here: the
//! adjoint gradient of `mean(sum_t rho^t r_t + beta sum_{t>=1} h(s_t))`
//! against finite differences, and recomputed forward passes against
//! stored ones.

use ccrl_core::activation::Activation;
use ccrl_core::affine::AffineParts;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::mlp::Mlp;
use ccrl_core::noise::standard_normal;
use ccrl_core::policy::Actor;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::{Objective, Rollout, RolloutRun, RolloutSettings, Storage, Trajectories};
use ccrl_core::scalar::Precision;
use ccrl_core::{Real, System};
use rand::{Rng, RngExt};

/// A nonlinear two-state plant, or (`linear`) its counterpart with affine
/// dynamics and constraint, and (`linear_reward`) an affine reward,
/// declaring whichever parts a test asks for.
struct Swing {
    bounds: ActionBounds,
    linear: bool,
    linear_reward: bool,
    declared: AffineParts,
}

impl Swing {
    /// The plant with its parts linear as asked, declaring `declared`.
    fn new(linear: bool, linear_reward: bool, declared: AffineParts) -> Self {
        Self { bounds: ActionBounds::new(vec![-1.0], vec![1.0]).unwrap(), linear, linear_reward, declared }
    }
}

impl System for Swing {
    fn state_dim(&self) -> usize {
        2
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
        let pull = if self.linear { s[0] * 0.05 } else { s[0].sin() * 0.1 };
        next[0] = s[0] + s[1] * 0.1;
        next[1] = s[1] * 0.95 - pull + a[0] * 0.1 + xi[0] * 0.03;
    }
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        if self.linear_reward {
            s[1] * 0.4 - s[0] * 0.3 - a[0] * 0.2
        } else {
            -(s[0] * s[0]) - a[0] * a[0] * 0.1
        }
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        if self.linear {
            s[0] * 0.5 + s[1] - 0.2
        } else {
            s[0] * s[1] - 0.2
        }
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = standard_normal(rng);
    }
    fn affine(&self) -> AffineParts {
        self.declared
    }
}

/// `mean(sum_{t<N} rho^t r_t + beta sum_{t=1..N} h(s_t))`: a linear cost,
/// no terminal value, nothing kept per chunk but the chunk's sums.
struct Linear {
    rho: f64,
    trajectories: usize,
}

impl Objective for Linear {
    type Chunk = (f64, f64);
    type Totals = (f64, f64);
    type Head = f64;

    fn new_chunk(&self, _cap: usize) -> (f64, f64) {
        (0.0, 0.0)
    }
    fn fits(&self, _chunk: &(f64, f64)) -> bool {
        true
    }
    fn chunk_bytes(&self, _cap: usize) -> f64 {
        0.0
    }
    fn measure(&self, paths: &Trajectories, chunk: &mut (f64, f64)) {
        *chunk = (0.0, 0.0);
        for t in 0..paths.horizon() {
            for i in 0..paths.rows() {
                chunk.0 += self.rho.powi(t as i32) * paths.reward(t, i);
                chunk.1 += paths.constraint(t, i);
            }
        }
    }
    fn totals(&self) -> (f64, f64) {
        (0.0, 0.0)
    }
    fn accumulate(&self, totals: &mut (f64, f64), _paths: &Trajectories, chunk: &(f64, f64)) {
        totals.0 += chunk.0 / self.trajectories as f64;
        totals.1 += chunk.1 / self.trajectories as f64;
    }
    fn reward_cotangent(&self, _beta: &f64, t: usize) -> Option<f64> {
        Some(self.rho.powi(t as i32) / self.trajectories as f64)
    }
    fn constraint_scale(&self, beta: &f64) -> f64 {
        *beta
    }
    fn counts_constraint(&self, _chunk: &(f64, f64), _i: usize, _t: usize) -> bool {
        true
    }
    fn constraint_cotangent(&self, _h: f64) -> f64 {
        1.0 / self.trajectories as f64
    }
    fn terminal(&self, _: &mut (f64, f64), _: &Trajectories, _: &f64, lam: &mut [f64], g: &mut [f64]) {
        lam.fill(0.0);
        g.fill(0.0);
    }
}

const BETA: f64 = 0.7;

fn setup() -> (Swing, InitialDistribution, Actor) {
    let sys = Swing::new(false, false, AffineParts::NONE);
    let init = InitialDistribution::UniformBox { low: vec![-0.5, -0.5], high: vec![0.5, 0.5] };
    let mut rng = stream(2, Purpose::Init, 0, 0);
    let actor = Actor::new(Mlp::new(&[2, 6, 1], Activation::Tanh, &mut rng).unwrap(), sys.bounds.clone()).unwrap();
    (sys, init, actor)
}

fn run(sys: &Swing, init: &InitialDistribution, actor: &Actor, storage: Storage, grad: bool) -> RolloutRun<(f64, f64)> {
    run_heads(sys, init, actor, storage, if grad { &[BETA] } else { &[] })
}

/// One iteration with a head per constraint weight in `betas`.
fn run_heads(
    sys: &Swing,
    init: &InitialDistribution,
    actor: &Actor,
    storage: Storage,
    betas: &[f64],
) -> RolloutRun<(f64, f64)> {
    let sizes = RolloutSettings { trajectories: 11, horizon: 9, chunk_size: 3, precision: Precision::F64 };
    let objective = Linear { rho: 0.9, trajectories: sizes.trajectories };
    let mut engine = Rollout::new(sys, init, sizes).unwrap();
    engine.set_storage(storage);
    engine.run(actor, &objective, 3, 1, |_, _| betas.to_vec()).unwrap()
}

#[test]
fn adjoint_gradient_of_a_neutral_objective_matches_finite_differences() {
    let (sys, init, actor) = setup();
    let exact = run(&sys, &init, &actor, Storage::Stored, true).gradients.remove(0);
    let mut rng = stream(5, Purpose::Other, 0, 0);
    for _ in 0..3 {
        let dir: Vec<f64> = (0..actor.net.num_params()).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let value = |step: f64| {
            let mut a = actor.clone();
            for (p, d) in a.net.params_mut().iter_mut().zip(&dir) {
                *p += step * d;
            }
            let (r, c) = run(&sys, &init, &a, Storage::Stored, false).totals;
            r + BETA * c
        };
        let h = 1e-6;
        let fd = (value(h) - value(-h)) / (2.0 * h);
        let an: f64 = exact.iter().zip(&dir).map(|(g, d)| g * d).sum();
        assert!((fd - an).abs() <= 1e-6 * (1.0 + fd.abs()), "finite difference {fd} vs adjoint {an}");
    }
}

#[test]
fn recomputed_forward_passes_give_the_stored_results() {
    let (sys, init, actor) = setup();
    let stored = run(&sys, &init, &actor, Storage::Stored, true);
    assert_eq!(stored, run(&sys, &init, &actor, Storage::Recompute, true));
    assert_eq!(stored.safety.trajectories, 11);
}

#[test]
fn recomputing_fits_any_number_of_trajectories_and_storing_does_not() {
    let (sys, init, actor) = setup();
    let objective = Linear { rho: 0.9, trajectories: 1 };
    let check = |trajectories, storage| {
        let sizes = RolloutSettings { trajectories, horizon: 9, chunk_size: 3, precision: Precision::F64 };
        let mut engine = Rollout::new(&sys, &init, sizes).unwrap();
        engine.set_storage(storage);
        engine.check_memory(&actor, &objective)
    };
    // 10^15 trajectories: their stored workspaces would take petabytes,
    // and even a byte each would not fit.
    let many = 1_000_000_000_000_000;
    for storage in [Storage::Auto, Storage::Recompute] {
        assert!(check(many, storage).is_ok(), "{storage:?}");
    }
    let refused = check(many, Storage::Stored).unwrap_err().to_string();
    assert!(refused.contains("GiB") && refused.contains("trajectories (M)"), "{refused}");
    assert!(check(11, Storage::Stored).is_ok());
}

#[test]
fn declared_affine_parts_give_the_same_gradient_bit_for_bit() {
    let (_, init, actor) = setup();
    let cart = |declared| Swing::new(true, false, declared);
    let reference = run(&cart(AffineParts::NONE), &init, &actor, Storage::Stored, true);
    assert!(reference.gradients[0].iter().any(|g| g.abs() > 1e-3), "the gradient is not trivially zero");
    let honest = [
        AffineParts { dynamics: true, reward: false, constraint: true },
        AffineParts { dynamics: true, reward: false, constraint: false },
        AffineParts { dynamics: false, reward: false, constraint: true },
    ];
    for declared in honest {
        let got = run(&cart(declared), &init, &actor, Storage::Stored, true);
        let bits = |g: &[f64]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got.gradients[0]), bits(&reference.gradients[0]), "{declared:?}");
    }
    // A false promise (the reward is quadratic) is taken at its word: the
    // reward's slope at the origin is zero, and the gradient changes.
    let false_promise = run(&cart(AffineParts::ALL), &init, &actor, Storage::Stored, true);
    assert_ne!(false_promise.gradients[0], reference.gradients[0]);
}

#[test]
fn a_wholly_affine_plant_steps_back_by_columns_to_the_same_bits() {
    let (_, init, actor) = setup();
    let plant = |declared| Swing::new(true, true, declared);
    // Two heads, so that each keeps its own cotangents across the steps.
    let betas = [BETA, -0.3];
    let reference = run_heads(&plant(AffineParts::NONE), &init, &actor, Storage::Stored, &betas);
    let got = run_heads(&plant(AffineParts::ALL), &init, &actor, Storage::Stored, &betas);
    assert_eq!(reference.gradients.len(), 2);
    for (g, r) in got.gradients.iter().zip(&reference.gradients) {
        assert!(r.iter().any(|v| v.abs() > 1e-3), "the gradient is not trivially zero");
        let bits = |g: &[f64]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(g), bits(r));
    }
    assert_ne!(reference.gradients[0], reference.gradients[1], "the heads differ");
}

#[test]
fn an_engine_run_again_with_new_weights_gives_a_fresh_engines_results() {
    // A ReLU actor on states near the origin leaves many hidden units dead
    // on a whole chunk, so its passes run on weights cut to the live
    // units; the engine keeps those from step to step and must not keep
    // them across weights. Only the output layer's weights change, so the
    // same units die under both weight sets, and a block kept across
    // them would be taken for the new one.
    let sys = Swing::new(false, false, AffineParts::NONE);
    let init = InitialDistribution::UniformBox { low: vec![-0.05, -0.05], high: vec![0.05, 0.05] };
    let mut rng = stream(4, Purpose::Init, 0, 0);
    let net = Mlp::new(&[2, 48, 48, 1], Activation::Relu, &mut rng).unwrap();
    let first = Actor::new(net, sys.bounds.clone()).unwrap();
    let mut second = first.clone();
    let params = second.net.params_mut();
    let output_weights = params.len() - 49..params.len() - 1;
    params[output_weights].iter_mut().for_each(|p| *p += 0.05 * (2.0 * rng.random::<f64>() - 1.0));
    let sizes = RolloutSettings { trajectories: 128, horizon: 1, chunk_size: 64, precision: Precision::F32 };
    let objective = Linear { rho: 0.9, trajectories: sizes.trajectories };
    for storage in [Storage::Stored, Storage::Recompute] {
        let engine = || {
            let mut engine = Rollout::new(&sys, &init, sizes.clone()).unwrap();
            engine.set_storage(storage);
            engine
        };
        let mut reused = engine();
        let before = reused.run(&first, &objective, 3, 1, |_, _| vec![BETA]).unwrap();
        let after = reused.run(&second, &objective, 3, 1, |_, _| vec![BETA]).unwrap();
        let fresh = engine().run(&second, &objective, 3, 1, |_, _| vec![BETA]).unwrap();
        assert_ne!(before.gradients, after.gradients, "{storage:?}: the weights change the gradient");
        assert_eq!(after, fresh, "{storage:?}");
    }
}
