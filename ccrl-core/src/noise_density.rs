//! The known density of a plant's noise, and the mean-shifted proposals
//! importance sampling draws from.
//!
//! A plant that declares its density through
//! [`System::noise_density`](crate::System::noise_density) promises that
//! every component of `xi` is independent and follows this one law. The
//! likelihood ratio of a shifted proposal is then exact, truncation
//! included, which is what keeps importance sampling unbiased.

use crate::noise::{normal_cdf, standard_normal, TruncatedNormal};
use rand::Rng;

/// Smallest distance a proposal's mean keeps from a truncation point, so
/// that the shifted law keeps at least `Φ(0.5) ≈ 69%` of its mass inside
/// and rejection sampling stays fast.
const SHIFT_MARGIN: f64 = 0.5;

/// The law of every noise component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoiseDensity {
    /// Standard normal.
    StandardNormal,
    /// Standard normal truncated to `(low, high)`.
    Truncated(TruncatedNormal),
}

impl NoiseDensity {
    /// The nearest mean a proposal may use: `mu` itself without truncation,
    /// else `mu` kept [`SHIFT_MARGIN`] inside the interval.
    pub fn admissible_shift(&self, mu: f64) -> f64 {
        match self {
            Self::StandardNormal => mu,
            Self::Truncated(t) => mu.clamp(t.low() + SHIFT_MARGIN, t.high() - SHIFT_MARGIN),
        }
    }

    /// One draw of the proposal: the same law with its mean moved to `mu`
    /// (and, when truncated, cut at the same points). `mu` must be
    /// [`NoiseDensity::admissible_shift`].
    pub fn sample_shifted<R: Rng + ?Sized>(&self, rng: &mut R, mu: f64) -> f64 {
        match self {
            Self::StandardNormal => mu + standard_normal(rng),
            Self::Truncated(t) => loop {
                let x = mu + standard_normal(rng);
                if x > t.low() && x < t.high() {
                    return x;
                }
            },
        }
    }

    /// `ln q_mu(x) - ln p(x)`, the log-likelihood ratio of the proposal
    /// with mean `mu` against the true law at a point `x` of the support.
    pub fn log_ratio(&self, x: f64, mu: f64) -> f64 {
        let gaussian = x * mu - 0.5 * mu * mu;
        match self {
            Self::StandardNormal => gaussian,
            Self::Truncated(t) => {
                let mass = normal_cdf(t.high()) - normal_cdf(t.low());
                let shifted = normal_cdf(t.high() - mu) - normal_cdf(t.low() - mu);
                gaussian + mass.ln() - shifted.ln()
            }
        }
    }

    /// `ln(Φ(high - mu) - Φ(low - mu)) - ln(Φ(high) - Φ(low))` folded into
    /// one constant per shift, so per-sample work is one multiply-add.
    pub fn log_normaliser_ratio(&self, mu: f64) -> f64 {
        self.log_ratio(0.0, mu) + 0.5 * mu * mu
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Purpose};

    /// Integrates `q_mu` over the support by the trapezoid rule: a proposal
    /// whose ratio were off by a constant would not integrate to one.
    fn proposal_mass(d: &NoiseDensity, mu: f64, low: f64, high: f64) -> f64 {
        let (n, mut sum) = (200_000, 0.0);
        let h = (high - low) / n as f64;
        for i in 0..=n {
            let x = low + h * i as f64;
            let p = crate::noise::normal_pdf(x) / (normal_cdf(high) - normal_cdf(low));
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            sum += w * p * d.log_ratio(x, mu).exp();
        }
        sum * h
    }

    #[test]
    fn truncated_ratio_integrates_to_one() {
        let d = NoiseDensity::Truncated(TruncatedNormal::new(-2.0, 2.0).unwrap());
        for mu in [0.0, 0.7, d.admissible_shift(3.0)] {
            let mass = proposal_mass(&d, mu, -2.0, 2.0);
            assert!((mass - 1.0).abs() < 1e-6, "mu {mu}: {mass}");
        }
        assert_eq!(d.admissible_shift(3.0), 1.5);
    }

    #[test]
    fn shifted_draws_have_the_shifted_mean() {
        let d = NoiseDensity::StandardNormal;
        let mut rng = stream(0, Purpose::Other, 0, 0);
        let n = 100_000;
        let mean = (0..n).map(|_| d.sample_shifted(&mut rng, 3.0)).sum::<f64>() / n as f64;
        // Standard error 1/sqrt(n) ≈ 0.0032: 5 of them.
        assert!((mean - 3.0).abs() < 0.016, "{mean}");
        assert!((d.log_ratio(1.0, 2.0) - 0.0).abs() < 1e-15);
    }
}
