//! The product floor timed with all of a pool's threads at once.
//!
//! The floor of [`crate::bench_training`] times each product shape alone on
//! one thread and divides by the thread count: it assumes that two threads
//! do products twice as fast as one. On a shared host that need not hold.
//! The host can run other work on the physical cores behind our
//! processors; that slows them without counting as steal time. And two
//! threads running at once share the caches and the memory. So this floor
//! times every shape on each of the pool's threads together, and adds the
//! threads' rates: what the iteration's products would take on those
//! threads as they run at that moment, perfectly shared out. The speed-up
//! of this floor from one thread to two, in the same round as the
//! iteration's own, says how much of the iteration's speed-up the
//! processors themselves allowed.

use ccrl_core::product_meter::{self, ProductShape, ProductTally};
use std::collections::BTreeMap;
use std::sync::Barrier;

/// Seconds of each timed batch of one shape's products, for this floor and
/// the one-thread floor alike.
pub(crate) const BATCH_SECONDS: f64 = 2e-3;

/// Seconds the tallied products take on `pool`'s threads at once, each
/// shape timed on all of them together; a shape not in `per_call` yet is
/// timed now and kept there (seconds per product, the threads' rates
/// added).
pub fn together_floor_seconds(
    tally: &ProductTally,
    pool: &rayon::ThreadPool,
    per_call: &mut BTreeMap<ProductShape, f64>,
) -> f64 {
    tally.seconds_at(per_call, |shape| time_together(shape, pool))
}

/// Seconds per product of `shape` when every thread of `pool` does them at
/// once: one over the sum of each thread's rate.
fn time_together(shape: &ProductShape, pool: &rayon::ThreadPool) -> f64 {
    // The threads start each shape together, so that their timings overlap.
    let start = Barrier::new(pool.current_num_threads());
    let per_thread = pool.broadcast(|_| {
        start.wait();
        product_meter::time_per_call(shape, BATCH_SECONDS)
    });
    combined_per_call(&per_thread)
}

/// Seconds per product of threads working together whose own seconds per
/// product are `per_thread`: their rates add.
fn combined_per_call(per_thread: &[f64]) -> f64 {
    1.0 / per_thread.iter().map(|s| 1.0 / s).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_threads_rates_add() {
        // One thread at 1 s per product and one at 3 s: 4/3 products per
        // second together.
        assert_eq!(combined_per_call(&[1.0, 3.0]), 0.75);
        assert_eq!(combined_per_call(&[2.0]), 2.0);
    }

    #[test]
    fn a_shape_is_timed_once_on_every_thread_and_kept() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let shape = ProductShape {
            rows: 32,
            cols: 16,
            inner: 8,
            lhs_transposed: false,
            rhs_transposed: true,
            accumulate: false,
            single: true,
        };
        let tally = ProductTally { calls: [(shape, 10)].into(), ..Default::default() };
        let mut per_call = BTreeMap::new();
        let first = together_floor_seconds(&tally, &pool, &mut per_call);
        assert!(first.is_finite() && first > 0.0, "{first}");
        assert_eq!(per_call.len(), 1);
        assert_eq!(first, 10.0 * per_call[&shape]);
        // A kept time is reused, not measured again.
        per_call.insert(shape, 1.0);
        assert_eq!(together_floor_seconds(&tally, &pool, &mut per_call), 10.0);
    }
}
