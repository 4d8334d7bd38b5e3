//! Noise samplers plants use in [`System::sample_noise`](crate::System::sample_noise).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// One draw from the standard normal distribution.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

/// One draw from the standard normal truncated to `(low, high)`, by
/// rejection.
///
/// Rejection is exact and, for the wide intervals plants use (the
/// car-following noise is cut at ±5), almost never repeats. For an interval
/// holding little probability mass it would loop for long, so callers must
/// pass `low < high` with a reasonable mass; [`TruncatedNormal::new`] checks it.
pub fn truncated_standard_normal<R: Rng + ?Sized>(rng: &mut R, low: f64, high: f64) -> f64 {
    loop {
        let x = standard_normal(rng);
        if x > low && x < high {
            return x;
        }
    }
}

/// A standard normal truncated to `(low, high)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruncatedNormal {
    low: f64,
    high: f64,
}

impl TruncatedNormal {
    /// The truncation `(low, high)`; it must hold at least 1% of the mass so
    /// that rejection sampling stays fast.
    pub fn new(low: f64, high: f64) -> crate::Result<Self> {
        let mass = normal_cdf(high) - normal_cdf(low);
        if low >= high || mass.is_nan() || mass < 0.01 {
            return Err(crate::Error::out_of_range(
                "truncated normal",
                format!("interval ({low}, {high}) must be non-empty and hold at least 1% of the mass"),
            ));
        }
        Ok(Self { low, high })
    }

    /// Lower truncation point.
    pub fn low(&self) -> f64 {
        self.low
    }

    /// Upper truncation point.
    pub fn high(&self) -> f64 {
        self.high
    }

    /// One draw.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        truncated_standard_normal(rng, self.low, self.high)
    }

    /// Variance of the truncated distribution (less than 1).
    pub fn variance(&self) -> f64 {
        let (a, b) = (self.low, self.high);
        let z = normal_cdf(b) - normal_cdf(a);
        let (pa, pb) = (normal_pdf(a), normal_pdf(b));
        let ta = if a.is_finite() { a * pa } else { 0.0 };
        let tb = if b.is_finite() { b * pb } else { 0.0 };
        let mean = (pa - pb) / z;
        1.0 + (ta - tb) / z - mean * mean
    }
}

/// Density of the standard normal.
pub fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Distribution function of the standard normal (Φ), relative error below 1.2e-7.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Quantile of the standard normal: the `z` with `Φ(z) = p`, for `p` in
/// `(0, 1)` (NaN outside).
///
/// Starts from Acklam's rational approximation and polishes with Newton
/// steps on [`normal_cdf`], so that it inverts the same `Φ` the rest of
/// ccrl uses; the tail probability is matched to its relative accuracy.
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    // Work on the smaller tail so the target keeps its relative precision.
    let (tail, sign) = if p < 0.5 { (p, -1.0) } else { (1.0 - p, 1.0) };
    let mut z = -acklam_lower(tail);
    for _ in 0..3 {
        // Solve Φ(-z) = tail for z >= 0.
        let f = normal_cdf(-z) - tail;
        z += f / normal_pdf(z);
    }
    sign * z
}

/// Acklam's approximation of the quantile for `p <= 0.5` (relative error
/// about 1e-9).
fn acklam_lower(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    if p < 0.02425 {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Complementary error function by the Chebyshev-fitted exponential form
/// (relative error below 1.2e-7 everywhere), enough for interval and
/// variance computations.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_matches_known_values() {
        // Φ(1.959963984540054) = 0.975 and Φ(0) = 0.5, to the fit's accuracy.
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.959_963_984_540_054) - 0.975).abs() < 1e-7);
        assert!((normal_cdf(-3.0) - 0.001_349_898_031_630_095).abs() < 1e-8);
    }

    #[test]
    fn truncated_variance_is_below_one_and_tends_to_one() {
        let narrow = TruncatedNormal::new(-1.0, 1.0).unwrap().variance();
        // Var of N(0,1) cut to (-1, 1) is 1 - 2 φ(1) / (2Φ(1) - 1) = 0.29112.
        assert!((narrow - 0.291_125).abs() < 1e-5, "{narrow}");
        let wide = TruncatedNormal::new(-5.0, 5.0).unwrap().variance();
        assert!(wide < 1.0 && wide > 0.9999);
    }

    #[test]
    fn quantile_inverts_the_cdf() {
        // Reference values: z_0.975 = 1.959964, z_{1 - 0.1/80} = 3.023341,
        // z_{1 - 0.001/80} = 4.214800 (to the erfc fit's accuracy).
        assert!((normal_quantile(0.975) - 1.959_964).abs() < 1e-5);
        assert!((normal_quantile(1.0 - 0.1 / 80.0) - 3.023_341).abs() < 1e-4);
        assert!((normal_quantile(1.0 - 0.001 / 80.0) - 4.214_800).abs() < 1e-4);
        assert!((normal_quantile(0.5)).abs() < 1e-7);
        for p in [1e-9, 1e-4, 0.01, 0.3, 0.7, 0.99, 1.0 - 1e-6] {
            let z = normal_quantile(p);
            let back = normal_cdf(z);
            let tail = p.min(1.0 - p);
            assert!((back - p).abs() < 1e-6 * tail, "p {p}: z {z}, back {back}");
        }
        assert!(normal_quantile(0.0).is_nan() && normal_quantile(1.0).is_nan());
    }

    #[test]
    fn rejects_empty_interval() {
        assert!(TruncatedNormal::new(1.0, -1.0).is_err());
        assert!(TruncatedNormal::new(8.0, 9.0).is_err());
    }
}
