//! CCAC's adaptive penalty on the chance constraint.
//!
//! The actor ascends `grad J_r - w_k grad J_c` with
//! `w_k = max(1 - delta - p_s, 0) * b_k` and `b_k = min(b0 * rate^k, b_max)`:
//! the weight is zero while the estimated safe probability meets the
//! threshold and grows with the violation and with the iteration count.
//! How the two gradients are combined is a [`Weighting`]. The PI multiplier
//! of [`crate::lagrangian`] is the alternative without the dead band.

use crate::lagrangian::PiLagrangian;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The increasing penalty factor `b_k = min(initial * rate^k, max)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PenaltySchedule {
    /// `b_0` (paper: 1000).
    pub initial: f64,
    /// Growth per iteration (paper: 1.01).
    pub rate: f64,
    /// Cap `b_max` (paper: 10000).
    pub max: f64,
}

impl Default for PenaltySchedule {
    fn default() -> Self {
        Self { initial: 1000.0, rate: 1.01, max: 10000.0 }
    }
}

impl PenaltySchedule {
    /// Checks `initial > 0`, `rate >= 1`, `max >= initial`.
    pub fn validate(&self, field: &str) -> Result<()> {
        if !(self.initial.is_finite() && self.initial > 0.0) {
            return Err(Error::out_of_range(
                format!("{field}.initial"),
                format!("must be positive, got {}", self.initial),
            ));
        }
        if !(self.rate.is_finite() && self.rate >= 1.0) {
            return Err(Error::out_of_range(format!("{field}.rate"), format!("must be at least 1, got {}", self.rate)));
        }
        if !(self.max.is_finite() && self.max >= self.initial) {
            return Err(Error::out_of_range(
                format!("{field}.max"),
                format!("must be at least initial, got {}", self.max),
            ));
        }
        Ok(())
    }

    /// `b_k`.
    pub fn factor(&self, k: u64) -> f64 {
        // Past the cap the power can overflow to infinity; min keeps it at max.
        (self.initial * self.rate.powf(k as f64)).min(self.max)
    }

    /// The weight `w_k = max(1 - delta - p_s, 0) * b_k` on `grad J_c`.
    pub fn weight(&self, k: u64, delta: f64, safe_probability: f64) -> f64 {
        let violation = (1.0 - delta - safe_probability).max(0.0);
        if violation == 0.0 {
            0.0
        } else {
            violation * self.factor(k)
        }
    }
}

/// Where the weight on `grad J_c` comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PenaltyRule {
    /// CCAC: `w_k = max(1 - delta - p_s, 0) * b_k`, zero while the
    /// constraint holds.
    Adaptive(PenaltySchedule),
    /// FWP (fixed-weight penalty): the same weight `w` at every iteration,
    /// whatever the safe probability.
    Fixed(f64),
    /// A PI-controlled Lagrange multiplier ([`PiLagrangian`]): no dead
    /// band, no offset; the weight of CCAC-PI.
    Lagrangian(PiLagrangian),
}

impl Default for PenaltyRule {
    fn default() -> Self {
        PenaltyRule::Adaptive(PenaltySchedule::default())
    }
}

impl PenaltyRule {
    /// Checks the schedule or that the fixed weight is finite and >= 0.
    pub fn validate(&self, field: &str) -> Result<()> {
        match self {
            PenaltyRule::Adaptive(s) => s.validate(field),
            PenaltyRule::Fixed(w) if w.is_finite() && *w >= 0.0 => Ok(()),
            PenaltyRule::Fixed(w) => {
                Err(Error::out_of_range(field, format!("fixed weight must be non-negative, got {w}")))
            }
            PenaltyRule::Lagrangian(pi) => pi.validate(field),
        }
    }

    /// The weight on `grad J_c` at iteration `k` given this iteration's `p_s`
    /// and the multiplier `lambda` (used by `Lagrangian` only).
    pub fn weight(&self, k: u64, lambda: f64, delta: f64, safe_probability: f64) -> f64 {
        match self {
            PenaltyRule::Adaptive(s) => s.weight(k, delta, safe_probability),
            PenaltyRule::Fixed(w) => *w,
            PenaltyRule::Lagrangian(pi) => pi.weight(lambda, delta, safe_probability),
        }
    }

    /// The weight of the newest iteration in the average of `p_s` that
    /// steers the weight ([`PiLagrangian::averaging`]); 1 (no averaging)
    /// for the rules other than `Lagrangian`.
    pub fn averaging(&self, delta: f64, trajectories: usize) -> f64 {
        match self {
            PenaltyRule::Lagrangian(pi) => pi.averaging(delta, trajectories),
            PenaltyRule::Adaptive(_) | PenaltyRule::Fixed(_) => 1.0,
        }
    }

    /// The multiplier after an iteration that measured `safe_probability`
    /// (unchanged, zero, for the rules without one).
    pub fn advance(&self, lambda: f64, delta: f64, safe_probability: f64) -> f64 {
        match self {
            PenaltyRule::Lagrangian(pi) => pi.advance(lambda, delta, safe_probability),
            PenaltyRule::Adaptive(_) | PenaltyRule::Fixed(_) => lambda,
        }
    }

    /// The penalty factor reported per iteration: `b_k`, the fixed weight
    /// itself for FWP, the multiplier `lambda` for `Lagrangian`.
    pub fn factor(&self, k: u64, lambda: f64) -> f64 {
        match self {
            PenaltyRule::Adaptive(s) => s.factor(k),
            PenaltyRule::Fixed(w) => *w,
            PenaltyRule::Lagrangian(_) => lambda,
        }
    }

    /// The method's name in reports: `CCAC`, `FWP-<w>` or `CCAC-PI`.
    pub fn method_name(&self) -> String {
        match self {
            PenaltyRule::Adaptive(_) => "CCAC".into(),
            PenaltyRule::Fixed(w) => format!("FWP-{w}"),
            PenaltyRule::Lagrangian(_) => "CCAC-PI".into(),
        }
    }
}

/// How `grad J_r` and `grad J_c` are combined with weight `w`.
///
/// The paper says only that "relative weights" are used because the raw
/// weight gets too large.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Weighting {
    /// `(grad J_r - w grad J_c) / (1 + w)`: bounded step size whatever `w`.
    /// The weight acts as a proportional controller on the violation, so
    /// the equilibrium sits above `1 - delta` by about (balancing
    /// multiplier) / `b_max`; visible at tight thresholds.
    Relative,
    /// As `Relative`, after scaling both gradients to unit L2 norm, so the
    /// balancing multiplier is O(1) and the equilibrium lands on target.
    Unit,
    /// `grad J_r - w grad J_c` as written; a weight near 1000 early on
    /// upsets Adam's moment estimates and trains very conservatively.
    Raw,
}

impl Weighting {
    /// Whether the combination needs both gradients separately (their norms)
    /// when `w > 0`; otherwise one reverse pass computes it directly.
    pub fn needs_separate(self) -> bool {
        matches!(self, Weighting::Unit)
    }

    /// Coefficients `(on J_r, on J_c)` of the ascent direction for the
    /// weightings that are a fixed linear combination.
    pub fn coefficients(self, w: f64) -> (f64, f64) {
        match self {
            Weighting::Relative | Weighting::Unit => (1.0 / (1.0 + w), -w / (1.0 + w)),
            Weighting::Raw => (1.0, -w),
        }
    }

    /// The ascent direction from separate gradients, written into `out`.
    pub fn combine(self, w: f64, reward: &[f64], constraint: &[f64], out: &mut [f64]) {
        let (mut a, mut b) = self.coefficients(w);
        if self == Weighting::Unit {
            let norm = |g: &[f64]| g.iter().map(|x| x * x).sum::<f64>().sqrt();
            let (nr, nc) = (norm(reward), norm(constraint));
            a = if nr > 0.0 { a / nr } else { 0.0 };
            b = if nc > 0.0 { b / nc } else { 0.0 };
        }
        for ((o, r), c) in out.iter_mut().zip(reward).zip(constraint) {
            *o = a * r + b * c;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_is_zero_when_the_constraint_holds() {
        let p = PenaltySchedule::default();
        assert_eq!(p.weight(0, 0.1, 0.9), 0.0);
        assert_eq!(p.weight(500, 0.1, 0.95), 0.0);
        assert_eq!(p.weight(10, 0.001, 1.0), 0.0);
    }

    #[test]
    fn weight_grows_with_violation_and_schedule() {
        let p = PenaltySchedule::default();
        assert!((p.weight(0, 0.1, 0.8) - 0.1 * 1000.0).abs() < 1e-9);
        assert!((p.factor(1) - 1010.0).abs() < 1e-9);
        assert!((p.factor(100) - 1000.0 * 1.01f64.powi(100)).abs() < 1e-6);
        // 1000 * 1.01^k reaches 10000 at k = ln 10 / ln 1.01 = 231.4.
        assert!(p.factor(231) < 10000.0);
        assert_eq!(p.factor(232), 10000.0);
        assert_eq!(p.factor(u64::MAX), 10000.0);
        assert!(p.weight(300, 0.1, 0.85) > p.weight(300, 0.1, 0.88));
    }

    #[test]
    fn weightings_combine_as_documented() {
        let (r, c) = ([3.0, 4.0], [0.0, 2.0]);
        let mut out = [0.0; 2];
        Weighting::Raw.combine(2.0, &r, &c, &mut out);
        assert_eq!(out, [3.0, 0.0]);
        Weighting::Relative.combine(2.0, &r, &c, &mut out);
        assert!((out[0] - 1.0).abs() < 1e-15 && out[1].abs() < 1e-15);
        Weighting::Unit.combine(1.0, &r, &c, &mut out);
        assert!((out[0] - 0.3).abs() < 1e-15 && (out[1] - (0.4 - 0.5)).abs() < 1e-15);
        Weighting::Unit.combine(0.0, &r, &c, &mut out);
        assert!((out[0] - 0.6).abs() < 1e-15 && (out[1] - 0.8).abs() < 1e-15);
    }

    #[test]
    fn validation_names_fields() {
        let bad = PenaltySchedule { rate: 0.5, ..Default::default() };
        assert!(bad.validate("penalty").unwrap_err().to_string().contains("penalty.rate"));
    }
}
