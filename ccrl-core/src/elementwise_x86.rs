//! The ReLU's slope pass with its bias-gradient sums, for `f32` layers,
//! in AVX2 intrinsics: the element-wise pass of the reverse pass that the
//! compiler does not vectorise well on its own.
//!
//! [`crate::elementwise::scale_by_slope_and_sum`] gates a layer's
//! cotangent by its ReLU and sums each column on the way. Written
//! generically, that sweep keeps eight columns side by side so that the
//! additions vectorise, and then reads 24 streams at once; one column at a
//! time in explicit vectors reads three and runs about twice as fast on
//! the 256-row layers of a rollout chunk. Each column's sum takes the same
//! additions in the same order (eight lanes, row `i` in lane `i mod 8`,
//! then the lanes in order, then the rows left over), so the results are
//! the same bit for bit.

/// When `T` is `f32` and the processor has AVX2: `out[i] = d[i]` where
/// `y[i] > 0` and zero elsewhere, each `rows`-row column's sum of `out`
/// added to `sums[j]`, and `true`. Otherwise nothing, and `false`.
pub(crate) fn relu_gate_and_sum_f32<T: 'static>(
    out: &mut [T],
    (d, y): (&[T], &[T]),
    rows: usize,
    sums: &mut [T],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let fits = out.len() == d.len() && d.len() == y.len() && sums.len() * rows <= out.len();
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
            && fits
            && std::arch::is_x86_feature_detected!("avx2")
        {
            let cast = |s: &[T]| {
                // SAFETY: `T` is `f32`, so the slice's memory holds `f32`s.
                unsafe { std::slice::from_raw_parts(s.as_ptr().cast::<f32>(), s.len()) }
            };
            let cast_mut = |s: &mut [T]| {
                // SAFETY: as above, and the slice is borrowed mutably.
                unsafe { std::slice::from_raw_parts_mut(s.as_mut_ptr().cast::<f32>(), s.len()) }
            };
            // SAFETY: the processor has AVX2.
            unsafe { avx2::gate_and_sum(cast_mut(out), (cast(d), cast(y)), rows, cast_mut(sums)) };
            return true;
        }
    }
    let _ = (out, d, y, rows, sums);
    false
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_and_ps, _mm256_cmp_ps, _mm256_loadu_ps, _mm256_setzero_ps, _mm256_storeu_ps,
        _CMP_GT_OQ,
    };

    /// [`super::relu_gate_and_sum_f32`] for `f32`, a column at a time.
    ///
    /// # Safety
    /// The processor must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn gate_and_sum(out: &mut [f32], (d, y): (&[f32], &[f32]), rows: usize, sums: &mut [f32]) {
        let whole = rows - rows % 8;
        for (j, total) in sums.iter_mut().enumerate() {
            let at = j * rows;
            let (o, dc, yc) = (&mut out[at..at + rows], &d[at..at + rows], &y[at..at + rows]);
            let mut acc = _mm256_setzero_ps();
            for i in (0..whole).step_by(8) {
                // SAFETY: `i + 8 <= whole <= rows`, the length of all three.
                unsafe {
                    let (dv, yv) = (_mm256_loadu_ps(dc.as_ptr().add(i)), _mm256_loadu_ps(yc.as_ptr().add(i)));
                    // All ones where `y > 0` (false for NaN), so `d` or +0.
                    let v = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(yv, _mm256_setzero_ps()), dv);
                    _mm256_storeu_ps(o.as_mut_ptr().add(i), v);
                    acc = _mm256_add_ps(acc, v);
                }
            }
            for i in whole..rows {
                o[i] = if yc[i] > 0.0 { dc[i] } else { 0.0 };
            }
            *total += lanes_then_rest(acc, &o[whole..]);
        }
    }

    /// The eight lanes added in order from zero, then `rest` in order.
    #[target_feature(enable = "avx2")]
    fn lanes_then_rest(acc: __m256, rest: &[f32]) -> f32 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds eight `f32`s.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc) };
        let mut total = 0f32;
        for v in lanes.into_iter().chain(rest.iter().copied()) {
            total += v;
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::activation::Activation;
    use crate::elementwise::{column_sum, scale_by_slope};

    /// Cotangents of mixed sign and size (so the order of additions shows
    /// in the last bits), with a NaN and a negative zero where the gate
    /// closes; outputs with zeros, negative zeros and a NaN.
    fn layer(len: usize) -> (Vec<f32>, Vec<f32>) {
        let d: Vec<f32> = (0..len).map(|i| ((i as f32 * 0.7123).sin()) * 10f32.powi((i % 5) as i32 - 2)).collect();
        let mut y: Vec<f32> = (0..len).map(|i| (i as f32 * 0.31).cos()).collect();
        let (mut d, last) = (d, len - 1);
        y[0] = 0.0;
        y[1 % len] = -0.0;
        y[last] = f32::NAN;
        d[last] = f32::NAN;
        if len > 3 {
            y[2] = -1.0;
            d[2] = -0.0;
        }
        (d, y)
    }

    #[test]
    fn the_kernel_gives_the_generic_pass_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (rows, cols) in [(256, 64), (37, 5), (8, 3), (3, 2)] {
            let (d, y) = layer(rows * cols);
            let (mut out, mut sums) = (vec![f32::NAN; d.len()], vec![0.25f32; cols]);
            assert!(relu_gate_and_sum_f32(&mut out, (&d, &y), rows, &mut sums));
            let mut want = vec![0f32; d.len()];
            scale_by_slope(&mut want, &d, &y, Activation::Relu);
            let mut want_sums = vec![0.25f32; cols];
            for (col, t) in want.chunks_exact(rows).zip(&mut want_sums) {
                *t += column_sum(col);
            }
            assert_eq!(bits(&out), bits(&want), "{rows} x {cols}: gated values");
            assert_eq!(bits(&sums), bits(&want_sums), "{rows} x {cols}: sums");
            if rows >= 37 {
                let serial: Vec<f32> =
                    want.chunks_exact(rows).map(|col| 0.25 + col.iter().fold(0.0f32, |a, v| a + v)).collect();
                assert_ne!(bits(&serial), bits(&sums), "{rows} x {cols}: serial sums round the same; pick others");
            }
        }
    }

    #[test]
    fn other_number_types_are_left_to_the_generic_pass() {
        let (d, y) = (vec![1.0f64; 16], vec![1.0f64; 16]);
        let (mut out, mut sums) = (vec![7.0f64; 16], vec![0.0f64; 2]);
        assert!(!relu_gate_and_sum_f32(&mut out, (&d, &y), 8, &mut sums));
        assert_eq!((out, sums), (vec![7.0; 16], vec![0.0; 2]));
    }
}
