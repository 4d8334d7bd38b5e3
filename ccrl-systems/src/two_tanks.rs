//! Two cascaded water tanks with Torricelli outflow: a nonlinear plant
//! whose safety limit sits on the state the action does not reach
//! directly.
//!
//! State `s = [h_1, h_2]` (levels, m), action: pump flow into the upper
//! tank, `u` in `[0, u_max]`. The upper tank drains into the lower one and
//! the lower one out, each through an orifice (flow `k sqrt(h)`); inflow
//! into the lower tank is disturbed (a noisy side stream):
//!
//! ```text
//! h_1' = h_1 + dt (u - k_1 sqrt(h_1))
//! h_2' = h_2 + dt (k_1 sqrt(h_1) - k_2 sqrt(h_2) + sigma xi)
//! ```
//!
//! `sqrt` is smoothed near empty (`(h^2 + e^2)^(1/4)`) so the dynamics
//! stay differentiable. Reward `h_2 - c_u u^2`: keep the lower tank full
//! (stored water), at small pumping cost. Constraint: the lower tank must
//! not overflow, `h = h_2 - h_max < 0`.

use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::TruncatedNormal;
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the two tanks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwoTanksParams {
    /// Time step, s.
    pub dt: f64,
    /// Outflow coefficient of the upper tank, m^0.5/s.
    pub k1: f64,
    /// Outflow coefficient of the lower tank, m^0.5/s.
    pub k2: f64,
    /// Largest pump flow, m/s.
    pub max_flow: f64,
    /// Standard deviation of the disturbance inflow, m/s.
    pub noise_std: f64,
    /// Overflow level of the lower tank, m.
    pub max_level: f64,
    /// Reward cost per squared unit of flow.
    pub flow_cost: f64,
}

impl Default for TwoTanksParams {
    fn default() -> Self {
        Self { dt: 0.5, k1: 0.5, k2: 0.4, max_flow: 1.2, noise_std: 0.1, max_level: 2.0, flow_cost: 0.1 }
    }
}

/// Smoothing of `sqrt` near an empty tank, m.
const EMPTY: f64 = 1e-2;

/// The two tanks.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoTanks {
    params: TwoTanksParams,
    bounds: ActionBounds,
    noise: TruncatedNormal,
}

impl TwoTanks {
    /// The tanks with the given parameters, validated.
    pub fn new(params: TwoTanksParams) -> Result<Self> {
        for (what, v) in [
            ("two_tanks.dt", params.dt),
            ("two_tanks.k1", params.k1),
            ("two_tanks.k2", params.k2),
            ("two_tanks.max_flow", params.max_flow),
            ("two_tanks.max_level", params.max_level),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::out_of_range(what, format!("must be positive, got {v}")));
            }
        }
        for (what, v) in [("two_tanks.noise_std", params.noise_std), ("two_tanks.flow_cost", params.flow_cost)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::out_of_range(what, format!("must be non-negative, got {v}")));
            }
        }
        let bounds = ActionBounds::new(vec![0.0], vec![params.max_flow])?;
        let noise = TruncatedNormal::new(-4.0, 4.0)?;
        Ok(Self { params, bounds, noise })
    }
}

/// `sqrt(|h|)`, smooth at 0.
#[inline]
fn outflow<D: Real>(h: D) -> D {
    (h * h + EMPTY * EMPTY).sqrt().sqrt()
}

impl Plant for TwoTanks {
    type Params = TwoTanksParams;

    fn from_params(params: &TwoTanksParams) -> Result<Self> {
        Self::new(params.clone())
    }
}

impl System for TwoTanks {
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

    #[inline]
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let p = &self.params;
        let (q1, q2) = (outflow(s[0]) * p.k1, outflow(s[1]) * p.k2);
        next[0] = s[0] + (a[0] - q1) * p.dt;
        next[1] = s[1] + (q1 - q2 + xi[0] * p.noise_std) * p.dt;
    }

    #[inline]
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        s[1] - a[0] * a[0] * self.params.flow_cost
    }

    #[inline]
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[1] - self.params.max_level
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_settle_where_flows_balance() {
        let tanks = TwoTanks::new(TwoTanksParams::default()).unwrap();
        // Constant pump u: h_1 -> (u/k1)^2, h_2 -> (u/k2)^2.
        let (u, mut s, mut next) = (0.5, [0.0, 0.0], [0.0; 2]);
        for _ in 0..2000 {
            tanks.step(&s, &[u], &[0.0], &mut next);
            s = next;
        }
        assert!((s[0] - (u / 0.5f64).powi(2)).abs() < 1e-3, "{s:?}");
        assert!((s[1] - (u / 0.4f64).powi(2)).abs() < 1e-3, "{s:?}");
        assert!(tanks.constraint(&[2.5, 1.5]) < 0.0 && tanks.constraint(&[0.0, 2.1]) > 0.0);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = TwoTanksParams { k2: 0.0, ..Default::default() };
        assert!(TwoTanks::new(bad).unwrap_err().to_string().contains("two_tanks.k2"));
    }
}
