//! The forward pass that writes its tape with streaming stores records the
//! same tape as the ordinary one, bit for bit: the same outputs, and the
//! same reverse pass from it. So does a lean tape, whose first hidden layer
//! the reverse pass recomputes.

use ccrl_core::activation::Activation;
use ccrl_core::input_map::InputMap;
use ccrl_core::mlp::Mlp;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::scalar::NetScalar;
use faer::MatRef;
use rand::RngExt;

fn random_vec<T: NetScalar>(seed: u64, len: usize) -> Vec<T> {
    let mut rng = stream(seed, Purpose::Other, 3, 0);
    (0..len).map(|_| T::from_f64(2.0 * rng.random::<f64>() - 1.0)).collect()
}

/// How a test's forward pass records its tape.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Form {
    Plain,
    Streamed,
    /// Streamed into a lean tape.
    Lean,
    /// Written plainly into a lean tape ([`Mlp::forward_kept`]).
    Kept,
}

/// Outputs, weight gradient and input gradient after a forward pass of
/// `rows` rows in `form`, through tapes and scratch of `capacity`.
fn passes<T: NetScalar>(net: &Mlp, rows: usize, capacity: usize, form: Form) -> [Vec<T>; 3] {
    let params: Vec<T> = net.params().iter().map(|&p| T::from_f64(p)).collect();
    let x = random_vec::<T>(11, rows * net.input_dim());
    let d_out = random_vec::<T>(12, rows * net.output_dim());
    let xm = MatRef::from_column_major_slice(&x, rows, net.input_dim());
    let lean = matches!(form, Form::Lean | Form::Kept);
    let mut tape = if lean { net.new_lean_tape::<T>(capacity) } else { net.new_tape::<T>(capacity) };
    assert_eq!(tape.is_lean(), lean && net.recomputes_first_layer());
    let mut scratch = net.new_scratch::<T>(capacity);
    // An earlier, larger batch leaves its values in the tape and scratch:
    // none may leak into this one.
    let wide = random_vec::<T>(13, capacity * net.input_dim());
    let wide = MatRef::from_column_major_slice(&wide, capacity, net.input_dim());
    net.forward_streamed(&params, wide, &mut tape, &mut scratch);
    match form {
        Form::Plain => net.forward_with(&params, xm, &mut tape),
        Form::Kept => net.forward_kept(&params, xm, &mut tape, &mut scratch),
        Form::Streamed | Form::Lean => net.forward_streamed(&params, xm, &mut tape, &mut scratch),
    }
    let outputs = tape.output().to_vec();
    let (mut grad, mut dx) = (vec![T::default(); net.num_params()], vec![T::default(); rows * net.input_dim()]);
    net.backward_with(&params, xm, &tape, &d_out, Some(&mut grad), Some(&mut dx), &mut scratch);
    [outputs, grad, dx]
}

fn bits<T: NetScalar>(v: &[T]) -> Vec<u64> {
    v.iter().map(|x| x.to_f64().to_bits()).collect()
}

fn assert_same<T: NetScalar>(net: &Mlp, rows: usize, capacity: usize) {
    let plain = passes::<T>(net, rows, capacity, Form::Plain);
    for form in [Form::Streamed, Form::Lean, Form::Kept] {
        let other = passes::<T>(net, rows, capacity, form);
        for (what, (a, b)) in ["outputs", "weight gradient", "input gradient"].iter().zip(plain.iter().zip(&other)) {
            assert!(a.iter().any(|v| v.to_f64() != 0.0), "{what}: all zero, nothing compared");
            assert_eq!(bits(a), bits(b), "{what} of {:?}, {rows} rows, {form:?}", net.sizes());
        }
    }
}

#[test]
fn streamed_tapes_give_the_same_passes_bit_for_bit() {
    let mut rng = stream(5, Purpose::Init, 0, 0);
    let nets = [
        Mlp::new(&[3, 64, 64, 1], Activation::Relu, &mut rng).unwrap(),
        Mlp::new(&[4, 7, 5, 9, 2], Activation::Tanh, &mut rng).unwrap(),
        Mlp::new(&[2, 1], Activation::Relu, &mut rng).unwrap(),
        Mlp::new(&[16, 8, 3], Activation::Relu, &mut rng).unwrap(),
        Mlp::new(&[17, 8, 3], Activation::Relu, &mut rng).unwrap(),
    ];
    let lean: Vec<bool> = nets.iter().map(Mlp::recomputes_first_layer).collect();
    assert_eq!(lean, [true, false, false, true, false], "which networks leave their first layer out");
    for net in &nets {
        for (rows, capacity) in [(256, 256), (37, 40), (1, 3)] {
            assert_same::<f32>(net, rows, capacity);
            assert_same::<f64>(net, rows, capacity);
        }
    }
}

#[test]
fn streamed_forward_with_maps_matches_the_ordinary_one() {
    let mut rng = stream(6, Purpose::Init, 0, 0);
    let mut net = Mlp::new(&[3, 16, 16, 2], Activation::Relu, &mut rng).unwrap();
    net.set_input_map(Some(InputMap::new(vec![1.0, -2.0, 0.5], vec![2.0, 0.5, 3.0], 3).unwrap())).unwrap();
    net.set_output_map(Some(InputMap::new(vec![10.0, -1.0], vec![4.0, 0.25], 2).unwrap())).unwrap();
    assert!(net.recomputes_first_layer());
    assert_same::<f32>(&net, 50, 64);
    assert_same::<f64>(&net, 50, 64);
    net.set_input_map(None).unwrap();
    assert_same::<f32>(&net, 50, 64);
}

