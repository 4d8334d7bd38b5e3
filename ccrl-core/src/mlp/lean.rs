//! The passes of a lean tape ([`Mlp::new_lean_tape`]): the forward pass
//! that streams the tape out, and the reverse pass that recomputes the
//! first hidden layer, both on the live units of every hidden layer alone
//! ([`super::live_units`]).
//!
//! Forward, each hidden layer's dead units are dropped from its output
//! before the next product, whose weights are cut to the live rows; the
//! tape keeps the live columns and which units they are. Backward, every
//! product runs on the live units of the layers it joins: the weight
//! gradient's block, the cotangent below, and the first layer recomputed
//! for its live units only. Every value computed is the one the dense
//! passes compute, bit for bit (the tests of `mlp_streamed` compare them).

use super::cut_weights::{CutWeights, Pass};
use super::live_units::{gather, partial, scatter, LiveUnits};
use super::{weight, Layer, Mlp, MlpScratch, MlpTape};
use crate::elementwise::{
    add_column_sums, bias_activate_rows, bias_relu_columns_marking, scale_by_slope, scale_by_slope_and_sum,
    scale_by_slope_and_sum_rows,
};
use crate::phase_meter::{self, Phase};
use crate::product_meter;
use crate::scalar::NetScalar;
use crate::stream_copy::copy_streaming;
use faer::{MatMut, MatRef};

/// The most multiply-adds (`m n k`) for which faer uses its small-product
/// kernel.
const SMALL_PRODUCT: usize = 16 * 16 * 16;

