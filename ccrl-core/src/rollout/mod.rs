//! Batched rollouts with exact gradients through the dynamics.
//!
//! A [`Rollout`] simulates `M` trajectories of `N` steps under an
//! [`Actor`](crate::policy::Actor), in fixed-size chunks in parallel, and
//! back-propagates what a method makes of them to the actor's parameters
//! with the adjoint recursion (for `lam_t = dL/ds_t`):
//!
//! ```text
//! g_t   = dl_t/da + lam_{t+1} df/da            what the action at t is worth
//! lam_t = dl_t/ds + lam_{t+1} df/ds + g_t dpi/ds
//! grad += g_t dpi/dtheta
//! ```
//!
//! which costs one reverse pass instead of the `O(#params)` per step of the
//! forward-sensitivity form. The engine names no method: a method is an
//! [`Objective`], which measures each chunk's trajectories and supplies the
//! per-step cotangents `dl_t/dr_t` and `dl_t/dh(s_t)` and the terminal
//! ones at `(s_N, a_N)`. (CCAC's smoothed cost and critic target live in
//! `ccrl-algos`.)
//!
//! The parts, one per file:
//!
//! - `settings`: the sizes ([`RolloutSettings`]);
//! - `trajectories`: one chunk's states, actions, noise, rewards and
//!   constraint values ([`Trajectories`]);
//! - `forward`: the chunked forward pass ([`simulate`]), shared with
//!   model-free methods through their own [`StepPolicy`];
//! - `actor`: the deterministic actor's batched passes, in f64 or f32;
//! - `objective`: what a method supplies ([`Objective`]);
//! - `adjoint`: the reverse pass over one chunk;
//! - `storage`: stored or recomputed forward passes, and the memory check
//!   ([`Storage`]);
//! - `workspace`: one chunk's buffers, reused across runs;
//! - `engine`: the phases and their sums ([`Rollout`], [`RolloutRun`], [`SafeCount`]).
//!
//! Chunk `c` of iteration `k` draws its initial states and noise from
//! stream `(seed, Train, k, c)` and chunk results are summed in chunk
//! order, so a seed gives bit-identical results on any number of threads,
//! and a recomputed forward pass is the stored one.

mod actor;
mod adjoint;
mod engine;
mod forward;
mod objective;
mod settings;
mod storage;
mod trajectories;
mod workspace;

pub use engine::{Rollout, RolloutRun, SafeCount};
pub use forward::{simulate, StepPolicy};
pub use objective::Objective;
pub use settings::RolloutSettings;
pub use storage::Storage;
pub use trajectories::Trajectories;
