//! Quantiles of Student's t distribution, for intervals on the mean of a
//! modest number of independent estimates (splitting runs).

use super::beta_quantile::beta_quantile;

/// The `t` with `Pr{|T_nu| > t} = alpha` (the two-sided critical value);
/// `nu` is the degrees of freedom (at least 1).
pub fn two_sided(alpha: f64, nu: f64) -> f64 {
    // Pr{|T| > t} = I_{nu / (nu + t^2)}(nu / 2, 1 / 2).
    let x = beta_quantile(alpha, 0.5 * nu, 0.5);
    (nu * (1.0 - x) / x).sqrt()
}

/// The `t` with `Pr{T_nu <= t} = confidence` (`confidence > 0.5`).
pub fn one_sided(confidence: f64, nu: f64) -> f64 {
    two_sided(2.0 * (1.0 - confidence), nu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_tables() {
        // t_{0.975} at 1, 9 and 30 degrees of freedom; t_{0.99} at 10.
        assert!((two_sided(0.05, 1.0) - 12.706).abs() < 1e-3);
        assert!((two_sided(0.05, 9.0) - 2.262).abs() < 1e-3);
        assert!((two_sided(0.05, 30.0) - 2.042).abs() < 1e-3);
        assert!((one_sided(0.99, 10.0) - 2.764).abs() < 1e-3);
        assert!((two_sided(0.05, 1e7) - crate::stats::Z_95).abs() < 1e-4);
    }
}