impl Mlp {
    /// The forward pass into a lean tape, written with streaming stores
    /// when `streamed` ([`Mlp::forward_streamed`]) or plainly, to be read
    /// back while still in cache ([`Mlp::forward_kept`]).
    pub(super) fn forward_lean<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        (tape, streamed): (&mut MlpTape<T>, bool),
        scratch: &mut MlpScratch<T>,
    ) {
        let rows = x.nrows();
        let x = self.map_inputs(x, &mut tape.input);
        let last = self.num_layers() - 1;
        let MlpScratch { a, b, cuts, positive, .. } = scratch;
        cuts.start_pass();
        let (mut current, mut next) = (a, b);
        for l in 0..=last {
            let layer = self.layer(l);
            let (done, rest) = tape.live.split_at_mut(l.min(last));
            let live_in = l.checked_sub(1).map(|k| &done[k]);
            let inner = live_in.map_or(layer.inputs, LiveUnits::len);
            let input = if l == 0 { x } else { MatRef::from_column_major_slice(&current[..rows * inner], rows, inner) };
            let w = weight_block(params, (l, &layer, Pass::Forward), (live_in.and_then(partial), None), cuts);
            let out: &mut [T] = if l == last { &mut tape.output } else { &mut next[..] };
            let out = &mut out[..rows * layer.outputs];
            product(out, input, w, (rows, layer.outputs, layer.inputs));
            let bias = &params[layer.bias..layer.bias + layer.outputs];
            if l == last {
                self.finish_outputs(out, rows, bias);
                break;
            }
            let live = &mut rest[0];
            bias_relu_columns_marking(out, rows, bias, positive);
            live.set_from_flags(positive);
            let _span = phase_meter::span(Phase::Elementwise);
            if worth_cutting(live.len(), layer.outputs) && self.cuts_keep_kernels(l, rows, (inner, live.len())) {
                live.move_to_front(out, rows);
            } else {
                live.keep_all();
            }
            if l > 0 {
                let kept = rows * live.len();
                if streamed {
                    copy_streaming(&mut tape.hidden[l][..kept], &out[..kept]);
                } else {
                    tape.hidden[l][..kept].copy_from_slice(&out[..kept]);
                }
            }
            std::mem::swap(&mut current, &mut next);
        }
    }

    /// [`Mlp::backward_with`] from a lean tape, the output cotangent
    /// already in `scratch.a`.
    pub(super) fn backward_lean<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &MlpTape<T>,
        mut grad: Option<&mut [T]>,
        d_x: Option<&mut [T]>,
        scratch: &mut MlpScratch<T>,
    ) {
        scratch.cuts.start_pass();
        for l in (2..self.num_layers()).rev() {
            self.lean_layer_back(params, l, tape, grad.as_deref_mut(), scratch);
        }
        self.lean_tail_back(params, x, tape, (grad, d_x), scratch);
    }

    /// Whether hidden layer `l`'s products may run on its `live` units
    /// alone (`below` of them live in the layer under it, or the inputs)
    /// on a batch of `rows`: only where every product they cut stays with
    /// the kind of kernel faer picks for the whole product.
    ///
    /// faer forms a product that is large in all three sizes by multiply-add
    /// chains from `+0`, entry by entry, whatever the sizes; with a size of
    /// one it switches to a matrix-vector or rank-one kernel, and with few
    /// multiply-adds in all to a small-product kernel. A matrix-vector
    /// product along the cut units, or a switch of kernel, would round
    /// differently. With one output (an action) the products beside the
    /// output layer are matrix-vector or rank-one ones whole and cut alike,
    /// each entry on its own.
    fn cuts_keep_kernels(&self, l: usize, rows: usize, (below, live): (usize, usize)) -> bool {
        // The sizes of each product enter as `m n k` and `min(m, n, k)`,
        // so their order does not matter.
        let general = |m: usize, n: usize, k: usize| m.min(n).min(k) >= 2 && m * n * k > SMALL_PRODUCT;
        let above = self.sizes[l + 2];
        let next = above == 1 || general(rows, above, live);
        let own = general(if l == 0 { self.input_dim() } else { below }, rows, live);
        next && own
    }

    /// The live units of hidden layer `l`'s output, or `None` for the
    /// output layer (all of its units count).
    fn live_out<'t, T>(&self, tape: &'t MlpTape<T>, l: usize) -> Option<&'t LiveUnits> {
        (l + 1 < self.num_layers()).then(|| &tape.live[l])
    }

    /// Layer `l >= 2` backward: its weight gradient, and its cotangent
    /// (live columns, in `scratch.a`) taken down to the live units below.
    fn lean_layer_back<T: NetScalar>(
        &self,
        params: &[T],
        l: usize,
        tape: &MlpTape<T>,
        mut grad: Option<&mut [T]>,
        scratch: &mut MlpScratch<T>,
    ) {
        let (layer, rows) = (self.layer(l), tape.rows);
        let (live_in, live_out) = (&tape.live[l - 1], self.live_out(tape, l));
        let (inner, outer) = (live_in.len(), live_out.map_or(layer.outputs, LiveUnits::len));
        let MlpScratch { a, b, cuts, block, sums, .. } = scratch;
        let delta = MatRef::from_column_major_slice(&a[..rows * outer], rows, outer);
        let y = &tape.hidden[l - 1][..rows * inner];
        if let Some(g) = grad.as_deref_mut() {
            let input = MatRef::from_column_major_slice(y, rows, inner);
            let units = (partial(live_in), live_out.and_then(partial));
            let top = live_out.is_none().then(|| (&a[..rows * outer], rows));
            add_layer_gradient(g, &layer, units, (input.transpose(), delta), block, top);
        }
        let units = (partial(live_in), live_out.and_then(partial));
        let w = weight_block(params, (l, &layer, Pass::Reverse), units, cuts);
        let below = &mut b[..rows * inner];
        product(below, delta, w.transpose(), (rows, layer.inputs, layer.outputs));
        let next = &mut a[..rows * inner];
        match grad {
            Some(g) => {
                let bias = layer_bias(g, &self.layer(l - 1));
                with_live_sums(bias, partial(live_in), sums, |s| {
                    scale_by_slope_and_sum(next, below, y, rows, self.activation, s)
                });
            }
            None => scale_by_slope(next, below, y, self.activation),
        }
    }

    /// Layers 1 and 0 backward, from layer 1's cotangent in `scratch.a`.
    /// The first hidden layer's live units are recomputed transposed
    /// (`live x rows`, one sample's values together), and the cotangent
    /// below them is taken transposed too: then the products that meet the
    /// few inputs run along the units, several times faster than along the
    /// inputs.
    fn lean_tail_back<T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &MlpTape<T>,
        (mut grad, d_x): (Option<&mut [T]>, Option<&mut [T]>),
        scratch: &mut MlpScratch<T>,
    ) {
        let (first, second, rows) = (self.layer(0), self.layer(1), tape.rows);
        let (live0, live1) = (&tape.live[0], self.live_out(tape, 1));
        let (units, outer) = (live0.len(), live1.map_or(second.outputs, LiveUnits::len));
        let MlpScratch { a, b, first: h, narrow, lanes, cuts, block, sums, .. } = scratch;
        let h = self.recompute_first_layer(params, x, live0, (h, cuts, sums));
        let delta = MatRef::from_column_major_slice(&a[..rows * outer], rows, outer);
        if let Some(g) = grad.as_deref_mut() {
            let blocks = (partial(live0), live1.and_then(partial));
            let hm = if outer == 1 {
                // One output: the dense pass takes this gradient as a
                // matrix-vector product along the rows of the layer laid
                // out as the forward pass keeps it, and so must this one.
                let h_rows = transpose_into(&mut b[..rows * units], h, units);
                MatRef::from_column_major_slice(&*h_rows, rows, units).transpose()
            } else {
                MatRef::from_column_major_slice(h, units, rows)
            };
            let top = live1.is_none().then(|| (&a[..rows * outer], rows));
            add_layer_gradient(g, &second, blocks, (hm, delta), block, top);
        }
        let cut = (partial(live0), live1.and_then(partial));
        let w = weight_block(params, (1, &second, Pass::Reverse), cut, cuts);
        let below = &mut b[..units * rows];
        product(below, w, delta.transpose(), (second.inputs, rows, second.outputs));
        let next = &mut a[..units * rows];
        match grad.as_deref_mut() {
            Some(g) => with_live_sums(layer_bias(g, &first), partial(live0), sums, |s| {
                scale_by_slope_and_sum_rows(next, (below, h), units, self.activation, (s, &mut lanes[..]))
            }),
            None => scale_by_slope(next, below, h, self.activation),
        }
        let delta = MatRef::from_column_major_slice(&a[..units * rows], units, rows).transpose();
        if let Some(g) = grad {
            let gw = layer_weights(g, &first);
            if self.narrow_first_gradient() {
                super::add_transposed_product(gw.0, delta, x, narrow, partial(live0));
            } else {
                add_block_product(gw, (None, partial(live0)), (x.transpose(), delta), block);
            }
        }
        if let Some(dx) = d_x {
            let w = weight_block(params, (0, &first, Pass::Reverse), (None, partial(live0)), cuts);
            product(&mut dx[..rows * first.inputs], delta, w.transpose(), (rows, first.inputs, first.outputs));
            self.unmap_input_gradient(dx, rows);
        }
    }

    /// The first hidden layer's live units, recomputed from the inputs
    /// transposed (`live x rows`) into `h`: the values the forward pass
    /// kept, bit for bit.
    fn recompute_first_layer<'h, T: NetScalar>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        live: &LiveUnits,
        (h, cuts, bias): (&'h mut [T], &mut CutWeights<T>, &mut [T]),
    ) -> &'h [T] {
        let (first, rows, units) = (self.layer(0), x.nrows(), live.len());
        assert!(rows * units <= h.len(), "scratch made for another network");
        let h = &mut h[..units * rows];
        let w = weight_block(params, (0, &first, Pass::Reverse), (None, partial(live)), cuts);
        product(h, w.transpose(), x.transpose(), (first.outputs, rows, first.inputs));
        let all_bias = &params[first.bias..first.bias + first.outputs];
        let bias = gather(bias, (all_bias, first.outputs), partial(live), None);
        bias_activate_rows(h, units, bias, self.activation);
        h
    }
}

