//! One chunk's workspace, allocated once and reused across runs, and the
//! set of them a rollout keeps.

use super::actor::ActorPasses;
use super::adjoint::Adjoint;
use super::objective::Objective;
use super::settings::RolloutSettings;
use super::trajectories::Trajectories;
use crate::policy::Actor;
use crate::scalar::NetScalar;
use crate::System;
use rayon::prelude::*;

/// Everything one chunk needs from its forward to its reverse pass: its
/// trajectories, the actor's tapes, the adjoint's buffers and the
/// method's chunk state `C`.
pub(super) struct Workspace<T, C> {
    pub(super) paths: Trajectories,
    pub(super) actor: ActorPasses<T>,
    pub(super) adjoint: Adjoint<T>,
    pub(super) method: C,
}

impl<T: NetScalar, C> Workspace<T, C> {
    fn new<S: System, O: Objective<Chunk = C>>(
        system: &S,
        settings: &RolloutSettings,
        actor: &Actor,
        objective: &O,
    ) -> Self {
        let (cap, horizon) = (settings.chunk_size, settings.horizon);
        Self {
            paths: Trajectories::for_system(system, horizon, cap),
            actor: ActorPasses::new(actor, cap, horizon),
            adjoint: Adjoint::new(system, actor, cap),
            method: objective.new_chunk(cap),
        }
    }

    /// About the bytes of one workspace: what grows with the chunk and
    /// the horizon, the same in the stored and the recomputed form.
    pub(super) fn bytes<S: System, O: Objective>(
        system: &S,
        settings: &RolloutSettings,
        actor: &Actor,
        objective: &O,
    ) -> f64 {
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        let (cap, horizon) = (settings.chunk_size, settings.horizon);
        Trajectories::bytes((n, m, q), horizon, cap)
            + ActorPasses::<T>::bytes(actor, cap, horizon)
            + objective.chunk_bytes(cap)
    }
}

/// The workspaces of one number type (one per chunk, or a pool of one per
/// thread), and the actor shape they were made for.
pub(super) struct Workspaces<T, C> {
    pub(super) chunks: Vec<Workspace<T, C>>,
    shape: Vec<usize>,
}

impl<T, C> Default for Workspaces<T, C> {
    fn default() -> Self {
        Self { chunks: Vec::new(), shape: Vec::new() }
    }
}

impl<T: NetScalar, C: Send> Workspaces<T, C> {
    /// Makes `width` workspaces that fit `actor` and `objective`, reusing
    /// the current ones when they do. A workspace is the same whether it
    /// is kept from the forward to the reverse phase (the stored form) or
    /// reused for every chunk in turn.
    pub(super) fn prepare<S: System, O: Objective<Chunk = C>>(
        &mut self,
        system: &S,
        settings: &RolloutSettings,
        actor: &Actor,
        objective: &O,
        width: usize,
    ) {
        let fits = self.chunks.len() == width
            && self.shape == actor.net.sizes()
            && self.chunks.iter().all(|ws| objective.fits(&ws.method));
        if !fits {
            self.chunks =
                (0..width).into_par_iter().map(|_| Workspace::new(system, settings, actor, objective)).collect();
            self.shape = actor.net.sizes().to_vec();
        }
    }
}
