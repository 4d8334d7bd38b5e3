//! A meter on the networks' dense products, for benchmarks that put an
//! iteration's time beside the time its products alone would take
//! (`ccrl-cli bench --training`).
//!
//! Every dense product of the networks goes through
//! [`NetScalar::gemm`](crate::scalar::NetScalar::gemm), which reports to
//! this meter. The meter is off unless [`start`] switches it on, and then
//! costs one relaxed atomic load per product. While it is on, it counts
//! each product shape and sums the time spent in products over all
//! threads. [`time_per_call`] then times one shape alone, so that a tally
//! gives the product floor of what it measured: the time of its products at
//! the rate they reach in isolation.

use crate::scalar::NetScalar;
use faer::{MatMut, MatRef};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The shape and layout of one product `dst (+)= lhs rhs`, as the meter
/// keys it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ProductShape {
    /// Rows of `dst` and `lhs`.
    pub rows: usize,
    /// Columns of `dst` and `rhs`.
    pub cols: usize,
    /// Columns of `lhs`, rows of `rhs`.
    pub inner: usize,
    /// `lhs` is a row-major view (the transpose of a column-major matrix).
    pub lhs_transposed: bool,
    /// `rhs` is a row-major view.
    pub rhs_transposed: bool,
    /// The product adds to `dst` rather than replacing it.
    pub accumulate: bool,
    /// The product runs in `f32` rather than `f64`.
    pub single: bool,
}

impl ProductShape {
    /// Floating-point operations of one product (a multiply and an add per
    /// term).
    pub fn flops(&self) -> f64 {
        2.0 * self.rows as f64 * self.cols as f64 * self.inner as f64
    }
}

/// What the meter saw between [`start`] and [`stop`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProductTally {
    /// Calls per shape.
    pub calls: BTreeMap<ProductShape, u64>,
    /// Seconds spent in each shape's products, summed over threads.
    pub shape_seconds: BTreeMap<ProductShape, f64>,
    /// Seconds spent in products, summed over threads.
    pub seconds: f64,
    /// Calls per shape as the products would be on every unit of the
    /// networks' layers: the counted shape, or for a product cut to the
    /// live units of a lean tape ([`crate::mlp::MlpTape::live_units`]),
    /// the shape before the cut.
    pub uncut: BTreeMap<ProductShape, u64>,
}

impl ProductTally {
    /// Floating-point operations of every counted product.
    pub fn flops(&self) -> f64 {
        self.calls.iter().map(|(s, &n)| s.flops() * n as f64).sum()
    }

    /// The tally of the products as they would be on every unit
    /// ([`ProductTally::uncut`]), without their times.
    pub fn uncut_tally(&self) -> ProductTally {
        ProductTally { calls: self.uncut.clone(), ..ProductTally::default() }
    }

    /// Products counted.
    pub fn products(&self) -> u64 {
        self.calls.values().sum()
    }

    /// Seconds the counted products take at the seconds per call kept in
    /// `per_call`; a shape not kept there yet is timed by `time` and kept.
    pub fn seconds_at(
        &self,
        per_call: &mut BTreeMap<ProductShape, f64>,
        mut time: impl FnMut(&ProductShape) -> f64,
    ) -> f64 {
        self.calls.iter().map(|(shape, &n)| *per_call.entry(*shape).or_insert_with(|| time(shape)) * n as f64).sum()
    }
}

static ON: AtomicBool = AtomicBool::new(false);

thread_local! {
    /// The sizes `(rows, cols, inner)` the next product on this thread
    /// would have on every unit ([`cut_from`]).
    static UNCUT: Cell<Option<(usize, usize, usize)>> = const { Cell::new(None) };
}
static TALLY: Mutex<Option<ProductTally>> = Mutex::new(None);

fn tally() -> std::sync::MutexGuard<'static, Option<ProductTally>> {
    // A panic elsewhere while the lock was held leaves a tally that is
    // still a valid count: keep using it.
    TALLY.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Clears the tally and switches the meter on.
pub fn start() {
    *tally() = Some(ProductTally::default());
    ON.store(true, Ordering::SeqCst);
}

/// Switches the meter off and returns what it counted since [`start`].
pub fn stop() -> ProductTally {
    ON.store(false, Ordering::SeqCst);
    tally().take().unwrap_or_default()
}

/// Runs `product`, one product cut to the live units of its layers, and
/// tells the meter, when it is on, the sizes `(rows, cols, inner)` it would
/// have had on every unit.
#[inline]
pub(crate) fn cut_from<R>(uncut: (usize, usize, usize), product: impl FnOnce() -> R) -> R {
    if !ON.load(Ordering::Relaxed) {
        return product();
    }
    UNCUT.with(|u| u.set(Some(uncut)));
    let out = product();
    UNCUT.with(|u| u.set(None));
    out
}

