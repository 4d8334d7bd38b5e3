//! The number type plants are written in.

use num_dual::DualNum;

/// A scalar a [`System`](crate::System) can be evaluated on: `f64` itself, or
/// any of num-dual's dual numbers over `f64`.
///
/// Writing a plant generic over `D: Real` is what lets ccrl take exact
/// derivatives of it; `f64` constants mix with `D` directly (`x * 0.1`).
pub trait Real: DualNum<Primitive = f64> + Copy + Send + Sync {}

impl<T: DualNum<Primitive = f64> + Copy + Send + Sync> Real for T {}
