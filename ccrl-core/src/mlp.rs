//! Multi-layer perceptrons with batched forward and reverse passes.
//!
//! A batch of inputs is a `rows x input_dim` column-major matrix; every layer
//! is one dense product on faer plus an element-wise bias and activation
//! pass. The reverse pass takes a cotangent on the output and returns the
//! gradient with respect to the weights (accumulated) and to the inputs.
//!
//! An optional fixed [`InputMap`] standardises the inputs before the first
//! layer; the input gradient is taken with respect to the raw inputs. An
//! optional output map does the reverse at the end: the last layer computes
//! a standardised value `z` and the network returns `shift + scale z`, so a
//! value of size 100 needs no weights of that size.
//!
//! Parameters live in one flat vector so that optimisers, checkpoints and
//! finite-difference checks see a plain `&[f64]`; layer `l` holds its weight
//! matrix `W_l` (`in x out`, column-major) followed by its bias `b_l`.

use crate::activation::Activation;
use crate::elementwise::{add_column_sums, bias_activate_columns, scale_by_slope, scale_by_slope_and_sum};
use crate::input_map::InputMap;
use crate::phase_meter::{self, Phase};
use crate::scalar::NetScalar;
use crate::stream_copy::copy_streaming;
use crate::{Error, Result};
use cut_weights::CutWeights;
use faer::{MatMut, MatRef};
use live_units::LiveUnits;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

mod cut_weights;
mod lean;
mod live_units;

/// A fully connected network `sizes[0] -> sizes[1] -> ... -> sizes[L]` with
/// the same activation on every hidden layer and a linear output layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    sizes: Vec<usize>,
    activation: Activation,
    params: Vec<f64>,
    /// Fixed map applied to the inputs first; absent in the paper's networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    input: Option<Box<InputMap>>,
    /// Fixed map the outputs are restored by (`shift + scale z`); absent in
    /// the paper's networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    output: Option<Box<InputMap>>,
}

/// The hidden activations of one batch, kept for the reverse pass, in the
/// number type `T` the pass ran in.
#[derive(Debug, Clone)]
pub struct MlpTape<T = f64> {
    capacity: usize,
    rows: usize,
    /// The mapped inputs (empty without an input map).
    input: Vec<T>,
    /// Every hidden layer's activations; the first is empty in a lean tape,
    /// and the others hold only their live units' columns.
    hidden: Vec<Vec<T>>,
    /// A lean tape's live units of every hidden layer (empty otherwise).
    live: Vec<LiveUnits>,
    output: Vec<T>,
    /// Whether the first hidden layer is left out and recomputed by the
    /// reverse pass ([`Mlp::new_lean_tape`]).
    lean: bool,
}

impl<T> MlpScratch<T> {
    /// Tells the scratch that the weights of its next passes differ from
    /// those of its last ones. A scratch told this keeps the weights its
    /// lean passes cut to the live units from batch to batch, while the
    /// units stay the same, until it is told again; so its owner must tell
    /// it of every change. Any other scratch cuts them afresh every pass.
    pub(crate) fn new_weights(&mut self) {
        self.cuts.new_weights();
    }
}

impl<T: NetScalar> MlpTape<T> {
    /// Rows of the batch last run forward.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Whether the tape leaves its first hidden layer to the reverse pass
    /// ([`Mlp::new_lean_tape`]).
    pub fn is_lean(&self) -> bool {
        self.lean
    }

    /// The units of hidden layer `l` that the last batch left alive, in
    /// increasing order, when the tape is lean and its passes run on them
    /// alone ([`Mlp::new_lean_tape`]); `None` otherwise.
    pub fn live_units(&self, l: usize) -> Option<&[usize]> {
        self.live.get(l).filter(|live| !live.all()).map(LiveUnits::units)
    }

    /// The network outputs of the last forward pass, `rows x output_dim`
    /// column-major.
    pub fn output(&self) -> &[T] {
        &self.output[..self.rows * (self.output.len() / self.capacity)]
    }
}

