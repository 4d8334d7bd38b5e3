//! What a method makes of a rollout: its measurements of each chunk, and
//! the cotangents that drive the adjoint pass.
//!
//! A head of the reverse pass differentiates
//!
//! ```text
//! L = sum_{t<N} sum_i rho_t r(s_t, a_t) + beta sum_{counted (t, i)} c(h(s_t)) + V(s_N, a_N)
//! ```
//!
//! where the method supplies `rho_t = dL/dr_t` ([`Objective::reward_cotangent`]),
//! `beta` ([`Objective::constraint_scale`]), which steps count
//! ([`Objective::counts_constraint`]), the slope `c'(h)`
//! ([`Objective::constraint_cotangent`]) and the terminal cotangents
//! `dV/ds_N`, `dV/da_N` ([`Objective::terminal`]). The engine supplies the
//! plant's and the actor's derivatives.

use super::trajectories::Trajectories;

/// A method's view of a rollout. Everything per chunk lives in its
/// [`Objective::Chunk`], kept beside the chunk's workspace between the
/// forward and the reverse phase (and recomputed with it).
pub trait Objective: Sync {
    /// What the method keeps per chunk: its measurements, its networks'
    /// tapes and scratch.
    type Chunk: Send;
    /// What the forward phase measured over all chunks.
    type Totals;
    /// What one reverse pass differentiates.
    type Head: Sync;

    /// A chunk state for `cap` trajectories.
    fn new_chunk(&self, cap: usize) -> Self::Chunk;
    /// Whether a chunk state made earlier still fits this objective (its
    /// networks' shapes); otherwise every workspace is made anew.
    fn fits(&self, chunk: &Self::Chunk) -> bool;
    /// About the bytes of one chunk state, for the memory check.
    fn chunk_bytes(&self, cap: usize) -> f64;

    /// Measures a chunk's trajectories right after they are simulated.
    fn measure(&self, paths: &Trajectories, chunk: &mut Self::Chunk);
    /// Totals before the first chunk.
    fn totals(&self) -> Self::Totals;
    /// Adds one chunk's measurements; called in chunk order, so the sums
    /// do not depend on the thread count.
    fn accumulate(&self, totals: &mut Self::Totals, paths: &Trajectories, chunk: &Self::Chunk);

    /// `dL/dr_t`, the same for every trajectory, or `None` when the head
    /// does not differentiate the rewards.
    fn reward_cotangent(&self, head: &Self::Head, t: usize) -> Option<f64>;
    /// The head's weight `beta` on the constraint cost; when it is zero for
    /// every head, no constraint derivative is taken.
    fn constraint_scale(&self, head: &Self::Head) -> f64;
    /// Whether trajectory `i`'s `h(s_t)`, `t = 1..=N`, enters the cost.
    fn counts_constraint(&self, chunk: &Self::Chunk, i: usize, t: usize) -> bool;
    /// The cost's slope `c'(h)` at a counted step's `h(s_t)`.
    fn constraint_cotangent(&self, h: f64) -> f64;
    /// The terminal cotangents `dV/ds_N` (into `lam`, `rows x n`) and
    /// `dV/da_N` (into `g`, `rows x m`), both column-major, for `head`.
    fn terminal(
        &self,
        chunk: &mut Self::Chunk,
        paths: &Trajectories,
        head: &Self::Head,
        lam: &mut [f64],
        g: &mut [f64],
    );
}
