//! Car-following with quadratic aerodynamic drag on the ego car and a
//! front car whose speed wanders: a nonlinear variant of the paper's task.
//!
//! ```text
//! v_e' = v_e + T (a - k v_e^2)
//! v_f' = v_f + T sigma_f xi_2
//! eps' = eps + T (v_f - v_e) + T xi_1
//! ```
//!
//! `xi ~ N(0, I_2)` truncated to `(-5, 5)`; reward `0.2 v_e - 0.05 eps`;
//! constraint `eps > 2`. The drag makes speed costly to hold, and the
//! wandering front car makes the gap drift faster than in the paper's plant.

use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::TruncatedNormal;
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters; the defaults match the paper's plant where they overlap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarFollowingDragParams {
    /// Time step `T`, s.
    pub dt: f64,
    /// Drag coefficient `k`, 1/m (deceleration `k v^2`).
    pub drag: f64,
    /// Spread `sigma_f` of the front car's acceleration, m/s².
    pub front_accel_std: f64,
    /// Lowest acceleration, m/s².
    pub min_accel: f64,
    /// Highest acceleration, m/s².
    pub max_accel: f64,
    /// Minimum safe gap, m.
    pub min_gap: f64,
    /// Reward per unit of ego speed.
    pub speed_weight: f64,
    /// Reward cost per metre of gap.
    pub gap_weight: f64,
}

impl Default for CarFollowingDragParams {
    fn default() -> Self {
        Self {
            dt: 0.1,
            drag: 0.005,
            front_accel_std: 0.5,
            min_accel: -4.0,
            max_accel: 3.0,
            min_gap: 2.0,
            speed_weight: 0.2,
            gap_weight: 0.05,
        }
    }
}

/// The plant.
#[derive(Debug, Clone, PartialEq)]
pub struct CarFollowingDrag {
    params: CarFollowingDragParams,
    bounds: ActionBounds,
    noise: TruncatedNormal,
}

impl CarFollowingDrag {
    /// The plant with the given parameters, validated.
    pub fn new(params: CarFollowingDragParams) -> Result<Self> {
        for (what, v) in [("car_following_drag.dt", params.dt)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::out_of_range(what, format!("must be positive, got {v}")));
            }
        }
        for (what, v) in
            [("car_following_drag.drag", params.drag), ("car_following_drag.front_accel_std", params.front_accel_std)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::out_of_range(what, format!("must be non-negative, got {v}")));
            }
        }
        let bounds = ActionBounds::new(vec![params.min_accel], vec![params.max_accel])
            .map_err(|e| Error::out_of_range("car_following_drag.min_accel/max_accel", e.to_string()))?;
        let noise = TruncatedNormal::new(-5.0, 5.0)?;
        Ok(Self { params, bounds, noise })
    }
}

impl Plant for CarFollowingDrag {
    type Params = CarFollowingDragParams;

    fn from_params(params: &CarFollowingDragParams) -> Result<Self> {
        Self::new(params.clone())
    }
}

impl System for CarFollowingDrag {
    fn state_dim(&self) -> usize {
        3
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn noise_dim(&self) -> usize {
        2
    }

    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }

    #[inline]
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let p = &self.params;
        next[0] = s[0] + (a[0] - s[0] * s[0] * p.drag) * p.dt;
        next[1] = s[1] + xi[1] * (p.front_accel_std * p.dt);
        next[2] = s[2] + (s[1] - s[0]) * p.dt + xi[0] * p.dt;
    }

    #[inline]
    fn reward<D: Real>(&self, s: &[D], _a: &[D]) -> D {
        s[0] * self.params.speed_weight - s[2] * self.params.gap_weight
    }

    #[inline]
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        -s[2] + self.params.min_gap
    }

    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        for x in xi {
            *x = self.noise.sample(rng);
        }
    }

    fn noise_density(&self) -> Option<NoiseDensity> {
        Some(NoiseDensity::Truncated(self.noise))
    }

    fn noise_covariance(&self) -> Option<Vec<f64>> {
        let q = self.noise_dim();
        let v = self.noise.variance();
        Some((0..q * q).map(|k| if k % (q + 1) == 0 { v } else { 0.0 }).collect())
    }
}
