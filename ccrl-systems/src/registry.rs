//! Names for the built-in plants, so experiment files can choose one.

use crate::car_following::{CarFollowing, CarFollowingParams};
use crate::car_following_drag::{CarFollowingDrag, CarFollowingDragParams};
use crate::linear::{LinearGaussian, LinearGaussianParams};
use crate::pendulum::{Pendulum, PendulumParams};
use crate::two_tanks::{TwoTanks, TwoTanksParams};
use ccrl_core::bounds::ActionBounds;
use ccrl_core::{Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A plant as an experiment file names it, with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SystemSpec {
    /// [`CarFollowing`]; every parameter defaults to the paper's value.
    CarFollowing(#[serde(default)] CarFollowingParams),
    /// [`CarFollowingDrag`]: drag and a wandering front car.
    CarFollowingDrag(#[serde(default)] CarFollowingDragParams),
    /// [`Pendulum`].
    Pendulum(#[serde(default)] PendulumParams),
    /// [`LinearGaussian`], all matrices given in the file.
    LinearGaussian(LinearGaussianParams),
    /// [`TwoTanks`]: cascaded tanks with Torricelli outflow.
    TwoTanks(#[serde(default)] TwoTanksParams),
}

impl SystemSpec {
    /// The registry name used in experiment files.
    pub fn name(&self) -> &'static str {
        match self {
            SystemSpec::CarFollowing(_) => "CarFollowing",
            SystemSpec::CarFollowingDrag(_) => "CarFollowingDrag",
            SystemSpec::Pendulum(_) => "Pendulum",
            SystemSpec::LinearGaussian(_) => "LinearGaussian",
            SystemSpec::TwoTanks(_) => "TwoTanks",
        }
    }

    /// Builds and validates the plant.
    pub fn build(&self) -> Result<AnySystem> {
        Ok(match self {
            SystemSpec::CarFollowing(p) => AnySystem::CarFollowing(CarFollowing::new(p.clone())?),
            SystemSpec::CarFollowingDrag(p) => AnySystem::CarFollowingDrag(CarFollowingDrag::new(p.clone())?),
            SystemSpec::Pendulum(p) => AnySystem::Pendulum(Pendulum::new(p.clone())?),
            SystemSpec::LinearGaussian(p) => AnySystem::LinearGaussian(LinearGaussian::new(p)?),
            SystemSpec::TwoTanks(p) => AnySystem::TwoTanks(TwoTanks::new(p.clone())?),
        })
    }
}

/// Any built-in plant. It implements [`System`] by forwarding, so trainers
/// stay generic and monomorphic code runs for every plant.
#[derive(Debug, Clone, PartialEq)]
pub enum AnySystem {
    /// The car-following plant.
    CarFollowing(CarFollowing),
    /// Car-following with drag.
    CarFollowingDrag(CarFollowingDrag),
    /// The inverted pendulum.
    Pendulum(Pendulum),
    /// A linear Gaussian plant from the experiment file.
    LinearGaussian(LinearGaussian),
    /// The two tanks.
    TwoTanks(TwoTanks),
}

macro_rules! forward {
    ($self:ident, $s:ident => $e:expr) => {
        match $self {
            AnySystem::CarFollowing($s) => $e,
            AnySystem::CarFollowingDrag($s) => $e,
            AnySystem::Pendulum($s) => $e,
            AnySystem::LinearGaussian($s) => $e,
            AnySystem::TwoTanks($s) => $e,
        }
    };
}

impl System for AnySystem {
    fn state_dim(&self) -> usize {
        forward!(self, s => s.state_dim())
    }
    fn action_dim(&self) -> usize {
        forward!(self, s => s.action_dim())
    }
    fn noise_dim(&self) -> usize {
        forward!(self, s => s.noise_dim())
    }
    fn action_bounds(&self) -> &ActionBounds {
        forward!(self, s => s.action_bounds())
    }
    #[inline]
    fn step<D: Real>(&self, st: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        forward!(self, s => s.step(st, a, xi, next))
    }
    #[inline]
    fn reward<D: Real>(&self, st: &[D], a: &[D]) -> D {
        forward!(self, s => s.reward(st, a))
    }
    #[inline]
    fn constraint<D: Real>(&self, st: &[D]) -> D {
        forward!(self, s => s.constraint(st))
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        forward!(self, s => s.sample_noise(rng, xi))
    }
    fn noise_covariance(&self) -> Option<Vec<f64>> {
        forward!(self, s => s.noise_covariance())
    }
}
