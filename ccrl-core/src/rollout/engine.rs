//! The engine: the forward phase over every chunk, the method's decision,
//! then the reverse phase, with every sum taken in chunk order.

use super::actor::Acting;
use super::adjoint::Inputs;
use super::forward::simulate;
use super::objective::Objective;
use super::settings::RolloutSettings;
use super::storage::{pool_width, Storage};
use super::workspace::{Workspace, Workspaces};
use crate::initial::InitialDistribution;
use crate::phase_meter::{self, Phase};
use crate::policy::Actor;
use crate::rng::{stream, Purpose};
use crate::scalar::{NetScalar, Precision};
use crate::{Error, Result, System};
use rayon::prelude::*;

/// The rollout engine for one system, initial distribution and settings,
/// for a method whose chunk state is `C` ([`Objective::Chunk`]).
///
/// It keeps one workspace per chunk between the forward and the reverse
/// phase, and between calls, so repeated runs allocate almost nothing; the
/// actor's stored activations take about `8 M (N + 1) (sum of widths)`
/// bytes in f64 ([`Rollout::workspace_bytes`]), less the first hidden
/// layer's when the reverse pass recomputes it
/// ([`crate::mlp::Mlp::recomputes_first_layer`]). When that does not fit, it keeps
/// one workspace per thread and recomputes each chunk's forward pass in
/// the reverse phase ([`Storage`]), with the same results.
pub struct Rollout<'a, S: System, C> {
    system: &'a S,
    initial: &'a InitialDistribution,
    settings: RolloutSettings,
    storage: Storage,
    double: Workspaces<f64, C>,
    single: Workspaces<f32, C>,
}

/// How many of a run's trajectories stayed safe (`h(s_t) < 0`) for all
/// `t = 1..N`: a count, so that nothing a run keeps grows with `M`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafeCount {
    /// Trajectories simulated (`M`).
    pub trajectories: usize,
    /// Of those, the ones that stayed safe.
    pub safe: usize,
}

/// What a run measured and computed.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutRun<Totals> {
    /// How many trajectories stayed safe.
    pub safety: SafeCount,
    /// The method's measurements, summed in chunk order.
    pub totals: Totals,
    /// The actor's gradient of every head, in the order asked for.
    pub gradients: Vec<Vec<f64>>,
}

/// What one phase of one run reads.
struct Pass<'r, S, O> {
    system: &'r S,
    initial: &'r InitialDistribution,
    settings: &'r RolloutSettings,
    actor: &'r Actor,
    objective: &'r O,
    seed: u64,
    iteration: u64,
}

impl<'a, S: System, C: Send> Rollout<'a, S, C> {
    /// An engine; fails when the settings or the initial distribution do not
    /// fit the system.
    pub fn new(system: &'a S, initial: &'a InitialDistribution, settings: RolloutSettings) -> Result<Self> {
        settings.validate()?;
        initial.validate(system.state_dim())?;
        let (double, single) = (Workspaces::default(), Workspaces::default());
        Ok(Self { system, initial, settings, storage: Storage::Auto, double, single })
    }

    /// The settings.
    pub fn settings(&self) -> &RolloutSettings {
        &self.settings
    }

    /// Chooses how the workspaces are kept ([`Storage`]); the results are
    /// the same bit for bit.
    pub fn set_storage(&mut self, storage: Storage) {
        self.storage = storage;
    }

    /// About the bytes the workspaces of a run with `actor` and `objective`
    /// take when every chunk's is kept: they grow with `M N`.
    pub fn workspace_bytes<O: Objective<Chunk = C>>(&self, actor: &Actor, objective: &O) -> f64 {
        self.settings.chunks() as f64 * self.chunk_bytes(actor, objective)
    }

    /// About the bytes of one chunk's workspace (the same in either form).
    fn chunk_bytes<O: Objective<Chunk = C>>(&self, actor: &Actor, objective: &O) -> f64 {
        match self.settings.precision {
            Precision::F64 => Workspace::<f64, C>::bytes(self.system, &self.settings, actor, objective),
            Precision::F32 => Workspace::<f32, C>::bytes(self.system, &self.settings, actor, objective),
        }
    }

    /// Whether the reverse phase recomputes each chunk's forward pass
    /// ([`Storage::recomputes`]).
    fn recomputes<O: Objective<Chunk = C>>(&self, actor: &Actor, objective: &O) -> Result<bool> {
        self.storage.recomputes(&self.settings, self.chunk_bytes(actor, objective))
    }

    /// Fails, naming the sizes to lower, when the workspaces do not fit in
    /// what the machine can give, in the form [`Storage`] chooses.
    pub fn check_memory<O: Objective<Chunk = C>>(&self, actor: &Actor, objective: &O) -> Result<()> {
        self.recomputes(actor, objective).map(|_| ())
    }

