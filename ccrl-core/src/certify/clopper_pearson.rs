//! Exact (Clopper–Pearson) confidence bounds for a binomial proportion.
//!
//! The bounds invert the binomial distribution itself, so their coverage is
//! at least nominal for every `n` and every true proportion; that is what
//! a safety case needs at failure counts of a handful, where normal and
//! even Wilson intervals undercover.

use super::beta_quantile::beta_quantile;
use crate::stats::Interval;

/// The two-sided interval at level `level` (e.g. 0.95) for `failures` out
/// of `trials`: `[B(a/2; k, n-k+1), B(1-a/2; k+1, n-k)]`, `a = 1 - level`.
pub fn interval(failures: u64, trials: u64, level: f64) -> Interval {
    if trials == 0 {
        return Interval { low: 0.0, high: 1.0 };
    }
    let alpha = 1.0 - level;
    let (k, n) = (failures.min(trials) as f64, trials as f64);
    let low = if k == 0.0 { 0.0 } else { beta_quantile(0.5 * alpha, k, n - k + 1.0) };
    let high = if k == n { 1.0 } else { beta_quantile(1.0 - 0.5 * alpha, k + 1.0, n - k) };
    Interval { low, high }
}

/// The one-sided upper bound at `confidence`: `p <= B(c; k+1, n-k)` with
/// probability at least `c`.
pub fn upper_bound(failures: u64, trials: u64, confidence: f64) -> f64 {
    if trials == 0 || failures >= trials {
        return 1.0;
    }
    let (k, n) = (failures as f64, trials as f64);
    beta_quantile(confidence, k + 1.0, n - k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_failures_give_the_closed_form() {
        // With no failures the upper bound solves (1 - p)^n = 1 - c.
        for n in [10u64, 1000, 10_000_000] {
            let exact = 1.0 - (0.01f64).powf(1.0 / n as f64);
            let b = upper_bound(0, n, 0.99);
            assert!((b - exact).abs() < 1e-6 * exact, "n {n}: {b} vs {exact}");
        }
        let i = interval(0, 10, 0.95);
        // 1 - 0.025^(1/10) = 0.30850.
        assert!(i.low == 0.0 && (i.high - 0.308_50).abs() < 1e-5, "{i:?}");
    }

    #[test]
    fn matches_published_intervals() {
        // 81 of 263 at 95%: 0.2527 to 0.3676 (Newcombe 1998, method 5).
        let i = interval(81, 263, 0.95);
        assert!((i.low - 0.2527).abs() < 1e-4 && (i.high - 0.3676).abs() < 1e-4, "{i:?}");
        // 5 of 1e7: Poisson limits 1.6235 and 11.668 per 1e7.
        let i = interval(5, 10_000_000, 0.95);
        assert!((i.low * 1e7 - 1.6235).abs() < 1e-3 && (i.high * 1e7 - 11.668).abs() < 1e-2, "{i:?}");
        assert_eq!(interval(3, 3, 0.95).high, 1.0);
    }
}
