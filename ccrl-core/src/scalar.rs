//! The number types networks can run in.
//!
//! Plants, optimisers and gradient checks always work in `f64`. The dense
//! products of the networks may run in `f32`, which doubles the SIMD width
//! and halves memory traffic; master weights stay `f64` and the rollout
//! converts at the boundary.

use crate::activation::Activation;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};
use std::iter::Sum;
use std::ops::{Add, AddAssign, Mul, MulAssign};

/// Precision of the networks' batched passes in a rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Precision {
    /// Double precision throughout.
    #[default]
    F64,
    /// Single-precision products and activations; `f64` plant, adjoint
    /// states, master weights and gradient reduction.
    F32,
}

/// A scalar the batched network passes run in: `f32` or `f64`.
pub trait NetScalar:
    Copy
    + Send
    + Sync
    + Default
    + PartialEq
    + PartialOrd
    + std::fmt::Debug
    + 'static
    + Add<Output = Self>
    + Mul<Output = Self>
    + AddAssign
    + MulAssign
    + Sum
{
    /// Converts from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    /// `act(self)`.
    fn activate(self, act: Activation) -> Self;
    /// `act'` written in terms of the output `self = act(x)`.
    fn slope_from_output(self, act: Activation) -> Self;
    /// `dst = lhs rhs` (or `dst += lhs rhs` when `accumulate`), on one thread.
    fn gemm(dst: MatMut<'_, Self>, accumulate: bool, lhs: MatRef<'_, Self>, rhs: MatRef<'_, Self>);
}

macro_rules! net_scalar {
    ($t:ty) => {
        impl NetScalar for $t {
            #[inline]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn activate(self, act: Activation) -> Self {
                match act {
                    Activation::Relu => self.max(0.0),
                    Activation::Tanh => self.tanh(),
                }
            }
            #[inline]
            fn slope_from_output(self, act: Activation) -> Self {
                match act {
                    Activation::Relu => {
                        if self > 0.0 {
                            1.0
                        } else {
                            0.0
                        }
                    }
                    Activation::Tanh => 1.0 - self * self,
                }
            }
            #[inline]
            fn gemm(dst: MatMut<'_, Self>, accumulate: bool, lhs: MatRef<'_, Self>, rhs: MatRef<'_, Self>) {
                let accum = if accumulate { Accum::Add } else { Accum::Replace };
                let cols = dst.ncols();
                $crate::product_meter::metered(cols, accumulate, lhs, rhs, || {
                    matmul(dst, accum, lhs, rhs, 1.0, Par::Seq)
                });
            }
        }
    };
}

net_scalar!(f32);
net_scalar!(f64);
