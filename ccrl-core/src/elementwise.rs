//! The networks' element-wise passes over whole layers: bias and
//! activation after a forward product, the activation's slope and the bias
//! gradient after a reverse one.
//!
//! A release build targets the x86-64 baseline, whose vectors hold four
//! `f32`. Each pass here runs inside [`wide`], which picks at run time the
//! widest vector instructions the processor has and compiles the pass for
//! them. The arithmetic is the same operation on the same elements in the
//! same order (no multiply and add is contracted, nothing reassociated), so
//! the results are the same bit for bit on any processor. Passes may share
//! a sweep over memory: the slope and the bias gradient are one.

use crate::activation::Activation;
use crate::elementwise_x86::relu_gate_and_sum_f32;
use crate::phase_meter::{self, Phase};
use crate::scalar::NetScalar;

/// Runs `pass` compiled for the widest vector instructions this processor
/// offers, chosen at run time.
#[inline(always)]
pub fn wide<R>(pass: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(pass)
}

/// [`wide`] for a pass over a network's layer, its time counted as
/// [`Phase::Elementwise`] while the phase meter is on.
#[inline(always)]
pub fn layer_pass<R>(pass: impl FnOnce() -> R) -> R {
    let _span = phase_meter::span(Phase::Elementwise);
    wide(pass)
}

/// Every column `j` of the `rows`-row column-major `out`:
/// `out[i, j] = act(out[i, j] + bias[j])`.
pub fn bias_activate_columns<T: NetScalar>(out: &mut [T], rows: usize, bias: &[T], act: Activation) {
    layer_pass(
        #[inline(always)]
        || {
            for (col, &b) in out.chunks_exact_mut(rows).zip(bias) {
                bias_activate(col, std::iter::repeat(b), act);
            }
        },
    )
}

/// [`bias_activate_columns`] for a ReLU, and `positive[j]` set to whether
/// column `j` kept a positive value (every other value becomes `+0`).
pub fn bias_relu_columns_marking<T: NetScalar>(out: &mut [T], rows: usize, bias: &[T], positive: &mut [bool]) {
    layer_pass(
        #[inline(always)]
        || {
            let zero = T::default();
            for ((col, &b), flag) in out.chunks_exact_mut(rows).zip(bias).zip(positive.iter_mut()) {
                let mut any = false;
                for v in col.iter_mut() {
                    let z = *v + b;
                    let keep = z > zero;
                    *v = if keep { z } else { zero };
                    any |= keep;
                }
                *flag = any;
            }
        },
    )
}

/// [`bias_activate_columns`] on a layer laid out transposed, one sample's
/// `width` values after another:
/// `out[j + width p] = act(out[j + width p] + bias[j])`.
pub fn bias_activate_rows<T: NetScalar>(out: &mut [T], width: usize, bias: &[T], act: Activation) {
    layer_pass(
        #[inline(always)]
        || {
            for sample in out.chunks_exact_mut(width) {
                bias_activate(sample, bias.iter().copied(), act);
            }
        },
    )
}

/// [`scale_by_slope_and_sum`] on a layer laid out transposed (one sample's
/// `width` values after another): `out = d act'` element by element, and
/// each unit's sum over the samples added to `sums[j]`, with
/// [`column_sum`]'s additions in its order (sample `p` in lane `p mod 8`).
/// `lanes` is scratch of at least `8 width` values.
pub fn scale_by_slope_and_sum_rows<T: NetScalar>(
    out: &mut [T],
    (d, y): (&[T], &[T]),
    width: usize,
    act: Activation,
    (sums, lanes): (&mut [T], &mut [T]),
) {
    layer_pass(
        #[inline(always)]
        || match act {
            Activation::Relu => gate_and_sum_rows(out, (d, y), width, (sums, lanes), relu_gate),
            Activation::Tanh => {
                gate_and_sum_rows(out, (d, y), width, (sums, lanes), |dv, yv: T| dv * yv.slope_from_output(act))
            }
        },
    )
}

/// [`scale_by_slope_and_sum_rows`]'s loops, for the caller's [`wide`].
#[inline(always)]
fn gate_and_sum_rows<T: NetScalar>(
    out: &mut [T],
    (d, y): (&[T], &[T]),
    width: usize,
    (sums, lanes): (&mut [T], &mut [T]),
    gate: impl Fn(T, T) -> T,
) {
    let samples = out.len() / width;
    let whole = samples - samples % LANES;
    let lanes = &mut lanes[..LANES * width];
    lanes.fill(T::default());
    let rows = out.chunks_exact_mut(width).zip(d.chunks_exact(width).zip(y.chunks_exact(width)));
    for (p, (o, (dp, yp))) in rows.enumerate() {
        for (ov, (&dv, &yv)) in o.iter_mut().zip(dp.iter().zip(yp)) {
            *ov = gate(dv, yv);
        }
        if p < whole {
            let acc = &mut lanes[(p % LANES) * width..][..width];
            acc.iter_mut().zip(o.iter()).for_each(|(a, &v)| *a += v);
        }
    }
    for (j, s) in sums[..width].iter_mut().enumerate() {
        let lane_values = (0..LANES).map(|k| lanes[k * width + j]);
        let rest = (whole..samples).map(|p| out[p * width + j]);
        let mut total = T::default();
        lane_values.chain(rest).for_each(|v| total += v);
        *s += total;
    }
}