/// Scratch buffers of the reverse pass.
#[derive(Debug, Clone)]
pub struct MlpScratch<T = f64> {
    a: Vec<T>,
    b: Vec<T>,
    /// The first hidden layer recomputed for a lean tape.
    first: Vec<T>,
    /// The first layer's weight gradient, transposed, when its inputs are
    /// few ([`Mlp::narrow_first_gradient`]).
    narrow: Vec<T>,
    /// Lane sums of the first layer's bias gradient for a lean tape.
    lanes: Vec<T>,
    /// A lean tape's weights cut to the live units, kept while the units
    /// repeat.
    cuts: CutWeights<T>,
    /// A lean tape's weight-gradient block on the live units.
    block: Vec<T>,
    /// A lean tape's biases or bias sums of the live units.
    sums: Vec<T>,
    /// Which units of a lean tape's hidden layer kept a positive value.
    positive: Vec<bool>,
}

/// The most inputs at which [`Mlp::recomputes_first_layer`] holds.
pub const LEAN_INPUTS: usize = 16;

/// Scratch for single-input evaluation ([`Mlp::forward_one`]).
#[derive(Debug, Clone)]
pub struct MlpOneScratch {
    a: Vec<f64>,
    b: Vec<f64>,
}

struct Layer {
    inputs: usize,
    outputs: usize,
    weight: usize,
    bias: usize,
}