/// Whether a layer of `width` units with `live` of them alive is worth
/// cutting: each dead unit saves its share of three products, while the
/// cut itself moves the weights and the gradient blocks once per batch, so
/// a layer cut for one or two dead units of many would run slower.
fn worth_cutting(live: usize, width: usize) -> bool {
    live * 8 <= width * 7
}

/// `src` (`height` rows, column-major) transposed into `dst`.
fn transpose_into<'d, T: Copy>(dst: &'d mut [T], src: &[T], height: usize) -> &'d mut [T] {
    let _span = phase_meter::span(Phase::Elementwise);
    let width = src.len() / height;
    for (j, column) in src.chunks_exact(height).enumerate() {
        for (i, &v) in column.iter().enumerate() {
            dst[j + width * i] = v;
        }
    }
    dst
}

/// Layer `l`'s weights (`layer`) on the rows and columns `units` (all
/// where `None`) for `pass`: a view of `params`, or the block cut in
/// `cuts`.
fn weight_block<'p, T: NetScalar>(
    params: &'p [T],
    (l, layer, pass): (usize, &Layer, Pass),
    (rows, cols): (Option<&LiveUnits>, Option<&LiveUnits>),
    cuts: &'p mut CutWeights<T>,
) -> MatRef<'p, T> {
    if rows.is_none() && cols.is_none() {
        return weight(params, layer);
    }
    let (height, width) = (rows.map_or(layer.inputs, LiveUnits::len), cols.map_or(layer.outputs, LiveUnits::len));
    let block = cuts.cut((l, pass), (&params[layer.weight..layer.bias], layer.inputs), (rows, cols));
    MatRef::from_column_major_slice(block, height, width)
}

