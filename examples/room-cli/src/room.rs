//! A room heated by a radiator on a cold day: keep it warm enough with
//! high probability while spending as little on heating as possible.
//!
//! State `(T, T_out)`: room and outside temperature, °C. Action `u`: heater
//! power in `[0, 1]`. Per step of `dt` hours,
//!
//! ```text
//! T'     = T + dt (-loss (T - T_out) + gain u^2 (2 - u)) + noise_room sqrt(dt) xi_0
//! T_out' = T_out + noise_out sqrt(dt) xi_1
//! ```
//!
//! The heater's output `u^2 (2 - u)` saturates at full power, which makes
//! the plant nonlinear. Reward `-price u` per step; safe while
//! `T > min_temp`.

use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::standard_normal;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the room; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoomParams {
    /// Time step, h.
    pub dt: f64,
    /// Heat loss rate to the outside, 1/h.
    pub loss: f64,
    /// Warming rate at full power, °C/h.
    pub gain: f64,
    /// Room temperature noise, °C/sqrt(h).
    pub noise_room: f64,
    /// Outside temperature noise, °C/sqrt(h).
    pub noise_out: f64,
    /// Lowest comfortable temperature, °C.
    pub min_temp: f64,
    /// Cost of one step at full power.
    pub price: f64,
}

impl Default for RoomParams {
    fn default() -> Self {
        Self { dt: 0.25, loss: 0.3, gain: 8.0, noise_room: 0.4, noise_out: 0.5, min_temp: 19.0, price: 1.0 }
    }
}

/// The heated room.
#[derive(Debug, Clone)]
pub struct Room {
    p: RoomParams,
    bounds: ActionBounds,
}

impl Plant for Room {
    type Params = RoomParams;

    fn from_params(p: &RoomParams) -> Result<Self> {
        for (field, v) in [("dt", p.dt), ("loss", p.loss), ("gain", p.gain)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::out_of_range(format!("room.{field}"), format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [("noise_room", p.noise_room), ("noise_out", p.noise_out)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Error::out_of_range(format!("room.{field}"), format!("must be at least 0, got {v}")));
            }
        }
        let bounds = ActionBounds::new(vec![0.0], vec![1.0])?;
        Ok(Self { p: p.clone(), bounds })
    }
}

impl System for Room {
    fn state_dim(&self) -> usize {
        2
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
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let p = &self.p;
        let heat = a[0] * a[0] * (-a[0] + 2.0) * p.gain;
        let root_dt = p.dt.sqrt();
        next[0] = s[0] + ((s[0] - s[1]) * -p.loss + heat) * p.dt + xi[0] * (p.noise_room * root_dt);
        next[1] = s[1] + xi[1] * (p.noise_out * root_dt);
    }
    fn reward<D: Real>(&self, _s: &[D], a: &[D]) -> D {
        a[0] * -self.p.price
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        -s[0] + self.p.min_temp
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = standard_normal(rng);
        xi[1] = standard_normal(rng);
    }
    fn noise_covariance(&self) -> Option<Vec<f64>> {
        Some(vec![1.0, 0.0, 0.0, 1.0])
    }
}
