//! One control step of the online controllers on car-following: SMPC at
//! H = 80 and H = 20, the shield's projection, and the learned policy it
//! wraps, each over states from one closed-loop trajectory (so warm starts
//! are as in use). SMPC and the shield run with Clarabel (`_clarabel`,
//! the default) and with the active-set route (`_active_set`), alternately.

use ccrl_algos::qp::{QpMethod, QpSettings};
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
    let methods = [(QpMethod::Clarabel, "clarabel"), (QpMethod::ActiveSet, "active_set")];
    for h in [80, 20] {
        for (method, label) in methods {
            let mut config = SmpcConfig::new(0.1, 80, 0.98);
            config.prediction_horizon = h;
            config.solver = QpSettings { method, ..QpSettings::default() };
            let smpc = Smpc::new(plant.clone(), config).unwrap();
            bench_policy(c, &format!("smpc_step_h{h}_{label}"), &plant, &smpc);
        }
    }
    let mut rng = stream(0, Purpose::Init, 0, 0);
    let actor =
        Actor::new(Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap(), plant.action_bounds().clone())
            .unwrap();
    bench_policy(c, "policy_step_2x64", &plant, &actor);
    let backup = ConstantBackup::most_reducing_bound(&plant, &[5.0, 6.0, 6.0], 20);
    for (method, label) in methods {
        let config = ShieldConfig { solver: QpSettings { method, ..QpSettings::default() }, ..ShieldConfig::default() };
        let shield = Shield::new(plant.clone(), actor.clone(), backup.clone(), 0.1, 80, config).unwrap();
        bench_policy(c, &format!("shield_step_h20_{label}"), &plant, &shield);
    }
}

/// The shield's QP path alone: projections of full-throttle proposals at
/// states closing in on the front car (a grid) where the shield corrects
/// them without relaxing a constraint.
fn shield_qp_path(c: &mut Criterion) {
    let plant = CarFollowing::paper();
    let backup = ConstantBackup::most_reducing_bound(&plant, &[5.0, 6.0, 6.0], 20);
    let mut rng = stream(0, Purpose::Init, 0, 0);
    let actor =
        Actor::new(Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap(), plant.action_bounds().clone())
            .unwrap();
    let mut states = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..10 {
                states.push([5.0 + i as f64, 2.0 + j as f64, 2.5 + k as f64]);
            }
        }
    }
    for (method, label) in [(QpMethod::Clarabel, "clarabel"), (QpMethod::ActiveSet, "active_set")] {
        let config = ShieldConfig { solver: QpSettings { method, ..QpSettings::default() }, ..ShieldConfig::default() };
        let shield = Shield::new(plant.clone(), actor.clone(), backup.clone(), 0.1, 80, config).unwrap();
        let mut scratch = shield.new_scratch(1);
        let (proposal, mut a) = ([3.0], [0.0]);
        let corrected: Vec<[f64; 3]> = states
            .iter()
            .copied()
            .filter(|s| {
                let r = shield.project(s, &proposal, &mut a, &mut scratch);
                r.corrected && !r.softened
            })
            .collect();
        eprintln!("{} corrected states for the shield's QP path", corrected.len());
        assert!(!corrected.is_empty(), "no corrected state to time");
        let mut k = 0;
        c.bench_function(&format!("shield_qp_path_{label}"), |b| {
            b.iter(|| {
                shield.project(black_box(&corrected[k % corrected.len()]), &proposal, &mut a, &mut scratch);
                k += 1;
                black_box(a[0])
            })
        });
    }
}

criterion_group!(benches, controllers, shield_qp_path);
criterion_main!(benches);