/// Runs `product` (which computes `dst (+)= lhs rhs`, `dst` with `cols`
/// columns) and, when the meter is on, counts its shape and time.
#[inline]
pub(crate) fn metered<T: NetScalar>(
    cols: usize,
    accumulate: bool,
    lhs: MatRef<'_, T>,
    rhs: MatRef<'_, T>,
    product: impl FnOnce(),
) {
    if !ON.load(Ordering::Relaxed) {
        product();
        return;
    }
    let shape = ProductShape {
        rows: lhs.nrows(),
        cols,
        inner: lhs.ncols(),
        lhs_transposed: lhs.row_stride() != 1,
        rhs_transposed: rhs.row_stride() != 1,
        accumulate,
        single: std::mem::size_of::<T>() == 4,
    };
    let start = Instant::now();
    product();
    let seconds = start.elapsed().as_secs_f64();
    if let Some(t) = tally().as_mut() {
        *t.calls.entry(shape).or_insert(0) += 1;
        *t.shape_seconds.entry(shape).or_insert(0.0) += seconds;
        let uncut =
            UNCUT.with(Cell::take).map_or(shape, |(rows, cols, inner)| ProductShape { rows, cols, inner, ..shape });
        *t.uncut.entry(uncut).or_insert(0) += 1;
        t.seconds += seconds;
    }
}

/// Median seconds of one product of `shape` alone on this thread, over
/// repeated batches of calls lasting about `batch_seconds` each.
pub fn time_per_call(shape: &ProductShape, batch_seconds: f64) -> f64 {
    if shape.single {
        time_typed::<f32>(shape, batch_seconds)
    } else {
        time_typed::<f64>(shape, batch_seconds)
    }
}

/// Batches timed by [`time_per_call`].
const BATCHES: usize = 7;

fn time_typed<T: NetScalar>(shape: &ProductShape, batch_seconds: f64) -> f64 {
    let fill = |len: usize| -> Vec<T> { (0..len).map(|i| T::from_f64(0.5 + 1e-3 * (i % 97) as f64)).collect() };
    let (lhs, rhs) = (fill(shape.rows * shape.inner), fill(shape.inner * shape.cols));
    let mut dst = vec![T::default(); shape.rows * shape.cols];
    // A transposed operand is stored column-major the other way round and
    // viewed through `transpose`, as the networks' reverse pass does.
    fn view<T>(data: &[T], rows: usize, cols: usize, transposed: bool) -> MatRef<'_, T> {
        if transposed {
            MatRef::from_column_major_slice(data, cols, rows).transpose()
        } else {
            MatRef::from_column_major_slice(data, rows, cols)
        }
    }
    let lhs = view(&lhs, shape.rows, shape.inner, shape.lhs_transposed);
    let rhs = view(&rhs, shape.inner, shape.cols, shape.rhs_transposed);
    let mut call = || {
        let out = MatMut::from_column_major_slice_mut(&mut dst, shape.rows, shape.cols);
        T::gemm(out, shape.accumulate, lhs, rhs)
    };
    let start = Instant::now();
    call();
    let once = start.elapsed().as_secs_f64().max(1e-9);
    let per_batch = ((batch_seconds / once) as usize).clamp(1, 1_000_000);
    let mut batches: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let start = Instant::now();
            (0..per_batch).for_each(|_| call());
            start.elapsed().as_secs_f64() / per_batch as f64
        })
        .collect();
    batches.sort_by(f64::total_cmp);
    batches[BATCHES / 2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn counts_shapes_and_flops_of_metered_products() {
        let a = Mat::<f64>::from_fn(8, 3, |i, j| (i + j) as f64);
        let b = Mat::<f64>::from_fn(3, 5, |i, j| (i * j) as f64);
        let mut c = Mat::<f64>::zeros(8, 5);
        let mut d = Mat::<f64>::zeros(8, 5);
        // One test only switches the meter on: tests run side by side.
        start();
        f64::gemm(c.as_mut(), false, a.as_ref(), b.as_ref());
        f64::gemm(c.as_mut(), true, a.as_ref(), b.as_ref());
        cut_from((8, 5, 11), || f64::gemm(d.as_mut(), false, a.as_ref(), b.as_ref()));
        let tally = stop();
        // Other tests may run products on other threads while the meter is
        // on: count only this test's shapes.
        let shape = |accumulate| ProductShape {
            rows: 8,
            cols: 5,
            inner: 3,
            lhs_transposed: false,
            rhs_transposed: false,
            accumulate,
            single: false,
        };
        assert!(tally.calls.get(&shape(false)).copied().unwrap_or(0) >= 1);
        assert!(tally.calls.get(&shape(true)).copied().unwrap_or(0) >= 1);
        assert_eq!(shape(true).flops(), 240.0);
        // The cut product counts as itself, and uncut as it would have been.
        let uncut = ProductShape { inner: 11, ..shape(false) };
        assert!(tally.calls.get(&shape(false)).copied().unwrap_or(0) >= 2);
        assert!(tally.uncut.get(&uncut).copied().unwrap_or(0) >= 1, "the cut product's shape before the cut");
        assert!(tally.uncut.get(&shape(true)).copied().unwrap_or(0) >= 1, "a product not cut is its own uncut shape");
        assert!(tally.uncut_tally().flops() > tally.flops());
        // The product still happened: c = 2 a b.
        let expected = 2.0 * (a.as_ref() * b.as_ref())[(7, 4)];
        assert_eq!(c[(7, 4)], expected);
        assert!(expected > 0.0);
    }

    #[test]
    fn every_layout_can_be_timed_alone() {
        for (lhs_transposed, rhs_transposed, single) in
            [(false, false, false), (true, false, true), (false, true, true)]
        {
            let shape =
                ProductShape { rows: 16, cols: 8, inner: 4, lhs_transposed, rhs_transposed, accumulate: true, single };
            let t = time_per_call(&shape, 1e-4);
            assert!(t.is_finite() && t > 0.0, "{shape:?}: {t}");
        }
    }
}
