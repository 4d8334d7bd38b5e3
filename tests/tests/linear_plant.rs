//! The linear Gaussian plant from an experiment file: the car-following
//! task written as matrices behaves exactly like the built-in plant, and
//! shape errors name the field and the expected shape.

use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;
use ccrl_systems::linear::{HalfPlane, LinearGaussian, LinearGaussianParams, LinearReward};
use ccrl_systems::CarFollowing;
use rand::RngExt;

fn car_following_as_matrices() -> LinearGaussianParams {
    let t = 0.1;
    LinearGaussianParams {
        a: vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0], vec![-t, t, 1.0]],
        b: vec![vec![t], vec![0.0], vec![0.0]],
        d: vec![vec![0.0], vec![0.0], vec![t]],
        noise_truncation: Some(5.0),
        reward: LinearReward { state: vec![0.2, 0.0, -0.05], ..Default::default() },
        constraint: HalfPlane { c: vec![0.0, 0.0, -1.0], d: -2.0 },
        action_low: vec![-4.0],
        action_high: vec![3.0],
    }
}

#[test]
fn car_following_from_matrices_gives_the_same_trajectories() {
    let built_in = CarFollowing::paper();
    let linear = LinearGaussian::new(&car_following_as_matrices()).unwrap();
    assert_eq!(linear.action_bounds(), built_in.action_bounds());
    let (mut rng_a, mut rng_b) = (stream(1, Purpose::Other, 0, 0), stream(1, Purpose::Other, 0, 0));
    let mut actions = stream(2, Purpose::Other, 0, 0);
    for _ in 0..50 {
        let mut sa = [5.0, 6.0, 6.0];
        let mut sb = sa;
        for _ in 0..80 {
            let a = [-4.0 + 7.0 * actions.random::<f64>()];
            let (mut xa, mut xb) = ([0.0], [0.0]);
            built_in.sample_noise(&mut rng_a, &mut xa);
            linear.sample_noise(&mut rng_b, &mut xb);
            assert_eq!(xa, xb, "same noise draws");
            assert!((built_in.reward(&sa, &a) - linear.reward(&sb, &a)).abs() < 1e-12);
            assert!((built_in.constraint(&sa) - linear.constraint(&sb)).abs() < 1e-12);
            let (mut na, mut nb) = ([0.0; 3], [0.0; 3]);
            built_in.step(&sa, &a, &xa, &mut na);
            linear.step(&sb, &a, &xb, &mut nb);
            (sa, sb) = (na, nb);
            for (x, y) in sa.iter().zip(&sb) {
                assert!((x - y).abs() < 1e-10, "{sa:?} vs {sb:?}");
            }
        }
    }
}

#[test]
fn shape_errors_name_the_field_and_the_expected_shape() {
    type Mutation = Box<dyn Fn(&mut LinearGaussianParams)>;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|p| p.a[1].push(0.0)), "linear_gaussian.a[1]: expected 3 columns, got 4"),
        (Box::new(|p| p.b.pop().map(|_| ()).unwrap_or(())), "linear_gaussian.b: expected 3 rows, got 2"),
        (Box::new(|p| p.d[2] = vec![0.1, 0.2]), "linear_gaussian.d[2]: expected 1 columns, got 2"),
        (Box::new(|p| p.reward.state = vec![1.0]), "linear_gaussian.reward.state: expected length 3, got 1"),
        (Box::new(|p| p.constraint.c = vec![0.0; 4]), "linear_gaussian.constraint.c: expected length 3, got 4"),
        (Box::new(|p| p.action_high = vec![-5.0]), "linear_gaussian.action_low/action_high"),
        (
            Box::new(|p| p.reward.state_quadratic = Some(vec![vec![1.0; 2]; 2])),
            "linear_gaussian.reward.state_quadratic: expected 3 rows, got 2",
        ),
        (Box::new(|p| p.a[0][0] = f64::NAN), "linear_gaussian.a[0][0]: must be finite"),
    ];
    for (i, (mutate, needle)) in cases.iter().enumerate() {
        let mut p = car_following_as_matrices();
        mutate(&mut p);
        let msg = LinearGaussian::new(&p).unwrap_err().to_string();
        assert!(msg.contains(needle), "case {i}: {needle:?} not in {msg:?}");
    }
}

#[test]
fn quadratic_reward_terms_count() {
    let mut p = car_following_as_matrices();
    p.reward.state_quadratic = Some(vec![vec![1.0, 0.0, 0.0], vec![0.0, 0.0, 0.0], vec![0.0, 0.0, -0.5]]);
    p.reward.action_quadratic = Some(vec![vec![-0.1]]);
    let sys = LinearGaussian::new(&p).unwrap();
    let (s, a) = ([2.0f64, 3.0, 4.0], [1.5f64]);
    let expect: f64 = 0.2 * 2.0 - 0.05 * 4.0 + 2.0 * 2.0 - 0.5 * 16.0 - 0.1 * 2.25;
    assert!((sys.reward(&s, &a) - expect).abs() < 1e-12);
}
