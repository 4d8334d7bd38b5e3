//! An inverted pendulum with torque noise and a chance constraint on the
//! angle: a nonlinear plant.
//!
//! State `s = [theta, omega]` (rad, rad/s, upright at 0), action: torque.
//! Semi-implicit Euler with step `dt`:
//!
//! ```text
//! omega' = omega + dt (g/l sin(theta) - b omega + u / (m l^2) + sigma xi)
//! theta' = theta + dt omega'
//! ```
//!
//! Reward `-((theta - theta_target)^2 + 0.1 omega^2 + c_u u^2)`: the
//! pendulum is asked to lean towards `theta_target`, close to the safe
//! limit, so the chance constraint `|theta| < theta_max` (written smoothly
//! as `h = theta^2 - theta_max^2`) is what holds it back.

use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::TruncatedNormal;
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the pendulum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PendulumParams {
    /// Time step, s.
    pub dt: f64,
    /// Gravity, m/s².
    pub gravity: f64,
    /// Length, m.
    pub length: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Viscous damping, 1/s.
    pub damping: f64,
    /// Largest torque magnitude, N m.
    pub max_torque: f64,
    /// Standard deviation of the angular-acceleration noise, rad/s².
    pub noise_std: f64,
    /// Largest safe angle, rad.
    pub max_angle: f64,
    /// Angle the reward asks for, rad.
    pub target_angle: f64,
    /// Reward cost per squared N m of torque.
    pub torque_cost: f64,
}

impl Default for PendulumParams {
    fn default() -> Self {
        Self {
            dt: 0.05,
            gravity: 9.81,
            length: 1.0,
            mass: 1.0,
            damping: 0.1,
            max_torque: 15.0,
            noise_std: 1.0,
            max_angle: 0.5,
            target_angle: 0.4,
            torque_cost: 1e-4,
        }
    }
}

/// The inverted pendulum.
#[derive(Debug, Clone, PartialEq)]
pub struct Pendulum {
    params: PendulumParams,
    bounds: ActionBounds,
    noise: TruncatedNormal,
}

impl Pendulum {
    /// The pendulum with the given parameters, validated.
    pub fn new(params: PendulumParams) -> Result<Self> {
        for (what, v) in [
            ("pendulum.dt", params.dt),
            ("pendulum.length", params.length),
            ("pendulum.mass", params.mass),
            ("pendulum.max_torque", params.max_torque),
            ("pendulum.max_angle", params.max_angle),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::out_of_range(what, format!("must be positive, got {v}")));
            }
        }
        if !(params.torque_cost.is_finite() && params.torque_cost >= 0.0) {
            return Err(Error::out_of_range("pendulum.torque_cost", "must be non-negative"));
        }
        if !params.target_angle.is_finite() {
            return Err(Error::out_of_range("pendulum.target_angle", "must be finite"));
        }
        if !(params.noise_std.is_finite() && params.noise_std >= 0.0) {
            return Err(Error::out_of_range("pendulum.noise_std", "must be non-negative"));
        }
        let bounds = ActionBounds::new(vec![-params.max_torque], vec![params.max_torque])?;
        let noise = TruncatedNormal::new(-4.0, 4.0)?;
        Ok(Self { params, bounds, noise })
    }
}

impl Plant for Pendulum {
    type Params = PendulumParams;

    fn from_params(params: &PendulumParams) -> Result<Self> {
        Self::new(params.clone())
    }
}

impl System for Pendulum {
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
        let inertia = p.mass * p.length * p.length;
        let accel = s[0].sin() * (p.gravity / p.length) - s[1] * p.damping + a[0] / inertia + xi[0] * p.noise_std;
        let omega = s[1] + accel * p.dt;
        next[0] = s[0] + omega * p.dt;
        next[1] = omega;
    }

    #[inline]
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        let off = s[0] - self.params.target_angle;
        -(off * off + s[1] * s[1] * 0.1 + a[0] * a[0] * self.params.torque_cost)
    }

    #[inline]
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[0] * s[0] - self.params.max_angle * self.params.max_angle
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
