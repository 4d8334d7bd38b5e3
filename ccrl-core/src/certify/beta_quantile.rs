//! Quantiles of the beta distribution, by bisection on the regularised
//! incomplete beta function.
//!
//! `puruspe`'s `invbetai` uses Halley steps that can leave `[0, 1]` (and
//! then panic), and its `betai` switches to a quadrature that is wrong for
//! shapes above 3000, both of which Clopper–Pearson meets (`Beta(2e5, 4e6)`).
//! Here the incomplete beta function is the continued fraction evaluated
//! to convergence, and the quantile a bisection on `ln x`, which cannot
//! leave the interval and keeps relative precision far in the lower tail.

use puruspe::ln_gamma;

/// Most continued-fraction terms; convergence takes about `sqrt(a + b)`.
const MAX_TERMS: usize = 1_000_000;

/// Bisection steps; each halves the bracket of `ln x` in `[-745, 0]`.
const STEPS: usize = 120;

/// The `x` in `[0, 1]` with `I_x(a, b) = p`, for `a, b > 0` and `p` in
/// `[0, 1]`.
pub fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    if p <= 0.0 {
        return 0.0;
    }
    if p >= 1.0 {
        return 1.0;
    }
    let (mut lo, mut hi) = (f64::MIN_POSITIVE.ln(), 0.0f64);
    for _ in 0..STEPS {
        let mid = 0.5 * (lo + hi);
        if regularized_beta(a, b, mid.exp().min(1.0)) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// `I_x(a, b)`, by the continued fraction on the side of the mean where
/// it converges (Numerical Recipes' `betacf`, modified Lentz).
pub fn regularized_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let log_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        (log_front.exp() * continued_fraction(a, b, x) / a).min(1.0)
    } else {
        (1.0 - log_front.exp() * continued_fraction(b, a, 1.0 - x) / b).max(0.0)
    }
}

/// The continued fraction of `I_x(a, b)`.
fn continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    d = 1.0 / if d.abs() < TINY { TINY } else { d };
    let mut h = d;
    for m in 1..MAX_TERMS {
        let m = m as f64;
        let m2 = 2.0 * m;
        for aa in [m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))] {
            d = 1.0 + aa * d;
            d = 1.0 / if d.abs() < TINY { TINY } else { d };
            c = 1.0 + aa / c;
            c = if c.abs() < TINY { TINY } else { c };
            h *= d * c;
            if (d * c - 1.0).abs() < 1e-15 && aa < 0.0 {
                return h;
            }
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverts_closed_forms() {
        // I_x(1, b) = 1 - (1 - x)^b and I_x(a, 1) = x^a.
        let x = beta_quantile(0.3, 1.0, 4.0);
        assert!((x - (1.0 - 0.7f64.powf(0.25))).abs() < 1e-12, "{x}");
        let x = beta_quantile(0.01, 3.0, 1.0);
        assert!((x - 0.01f64.powf(1.0 / 3.0)).abs() < 1e-12, "{x}");
        let x = beta_quantile(0.975, 6.0, 1e8);
        assert!(x > 0.0 && x < 2e-7, "{x}");
        // Large shapes: Beta(2e5, 3.8e6) is nearly normal, mean 0.05.
        let (a, b) = (2e5f64, 3.8e6f64);
        let (mean, sd) = (a / (a + b), (a * b / ((a + b) * (a + b) * (a + b + 1.0))).sqrt());
        let x = beta_quantile(0.975, a, b);
        assert!(((x - mean) / sd - 1.96).abs() < 0.01, "{x}");
    }
}