impl Mlp {
    /// A network with PyTorch-style initialisation: every weight and bias of a
    /// layer with `k` inputs uniform in `(-1/sqrt(k), 1/sqrt(k))`.
    pub fn new<R: Rng + ?Sized>(sizes: &[usize], activation: Activation, rng: &mut R) -> Result<Self> {
        if sizes.len() < 2 {
            return Err(Error::out_of_range("network sizes", "need at least an input and an output size"));
        }
        if let Some(i) = sizes.iter().position(|&s| s == 0) {
            return Err(Error::out_of_range(format!("network sizes[{i}]"), "layer sizes must be positive"));
        }
        let mut net = Self { sizes: sizes.to_vec(), activation, params: Vec::new(), input: None, output: None };
        let total = (0..net.num_layers()).map(|l| net.layer(l)).map(|l| l.inputs * l.outputs + l.outputs).sum();
        net.params = vec![0.0; total];
        for l in 0..net.num_layers() {
            let layer = net.layer(l);
            let bound = 1.0 / (layer.inputs as f64).sqrt();
            for p in &mut net.params[layer.weight..layer.bias + layer.outputs] {
                let u: f64 = rng.random();
                *p = bound * (2.0 * u - 1.0);
            }
        }
        Ok(net)
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// The fixed map applied to the inputs, if any.
    pub fn input_map(&self) -> Option<&InputMap> {
        self.input.as_deref()
    }

    /// Sets (or removes) the fixed input map; fails if it does not fit the
    /// input dimension. Tapes made before the change must be made again.
    pub fn set_input_map(&mut self, map: Option<InputMap>) -> Result<()> {
        if let Some(m) = &map {
            m.validate(self.input_dim())?;
        }
        self.input = map.map(Box::new);
        Ok(())
    }

    /// The fixed map the outputs are restored by, if any.
    pub fn output_map(&self) -> Option<&InputMap> {
        self.output.as_deref()
    }

    /// Sets (or removes) the output map: outputs become `shift + scale z`.
    pub fn set_output_map(&mut self, map: Option<InputMap>) -> Result<()> {
        if let Some(m) = &map {
            m.validate(self.output_dim())?;
        }
        self.output = map.map(Box::new);
        Ok(())
    }

    /// Hidden-layer activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Output dimension.
    pub fn output_dim(&self) -> usize {
        *self.sizes.last().expect("sizes has at least two entries")
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// The flat parameter vector.
    pub fn params(&self) -> &[f64] {
        &self.params
    }

    /// The flat parameter vector, mutable (optimisers write here).
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    /// Checks a deserialised network: sizes and parameter count agree, all
    /// parameters finite.
    pub fn validate(&self) -> Result<()> {
        if self.sizes.len() < 2 || self.sizes.contains(&0) {
            return Err(Error::out_of_range("network sizes", "need at least two positive sizes"));
        }
        let expected: usize =
            (0..self.num_layers()).map(|l| self.layer(l)).map(|l| l.inputs * l.outputs + l.outputs).sum();
        Error::check_dim("network parameters", expected, self.params.len())?;
        if self.params.iter().any(|p| !p.is_finite()) {
            return Err(Error::NonFinite { what: "network parameters".into() });
        }
        if let Some(m) = &self.input {
            m.validate(self.input_dim())?;
        }
        match &self.output {
            Some(m) => m.validate(self.output_dim()),
            None => Ok(()),
        }
    }

    fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }

    fn max_width(&self) -> usize {
        *self.sizes.iter().max().expect("sizes is non-empty")
    }

    fn layer(&self, l: usize) -> Layer {
        let mut offset = 0;
        for k in 0..l {
            offset += self.sizes[k] * self.sizes[k + 1] + self.sizes[k + 1];
        }
        let (inputs, outputs) = (self.sizes[l], self.sizes[l + 1]);
        Layer { inputs, outputs, weight: offset, bias: offset + inputs * outputs }
    }

    /// The parameters converted to `T`, for [`Mlp::forward_with`] and
    /// [`Mlp::backward_with`].
    pub fn params_as<T: NetScalar>(&self) -> Vec<T> {
        self.params.iter().map(|&p| T::from_f64(p)).collect()
    }

    /// A tape for batches of up to `capacity` rows.
    pub fn new_tape<T: NetScalar>(&self, capacity: usize) -> MlpTape<T> {
        self.tape(capacity, false)
    }

    /// A tape for batches of up to `capacity` rows that leaves out the first
    /// hidden layer when [`Mlp::recomputes_first_layer`] says so: the
    /// reverse pass computes it again from the inputs, with the same
    /// values. Written by [`Mlp::forward_streamed`] or [`Mlp::forward_kept`]
    /// only.
    ///
    /// Its passes also leave out the hidden units that a batch keeps at
    /// zero on every row ([`MlpTape::live_units`]): their terms add nothing
    /// to any sum, and the results are the same bit for bit.
    pub fn new_lean_tape<T: NetScalar>(&self, capacity: usize) -> MlpTape<T> {
        self.tape(capacity, self.recomputes_first_layer())
    }

    fn tape<T: NetScalar>(&self, capacity: usize, lean: bool) -> MlpTape<T> {
        let widths = &self.sizes[1..self.sizes.len() - 1];
        let hidden = widths
            .iter()
            .enumerate()
            .map(|(l, &w)| if lean && l == 0 { Vec::new() } else { vec![T::default(); capacity * w] })
            .collect();
        let input = if self.input.is_some() { vec![T::default(); capacity * self.input_dim()] } else { Vec::new() };
        let live = if lean { widths.iter().map(|&w| LiveUnits::with_width(w)).collect() } else { Vec::new() };
        let output = vec![T::default(); capacity * self.output_dim()];
        MlpTape { capacity, rows: 0, input, hidden, live, output, lean }
    }

    /// Whether a lean tape leaves out the first hidden layer: when there
    /// is one, its activation is cheap to apply, and its inputs are few.
    ///
    /// A tape read back from memory costs a store and a load per value,
    /// while recomputing the first layer costs `input_dim` multiply-adds
    /// per value on inputs the tape keeps anyway; below
    /// [`LEAN_INPUTS`] inputs the product is the cheaper of the two. An
    /// activation through libm (`tanh`) would cost more than the memory.
    pub fn recomputes_first_layer(&self) -> bool {
        self.num_layers() > 1 && self.activation == Activation::Relu && self.input_dim() <= LEAN_INPUTS
    }

    /// Whether the first layer's weight gradient `X^T D` (`inputs x width`)
    /// is taken as its transpose `D^T X` into scratch and then added: with
    /// few inputs, the product vectorises along the layer's width instead
    /// of along its inputs, and runs several times faster. Each entry is
    /// the same sum in the same order, added to the gradient the same way.
    fn narrow_first_gradient(&self) -> bool {
        self.input_dim() <= LEAN_INPUTS && self.input_dim() < self.sizes[1]
    }

    /// The values per row a tape keeps: the hidden widths (all but the
    /// first in a lean tape), the output and the mapped inputs if any.
    pub fn tape_width(&self, lean: bool) -> usize {
        let widths = &self.sizes[1..self.sizes.len() - 1];
        let skipped = if lean && self.recomputes_first_layer() { widths[0] } else { 0 };
        let mapped = if self.input.is_some() { self.input_dim() } else { 0 };
        widths.iter().sum::<usize>() - skipped + self.output_dim() + mapped
    }

    /// Reverse-pass scratch for batches of up to `capacity` rows.
    pub fn new_scratch<T: NetScalar>(&self, capacity: usize) -> MlpScratch<T> {
        let (len, width) = (capacity * self.max_width(), self.sizes[1]);
        let zeros = |len| vec![T::default(); len];
        let when = |needed: bool, len: usize| zeros(if needed { len } else { 0 });
        let lean = self.recomputes_first_layer();
        let largest_weights = (0..self.num_layers()).map(|l| self.layer(l)).map(|l| l.inputs * l.outputs).max();
        let largest_weights = largest_weights.unwrap_or(0);
        MlpScratch {
            a: zeros(len),
            b: zeros(len),
            first: when(lean, capacity * width),
            narrow: when(self.narrow_first_gradient(), self.input_dim() * width),
            lanes: when(lean, crate::elementwise::LANES * width),
            cuts: CutWeights::new(if lean { self.num_layers() } else { 0 }, largest_weights),
            block: when(lean, largest_weights),
            sums: when(lean, self.max_width()),
            positive: vec![false; if lean { self.max_width() } else { 0 }],
        }
    }

    /// Scratch for [`Mlp::forward_one`].
    pub fn new_one_scratch(&self) -> MlpOneScratch {
        MlpOneScratch { a: vec![0.0; self.max_width()], b: vec![0.0; self.max_width()] }
    }

    /// Runs the batch `x` (`rows x input_dim`) forward, keeping what the
    /// reverse pass needs in `tape`; the outputs are in [`MlpTape::output`].
    ///
    /// # Panics
    /// If `x` has the wrong width or more rows than the tape's capacity
    /// (a programming error, not user input).
    #[track_caller]
    pub fn forward(&self, x: MatRef<'_, f64>, tape: &mut MlpTape) {
        self.forward_with(&self.params, x, tape);
    }

    /// [`Mlp::forward`] in number type `T` with parameters `params` (this
    /// network's, converted by [`Mlp::params_as`]).
    ///
    /// # Panics
    /// As [`Mlp::forward`], and on a lean tape ([`Mlp::new_lean_tape`]),
    /// which has no room for the first hidden layer: write it with
    /// [`Mlp::forward_streamed`].
    #[track_caller]
    pub fn forward_with<T: NetScalar>(&self, params: &[T], x: MatRef<'_, T>, tape: &mut MlpTape<T>) {
        assert_eq!(params.len(), self.num_params(), "parameter count");
        let rows = x.nrows();
        assert_eq!(x.ncols(), self.input_dim(), "input width");
        assert!(rows <= tape.capacity, "batch larger than tape capacity");
        assert!(!tape.lean, "a lean tape is written by forward_streamed");
        tape.rows = rows;
        let x = self.map_inputs(x, &mut tape.input);
        let last = self.num_layers() - 1;
        for l in 0..=last {
            let layer = self.layer(l);
            let (done, rest) = tape.hidden.split_at_mut(l.min(last));
            let input = if l == 0 {
                x
            } else {
                MatRef::from_column_major_slice(&done[l - 1][..rows * layer.inputs], rows, layer.inputs)
            };
            let out: &mut [T] = if l == last { &mut tape.output } else { &mut rest[0] };
            self.layer_forward(params, &layer, l == last, input, &mut out[..rows * layer.outputs]);
        }
    }

    /// [`Mlp::forward_with`], with each hidden layer computed in `scratch`
    /// (where the next layer reads it, still in cache) and then copied to
    /// `tape` with streaming stores ([`copy_streaming`]). For tapes read
    /// back only after much else has run: writing them costs one trip to
    /// memory instead of two. The tape holds the same values bit for bit.
    pub fn forward_streamed<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &mut MlpTape<T>,
        scratch: &mut MlpScratch<T>,
    ) {
        let rows = self.start_scratch_forward(params, x, tape, scratch);
        if tape.lean {
            return self.forward_lean(params, x, (tape, true), scratch);
        }
        let x = self.map_inputs(x, &mut tape.input);
        let last = self.num_layers() - 1;
        let (mut current, mut next) = (&mut scratch.a, &mut scratch.b);
        for l in 0..=last {
            let layer = self.layer(l);
            let input = if l == 0 {
                x
            } else {
                MatRef::from_column_major_slice(&current[..rows * layer.inputs], rows, layer.inputs)
            };
            let out: &mut [T] = if l == last { &mut tape.output } else { &mut next[..] };
            let out = &mut out[..rows * layer.outputs];
            self.layer_forward(params, &layer, l == last, input, out);
            if l == last {
                break;
            }
            let _span = phase_meter::span(Phase::Elementwise);
            copy_streaming(&mut tape.hidden[l][..rows * layer.outputs], out);
            std::mem::swap(&mut current, &mut next);
        }
    }

