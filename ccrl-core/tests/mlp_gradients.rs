//! The network's reverse pass against central finite differences.

use ccrl_core::activation::Activation;
use ccrl_core::input_map::InputMap;
use ccrl_core::mlp::Mlp;
use ccrl_core::rng::{stream, Purpose};
use faer::MatRef;
use proptest::prelude::*;
use rand::RngExt;

/// `L = sum(c ⊙ net(x))` for a fixed cotangent `c`.
fn loss(net: &Mlp, x: &[f64], rows: usize, c: &[f64]) -> f64 {
    let mut tape = net.new_tape(rows);
    net.forward(MatRef::from_column_major_slice(x, rows, net.input_dim()), &mut tape);
    tape.output().iter().zip(c).map(|(o, c)| o * c).sum()
}

fn random_vec(seed: u64, len: usize, scale: f64) -> Vec<f64> {
    let mut rng = stream(seed, Purpose::Other, 7, 0);
    (0..len).map(|_| scale * (2.0 * rng.random::<f64>() - 1.0)).collect()
}

fn check(activation: Activation, sizes: Vec<usize>, rows: usize, seed: u64, tol: f64) {
    let mut rng = stream(seed, Purpose::Init, 0, 0);
    check_net(Mlp::new(&sizes, activation, &mut rng).unwrap(), rows, seed, tol);
}

/// A network behind a random input map `(x - shift) / scale`.
fn mapped(activation: Activation, sizes: Vec<usize>, seed: u64) -> Mlp {
    let mut rng = stream(seed, Purpose::Init, 0, 0);
    let mut net = Mlp::new(&sizes, activation, &mut rng).unwrap();
    let shift = random_vec(seed ^ 3, sizes[0], 5.0);
    let scale: Vec<f64> = random_vec(seed ^ 4, sizes[0], 1.0).iter().map(|v| 0.1 + v.abs()).collect();
    net.set_input_map(Some(InputMap::new(shift, scale, sizes[0]).unwrap())).unwrap();
    net
}

fn check_net(net: Mlp, rows: usize, seed: u64, tol: f64) {
    let (ni, no) = (net.input_dim(), net.output_dim());
    let x = random_vec(seed ^ 1, rows * ni, 2.0);
    let c = random_vec(seed ^ 2, rows * no, 1.0);

    let mut tape = net.new_tape(rows);
    let xm = MatRef::from_column_major_slice(&x, rows, ni);
    net.forward(xm, &mut tape);
    let mut grad = vec![0.0; net.num_params()];
    let mut dx = vec![0.0; rows * ni];
    let mut scratch = net.new_scratch(rows);
    net.backward(xm, &tape, &c, Some(&mut grad), Some(&mut dx), &mut scratch);

    let h = 1e-6;
    // Every input.
    for i in 0..x.len() {
        let (mut xp, mut xn) = (x.clone(), x.clone());
        xp[i] += h;
        xn[i] -= h;
        let fd = (loss(&net, &xp, rows, &c) - loss(&net, &xn, rows, &c)) / (2.0 * h);
        assert!((fd - dx[i]).abs() <= tol * (1.0 + fd.abs()), "input {i}: fd {fd} vs {}", dx[i]);
    }
    // Every parameter.
    for (p, &exact) in grad.iter().enumerate() {
        let (mut np, mut nn) = (net.clone(), net.clone());
        np.params_mut()[p] += h;
        nn.params_mut()[p] -= h;
        let fd = (loss(&np, &x, rows, &c) - loss(&nn, &x, rows, &c)) / (2.0 * h);
        assert!((fd - exact).abs() <= tol * (1.0 + fd.abs()), "param {p}: fd {fd} vs {exact}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// tanh networks are smooth: tight tolerance.
    #[test]
    fn tanh_gradients_match_finite_differences(
        seed in any::<u64>(),
        ni in 1usize..5, h1 in 1usize..9, h2 in 1usize..9, no in 1usize..3, rows in 1usize..7,
    ) {
        check(Activation::Tanh, vec![ni, h1, h2, no], rows, seed, 1e-6);
    }

    /// ReLU networks are piecewise linear; a kink within the step is
    /// vanishingly unlikely for random inputs, so the same tolerance holds.
    /// An input map changes what the first layer sees; the input gradient
    /// is still taken with respect to the raw inputs.
    #[test]
    fn mapped_gradients_match_finite_differences(
        seed in any::<u64>(), ni in 1usize..5, h1 in 1usize..9, no in 1usize..3, rows in 1usize..7,
    ) {
        check_net(mapped(Activation::Tanh, vec![ni, h1, no], seed), rows, seed, 1e-6);
    }

    #[test]
    fn relu_gradients_match_finite_differences(
        seed in any::<u64>(),
        ni in 1usize..5, h1 in 1usize..9, no in 1usize..3, rows in 1usize..7,
    ) {
        check(Activation::Relu, vec![ni, h1, no], rows, seed, 1e-6);
    }
}

#[test]
fn single_input_path_matches_the_batch() {
    let mut rng = stream(5, Purpose::Init, 0, 0);
    single_matches_batch(Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap());
    single_matches_batch(mapped(Activation::Relu, vec![3, 64, 64, 1], 5));
}

/// A mapped network equals the plain one on mapped inputs, and survives a
/// JSON round trip with its map.
#[test]
fn input_map_is_applied_and_saved() {
    let net = mapped(Activation::Tanh, vec![2, 5, 1], 8);
    let map = net.input_map().unwrap().clone();
    let mut plain = net.clone();
    plain.set_input_map(None).unwrap();
    let x = [1.5, -2.0];
    let (mut a, mut b) = ([0.0], [0.0]);
    net.forward_one(&x, &mut a, &mut net.new_one_scratch());
    plain.forward_one(&[map.apply(0, x[0]), map.apply(1, x[1])], &mut b, &mut plain.new_one_scratch());
    assert!((a[0] - b[0]).abs() < 1e-14 && a[0] != 0.0);
    let back: Mlp = serde_json::from_str(&serde_json::to_string(&net).unwrap()).unwrap();
    assert_eq!(back, net);
    assert!(!serde_json::to_string(&plain).unwrap().contains("input"), "no map, no field");
}

fn single_matches_batch(net: Mlp) {
    let x = random_vec(9, 3 * 5, 5.0);
    let mut tape = net.new_tape(5);
    net.forward(MatRef::from_column_major_slice(&x, 5, 3), &mut tape);
    let mut scratch = net.new_one_scratch();
    for i in 0..5 {
        let xi = [x[i], x[i + 5], x[i + 10]];
        let mut out = [0.0];
        net.forward_one(&xi, &mut out, &mut scratch);
        assert!((out[0] - tape.output()[i]).abs() < 1e-12);
    }
}
