//! The deterministic actor's batched passes in the rollout's number type:
//! the forward pass that acts at every step, and the reverse pass that
//! pulls an action cotangent back to the weights and the state.

use super::forward::StepPolicy;
use crate::elementwise::layer_pass;
use crate::mlp::{MlpScratch, MlpTape};
use crate::phase_meter::{self, Phase};
use crate::policy::Actor;
use crate::rng::StreamRng;
use crate::scalar::NetScalar;
use faer::MatRef;

/// The actor's weights, inputs and tapes for one chunk, in number type `T`.
pub(super) struct ActorPasses<T> {
    cap: usize,
    n: usize,
    params: Vec<T>,
    /// `s_0 .. s_N` as the network saw them (`T`), for its reverse pass.
    inputs: Vec<T>,
    tapes: Vec<MlpTape<T>>,
    scratch: MlpScratch<T>,
    /// The action cotangent through the squash.
    cotangent: Vec<T>,
    dx: Vec<T>,
}

impl<T: NetScalar> ActorPasses<T> {
    /// Room for `cap` trajectories of `horizon` steps, in lean tapes
    /// ([`Mlp::new_lean_tape`]) where the network allows: their passes
    /// run on the live units alone, whether the tapes are kept from the
    /// forward to the reverse phase or recomputed just before it.
    ///
    /// [`Mlp::new_lean_tape`]: crate::mlp::Mlp::new_lean_tape
    pub(super) fn new(actor: &Actor, cap: usize, horizon: usize) -> Self {
        let (n, m) = (actor.net.input_dim(), actor.net.output_dim());
        let tape = |_| actor.net.new_lean_tape(cap);
        Self {
            cap,
            n,
            params: Vec::with_capacity(actor.net.num_params()),
            inputs: vec![T::default(); (horizon + 1) * cap * n],
            tapes: (0..=horizon).map(tape).collect(),
            scratch: actor.net.new_scratch(cap),
            cotangent: vec![T::default(); cap * m],
            dx: vec![T::default(); cap * n],
        }
    }

    /// About the bytes of [`ActorPasses::new`]'s inputs and tapes.
    pub(super) fn bytes(actor: &Actor, cap: usize, horizon: usize) -> f64 {
        let net_bytes = std::mem::size_of::<T>() as f64;
        let width = (actor.net.input_dim() + actor.net.tape_width(true)) as f64;
        net_bytes * (horizon as f64 + 1.0) * cap as f64 * width
    }

    /// Takes the actor's current weights, in `T`. The weights change only
    /// here, so the scratch may keep its cut weights until the next load.
    pub(super) fn load(&mut self, actor: &Actor) {
        self.params.clear();
        self.params.extend(actor.net.params().iter().map(|&p| T::from_f64(p)));
        self.scratch.new_weights();
    }

    /// The squashed actions at step `t`'s states; the tape is written with
    /// streaming stores when `streamed`.
    fn forward(&mut self, actor: &Actor, t: usize, streamed: bool, states: &[f64], rows: usize, actions: &mut [f64]) {
        let _span = phase_meter::span(Phase::Network);
        let n = self.n;
        let inputs = &mut self.inputs[t * self.cap * n..][..rows * n];
        layer_pass(
            #[inline(always)]
            || inputs.iter_mut().zip(states).for_each(|(dst, src)| *dst = T::from_f64(*src)),
        );
        let x = MatRef::from_column_major_slice(inputs, rows, n);
        if streamed {
            actor.net.forward_streamed(&self.params, x, &mut self.tapes[t], &mut self.scratch);
        } else {
            actor.net.forward_kept(&self.params, x, &mut self.tapes[t], &mut self.scratch);
        }
        actor.squash_outputs(&self.tapes[t], actions);
    }

    /// Pulls the action cotangent `g` at step `t` (`rows x m`) through the
    /// squash and the actor: adds the weight gradient to `grad` and
    /// `g dpi/ds` to `lam` (`rows x n`).
    pub(super) fn pull_back(
        &mut self,
        actor: &Actor,
        (t, rows): (usize, usize),
        actions: &[f64],
        g: &[f64],
        grad: &mut [T],
        lam: &mut [f64],
    ) {
        let _span = phase_meter::span(Phase::Network);
        let n = self.n;
        let squash = actor.squash();
        let columns =
            self.cotangent[..g.len()].chunks_exact_mut(rows).zip(g.chunks_exact(rows).zip(actions.chunks_exact(rows)));
        layer_pass(
            #[inline(always)]
            || {
                for (k, (ct, (gc, ac))) in columns.enumerate() {
                    for (c, (gv, av)) in ct.iter_mut().zip(gc.iter().zip(ac)) {
                        *c = T::from_f64(gv * squash.derivative_from_output(k, *av));
                    }
                }
            },
        );
        let x = MatRef::from_column_major_slice(&self.inputs[t * self.cap * n..][..rows * n], rows, n);
        actor.net.backward_with(
            &self.params,
            x,
            &self.tapes[t],
            &self.cotangent[..g.len()],
            Some(grad),
            Some(&mut self.dx[..rows * n]),
            &mut self.scratch,
        );
        let dx = &self.dx[..rows * n];
        layer_pass(
            #[inline(always)]
            || lam.iter_mut().zip(dx).for_each(|(l, d)| *l += d.to_f64()),
        );
    }
}

/// The actor acting through its passes: the [`StepPolicy`] of a rollout.
pub(super) struct Acting<'a, T> {
    pub(super) actor: &'a Actor,
    pub(super) passes: &'a mut ActorPasses<T>,
    /// Whether the tapes are read back only after every chunk has run
    /// forward (the stored form), long after they have left the caches:
    /// then they are written past the caches ([`Mlp::forward_streamed`]).
    /// A chunk recomputed just before its reverse pass keeps its tapes in
    /// cache instead.
    ///
    /// [`Mlp::forward_streamed`]: crate::mlp::Mlp::forward_streamed
    pub(super) streamed: bool,
}

impl<T: NetScalar> StepPolicy for Acting<'_, T> {
    fn act(&mut self, t: usize, states: &[f64], rows: usize, actions: &mut [f64], _rng: &mut StreamRng) {
        self.passes.forward(self.actor, t, self.streamed, states, rows, actions);
    }
}