    /// [`Mlp::forward_with`] on any tape, a lean one included, writing it
    /// plainly: for a tape read back soon after, while it is still in
    /// cache. The tape holds what [`Mlp::forward_streamed`] writes, bit for
    /// bit.
    #[track_caller]
    pub fn forward_kept<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &mut MlpTape<T>,
        scratch: &mut MlpScratch<T>,
    ) {
        if !tape.lean {
            return self.forward_with(params, x, tape);
        }
        self.start_scratch_forward(params, x, tape, scratch);
        self.forward_lean(params, x, (tape, false), scratch);
    }

    /// Panics, naming the size, when a forward pass through `scratch` does
    /// not fit the network, the tape or the scratch; then records the
    /// batch's rows in `tape` and returns them.
    #[track_caller]
    fn start_scratch_forward<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &mut MlpTape<T>,
        scratch: &MlpScratch<T>,
    ) -> usize {
        assert_eq!(params.len(), self.num_params(), "parameter count");
        let rows = x.nrows();
        assert_eq!(x.ncols(), self.input_dim(), "input width");
        assert!(rows <= tape.capacity, "batch larger than tape capacity");
        assert!(rows * self.max_width() <= scratch.a.len(), "batch larger than scratch capacity");
        tape.rows = rows;
        rows
    }

    /// The first layer's input: `x` itself, or `x` through the input map,
    /// written to `mapped` (the tape's, which the reverse pass reads).
    fn map_inputs<'x, T: NetScalar>(&self, x: MatRef<'x, T>, mapped: &'x mut [T]) -> MatRef<'x, T> {
        let Some(map) = &self.input else { return x };
        let rows = x.nrows();
        let mapped = &mut mapped[..rows * self.input_dim()];
        for (j, col) in mapped.chunks_exact_mut(rows).enumerate() {
            for (i, v) in col.iter_mut().enumerate() {
                *v = T::from_f64(map.apply(j, x[(i, j)].to_f64()));
            }
        }
        MatRef::from_column_major_slice(mapped, rows, self.input_dim())
    }

    /// One layer forward: `out = input W`, then the bias and the activation
    /// (a hidden layer) or the output map (the last).
    fn layer_forward<T: NetScalar>(
        &self,
        params: &[T],
        layer: &Layer,
        last: bool,
        input: MatRef<'_, T>,
        out: &mut [T],
    ) {
        let rows = input.nrows();
        T::gemm(MatMut::from_column_major_slice_mut(out, rows, layer.outputs), false, input, weight(params, layer));
        let bias = &params[layer.bias..layer.bias + layer.outputs];
        if last {
            self.finish_outputs(out, rows, bias);
        } else {
            bias_activate_columns(out, rows, bias, self.activation);
        }
    }

    /// The output layer's bias, and the output map if any, on its product.
    fn finish_outputs<T: NetScalar>(&self, out: &mut [T], rows: usize, bias: &[T]) {
        let _span = phase_meter::span(Phase::Elementwise);
        for (j, (col, &b)) in out.chunks_exact_mut(rows).zip(bias).enumerate() {
            match &self.output {
                None => col.iter_mut().for_each(|v| *v += b),
                Some(map) => {
                    let (shift, scale) = (T::from_f64(map.shift[j]), T::from_f64(map.scale[j]));
                    col.iter_mut().for_each(|v| *v = shift + scale * (*v + b));
                }
            }
        }
    }

    /// Reverse pass of the last [`Mlp::forward`] of `x` recorded in `tape`.
    ///
    /// `d_out` (`rows x output_dim`, column-major) is the cotangent of the
    /// outputs. When `grad` is given, the weight gradient is **added** to it;
    /// when `d_x` is given (`rows x input_dim`, column-major), the input
    /// gradient is **written** to it.
    #[track_caller]
    pub fn backward(
        &self,
        x: MatRef<'_, f64>,
        tape: &MlpTape,
        d_out: &[f64],
        grad: Option<&mut [f64]>,
        d_x: Option<&mut [f64]>,
        scratch: &mut MlpScratch,
    ) {
        self.backward_with(&self.params, x, tape, d_out, grad, d_x, scratch);
    }

    /// [`Mlp::backward`] in number type `T`, with the parameters given to
    /// the matching [`Mlp::forward_with`].
    #[track_caller]
    #[allow(clippy::too_many_arguments)]
    pub fn backward_with<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &MlpTape<T>,
        d_out: &[T],
        mut grad: Option<&mut [T]>,
        mut d_x: Option<&mut [T]>,
        scratch: &mut MlpScratch<T>,
    ) {
        self.check_backward(params, x, tape, d_out, (grad.as_deref(), d_x.as_deref()));
        let rows = tape.rows;
        let x = match &self.input {
            None => x,
            Some(_) => MatRef::from_column_major_slice(&tape.input[..rows * self.input_dim()], rows, self.input_dim()),
        };
        self.seed_output_cotangent(d_out, rows, &mut scratch.a);
        if tape.lean {
            return self.backward_lean(params, x, tape, grad, d_x, scratch);
        }
        for l in (0..self.num_layers()).rev() {
            let layer = self.layer(l);
            let delta = &scratch.a[..rows * layer.outputs];
            let input = if l == 0 {
                x
            } else {
                MatRef::from_column_major_slice(&tape.hidden[l - 1][..rows * layer.inputs], rows, layer.inputs)
            };
            if let Some(g) = grad.as_deref_mut() {
                self.add_layer_gradient((l, &layer), (input, delta), g, &mut scratch.narrow);
            }
            if l == 0 {
                if let Some(dx) = d_x.as_deref_mut() {
                    let (delta, w) =
                        (MatRef::from_column_major_slice(delta, rows, layer.outputs), weight(params, &layer));
                    T::gemm(MatMut::from_column_major_slice_mut(dx, rows, layer.inputs), false, delta, w.transpose());
                    self.unmap_input_gradient(dx, rows);
                }
                return;
            }
            self.cotangent_below(params, (l, rows), tape, grad.as_deref_mut(), scratch);
        }
    }

    /// Panics, naming the size, when a reverse pass's arguments do not fit
    /// this network and the recorded batch.
    #[track_caller]
    fn check_backward<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &MlpTape<T>,
        d_out: &[T],
        (grad, d_x): (Option<&[T]>, Option<&[T]>),
    ) {
        assert_eq!(params.len(), self.num_params(), "parameter count");
        let rows = tape.rows;
        assert_eq!(x.nrows(), rows, "input rows differ from the recorded batch");
        assert_eq!(d_out.len(), rows * self.output_dim(), "output cotangent size");
        if let Some(g) = grad {
            assert_eq!(g.len(), self.num_params(), "gradient size");
        }
        if let Some(dx) = d_x {
            assert_eq!(dx.len(), rows * self.input_dim(), "input cotangent size");
        }
    }

    /// The output cotangent into `a`, through the output map's scale.
    fn seed_output_cotangent<T: NetScalar>(&self, d_out: &[T], rows: usize, a: &mut [T]) {
        let _span = phase_meter::span(Phase::Elementwise);
        a[..d_out.len()].copy_from_slice(d_out);
        if let Some(map) = &self.output {
            for (col, s) in a[..d_out.len()].chunks_exact_mut(rows).zip(&map.scale) {
                let scale = T::from_f64(*s);
                col.iter_mut().for_each(|v| *v *= scale);
            }
        }
    }

    /// Adds layer `l`'s weight gradient `inputᵀ delta` to `g` (`delta`
    /// column-major, as many rows as `input`), and the last layer's bias
    /// gradient; a hidden layer's bias gradient was summed as its cotangent
    /// came through the activation ([`Mlp::cotangent_below`]).
    fn add_layer_gradient<T: NetScalar>(
        &self,
        (l, layer): (usize, &Layer),
        (input, delta): (MatRef<'_, T>, &[T]),
        g: &mut [T],
        narrow: &mut [T],
    ) {
        let rows = input.nrows();
        let d = MatRef::from_column_major_slice(delta, rows, layer.outputs);
        let (gw, gb) = g[layer.weight..layer.bias + layer.outputs].split_at_mut(layer.inputs * layer.outputs);
        if l == 0 && self.narrow_first_gradient() {
            add_transposed_product(gw, d, input, narrow, None);
        } else {
            let gw = MatMut::from_column_major_slice_mut(gw, layer.inputs, layer.outputs);
            T::gemm(gw, true, input.transpose(), d);
        }
        if l == self.num_layers() - 1 {
            add_column_sums(delta, rows, gb);
        }
    }

    /// Layer `l`'s cotangent in `scratch.a` taken down through its weights
    /// and the activation below, back into `scratch.a`, with the bias
    /// gradient below summed on the way when `grad` is given.
    fn cotangent_below<T: NetScalar>(
        &self,
        params: &[T],
        (l, rows): (usize, usize),
        tape: &MlpTape<T>,
        grad: Option<&mut [T]>,
        scratch: &mut MlpScratch<T>,
    ) {
        let layer = self.layer(l);
        let delta = MatRef::from_column_major_slice(&scratch.a[..rows * layer.outputs], rows, layer.outputs);
        let width = rows * layer.inputs;
        let below = MatMut::from_column_major_slice_mut(&mut scratch.b[..width], rows, layer.inputs);
        T::gemm(below, false, delta, weight(params, &layer).transpose());
        // The layer below's cotangent goes back into `a`: `delta` is spent.
        let (below, next) = (&scratch.b[..width], &mut scratch.a[..width]);
        let y = &tape.hidden[l - 1][..width];
        match grad {
            Some(g) => {
                let under = self.layer(l - 1);
                let sums = &mut g[under.bias..under.bias + under.outputs];
                scale_by_slope_and_sum(next, below, y, rows, self.activation, sums);
            }
            None => scale_by_slope(next, below, y, self.activation),
        }
    }

    /// The input gradient with respect to the raw inputs, from the one with
    /// respect to the mapped inputs.
    fn unmap_input_gradient<T: NetScalar>(&self, dx: &mut [T], rows: usize) {
        if let Some(map) = &self.input {
            let _span = phase_meter::span(Phase::Elementwise);
            for (col, s) in dx.chunks_exact_mut(rows).zip(&map.scale) {
                let inv = T::from_f64(1.0 / s);
                col.iter_mut().for_each(|v| *v *= inv);
            }
        }
    }

    /// Evaluates one input without faer, for low-latency inference.
    pub fn forward_one(&self, x: &[f64], out: &mut [f64], scratch: &mut MlpOneScratch) {
        let last = self.num_layers() - 1;
        match &self.input {
            None => scratch.a[..x.len()].copy_from_slice(x),
            Some(map) => {
                for (j, (a, v)) in scratch.a[..x.len()].iter_mut().zip(x).enumerate() {
                    *a = map.apply(j, *v);
                }
            }
        }
        for l in 0..=last {
            let layer = self.layer(l);
            let input = &scratch.a[..layer.inputs];
            let weights = &self.params[layer.weight..layer.bias];
            let bias = &self.params[layer.bias..layer.bias + layer.outputs];
            let dst = if l == last { &mut *out } else { &mut scratch.b[..layer.outputs] };
            for ((o, column), &b) in dst.iter_mut().zip(weights.chunks_exact(layer.inputs)).zip(bias) {
                let z = b + dot(input, column);
                *o = if l == last { z } else { self.activation.apply(z) };
            }
            std::mem::swap(&mut scratch.a, &mut scratch.b);
        }
        if let Some(map) = &self.output {
            for (j, o) in out.iter_mut().enumerate() {
                *o = map.shift[j] + map.scale[j] * *o;
            }
        }
    }
}