/// A ReLU network whose hidden units are dead on every input of `[-1, 1]^n`
/// (bias far below zero), alive on every one, or alive on some.
fn with_dead_units(sizes: &[usize], seed: u64) -> Mlp {
    let mut rng = stream(seed, Purpose::Init, 0, 0);
    let mut net = Mlp::new(sizes, Activation::Relu, &mut rng).unwrap();
    let mut offset = 0;
    let mut pick = stream(seed, Purpose::Other, 9, 0);
    let params = net.params_mut();
    for l in 0..sizes.len() - 1 {
        let (inputs, outputs) = (sizes[l], sizes[l + 1]);
        let bias = offset + inputs * outputs;
        if l + 2 < sizes.len() {
            for b in &mut params[bias..bias + outputs] {
                *b += match pick.random_range(0..4) {
                    0 => -50.0,
                    1 => 50.0,
                    _ => 0.0,
                };
            }
        }
        offset = bias + outputs;
    }
    net
}

#[test]
fn lean_passes_leave_out_dead_units_with_the_same_bits() {
    let shapes: [&[usize]; 5] =
        [&[3, 64, 64, 1], &[3, 64, 64, 2], &[2, 40, 30, 20, 1], &[3, 48, 1], &[4, 64, 64, 64, 3]];
    let mut cut = 0;
    for (k, sizes) in shapes.iter().enumerate() {
        let net = with_dead_units(sizes, 40 + k as u64);
        assert!(net.recomputes_first_layer());
        for (rows, capacity) in [(256, 256), (100, 128), (37, 40), (17, 17), (3, 8), (1, 4)] {
            assert_same::<f32>(&net, rows, capacity);
            assert_same::<f64>(&net, rows, capacity);
            let params: Vec<f32> = net.params().iter().map(|&p| p as f32).collect();
            let x = random_vec::<f32>(11, rows * net.input_dim());
            let (mut tape, mut scratch) = (net.new_lean_tape::<f32>(capacity), net.new_scratch::<f32>(capacity));
            net.forward_streamed(
                &params,
                MatRef::from_column_major_slice(&x, rows, net.input_dim()),
                &mut tape,
                &mut scratch,
            );
            cut += (0..sizes.len() - 2).filter(|&l| tape.live_units(l).is_some()).count();
            if rows == 1 {
                assert!(tape.live_units(0).is_none(), "one row: a cut would change faer's kernel");
            }
        }
    }
    assert!(cut >= 10, "only {cut} layers were cut: the comparison proves little");
}

/// Scratch reused across parameter sets and batches gives what fresh
/// scratch gives: nothing cut from one set of weights serves another.
#[test]
fn reused_scratch_follows_new_weights() {
    let sizes = [3, 64, 64, 1];
    let one = with_dead_units(&sizes, 60);
    // The upper layers scaled by a positive factor: other weights, the same
    // live units, so only the weights can tell the kept cuts are stale.
    let mut two = one.clone();
    let first_layer = 3 * 64 + 64;
    two.params_mut()[first_layer..].iter_mut().for_each(|p| *p *= 1.5);
    let rows = 200;
    let x = random_vec::<f32>(21, rows * 3);
    let d = random_vec::<f32>(22, rows);
    let xm = MatRef::from_column_major_slice(&x, rows, 3);
    let run = |net: &Mlp, tape: &mut ccrl_core::mlp::MlpTape<f32>, scratch: &mut ccrl_core::mlp::MlpScratch<f32>| {
        let params: Vec<f32> = net.params().iter().map(|&p| p as f32).collect();
        net.forward_streamed(&params, xm, tape, scratch);
        let (mut grad, mut dx) = (vec![0.0f32; net.num_params()], vec![0.0f32; rows * 3]);
        net.backward_with(&params, xm, tape, &d, Some(&mut grad), Some(&mut dx), scratch);
        assert!(tape.live_units(0).is_some() && tape.live_units(1).is_some(), "nothing was cut");
        [tape.output().to_vec(), grad, dx]
    };
    let (mut tape, mut scratch) = (one.new_lean_tape::<f32>(rows), one.new_scratch::<f32>(rows));
    run(&one, &mut tape, &mut scratch);
    let units = |tape: &ccrl_core::mlp::MlpTape<f32>| {
        (tape.live_units(0).map(<[usize]>::to_vec), tape.live_units(1).map(<[usize]>::to_vec))
    };
    let before = units(&tape);
    let reused = run(&two, &mut tape, &mut scratch);
    assert_eq!(units(&tape), before, "the scaled network left other units alive");
    let fresh = run(&two, &mut two.new_lean_tape::<f32>(rows), &mut two.new_scratch::<f32>(rows));
    for (a, b) in reused.iter().zip(&fresh) {
        assert_eq!(bits(a), bits(b));
    }
}
