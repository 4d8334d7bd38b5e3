//! Plants an experiment file can name: a [`System`] together with the
//! parameter type that a file gives it, so that a front end can read
//! `Room((volume: 40.0))` and build the plant without knowing its type in
//! advance.

use crate::{Result, System};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::fmt::Debug;

/// A [`System`] built from parameters that serde reads and writes.
///
/// Every shipped plant implements it, and so does a user's plant that is to
/// run under the command-line tool: register it under a name and
/// experiment files can choose it.
///
/// ```
/// use ccrl_core::bounds::ActionBounds;
/// use ccrl_core::{Plant, Real, Result, System};
/// use rand::Rng;
/// use serde::{Deserialize, Serialize};
///
/// #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
/// #[serde(default)]
/// struct DriftParams { rate: f64 }
///
/// #[derive(Debug, Clone)]
/// struct Drift { rate: f64, bounds: ActionBounds }
///
/// impl System for Drift {
///     fn state_dim(&self) -> usize { 1 }
///     fn action_dim(&self) -> usize { 1 }
///     fn noise_dim(&self) -> usize { 1 }
///     fn action_bounds(&self) -> &ActionBounds { &self.bounds }
///     fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
///         next[0] = s[0] + a[0] + xi[0] + self.rate;
///     }
///     fn reward<D: Real>(&self, s: &[D], _a: &[D]) -> D { -s[0] * s[0] }
///     fn constraint<D: Real>(&self, s: &[D]) -> D { s[0] - 1.0 }
///     fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
///         xi[0] = 0.01 * ccrl_core::noise::standard_normal(rng);
///     }
/// }
///
/// impl Plant for Drift {
///     type Params = DriftParams;
///     fn from_params(p: &DriftParams) -> Result<Self> {
///         let bounds = ActionBounds::new(vec![-1.0], vec![1.0])?;
///         Ok(Drift { rate: p.rate, bounds })
///     }
/// }
///
/// let plant = Drift::from_params(&DriftParams { rate: 0.1 }).unwrap();
/// assert_eq!(plant.state_dim(), 1);
/// ```
pub trait Plant: System + Clone + Debug + 'static {
    /// The parameters an experiment file gives the plant. With
    /// `#[serde(default)]` on the type, a file may write `Name(())`.
    type Params: Serialize + DeserializeOwned + Clone + Debug + PartialEq + Send + Sync + 'static;

    /// Builds the plant, checking the parameters; errors name the field.
    fn from_params(params: &Self::Params) -> Result<Self>;
}