/// `out[i] = d[i] act'(x_i)` given the outputs `y[i] = act(x_i)`.
///
/// Out of place on purpose: vectorised in place, the ReLU's "keep `d[i]`
/// or write zero" becomes a masked store of the zeros, which some
/// processors run many times slower than a plain store.
pub fn scale_by_slope<T: NetScalar>(out: &mut [T], d: &[T], y: &[T], act: Activation) {
    layer_pass(
        #[inline(always)]
        || slope_into(out, d, y, act),
    )
}

/// [`scale_by_slope`] on the `rows`-row column-major `d`, then each
/// scaled column's sum added to `sums[j]`, as [`add_column_sums`] does
/// (for a ReLU in `f32`, in AVX2 where the processor has it:
/// the `elementwise_x86` module).
pub fn scale_by_slope_and_sum<T: NetScalar>(
    out: &mut [T],
    d: &[T],
    y: &[T],
    rows: usize,
    act: Activation,
    sums: &mut [T],
) {
    let _span = phase_meter::span(Phase::Elementwise);
    if act == Activation::Relu && relu_gate_and_sum_f32(out, (d, y), rows, sums) {
        return;
    }
    wide(
        #[inline(always)]
        || match act {
            Activation::Relu => gate_and_sum_columns(out, (d, y), rows, sums, relu_gate),
            Activation::Tanh => {
                gate_and_sum_columns(out, (d, y), rows, sums, |dv, yv: T| dv * yv.slope_from_output(act))
            }
        },
    )
}

/// [`scale_by_slope`]'s loop, for the caller's [`wide`].
#[inline(always)]
fn slope_into<T: NetScalar>(out: &mut [T], d: &[T], y: &[T], act: Activation) {
    let pairs = out.iter_mut().zip(d.iter().zip(y));
    match act {
        Activation::Relu => pairs.for_each(|(o, (&dv, &yv))| *o = relu_gate(dv, yv)),
        Activation::Tanh => pairs.for_each(|(o, (&dv, &yv))| *o = dv * yv.slope_from_output(act)),
    }
}

/// The cotangent `d` through a ReLU whose output was `y`.
#[inline(always)]
fn relu_gate<T: NetScalar>(d: T, y: T) -> T {
    if y > T::default() {
        d
    } else {
        T::default()
    }
}

/// Adds each column's sum of the `rows`-row column-major `d` to `sums[j]`;
/// each sum is [`column_sum`]'s, to the bit.
pub fn add_column_sums<T: NetScalar>(d: &[T], rows: usize, sums: &mut [T]) {
    layer_pass(
        #[inline(always)]
        || column_sums_into(d, rows, sums),
    )
}

/// Sum of a column with eight independent accumulators, so the additions
/// vectorise (a plain fold is one serial dependency chain).
#[inline(always)]
pub fn column_sum<T: NetScalar>(col: &[T]) -> T {
    let mut acc = [T::default(); LANES];
    let (chunks, rest) = col.as_chunks::<LANES>();
    for c in chunks {
        for k in 0..LANES {
            acc[k] += c[k];
        }
    }
    lanes_total(acc, rest.iter().copied())
}

/// The accumulators of [`column_sum`].
pub(crate) const LANES: usize = 8;

/// Columns summed side by side: each column's sum is a chain of dependent
/// additions, and eight chains keep both adders busy.
const SIDE: usize = 8;

/// [`add_column_sums`], [`SIDE`] columns side by side.
#[inline(always)]
fn column_sums_into<T: NetScalar>(d: &[T], rows: usize, sums: &mut [T]) {
    let mut groups = d.chunks_exact(rows * SIDE);
    let mut sum_groups = sums.chunks_exact_mut(SIDE);
    for (group, total) in (&mut groups).zip(&mut sum_groups) {
        let cols: [_; SIDE] = std::array::from_fn(|c| group[c * rows..(c + 1) * rows].as_chunks::<LANES>());
        let mut acc = [[T::default(); LANES]; SIDE];
        for i in 0..cols[0].0.len() {
            for (a, (chunks, _)) in acc.iter_mut().zip(&cols) {
                for k in 0..LANES {
                    a[k] += chunks[i][k];
                }
            }
        }
        for ((t, a), (_, tail)) in total.iter_mut().zip(acc).zip(&cols) {
            *t += lanes_total(a, tail.iter().copied());
        }
    }
    for (col, t) in groups.remainder().chunks_exact(rows).zip(sum_groups.into_remainder()) {
        *t += column_sum(col);
    }
}

