//! The base of the online controllers (SMPC, the shield, and any new one).
//!
//! An online controller solves, at every step, a QP of fixed structure
//! whose numbers come from a stochastic tube ([`crate::tube`]) around a
//! nominal trajectory. The pieces every such controller shares live here,
//! one concept per module:
//!
//! - [`tightening`]: the one rule `z = Φ⁻¹(1 - delta / R)` and its one
//!   default risk split (`R` = the episode length);
//! - [`layout`]: where decisions, slacks, equalities, tightened rows and
//!   bound rows go;
//! - [`rows`]: the row builder, one walk that writes the sparsity pattern
//!   or the values, so they cannot disagree, with the tightened rows, the
//!   slack rows and the bound rows every controller has;
//! - [`soft_qp`]: the QP with its buffers and solver, and whether a
//!   solution relaxed a tightened row;
//! - [`controller`]: the plant, the tightening, the noise covariance and the
//!   step counters, with the accessors ([`OnlineController`]);
//! - [`batch`]: gathering and scattering the rows of a batch;
//! - [`dense_qp`] and [`active_set`]: the faster route, a dense
//!   Goldfarb–Idnani solve of the QP in its decisions and the slacks of
//!   the rows that must relax, exact, with Clarabel as the fallback
//!   (`solver: (method: ActiveSet)`), and the two vector kernels they and
//!   the condensing share.
//!
//! A controller on top of it writes one function that walks its QP with a
//! [`RowWriter`], one that builds the tube data the walk reads, and its
//! [`ccrl_core::policy::Policy`] impl; `docs/architecture.md` ("Adding
//! things") says how.

pub mod active_set;
pub mod batch;
pub mod controller;
pub mod dense_qp;
pub(crate) mod dense_vector;
pub mod layout;
pub mod rows;
pub mod soft_qp;
pub mod tightening;

pub use batch::RowBuffers;
pub use controller::{OnlineController, OnlineCore, StepReport};
pub use layout::Layout;
pub use rows::RowWriter;
pub use soft_qp::{SoftQp, SOFT_TOLERANCE};
pub use tightening::Tightening;
