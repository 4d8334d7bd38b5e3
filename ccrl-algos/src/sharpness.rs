//! The sigmoid's sharpness `eta` in the plant's own scale.
//!
//! The smoothed cost sums `sigmoid(eta h)`, so `eta` is in the units of
//! `1 / h`: the paper's `eta = 10` is sharp for a constraint in metres and
//! flat for one in millimetres. An `eta_distance` of `c` sets
//! `eta = c / |h(s̄_0)|`, where `s̄_0` is the mean initial state: the
//! sigmoid's width is then the same fraction of the distance the run
//! starts from the boundary on every plant and in every unit.
//!
//! The distance is read at the mean initial state, not averaged over
//! sampled ones, so it is exact and the same for every seed. (The spread of
//! `h` was tried as the scale and rejected: for a constraint such as
//! `theta^2 - theta_max^2` with starts near `theta = 0` it is a thousand
//! times smaller than the distance, and gave an `eta` of 6000.)

use crate::{Error, Result};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::System;

/// `|h(s̄_0)|`, the distance from the boundary of the mean initial state
/// in the units of `h`.
///
/// # Errors
/// If `h` is zero or not finite there: then no scale can be read from the
/// plant and `eta` must be given.
pub fn boundary_distance<S: System>(system: &S, initial: &InitialDistribution) -> Result<f64> {
    let (mean, _) = initial.moments();
    let h = system.constraint(&mean[..]);
    if h.is_finite() && h != 0.0 {
        Ok(h.abs())
    } else {
        Err(Error::unsupported(
            "algorithm.eta_distance",
            format!("h is {h} at the mean initial state, so eta cannot be scaled to it; give `eta` instead"),
        ))
    }
}

/// `c / |h(s̄_0)|`: the sharpness `eta_distance = c` stands for.
pub fn eta_from_distance<S: System>(c: f64, system: &S, initial: &InitialDistribution) -> Result<f64> {
    Ok(c / boundary_distance(system, initial)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_core::bounds::ActionBounds;
    use ccrl_core::Real;
    use rand::Rng;

    /// A cart whose position must stay below 1, measured in `unit`s.
    struct Cart {
        bounds: ActionBounds,
        unit: f64,
    }

    impl System for Cart {
        fn state_dim(&self) -> usize {
            2
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn noise_dim(&self) -> usize {
            1
        }
        fn action_bounds(&self) -> &ActionBounds {
            &self.bounds
        }
        fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
            next[0] = s[0] + s[1] * 0.1;
            next[1] = s[1] + a[0] * 0.1 + xi[0] * 0.05;
        }
        fn reward<D: Real>(&self, s: &[D], _a: &[D]) -> D {
            s[0]
        }
        fn constraint<D: Real>(&self, s: &[D]) -> D {
            (s[0] - 1.0) * self.unit
        }
        fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
            xi[0] = ccrl_core::noise::standard_normal(rng);
        }
    }

    fn cart(unit: f64) -> Cart {
        Cart { bounds: ActionBounds::new(vec![-1.0], vec![1.0]).unwrap(), unit }
    }

    fn starts(x_low: f64, x_high: f64) -> InitialDistribution {
        InitialDistribution::UniformBox { low: vec![x_low, -0.2], high: vec![x_high, 0.2] }
    }

    /// The mean start `x = -0.5` lies 1.5 from the boundary at 1.
    #[test]
    fn the_distance_is_h_at_the_mean_start() {
        assert_eq!(boundary_distance(&cart(1.0), &starts(-1.0, 0.0)).unwrap(), 1.5);
        assert_eq!(eta_from_distance(120.0, &cart(1.0), &starts(-1.0, 0.0)).unwrap(), 80.0);
        // A start past the boundary is as far from it.
        assert_eq!(boundary_distance(&cart(1.0), &starts(2.0, 3.0)).unwrap(), 1.5);
    }

    /// `eta` is in `1 / h`: measuring `h` in units 1000 times smaller makes
    /// it 1000 times smaller.
    #[test]
    fn eta_follows_the_constraints_unit() {
        let metres = eta_from_distance(120.0, &cart(1.0), &starts(-1.0, 0.0)).unwrap();
        let millimetres = eta_from_distance(120.0, &cart(1000.0), &starts(-1.0, 0.0)).unwrap();
        assert!((metres / millimetres / 1000.0 - 1.0).abs() < 1e-12, "{metres} against {millimetres}");
    }

    /// A mean start on the boundary gives no scale: an error that names the
    /// setting, not a division by zero.
    #[test]
    fn a_start_on_the_boundary_is_refused() {
        let err = boundary_distance(&cart(1.0), &starts(0.5, 1.5)).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("eta_distance") && text.contains("give `eta`"), "{text}");
    }
}