/// [`scale_by_slope_and_sum`] in one sweep, [`SIDE`] columns side by side:
/// each scaled value is stored and added to its column's lane while still
/// in a register, instead of being read back by a second pass. Every sum
/// gets [`column_sum`]'s additions in its order.
#[inline(always)]
fn gate_and_sum_columns<T: NetScalar>(
    out: &mut [T],
    (d, y): (&[T], &[T]),
    rows: usize,
    sums: &mut [T],
    gate: impl Fn(T, T) -> T,
) {
    let group = rows * SIDE;
    let whole = rows - rows % LANES;
    let groups = out.chunks_exact_mut(group).zip(d.chunks_exact(group).zip(y.chunks_exact(group)));
    for ((og, (dg, yg)), total) in groups.zip(sums.chunks_exact_mut(SIDE)) {
        let (mut cols, mut acc) = (og.chunks_exact_mut(rows), [[T::default(); LANES]; SIDE]);
        let outs: [&mut [T]; SIDE] = std::array::from_fn(|_| cols.next().expect("SIDE columns in a group"));
        let ds: [_; SIDE] = std::array::from_fn(|c| dg[c * rows..(c + 1) * rows].as_chunks::<LANES>());
        let ys: [_; SIDE] = std::array::from_fn(|c| yg[c * rows..(c + 1) * rows].as_chunks::<LANES>());
        for i in 0..whole / LANES {
            for c in 0..SIDE {
                let (dx, yx) = (&ds[c].0[i], &ys[c].0[i]);
                let mut v = [T::default(); LANES];
                for k in 0..LANES {
                    v[k] = gate(dx[k], yx[k]);
                    acc[c][k] += v[k];
                }
                outs[c][i * LANES..(i + 1) * LANES].copy_from_slice(&v);
            }
        }
        for (c, (oc, t)) in outs.into_iter().zip(total).enumerate() {
            for (o, (&dv, &yv)) in oc[whole..].iter_mut().zip(ds[c].1.iter().zip(ys[c].1)) {
                *o = gate(dv, yv);
            }
            *t += lanes_total(acc[c], oc[whole..].iter().copied());
        }
    }
    // The columns left over, one at a time.
    let done = sums.len() / SIDE * SIDE;
    let (o, d, y) = (&mut out[done * rows..], &d[done * rows..], &y[done * rows..]);
    let columns = o.chunks_exact_mut(rows).zip(d.chunks_exact(rows).zip(y.chunks_exact(rows)));
    for ((oc, (dc, yc)), t) in columns.zip(&mut sums[done..]) {
        for (ov, (&dv, &yv)) in oc.iter_mut().zip(dc.iter().zip(yc)) {
            *ov = gate(dv, yv);
        }
        *t += column_sum(oc);
    }
}

/// The accumulators added in order, then the leftover elements.
#[inline(always)]
fn lanes_total<T: NetScalar>(acc: [T; LANES], rest: impl Iterator<Item = T>) -> T {
    let mut total = T::default();
    for a in acc {
        total += a;
    }
    for v in rest {
        total += v;
    }
    total
}

