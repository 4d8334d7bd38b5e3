//! The plain-`f64` face of a plant, for model-free methods.
//!
//! A [`Simulator`] can be stepped and sampled but offers no way to take
//! derivatives: code generic over `Simulator` cannot reach the dual-number
//! evaluations of a [`System`], so a model-free method written against it
//! uses no model gradients by construction.

use crate::bounds::ActionBounds;
use crate::rng::StreamRng;
use crate::System;

/// A plant seen as a black-box simulator on `f64`.
pub trait Simulator: Send + Sync {
    /// Dimension of the state.
    fn state_dim(&self) -> usize;
    /// Dimension of the action.
    fn action_dim(&self) -> usize;
    /// Dimension of the noise.
    fn noise_dim(&self) -> usize;
    /// The action box.
    fn action_bounds(&self) -> &ActionBounds;
    /// `next = f(s, a, xi)`.
    fn simulate(&self, s: &[f64], a: &[f64], xi: &[f64], next: &mut [f64]);
    /// `r(s, a)`.
    fn reward_of(&self, s: &[f64], a: &[f64]) -> f64;
    /// `h(s)`.
    fn constraint_of(&self, s: &[f64]) -> f64;
    /// One noise draw.
    fn draw_noise(&self, rng: &mut StreamRng, xi: &mut [f64]);
}

impl<S: System> Simulator for S {
    fn state_dim(&self) -> usize {
        System::state_dim(self)
    }
    fn action_dim(&self) -> usize {
        System::action_dim(self)
    }
    fn noise_dim(&self) -> usize {
        System::noise_dim(self)
    }
    fn action_bounds(&self) -> &ActionBounds {
        System::action_bounds(self)
    }
    fn simulate(&self, s: &[f64], a: &[f64], xi: &[f64], next: &mut [f64]) {
        self.step(s, a, xi, next)
    }
    fn reward_of(&self, s: &[f64], a: &[f64]) -> f64 {
        self.reward(s, a)
    }
    fn constraint_of(&self, s: &[f64]) -> f64 {
        self.constraint(s)
    }
    fn draw_noise(&self, rng: &mut StreamRng, xi: &mut [f64]) {
        self.sample_noise(rng, xi)
    }
}