/// `g += xᵀ d` (`g` is `x.ncols() x d.ncols()`, column-major), computed as
/// `t = dᵀ x` into `t` and then added entry by entry; with `units`, `d`
/// holds the columns of those units of `g` alone.
fn add_transposed_product<T: NetScalar>(
    g: &mut [T],
    d: MatRef<'_, T>,
    x: MatRef<'_, T>,
    t: &mut [T],
    units: Option<&LiveUnits>,
) {
    let (inputs, outputs) = (x.ncols(), d.ncols());
    if outputs == 0 {
        return;
    }
    let t_view = MatMut::from_column_major_slice_mut(&mut t[..outputs * inputs], outputs, inputs);
    let uncut = (g.len() / inputs.max(1), inputs, x.nrows());
    crate::product_meter::cut_from(uncut, || T::gemm(t_view, false, d.transpose(), x));
    let _span = phase_meter::span(Phase::Elementwise);
    for j in 0..outputs {
        let unit = units.map_or(j, |u| u.units()[j]);
        for (i, v) in g[unit * inputs..(unit + 1) * inputs].iter_mut().enumerate() {
            *v += t[j + outputs * i];
        }
    }
}

/// The weight matrix of `layer` inside a flat parameter vector.
fn weight<'p, T: NetScalar>(params: &'p [T], layer: &Layer) -> MatRef<'p, T> {
    MatRef::from_column_major_slice(&params[layer.weight..layer.bias], layer.inputs, layer.outputs)
}