    /// Runs iteration `iteration` of seed `seed`: simulates every chunk and
    /// lets `objective` measure it; then computes the actor's gradient of
    /// each head `decide` picks from what was measured (the safe count and
    /// the totals).
    pub fn run<O: Objective<Chunk = C>>(
        &mut self,
        actor: &Actor,
        objective: &O,
        seed: u64,
        iteration: u64,
        decide: impl FnOnce(SafeCount, &O::Totals) -> Vec<O::Head>,
    ) -> Result<RolloutRun<O::Totals>> {
        Error::check_dim("actor input", self.system.state_dim(), actor.net.input_dim())?;
        Error::check_dim("actor output", self.system.action_dim(), actor.net.output_dim())?;
        let recompute = self.recomputes(actor, objective)?;
        let width = if recompute { pool_width(&self.settings) } else { self.settings.chunks() };
        let (system, initial, settings) = (self.system, self.initial, &self.settings);
        let pass = Pass { system, initial, settings, actor, objective, seed, iteration };
        Ok(match settings.precision {
            Precision::F64 => pass.run(&mut self.double, width, recompute, decide),
            Precision::F32 => pass.run(&mut self.single, width, recompute, decide),
        })
    }
}

impl<S: System, O: Objective> Pass<'_, S, O> {
    /// Both phases in workspaces of number type `T`.
    fn run<T: NetScalar>(
        &self,
        spaces: &mut Workspaces<T, O::Chunk>,
        width: usize,
        recompute: bool,
        decide: impl FnOnce(SafeCount, &O::Totals) -> Vec<O::Head>,
    ) -> RolloutRun<O::Totals> {
        spaces.prepare(self.system, self.settings, self.actor, self.objective, width);
        let (safety, totals) = self.forward_phase(spaces);
        let heads = decide(safety, &totals);
        let gradients = self.reverse_phase(spaces, recompute, &heads);
        RolloutRun { safety, totals, gradients }
    }

    /// The chunks in batches of at most `width`, in chunk order:
    /// `(first chunk, chunks in the batch)`.
    fn batches(&self, width: usize) -> impl Iterator<Item = (usize, usize)> {
        let chunks = self.settings.chunks();
        (0..chunks).step_by(width).map(move |start| (start, (chunks - start).min(width)))
    }

    /// Simulates chunk `c` from its own stream and lets the objective
    /// measure it; `streamed` says whether the actor's tapes are read back
    /// only after every chunk's forward pass ([`Acting::streamed`]).
    fn forward<T: NetScalar>(&self, ws: &mut Workspace<T, O::Chunk>, c: usize, streamed: bool) {
        ws.actor.load(self.actor);
        let mut rng = stream(self.seed, Purpose::Train, self.iteration, c as u64);
        let mut policy = Acting { actor: self.actor, passes: &mut ws.actor, streamed };
        simulate(self.system, self.initial, &mut rng, self.settings.rows(c), &mut policy, &mut ws.paths);
        self.objective.measure(&ws.paths, &mut ws.method);
    }

    /// Every chunk forward; the safe count, and the totals in chunk order.
    fn forward_phase<T: NetScalar>(&self, spaces: &mut Workspaces<T, O::Chunk>) -> (SafeCount, O::Totals) {
        let mut safety = SafeCount { trajectories: self.settings.trajectories, safe: 0 };
        let mut totals = self.objective.totals();
        for (start, len) in self.batches(spaces.chunks.len()) {
            let batch = &mut spaces.chunks[..len];
            let parallel = phase_meter::span(Phase::Parallel);
            batch.par_iter_mut().enumerate().for_each(|(j, ws)| self.forward(ws, start + j, true));
            drop(parallel);
            for ws in batch.iter() {
                safety.safe += ws.paths.safe().iter().filter(|s| **s).count();
                self.objective.accumulate(&mut totals, &ws.paths, &ws.method);
            }
        }
        (safety, totals)
    }

    /// Every chunk's adjoint pass for `heads`; their gradients summed in
    /// chunk order.
    fn reverse_phase<T: NetScalar>(
        &self,
        spaces: &mut Workspaces<T, O::Chunk>,
        recompute: bool,
        heads: &[O::Head],
    ) -> Vec<Vec<f64>> {
        let mut gradients = vec![vec![0.0; self.actor.net.num_params()]; heads.len()];
        if heads.is_empty() {
            return gradients;
        }
        for (start, len) in self.batches(spaces.chunks.len()) {
            let batch = &mut spaces.chunks[..len];
            let parallel = phase_meter::span(Phase::Parallel);
            batch.par_iter_mut().enumerate().for_each(|(j, ws)| {
                // The chunk's draws are keyed by its index, so the forward
                // pass done again is the one the totals saw.
                if recompute {
                    self.forward(ws, start + j, false);
                }
                let Workspace { paths, actor, adjoint, method } = ws;
                let (system, objective, actor_net) = (self.system, self.objective, self.actor);
                let inputs = Inputs { system, objective, heads, actor: actor_net, paths };
                adjoint.run(&inputs, actor, method);
            });
            drop(parallel);
            for ws in batch.iter() {
                for (acc, g) in gradients.iter_mut().zip(&ws.adjoint.grads) {
                    for (a, v) in acc.iter_mut().zip(g) {
                        *a += v.to_f64();
                    }
                }
            }
        }
        gradients
    }
}
