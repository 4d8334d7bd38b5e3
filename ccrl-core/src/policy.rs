//! Actors, critics and the policy interface every controller implements.

use crate::bounds::ActionBounds;
use crate::mlp::{Mlp, MlpOneScratch, MlpTape};
use crate::phase_meter::{self, Phase};
use crate::scalar::NetScalar;
use crate::squash::TanhSquash;
use crate::{Error, Result};
use faer::MatRef;
use serde::{Deserialize, Serialize};

/// A deterministic state-feedback controller `a = pi(s)`.
///
/// Learned networks and online optimisers alike implement it, so the
/// evaluator treats every method the same way.
pub trait Policy: Send + Sync {
    /// Per-thread buffers for [`Policy::act_batch`].
    type Scratch: Send;

    /// State dimension the policy reads.
    fn state_dim(&self) -> usize;
    /// Action dimension the policy writes.
    fn action_dim(&self) -> usize;
    /// Buffers for batches of up to `capacity` states.
    fn scratch(&self, capacity: usize) -> Self::Scratch;
    /// Actions for a batch: `states` is `rows x state_dim`, `actions` is
    /// `rows x action_dim` column-major.
    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut Self::Scratch);

    /// Called before the first step of a new batch of `rows` episodes, so
    /// that controllers with memory (warm starts) forget the last batch.
    fn start_episodes(&self, _scratch: &mut Self::Scratch, _rows: usize) {}

    /// The action for one state `s` into `a`, as episode 0 of the scratch's
    /// batch. The default goes through [`Policy::act_batch`] with one row;
    /// policies with a faster single-state path override it.
    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut Self::Scratch) {
        let x = MatRef::from_column_major_slice(s, 1, s.len());
        self.act_batch(x, a, scratch);
    }
}

/// A deterministic policy network: an [`Mlp`] whose outputs are squashed
/// into the action bounds by `tanh`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Actor {
    /// The network from state to raw action.
    pub net: Mlp,
    /// The action box the output is squashed into.
    pub bounds: ActionBounds,
    #[serde(skip)]
    squash: Option<TanhSquash>,
}

/// Buffers of an [`Actor`] on batches.
#[derive(Debug, Clone)]
pub struct ActorScratch {
    tape: MlpTape,
    one: MlpOneScratch,
}

impl Actor {
    /// An actor with network `net` (input: state, output: one value per action).
    pub fn new(net: Mlp, bounds: ActionBounds) -> Result<Self> {
        Error::check_dim("actor output", bounds.dim(), net.output_dim())?;
        let squash = Some(TanhSquash::new(&bounds));
        Ok(Self { net, bounds, squash })
    }

    /// Rebuilds derived state after deserialisation and checks consistency.
    pub fn validate(mut self) -> Result<Self> {
        self.net.validate()?;
        Error::check_dim("actor output", self.bounds.dim(), self.net.output_dim())?;
        self.squash = Some(TanhSquash::new(&self.bounds));
        Ok(self)
    }

    /// The output squash.
    pub fn squash(&self) -> &TanhSquash {
        self.squash.as_ref().expect("actor built through new or validate")
    }

    /// Squashes the raw outputs in `tape` into `actions` (column-major).
    pub fn squash_outputs<T: NetScalar>(&self, tape: &MlpTape<T>, actions: &mut [f64]) {
        let _span = phase_meter::span(Phase::Elementwise);
        let rows = tape.rows();
        let squash = self.squash();
        for (k, (dst, raw)) in actions.chunks_exact_mut(rows).zip(tape.output().chunks_exact(rows)).enumerate() {
            for (a, z) in dst.iter_mut().zip(raw) {
                *a = squash.apply(k, z.to_f64());
            }
        }
    }

    /// The action for one state, without batching (low latency).
    pub fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut MlpOneScratch) {
        self.net.forward_one(s, a, scratch);
        let squash = self.squash();
        for (k, x) in a.iter_mut().enumerate() {
            *x = squash.apply(k, *x);
        }
    }
}

impl Policy for Actor {
    type Scratch = ActorScratch;

    fn state_dim(&self) -> usize {
        self.net.input_dim()
    }

    fn action_dim(&self) -> usize {
        self.net.output_dim()
    }

    fn scratch(&self, capacity: usize) -> ActorScratch {
        ActorScratch { tape: self.net.new_tape(capacity), one: self.net.new_one_scratch() }
    }

    fn act_one(&self, s: &[f64], a: &mut [f64], scratch: &mut ActorScratch) {
        Actor::act_one(self, s, a, &mut scratch.one);
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], scratch: &mut ActorScratch) {
        self.net.forward(states, &mut scratch.tape);
        self.squash_outputs(&scratch.tape, actions);
    }
}

/// A state-action value network `Q(s, a)`: an [`Mlp`] on the concatenation
/// `[s, a]` with one output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Critic {
    /// The network from `[s, a]` to the value.
    pub net: Mlp,
}

impl Critic {
    /// A critic with network `net`, which must have one output and
    /// `state_dim + action_dim` inputs.
    pub fn new(net: Mlp, state_dim: usize, action_dim: usize) -> Result<Self> {
        Error::check_dim("critic output", 1, net.output_dim())?;
        Error::check_dim("critic input", state_dim + action_dim, net.input_dim())?;
        Ok(Self { net })
    }
}
