//! One CCAC-sized rollout with gradients (M = 8192, N = 80, 2x64 ReLU actor
//! and critic, car-following) and single-state actor inference.

use ccrl_algos::ccac_objective::ObjectiveSettings;
use ccrl_algos::ccac_rollout::{CcacRollout, GradientRequest};
use ccrl_core::activation::Activation;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::mlp::Mlp;
use ccrl_core::policy::{Actor, Critic};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::rollout::RolloutSettings;
use ccrl_core::scalar::Precision;
use ccrl_core::System;
use ccrl_systems::CarFollowing;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn nets(sys: &CarFollowing) -> (Actor, Critic) {
    let mut rng = stream(0, Purpose::Init, 0, 0);
    let actor = Actor::new(Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap(), sys.action_bounds().clone())
        .unwrap();
    let critic = Critic::new(Mlp::new(&[4, 64, 64, 1], Activation::Relu, &mut rng).unwrap(), 3, 1).unwrap();
    (actor, critic)
}

fn rollout(c: &mut Criterion) {
    let sys = CarFollowing::paper();
    let init = InitialDistribution::UniformBox { low: vec![4.0, 5.0, 5.0], high: vec![6.0, 7.0, 7.0] };
    let (actor, critic) = nets(&sys);
    let chunk = std::env::var("CCRL_BENCH_CHUNK").ok().and_then(|s| s.parse().ok()).unwrap_or(256);
    let mut group = c.benchmark_group("rollout_m8192_n80");
    group.sample_size(10);
    for (tag, precision) in [("f64", Precision::F64), ("f32", Precision::F32)] {
        let sizes = RolloutSettings { trajectories: 8192, horizon: 80, chunk_size: chunk, precision };
        let constants =
            ObjectiveSettings { gamma: 0.98, eta: 10.0, critic_states: Default::default(), cost: Default::default() };
        let mut engine = CcacRollout::new(&sys, &init, sizes, constants).unwrap();
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let combined = GradientRequest::Combined { reward: 1.0, constraint: -0.5 };
            group.bench_function(format!("{tag}_combined_gradient_{threads}_threads"), |b| {
                b.iter(|| pool.install(|| engine.run(&actor, &critic, 1, 0, combined).unwrap()))
            });
            group.bench_function(format!("{tag}_separate_gradients_{threads}_threads"), |b| {
                b.iter(|| pool.install(|| engine.run(&actor, &critic, 1, 0, GradientRequest::Separate).unwrap()))
            });
            group.bench_function(format!("{tag}_forward_only_{threads}_threads"), |b| {
                b.iter(|| pool.install(|| engine.run(&actor, &critic, 1, 0, GradientRequest::None).unwrap()))
            });
        }
    }
    group.finish();
}

fn inference(c: &mut Criterion) {
    let sys = CarFollowing::paper();
    let (actor, _) = nets(&sys);
    let mut scratch = actor.net.new_one_scratch();
    let mut a = [0.0];
    c.bench_function("actor_single_state", |b| {
        b.iter(|| {
            actor.act_one(black_box(&[5.0, 6.0, 6.0]), &mut a, &mut scratch);
            black_box(a[0])
        })
    });
}

criterion_group!(benches, rollout, inference);
criterion_main!(benches);