/// `dst = lhs rhs` (`dst` column-major, as many rows as `lhs`); all `+0`
/// when the inner size is zero, as the dense product with every unit dead
/// would give. `uncut` is the product's `(rows, cols, inner)` on every
/// unit, for the product meter.
fn product<T: NetScalar>(dst: &mut [T], lhs: MatRef<'_, T>, rhs: MatRef<'_, T>, uncut: (usize, usize, usize)) {
    if lhs.ncols() == 0 {
        dst.fill(T::default());
    } else if !dst.is_empty() {
        let dst = MatMut::from_column_major_slice_mut(dst, lhs.nrows(), rhs.ncols());
        product_meter::cut_from(uncut, || T::gemm(dst, false, lhs, rhs));
    }
}

/// Adds `lhs rhs` to the block of `g` (a layer's weight gradient,
/// `inputs x outputs` column-major) on the rows and columns `units`
/// (all where `None`), through `block` when the block is not all of `g`.
fn add_block_product<T: NetScalar>(
    (g, height): (&mut [T], usize),
    units: (Option<&LiveUnits>, Option<&LiveUnits>),
    (lhs, rhs): (MatRef<'_, T>, MatRef<'_, T>),
    block: &mut [T],
) {
    let (rows, cols) = (lhs.nrows(), rhs.ncols());
    if rows == 0 || cols == 0 || lhs.ncols() == 0 {
        return;
    }
    if matches!(units, (None, None)) {
        T::gemm(MatMut::from_column_major_slice_mut(g, rows, cols), true, lhs, rhs);
        return;
    }
    let part = gather(block, (g, height), units.0, units.1);
    let uncut = (height, g.len() / height, lhs.ncols());
    let part_view = MatMut::from_column_major_slice_mut(&mut *part, rows, cols);
    product_meter::cut_from(uncut, || T::gemm(part_view, true, lhs, rhs));
    scatter((g, height), part, units.0, units.1);
}

/// Adds `lhs rhs` to layer `layer`'s weight gradient in `g` on the block
/// `units` ([`add_block_product`]) and, for the output layer (`top`: its
/// cotangent and rows), the cotangent's column sums to its bias gradient.
fn add_layer_gradient<T: NetScalar>(
    g: &mut [T],
    layer: &Layer,
    units: (Option<&LiveUnits>, Option<&LiveUnits>),
    factors: (MatRef<'_, T>, MatRef<'_, T>),
    block: &mut [T],
    top: Option<(&[T], usize)>,
) {
    add_block_product(layer_weights(g, layer), units, factors, block);
    if let Some((delta, rows)) = top {
        add_column_sums(delta, rows, layer_bias(g, layer));
    }
}

/// Runs `pass` on the bias sums of the live units `live` (all where
/// `None`), gathered into `sums` and written back after.
fn with_live_sums<T: NetScalar>(bias: &mut [T], live: Option<&LiveUnits>, sums: &mut [T], pass: impl FnOnce(&mut [T])) {
    if live.is_none() {
        return pass(bias);
    }
    let width = bias.len();
    let part = gather(sums, (&*bias, width), live, None);
    pass(part);
    scatter((bias, width), part, live, None);
}

/// Layer `layer`'s weight gradient inside the flat gradient `g`, with its
/// row count.
fn layer_weights<'g, T>(g: &'g mut [T], layer: &Layer) -> (&'g mut [T], usize) {
    (&mut g[layer.weight..layer.bias], layer.inputs)
}

/// Layer `layer`'s bias gradient inside the flat gradient `g`.
fn layer_bias<'g, T>(g: &'g mut [T], layer: &Layer) -> &'g mut [T] {
    &mut g[layer.bias..layer.bias + layer.outputs]
}
