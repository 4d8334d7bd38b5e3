//! The trait a plant implements.

use crate::bounds::ActionBounds;
use crate::Real;
use rand::Rng;

/// A discrete-time stochastic plant `s' = f(s, a, xi)` with reward `r(s, a)`
/// and constraint function `h(s)`, safe where `h(s) < 0`.
///
/// `step`, `reward` and `constraint` are written once, generic over
/// [`Real`]; ccrl evaluates them on `f64` to simulate and on dual numbers to
/// obtain exact Jacobians ([`crate::jacobian`]), so no derivative is written
/// by hand. Write them with smooth operations: a `max`, `if` or clamp on a
/// state kills or breaks the derivative there.
///
/// # Example
/// ```
/// use ccrl_core::{bounds::ActionBounds, Real, System};
/// use rand::Rng;
///
/// /// A damped point mass pushed by a force, with noisy velocity.
/// struct PointMass { bounds: ActionBounds }
///
/// impl System for PointMass {
///     fn state_dim(&self) -> usize { 2 }
///     fn action_dim(&self) -> usize { 1 }
///     fn noise_dim(&self) -> usize { 1 }
///     fn action_bounds(&self) -> &ActionBounds { &self.bounds }
///     fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
///         next[0] = s[0] + s[1] * 0.1;
///         next[1] = s[1] * 0.95 + a[0] * 0.1 + xi[0] * 0.01;
///     }
///     fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
///         -(s[0] * s[0]) - a[0] * a[0] * 0.01
///     }
///     fn constraint<D: Real>(&self, s: &[D]) -> D { s[1] - 1.0 }
///     fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
///         xi[0] = ccrl_core::noise::standard_normal(rng);
///     }
/// }
/// let plant = PointMass { bounds: ActionBounds::new(vec![-1.0], vec![1.0]).unwrap() };
/// let mut next = [0.0f64; 2];
/// plant.step(&[1.0, 0.0], &[0.5], &[0.0], &mut next);
/// assert!((next[1] - 0.05).abs() < 1e-12);
/// ```
pub trait System: Send + Sync {
    /// Dimension of the state `s`.
    fn state_dim(&self) -> usize;
    /// Dimension of the action `a`.
    fn action_dim(&self) -> usize;
    /// Dimension of the noise `xi`.
    fn noise_dim(&self) -> usize;
    /// Box the action must stay in; policies squash their output into it.
    fn action_bounds(&self) -> &ActionBounds;
    /// Writes `f(s, a, xi)` into `next` (length [`System::state_dim`]).
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]);
    /// The one-step reward `r(s, a)`.
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D;
    /// The constraint function `h(s)`; the state is safe where it is `< 0`.
    fn constraint<D: Real>(&self, s: &[D]) -> D;
    /// Draws one noise sample `xi ~ p(xi)` into `xi` (length [`System::noise_dim`]).
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]);

    /// Covariance of `xi` (`q x q`, row-major), if known in closed form.
    ///
    /// Online controllers propagate it through the linearised dynamics to
    /// tighten the constraint. Without it they estimate it once from
    /// [`System::sample_noise`] draws. Noise is assumed zero-mean.
    fn noise_covariance(&self) -> Option<Vec<f64>> {
        None
    }

    /// The density [`System::sample_noise`] draws from, if it is known:
    /// independent components, each a standard normal or a truncated one.
    ///
    /// Importance sampling ([`crate::certify::importance`]) needs it to
    /// weight its samples; without it that estimator refuses the plant.
    fn noise_density(&self) -> Option<crate::noise_density::NoiseDensity> {
        None
    }

    /// Which of `step`, `reward` and `constraint` are affine in all their
    /// inputs (none, unless the plant says so).
    ///
    /// The rollout then takes those derivatives once instead of at every
    /// step of every trajectory ([`crate::affine`]). Declare only what holds
    /// everywhere: a wrong promise gives wrong gradients, and `ccrl-cli
    /// check` reports it.
    fn affine(&self) -> crate::affine::AffineParts {
        crate::affine::AffineParts::NONE
    }
}
