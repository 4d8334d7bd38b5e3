//! Confidence intervals for estimated probabilities.

use serde::{Deserialize, Serialize};

/// A two-sided interval `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower end.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

/// The 0.975 quantile of the standard normal: the `z` of a 95% interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `successes` out of `trials` Bernoulli draws at
/// normal quantile `z` (use [`Z_95`] for 95%).
///
/// Unlike the plain normal interval it stays inside `[0, 1]` and keeps a
/// sensible width when the observed proportion is 0 or 1, which matters at
/// a 99.9% threshold where a sample sees few failures.
pub fn wilson_interval(successes: u64, trials: u64, z: f64) -> Interval {
    if trials == 0 {
        return Interval { low: 0.0, high: 1.0 };
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let center = (p + z2 / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Interval { low: (center - half).max(0.0), high: (center + half).min(1.0) }
}

/// The mean of `x` and the half-width `z * sd / sqrt(len)` of its normal
/// interval (use [`Z_95`] for 95%); the half-width is NaN below two values.
pub fn mean_half_width(x: &[f64], z: f64) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    if x.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, z * (var / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // 81 of 263 (Wilson 1927 as tabulated by Newcombe 1998, example c):
        // 0.2553 to 0.3662 at 95%.
        let i = wilson_interval(81, 263, Z_95);
        assert!((i.low - 0.2553).abs() < 5e-5 && (i.high - 0.3662).abs() < 5e-5, "{i:?}");
        // 0 of 10: 0 to 0.2775.
        let i = wilson_interval(0, 10, Z_95);
        assert!(i.low == 0.0 && (i.high - 0.2775).abs() < 5e-5, "{i:?}");
        // 15 of 148: 0.0624 to 0.1605 (Newcombe example a).
        let i = wilson_interval(15, 148, Z_95);
        assert!((i.low - 0.0624).abs() < 5e-5 && (i.high - 0.1605).abs() < 5e-5, "{i:?}");
    }

    #[test]
    fn mean_half_width_is_the_normal_interval() {
        // Mean 2.5, sample sd sqrt(5/3), n = 4: half-width z sd / 2.
        let (m, h) = mean_half_width(&[1.0, 2.0, 3.0, 4.0], Z_95);
        assert_eq!(m, 2.5);
        assert!((h - Z_95 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert!(mean_half_width(&[1.0], Z_95).1.is_nan());
    }

    #[test]
    fn wilson_contains_the_estimate_and_shrinks_with_n() {
        let small = wilson_interval(90, 100, Z_95);
        let large = wilson_interval(90_000, 100_000, Z_95);
        assert!(small.low < 0.9 && small.high > 0.9);
        assert!(large.low < 0.9 && large.high > 0.9);
        assert!(large.high - large.low < small.high - small.low);
    }
}
