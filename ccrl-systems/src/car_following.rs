//! The stochastic car-following plant of the CCAC paper (section IV).
//!
//! State `s = [v_e, v_f, eps]`: ego speed, front-car speed, gap. With time
//! step `T`:
//!
//! ```text
//! s' = A s + B a + D xi,  A = [[1,0,0],[0,1,0],[-T,T,1]],  B = [T,0,0]^T,  D = [0,0,T]^T
//! ```
//!
//! `xi ~ N(0, 1)` truncated to `(-5, 5)` moves the front car's position;
//! the action is the ego acceleration in `(-4, 3)`; the reward is
//! `0.2 v_e - 0.05 eps` and the constraint `eps > 2`, i.e. `h(s) = 2 - eps`.

use ccrl_core::affine::AffineParts;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::TruncatedNormal;
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the car-following plant; the defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarFollowingParams {
    /// Time step `T` in seconds.
    pub dt: f64,
    /// Lowest acceleration, m/s².
    pub min_accel: f64,
    /// Highest acceleration, m/s².
    pub max_accel: f64,
    /// Minimum safe gap, m (`h(s) = min_gap - eps`).
    pub min_gap: f64,
    /// Reward per unit of ego speed.
    pub speed_weight: f64,
    /// Reward cost per metre of gap.
    pub gap_weight: f64,
    /// Noise truncation: `xi` lies in `(-noise_bound, noise_bound)`.
    pub noise_bound: f64,
}

impl Default for CarFollowingParams {
    fn default() -> Self {
        Self {
            dt: 0.1,
            min_accel: -4.0,
            max_accel: 3.0,
            min_gap: 2.0,
            speed_weight: 0.2,
            gap_weight: 0.05,
            noise_bound: 5.0,
        }
    }
}

/// The car-following plant.
#[derive(Debug, Clone, PartialEq)]
pub struct CarFollowing {
    params: CarFollowingParams,
    bounds: ActionBounds,
    noise: TruncatedNormal,
}

impl CarFollowing {
    /// The plant with the given parameters, validated.
    pub fn new(params: CarFollowingParams) -> Result<Self> {
        if !(params.dt.is_finite() && params.dt > 0.0) {
            return Err(Error::out_of_range("car_following.dt", format!("must be positive, got {}", params.dt)));
        }
        let bounds = ActionBounds::new(vec![params.min_accel], vec![params.max_accel])
            .map_err(|e| Error::out_of_range("car_following.min_accel/max_accel", e.to_string()))?;
        let noise = TruncatedNormal::new(-params.noise_bound, params.noise_bound)
            .map_err(|e| Error::out_of_range("car_following.noise_bound", e.to_string()))?;
        Ok(Self { params, bounds, noise })
    }

    /// The paper's plant.
    pub fn paper() -> Self {
        Self::new(CarFollowingParams::default()).expect("default parameters are valid")
    }

    /// The parameters.
    pub fn params(&self) -> &CarFollowingParams {
        &self.params
    }
}

impl Plant for CarFollowing {
    type Params = CarFollowingParams;

    fn from_params(params: &CarFollowingParams) -> Result<Self> {
        Self::new(params.clone())
    }
}

impl System for CarFollowing {
    fn state_dim(&self) -> usize {
        3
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

    #[inline]
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let t = self.params.dt;
        next[0] = s[0] + a[0] * t;
        next[1] = s[1];
        next[2] = s[2] + (s[1] - s[0]) * t + xi[0] * t;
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
        xi[0] = self.noise.sample(rng);
    }

    fn noise_density(&self) -> Option<NoiseDensity> {
        Some(NoiseDensity::Truncated(self.noise))
    }

    fn noise_covariance(&self) -> Option<Vec<f64>> {
        Some(vec![self.noise.variance()])
    }

    fn affine(&self) -> AffineParts {
        AffineParts::ALL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_paper_matrices() {
        let p = CarFollowing::paper();
        let s = [5.0f64, 6.0, 6.0];
        let mut next = [0.0f64; 3];
        p.step(&s, &[1.0], &[0.5], &mut next);
        // A s + B a + D xi with T = 0.1.
        let expect = [5.0 + 0.1, 6.0, -0.5 + 0.6 + 6.0 + 0.05];
        for (x, e) in next.iter().zip(expect) {
            assert!((x - e).abs() < 1e-12, "{next:?}");
        }
        assert!((p.reward(&s, &[0.0]) - (1.0f64 - 0.3)).abs() < 1e-12);
        assert_eq!(p.constraint(&s), -4.0);
        assert_eq!(p.action_bounds().low(), &[-4.0]);
        assert_eq!(p.action_bounds().high(), &[3.0]);
    }

    #[test]
    fn noise_is_truncated() {
        let p = CarFollowing::paper();
        let mut rng = ccrl_core::rng::stream(3, ccrl_core::rng::Purpose::Other, 0, 0);
        let mut xi = [0.0];
        let (mut sum, mut sq) = (0.0, 0.0);
        let k = 200_000;
        for _ in 0..k {
            p.sample_noise(&mut rng, &mut xi);
            assert!(xi[0].abs() < 5.0);
            sum += xi[0];
            sq += xi[0] * xi[0];
        }
        // Mean 0 and variance ~1: 5 standard errors of tolerance.
        let mean = sum / k as f64;
        assert!(mean.abs() < 5.0 / (k as f64).sqrt(), "{mean}");
        assert!((sq / k as f64 - 1.0).abs() < 0.02);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = CarFollowingParams { min_accel: 3.0, max_accel: -4.0, ..Default::default() };
        assert!(CarFollowing::new(bad).unwrap_err().to_string().contains("accel"));
        let bad = CarFollowingParams { dt: 0.0, ..Default::default() };
        assert!(CarFollowing::new(bad).is_err());
    }
}
