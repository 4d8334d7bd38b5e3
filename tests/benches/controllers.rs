//! One control step of the online controllers on car-following: SMPC at
//! H = 80 and H = 20, the shield's projection, and the learned policy it
//! wraps, each over states from one closed-loop trajectory (so warm starts
//! are as in use).

use ccrl_algos::shield::{ConstantBackup, Shield, ShieldConfig};
use ccrl_algos::smpc::{Smpc, SmpcConfig};
use ccrl_core::activation::Activation;
use ccrl_core::mlp::Mlp;
use ccrl_core::policy::{Actor, Policy};
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;
use ccrl_systems::CarFollowing;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

/// States visited by `policy` from (5, 6, 6) over 80 noisy steps.
fn closed_loop_states<P: Policy>(plant: &CarFollowing, policy: &P) -> Vec<[f64; 3]> {
    let mut scratch = policy.scratch(1);
    let mut rng = stream(9, Purpose::Other, 0, 0);
    let (mut s, mut a, mut xi, mut next) = ([5.0, 6.0, 6.0], [0.0], [0.0], [0.0; 3]);
    let mut states = Vec::new();
    for _ in 0..80 {
        states.push(s);
        policy.act_one(&s, &mut a, &mut scratch);
        plant.sample_noise(&mut rng, &mut xi);
        plant.step(&s[..], &a[..], &xi[..], &mut next[..]);
        s = next;
    }
    states
}

/// Times `policy` on the states in turn, cycling; the warm start follows.
fn bench_policy<P: Policy>(c: &mut Criterion, name: &str, plant: &CarFollowing, policy: &P) {
    let states = closed_loop_states(plant, policy);
    let mut scratch = policy.scratch(1);
    let mut a = [0.0];
    let mut k = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            if k % states.len() == 0 {
                policy.start_episodes(&mut scratch, 1);
            }
            policy.act_one(black_box(&states[k % states.len()]), &mut a, &mut scratch);
            k += 1;
            black_box(a[0])
        })
    });
}

fn controllers(c: &mut Criterion) {
    let plant = CarFollowing::paper();
    for h in [80, 20] {
        let mut config = SmpcConfig::new(0.1, 80, 0.98);
        config.prediction_horizon = h;
        let smpc = Smpc::new(plant.clone(), config).unwrap();
        bench_policy(c, &format!("smpc_step_h{h}"), &plant, &smpc);
    }
    let mut rng = stream(0, Purpose::Init, 0, 0);
    let actor =
        Actor::new(Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap(), plant.action_bounds().clone())
            .unwrap();
    bench_policy(c, "policy_step_2x64", &plant, &actor);
    let backup = ConstantBackup::most_reducing_bound(&plant, &[5.0, 6.0, 6.0], 20);
    let shield = Shield::new(plant.clone(), actor, backup, 0.1, 80, ShieldConfig::default()).unwrap();
    bench_policy(c, "shield_step_h20", &plant, &shield);
}

criterion_group!(benches, controllers);
criterion_main!(benches);