/// Dot product with four independent accumulators so the compiler can keep
/// several multiply-adds in flight.
#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (xc, xr) = x.as_chunks::<4>();
    let (yc, yr) = y.as_chunks::<4>();
    for (a, b) in xc.iter().zip(yc) {
        for k in 0..4 {
            acc[k] += a[k] * b[k];
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| a * b).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// The transposed product added entry by entry gives the gradient the
    /// accumulating product gives, bit for bit, in both number types.
    fn assert_transposed_product_matches<T: NetScalar>(rows: usize, inputs: usize, outputs: usize) {
        let value = |k: usize, scale: f64| T::from_f64(((k as f64 * 0.7123).sin() * scale * 1e3).round() / 1e3);
        let x = Mat::<T>::from_fn(rows, inputs, |i, j| value(i * 31 + j, 2.0));
        let d = Mat::<T>::from_fn(rows, outputs, |i, j| value(i * 17 + j * 5 + 3, 0.01));
        let start: Vec<T> = (0..inputs * outputs).map(|k| value(k + 7, 0.5)).collect();
        let mut plain = start.clone();
        let view = MatMut::from_column_major_slice_mut(&mut plain, inputs, outputs);
        T::gemm(view, true, x.as_ref().transpose(), d.as_ref());
        let (mut narrow, mut scratch) = (start.clone(), vec![T::default(); inputs * outputs]);
        add_transposed_product(&mut narrow, d.as_ref(), x.as_ref(), &mut scratch, None);
        let bits = |v: &[T]| v.iter().map(|x| x.to_f64().to_bits()).collect::<Vec<_>>();
        assert!(plain != start, "the product added nothing: the check proves nothing");
        assert_eq!(bits(&plain), bits(&narrow), "{rows} x {inputs} x {outputs}");
    }

    #[test]
    fn the_narrow_first_gradient_is_the_plain_one_bit_for_bit() {
        for (rows, inputs, outputs) in [(256, 3, 64), (37, 5, 8), (1, 16, 17), (100, 1, 3)] {
            assert_transposed_product_matches::<f32>(rows, inputs, outputs);
            assert_transposed_product_matches::<f64>(rows, inputs, outputs);
        }
    }
}