/// `values[i] = act(values[i] + bias_i)`, with the activation chosen outside the loop
/// so the loop vectorises.
#[inline(always)]
fn bias_activate<T: NetScalar>(values: &mut [T], bias: impl Iterator<Item = T>, act: Activation) {
    match act {
        Activation::Relu => {
            let zero = T::default();
            for (v, b) in values.iter_mut().zip(bias) {
                let z = *v + b;
                *v = if z > zero { z } else { zero };
            }
        }
        Activation::Tanh => {
            for (v, b) in values.iter_mut().zip(bias) {
                *v = (*v + b).activate(Activation::Tanh);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A column whose length is not a multiple of the lanes, with values
    /// of mixed sign and size so that the order of the additions shows in
    /// the last bits.
    fn column(len: usize, seed: u32) -> Vec<f32> {
        (0..len).map(|i| ((i as f32 + seed as f32) * 0.7123).sin() * 10f32.powi((i % 5) as i32 - 2)).collect()
    }

    #[test]
    fn columns_side_by_side_sum_as_one_column_at_a_time_bit_for_bit() {
        let rows = 37;
        // Two whole groups of eight side by side and one column left over;
        // one group and three left over; only columns left over.
        for (act, cols) in
            [(Activation::Relu, 17), (Activation::Tanh, 17), (Activation::Relu, 11), (Activation::Relu, 3)]
        {
            let y: Vec<f32> = column(rows * cols, 1).iter().map(|v| v.tanh()).collect();
            let d = column(rows * cols, 2);
            let (mut fused, mut sums_fused) = (vec![0f32; d.len()], vec![0.5f32; cols]);
            scale_by_slope_and_sum(&mut fused, &d, &y, rows, act, &mut sums_fused);
            let (mut apart, mut sums_apart) = (vec![0f32; d.len()], vec![0.5f32; cols]);
            scale_by_slope(&mut apart, &d, &y, act);
            let expected: Vec<f32> = match act {
                Activation::Relu => d.iter().zip(&y).map(|(&dv, &yv)| if yv > 0.0 { dv } else { 0.0 }).collect(),
                Activation::Tanh => d.iter().zip(&y).map(|(&dv, &yv)| dv * (1.0 - yv * yv)).collect(),
            };
            assert_eq!(apart, expected, "{act:?}: the slope");
            for (col, total) in apart.chunks_exact(rows).zip(&mut sums_apart) {
                *total += column_sum(col);
            }
            assert_eq!(fused, apart, "{act:?}: scaled cotangents");
            assert_eq!(sums_fused, sums_apart, "{act:?}, {cols} columns: column sums");
            let mut sums_side = vec![0.5f32; cols];
            add_column_sums(&apart, rows, &mut sums_side);
            assert_eq!(sums_side, sums_apart, "{cols} columns side by side");
            assert!(fused != d, "{act:?}: the slope changed nothing, so the check proves nothing");
        }
    }

    /// The transposed layout's passes give, element by element and sum by
    /// sum, what the column-major ones give, bit for bit.
    #[test]
    fn rows_layout_passes_match_the_columns_layout_bit_for_bit() {
        let (samples, width) = (37, 11);
        let at = |p: usize, j: usize| p + samples * j;
        for act in [Activation::Relu, Activation::Tanh] {
            let y: Vec<f32> = column(samples * width, 4).iter().map(|v| v.tanh()).collect();
            let d = column(samples * width, 5);
            let transpose =
                |v: &[f32]| -> Vec<f32> { (0..samples * width).map(|k| v[at(k / width, k % width)]).collect() };
            let (mut cols, mut col_sums) = (vec![0f32; d.len()], vec![0.25f32; width]);
            scale_by_slope_and_sum(&mut cols, &d, &y, samples, act, &mut col_sums);
            let (mut rows, mut row_sums, mut lanes) =
                (vec![0f32; d.len()], vec![0.25f32; width], vec![1f32; 8 * width]);
            scale_by_slope_and_sum_rows(
                &mut rows,
                (&transpose(&d), &transpose(&y)),
                width,
                act,
                (&mut row_sums, &mut lanes),
            );
            assert_eq!(rows, transpose(&cols), "{act:?}: scaled cotangents");
            assert_eq!(row_sums, col_sums, "{act:?}: sums");
            let bias: Vec<f32> = (0..width).map(|j| 0.1 * j as f32 - 0.4).collect();
            let mut by_cols = d.clone();
            bias_activate_columns(&mut by_cols, samples, &bias, act);
            let mut by_rows = transpose(&d);
            bias_activate_rows(&mut by_rows, width, &bias, act);
            assert_eq!(by_rows, transpose(&by_cols), "{act:?}: bias and activation");
        }
    }

    #[test]
    fn column_sum_adds_eight_lanes_then_the_rest() {
        let col = column(21, 3);
        let mut lanes = [0f32; 8];
        for (i, v) in col[..16].iter().enumerate() {
            lanes[i % 8] += v;
        }
        let mut expected = 0f32;
        for a in lanes {
            expected += a;
        }
        for v in &col[16..] {
            expected += v;
        }
        assert_eq!(column_sum(&col), expected);
        let serial: f32 = col.iter().sum();
        assert!(serial != expected || col.len() < 9, "a serial sum of this column rounds the same; pick another");
    }

    #[test]
    fn bias_activate_columns_adds_each_columns_own_bias() {
        let rows = 3;
        let mut out = vec![-1.0f64, 0.5, 2.0, -1.0, 0.5, 2.0];
        bias_activate_columns(&mut out, rows, &[0.0, 1.0], Activation::Relu);
        assert_eq!(out, vec![0.0, 0.5, 2.0, 0.0, 1.5, 3.0]);
    }
}
