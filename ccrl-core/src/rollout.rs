//! Batched rollouts with exact gradients through the dynamics.
//!
//! [`Rollout::run`] simulates `M` trajectories of `N` steps under an
//! [`Actor`], estimates the joint safe probability, the objective
//! `J_r = mean(sum_{t<N} gamma^t r_t + gamma^N Q(s_N, pi(s_N)))` and the
//! smoothed cost `J_c = mean(sum_{t<N} sigmoid(eta h(s_{t+1})))` (or of
//! the worst step only, [`ConstraintCost`]), and
//! back-propagates them to the actor's parameters with the adjoint
//! recursion (for `lam_t = dL/ds_t`):
//!
//! ```text
//! g_t   = dl_t/da + lam_{t+1} df/da            what the action at t is worth
//! lam_t = dl_t/ds + lam_{t+1} df/ds + g_t dpi/ds
//! grad += g_t dpi/dtheta
//! ```
//!
//! which costs one reverse pass instead of the `O(#params)` per step of the
//! forward-sensitivity form. It also returns the critic's semi-gradient on
//! the N-step target at `(s_0, a_0)`, or on the reward-to-go targets
//! `sum_{t<=k<N} gamma^(k-t) r_k + gamma^(N-t) Q(s_N, a_N)` at every
//! `stride`-th state along the trajectories ([`CriticStates`]).
//!
//! Trajectories are processed in fixed-size chunks in parallel; chunk `c`
//! of iteration `k` draws its initial states and noise from stream
//! `(seed, Train, k, c)` and chunk results are summed in chunk order, so a
//! seed gives bit-identical results on any number of threads.

use crate::initial::InitialDistribution;
use crate::jacobian::{JacobianWorkspace, LocalDerivatives};
use crate::mlp::{MlpScratch, MlpTape};
use crate::policy::{Actor, Critic};
use crate::rng::{stream, Purpose};
use crate::scalar::{NetScalar, Precision};
use crate::{Error, Result, System};
use faer::MatRef;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Sizes and constants of a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSettings {
    /// Trajectories `M`.
    pub trajectories: usize,
    /// Steps `N` (the chance constraint's horizon).
    pub horizon: usize,
    /// Trajectories per parallel chunk.
    pub chunk_size: usize,
    /// Discount factor `gamma`.
    pub gamma: f64,
    /// Sigmoid sharpness `eta` of the smoothed constraint cost.
    pub eta: f64,
    /// Number type of the actor's batched passes.
    pub precision: Precision,
    /// Where the critic is fitted.
    pub critic_states: CriticStates,
    /// How the smoothed cost counts a trajectory's steps near the boundary.
    pub cost: ConstraintCost,
}

/// The smoothed stand-in for a trajectory's failure indicator
/// `1[max_t h(s_t) >= 0]` in `J_c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ConstraintCost {
    /// `sum_{t=1..N} sigmoid(eta h(s_t))` (the CCAC paper): every step near
    /// the boundary counts, so a trajectory that stays close for many steps
    /// costs many times one that touches it once.
    #[default]
    EveryStep,
    /// `sigmoid(eta max_{t=1..N} h(s_t))`: only the trajectory's worst
    /// step counts, as in the joint chance constraint itself; the gradient
    /// flows through that step.
    WorstStep,
}

/// The states whose bootstrapped targets the critic is fitted to.
///
/// The actor's objective reads the critic at `s_N`, the end of the
/// rollout. Fitted only at the initial states, the critic there is an
/// extrapolation, and its errors enter the actor's gradient; fitting it
/// along the trajectories puts `s_N`'s neighbourhood in its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum CriticStates {
    /// `(s_0, a_0)` only, with the N-step target (the CCAC paper).
    #[default]
    Initial,
    /// `(s_t, a_t)` for `t = 0, k, 2k, ... < N`, each with its reward-to-go
    /// target.
    Every(usize),
}

impl CriticStates {
    /// The stride between fitted states (`N` or more: the initial state only).
    fn stride(self, horizon: usize) -> usize {
        match self {
            CriticStates::Initial => horizon,
            CriticStates::Every(k) => k,
        }
    }

    /// How many states per trajectory are fitted.
    fn count(self, horizon: usize) -> usize {
        horizon.div_ceil(self.stride(horizon))
    }
}

impl RolloutSettings {
    /// Checks ranges: positive sizes, `0 < gamma <= 1`, `eta > 0`.
    pub fn validate(&self) -> Result<()> {
        for (what, v) in
            [("trajectories", self.trajectories), ("horizon", self.horizon), ("chunk_size", self.chunk_size)]
        {
            if v == 0 {
                return Err(Error::invalid(what, "must be at least 1"));
            }
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(Error::invalid("gamma", format!("must lie in (0, 1], got {}", self.gamma)));
        }
        if !(self.eta > 0.0 && self.eta.is_finite()) {
            return Err(Error::invalid("eta", format!("must be positive, got {}", self.eta)));
        }
        if self.critic_states == CriticStates::Every(0) {
            return Err(Error::invalid("critic_states", "the stride of Every must be at least 1"));
        }
        Ok(())
    }

    fn chunks(&self) -> usize {
        self.trajectories.div_ceil(self.chunk_size)
    }
}

/// Which actor gradients a rollout computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GradientRequest {
    /// None: forward simulation and critic gradient only.
    None,
    /// The gradient of `reward * J_r + constraint * J_c`, in one reverse pass.
    Combined {
        /// Weight of `J_r`.
        reward: f64,
        /// Weight of `J_c`.
        constraint: f64,
    },
    /// `grad J_r` and `grad J_c` separately (two reverse passes).
    Separate,
}

/// Actor gradients as requested.
#[derive(Debug, Clone, PartialEq)]
pub enum ActorGradient {
    /// Nothing was requested.
    None,
    /// The gradient of the requested combination.
    Combined(Vec<f64>),
    /// Both gradients.
    Separate {
        /// `grad_theta J_r`.
        reward: Vec<f64>,
        /// `grad_theta J_c`.
        constraint: Vec<f64>,
    },
}

/// What one rollout measured and computed.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutOutcome {
    /// Trajectories that stayed safe (`h(s_t) < 0`) for all `t = 1..N`.
    pub safe_count: usize,
    /// Per trajectory, whether it stayed safe for all N steps.
    pub safe: Vec<bool>,
    /// Estimate of `J_r`.
    pub reward_objective: f64,
    /// Estimate of `J_c`.
    pub constraint_objective: f64,
    /// Requested actor gradients.
    pub actor_gradient: ActorGradient,
    /// Critic loss `mean(0.5 (Q(s_0, a_0) - target)^2)`.
    pub critic_loss: f64,
    /// Semi-gradient of the critic loss with respect to the critic's weights
    /// (the target held fixed).
    pub critic_gradient: Vec<f64>,
}

impl RolloutOutcome {
    /// The estimated joint safe probability `m / M`.
    pub fn safe_probability(&self) -> f64 {
        self.safe_count as f64 / self.safe.len() as f64
    }
}

/// One head of the reverse pass: the gradient of `alpha J_r + beta J_c`.
#[derive(Debug, Clone, Copy)]
struct Head {
    alpha: f64,
    beta: f64,
}

/// The rollout engine for one system, initial distribution and settings.
///
/// It keeps one workspace per chunk between the forward and the reverse
/// phase, and between calls, so repeated runs allocate almost nothing; the
/// actor's stored activations take about `8 M (N + 1) (sum of hidden
/// widths)` bytes ([`Rollout::workspace_bytes`]). When that does not fit,
/// it keeps one workspace per thread and recomputes each chunk's forward
/// pass in the reverse phase ([`Storage`]), with the same results.
pub struct Rollout<'a, S: System> {
    ctx: Context<'a, S>,
    storage: Storage,
    double: Workspaces<f64>,
    single: Workspaces<f32>,
}

/// How a rollout keeps what its reverse phase needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Storage {
    /// `Stored` when every chunk's workspace fits in the available memory,
    /// `Recompute` otherwise.
    #[default]
    Auto,
    /// Every chunk's workspace is kept from the forward to the reverse
    /// phase: memory grows with `M N`.
    Stored,
    /// One workspace per thread; the reverse phase runs each chunk's
    /// forward pass again from its own random stream. Memory no longer
    /// grows with `M`, and each forward pass is done twice.
    Recompute,
}

/// The workspaces of one precision (one per chunk, or a pool of one per
/// thread), and the network shapes they were made for.
struct Workspaces<T> {
    chunks: Vec<Workspace<T>>,
    shapes: (Vec<usize>, Vec<usize>),
}

impl<T> Default for Workspaces<T> {
    fn default() -> Self {
        Self { chunks: Vec::new(), shapes: (Vec::new(), Vec::new()) }
    }
}

/// What the forward phase measured, handed to the caller before it picks
/// which gradients to compute ([`Rollout::run_adaptive`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardSummary {
    /// Trajectories simulated.
    pub trajectories: usize,
    /// Trajectories safe for all N steps.
    pub safe_count: usize,
    /// Estimate of `J_r`.
    pub reward_objective: f64,
    /// Estimate of `J_c`.
    pub constraint_objective: f64,
}

impl ForwardSummary {
    /// The estimated joint safe probability `m / M`.
    pub fn safe_probability(&self) -> f64 {
        self.safe_count as f64 / self.trajectories as f64
    }
}

struct Context<'a, S: System> {
    system: &'a S,
    initial: &'a InitialDistribution,
    settings: RolloutSettings,
}

/// Everything one chunk needs, allocated once per worker and reused.
struct Workspace<T> {
    cap: usize,
    n: usize,
    m: usize,
    q: usize,
    states: Vec<f64>,
    actions: Vec<f64>,
    noise: Vec<f64>,
    states_t: Vec<T>,
    params_t: Vec<T>,
    tapes: Vec<MlpTape<T>>,
    actor_scratch: MlpScratch<T>,
    critic_in0: Vec<f64>,
    critic_in_n: Vec<f64>,
    critic_tape0: MlpTape,
    critic_tape_n: MlpTape,
    critic_scratch: MlpScratch,
    returns: Vec<f64>,
    /// Discounted return before each fitted state, `count x cap`.
    partial: Vec<f64>,
    costs: Vec<f64>,
    /// Each trajectory's largest `h(s_t)`, `t >= 1`, and its step.
    worst: Vec<(f64, usize)>,
    safe: Vec<bool>,
    lam: Vec<Vec<f64>>,
    g: Vec<Vec<f64>>,
    g_t: Vec<T>,
    dx: Vec<T>,
    dq: Vec<f64>,
    dout: Vec<f64>,
    jac: JacobianWorkspace,
    s: Vec<f64>,
    a: Vec<f64>,
    next: Vec<f64>,
    local: LocalDerivatives,
    hs: Vec<f64>,
    lam_new: Vec<f64>,
    rows: usize,
    reward_sum: f64,
    critic_loss_sum: f64,
    critic_grad: Vec<f64>,
    head_grads: Vec<Vec<T>>,
}

impl<T: NetScalar> Workspace<T> {
    fn new<S: System>(system: &S, actor: &Actor, critic: &Critic, cap: usize, settings: &RolloutSettings) -> Self {
        let horizon = settings.horizon;
        let fitted = cap * settings.critic_states.count(horizon);
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        Self {
            cap,
            n,
            m,
            q,
            states: vec![0.0; (horizon + 1) * cap * n],
            actions: vec![0.0; (horizon + 1) * cap * m],
            noise: vec![0.0; horizon * cap * q],
            states_t: vec![T::default(); (horizon + 1) * cap * n],
            params_t: Vec::with_capacity(actor.net.num_params()),
            tapes: (0..=horizon).map(|_| actor.net.new_tape(cap)).collect(),
            actor_scratch: actor.net.new_scratch(cap),
            critic_in0: vec![0.0; fitted * (n + m)],
            critic_in_n: vec![0.0; cap * (n + m)],
            critic_tape0: critic.net.new_tape(fitted),
            critic_tape_n: critic.net.new_tape(cap),
            critic_scratch: critic.net.new_scratch(fitted),
            returns: vec![0.0; cap],
            partial: vec![0.0; fitted],
            costs: vec![0.0; cap],
            worst: vec![(f64::NEG_INFINITY, 0); cap],
            safe: vec![true; cap],
            lam: vec![vec![0.0; cap * n]; 2],
            g: vec![vec![0.0; cap * m]; 2],
            g_t: vec![T::default(); cap * m],
            dx: vec![T::default(); cap * n],
            dq: vec![0.0; cap * (n + m)],
            dout: vec![0.0; fitted],
            jac: JacobianWorkspace::new(system),
            s: vec![0.0; n],
            a: vec![0.0; m],
            next: vec![0.0; n],
            local: JacobianWorkspace::new(system).new_local(),
            hs: vec![0.0; n],
            lam_new: vec![0.0; n],
            rows: 0,
            reward_sum: 0.0,
            critic_loss_sum: 0.0,
            critic_grad: vec![0.0; critic.net.num_params()],
            head_grads: vec![vec![T::default(); actor.net.num_params()]; 2],
        }
    }

    /// Offsets of time step `t` in the state, action and noise blocks.
    fn state_block(&self, t: usize) -> usize {
        t * self.cap * self.n
    }
    fn action_block(&self, t: usize) -> usize {
        t * self.cap * self.m
    }
    fn noise_block(&self, t: usize) -> usize {
        t * self.cap * self.q
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Copies row `i` of a column-major `rows x cols` block into `out`.
#[inline]
fn gather(block: &[f64], rows: usize, i: usize, out: &mut [f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        *o = block[i + j * rows];
    }
}

/// Writes `row` into row `i` of a column-major `rows x cols` block.
#[inline]
fn scatter(block: &mut [f64], rows: usize, i: usize, row: &[f64]) {
    for (j, v) in row.iter().enumerate() {
        block[i + j * rows] = *v;
    }
}

impl<'a, S: System> Rollout<'a, S> {
    /// An engine; fails when the settings or the initial distribution do not
    /// fit the system.
    pub fn new(system: &'a S, initial: &'a InitialDistribution, settings: RolloutSettings) -> Result<Self> {
        settings.validate()?;
        initial.validate(system.state_dim())?;
        Ok(Self {
            ctx: Context { system, initial, settings },
            storage: Storage::Auto,
            double: Workspaces::default(),
            single: Workspaces::default(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &RolloutSettings {
        &self.ctx.settings
    }

    /// About the bytes the workspaces of a run with networks of `actor`'s
    /// and `critic`'s shapes take: they are kept for every chunk between
    /// the forward and the reverse phase, so they grow with `M N`.
    pub fn workspace_bytes(&self, actor: &Actor, critic: &Critic) -> f64 {
        self.ctx.workspace_bytes(actor, critic)
    }

    /// Fails, naming the sizes to lower, when [`Rollout::workspace_bytes`]
    /// exceeds what the machine can give.
    pub fn check_memory(&self, actor: &Actor, critic: &Critic) -> Result<()> {
        self.ctx.check_memory(actor, critic, self.storage)
    }

    /// Chooses how the workspaces are kept ([`Storage`]); the results are
    /// the same bit for bit.
    pub fn set_storage(&mut self, storage: Storage) {
        self.storage = storage;
    }

    /// Runs iteration `iteration` of seed `seed`: simulates, estimates, and
    /// computes the requested gradients.
    pub fn run(
        &mut self,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        request: GradientRequest,
    ) -> Result<RolloutOutcome> {
        self.run_adaptive(actor, critic, seed, iteration, |_| request)
    }

    /// Like [`Rollout::run`], but the gradients to compute are chosen by
    /// `decide` after the forward phase, from what it measured (CCAC's
    /// penalty weight depends on this very rollout's safe probability).
    pub fn run_adaptive(
        &mut self,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        decide: impl FnOnce(&ForwardSummary) -> GradientRequest,
    ) -> Result<RolloutOutcome> {
        let (n, m) = (self.ctx.system.state_dim(), self.ctx.system.action_dim());
        Error::check_dim("actor input", n, actor.net.input_dim())?;
        Error::check_dim("actor output", m, actor.net.output_dim())?;
        Error::check_dim("critic input", n + m, critic.net.input_dim())?;
        Error::check_dim("critic output", 1, critic.net.output_dim())?;
        match self.ctx.settings.precision {
            Precision::F64 => self.ctx.run_in(&mut self.double, self.storage, actor, critic, seed, iteration, decide),
            Precision::F32 => self.ctx.run_in(&mut self.single, self.storage, actor, critic, seed, iteration, decide),
        }
    }
}

impl<S: System> Context<'_, S> {
    /// See [`Rollout::workspace_bytes`].
    fn workspace_bytes(&self, actor: &Actor, critic: &Critic) -> f64 {
        let st = &self.settings;
        let sys = self.system;
        let (n, m, q) = (sys.state_dim() as f64, sys.action_dim() as f64, sys.noise_dim() as f64);
        let (cap, big_n) = (st.chunk_size as f64, st.horizon as f64);
        let fitted = cap * st.critic_states.count(st.horizon) as f64;
        let width = |sizes: &[usize]| sizes.iter().sum::<usize>() as f64;
        let net_bytes = match st.precision {
            Precision::F64 => 8.0,
            Precision::F32 => 4.0,
        };
        let plain =
            (big_n + 1.0) * cap * (n + m) + big_n * cap * q + (fitted + cap) * (n + m + width(critic.net.sizes()));
        let actor_passes = (big_n + 1.0) * cap * (n + width(actor.net.sizes()));
        st.chunks() as f64 * (8.0 * plain + net_bytes * actor_passes)
    }

    /// See [`Rollout::check_memory`].
    fn check_memory(&self, actor: &Actor, critic: &Critic, storage: Storage) -> Result<()> {
        self.recomputes(actor, critic, storage).map(|_| ())
    }

    /// Whether the reverse phase recomputes each chunk's forward pass:
    /// `Auto` stores every chunk when that fits and recomputes otherwise.
    fn recomputes(&self, actor: &Actor, critic: &Critic, storage: Storage) -> Result<bool> {
        let stored = self.workspace_bytes(actor, critic);
        // Either way, every trajectory's safety flag is kept and returned.
        let flags = self.settings.trajectories as f64 * std::mem::size_of::<bool>() as f64;
        let fields = "trajectories (M), horizon (N) or chunk_size";
        let check_stored = || crate::memory::check_fits("rollout workspaces", stored + flags, fields);
        match storage {
            Storage::Stored => check_stored().map(|_| false),
            Storage::Recompute => self.check_pool(stored, flags, fields).map(|_| true),
            Storage::Auto => match check_stored() {
                Ok(()) => Ok(false),
                Err(_) => self.check_pool(stored, flags, fields).map(|_| true),
            },
        }
    }

    /// The memory check of a pool of [`Self::pool_width`] workspaces.
    fn check_pool(&self, stored: f64, flags: f64, fields: &str) -> Result<()> {
        let pool = stored / self.settings.chunks() as f64 * self.pool_width() as f64;
        crate::memory::check_fits("rollout workspaces (recomputed)", pool + flags, fields)
    }

    /// Workspaces kept when recomputing: one chunk per thread at a time.
    fn pool_width(&self) -> usize {
        rayon::current_num_threads().clamp(1, self.settings.chunks())
    }

    /// Makes `spaces` hold one workspace per chunk, or a pool of one per
    /// thread when the forward passes are recomputed; says which.
    fn prepare<T: NetScalar>(
        &self,
        spaces: &mut Workspaces<T>,
        actor: &Actor,
        critic: &Critic,
        storage: Storage,
    ) -> Result<bool> {
        let recompute = self.recomputes(actor, critic, storage)?;
        let width = if recompute { self.pool_width() } else { self.settings.chunks() };
        let shapes = (actor.net.sizes().to_vec(), critic.net.sizes().to_vec());
        if spaces.chunks.len() != width || spaces.shapes != shapes {
            spaces.chunks = (0..width)
                .into_par_iter()
                .map(|_| Workspace::new(self.system, actor, critic, self.settings.chunk_size, &self.settings))
                .collect();
            spaces.shapes = shapes;
        }
        Ok(recompute)
    }

    /// Both phases, with the actor's passes in number type `T`.
    #[allow(clippy::too_many_arguments)]
    fn run_in<T: NetScalar>(
        &self,
        spaces: &mut Workspaces<T>,
        storage: Storage,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        decide: impl FnOnce(&ForwardSummary) -> GradientRequest,
    ) -> Result<RolloutOutcome> {
        let ctx = self;
        let settings = &ctx.settings;
        let recompute = ctx.prepare(spaces, actor, critic, storage)?;
        let (chunks, width) = (settings.chunks(), spaces.chunks.len());
        let batches = || (0..chunks).step_by(width).map(move |start| (start, (chunks - start).min(width)));

        let total = settings.trajectories as f64;
        let mut safe = Vec::with_capacity(settings.trajectories);
        let (mut reward_sum, mut cost_sum, mut loss_sum) = (0.0, 0.0, 0.0);
        let mut critic_gradient = vec![0.0; critic.net.num_params()];
        for (start, len) in batches() {
            let batch = &mut spaces.chunks[..len];
            batch
                .par_iter_mut()
                .enumerate()
                .for_each(|(j, ws)| ctx.forward(ws, actor, critic, seed, iteration, start + j));
            for ws in batch.iter() {
                safe.extend_from_slice(&ws.safe[..ws.rows]);
                reward_sum += ws.reward_sum;
                cost_sum += ws.costs[..ws.rows].iter().sum::<f64>();
                loss_sum += ws.critic_loss_sum;
                add_into(&mut critic_gradient, &ws.critic_grad);
            }
        }
        let summary = ForwardSummary {
            trajectories: settings.trajectories,
            safe_count: safe.iter().filter(|s| **s).count(),
            reward_objective: reward_sum / total,
            constraint_objective: cost_sum / total,
        };

        let request = decide(&summary);
        let heads: Vec<Head> = match request {
            GradientRequest::None => vec![],
            GradientRequest::Combined { reward, constraint } => vec![Head { alpha: reward, beta: constraint }],
            GradientRequest::Separate => vec![Head { alpha: 1.0, beta: 0.0 }, Head { alpha: 0.0, beta: 1.0 }],
        };
        let mut head_grads = vec![vec![0.0; actor.net.num_params()]; heads.len()];
        for (start, len) in batches().filter(|_| !heads.is_empty()) {
            let batch = &mut spaces.chunks[..len];
            batch.par_iter_mut().enumerate().for_each(|(j, ws)| {
                // The chunk's draws are keyed by its index, so the forward
                // pass done again is the one the summary saw.
                if recompute {
                    ctx.forward(ws, actor, critic, seed, iteration, start + j);
                }
                ctx.reverse(ws, actor, critic, &heads)
            });
            for ws in batch.iter() {
                for (acc, g) in head_grads.iter_mut().zip(&ws.head_grads) {
                    for (a, v) in acc.iter_mut().zip(g) {
                        *a += v.to_f64();
                    }
                }
            }
        }
        let actor_gradient = match request {
            GradientRequest::None => ActorGradient::None,
            GradientRequest::Combined { .. } => ActorGradient::Combined(head_grads.pop().expect("one head")),
            GradientRequest::Separate => {
                let constraint = head_grads.pop().expect("two heads");
                let reward = head_grads.pop().expect("two heads");
                ActorGradient::Separate { reward, constraint }
            }
        };
        Ok(RolloutOutcome {
            safe_count: summary.safe_count,
            safe,
            reward_objective: summary.reward_objective,
            constraint_objective: summary.constraint_objective,
            actor_gradient,
            critic_loss: loss_sum / total,
            critic_gradient,
        })
    }

    /// Simulates chunk `c`, evaluates the critic and its semi-gradient, and
    /// leaves everything the reverse phase needs in `ws`.
    fn forward<T: NetScalar>(
        &self,
        ws: &mut Workspace<T>,
        actor: &Actor,
        critic: &Critic,
        seed: u64,
        iteration: u64,
        c: usize,
    ) {
        let sys = self.system;
        let st = &self.settings;
        let (n, m, q, big_n) = (ws.n, ws.m, ws.q, st.horizon);
        let first = c * st.chunk_size;
        let rows = st.chunk_size.min(st.trajectories - first);
        ws.rows = rows;

        ws.params_t.clear();
        ws.params_t.extend(actor.net.params().iter().map(|&p| T::from_f64(p)));

        // Draw everything random first, in a fixed order.
        let mut rng = stream(seed, Purpose::Train, iteration, c as u64);
        for i in 0..rows {
            self.initial.sample(&mut rng, &mut ws.s);
            scatter(&mut ws.states[..rows * n], rows, i, &ws.s);
        }
        for t in 0..big_n {
            let off = ws.noise_block(t);
            for i in 0..rows {
                sys.sample_noise(&mut rng, &mut ws.noise[off + i * q..off + (i + 1) * q]);
            }
        }

        // Forward simulation.
        ws.returns[..rows].fill(0.0);
        ws.costs[..rows].fill(0.0);
        ws.worst[..rows].fill((f64::NEG_INFINITY, 0));
        ws.safe[..rows].fill(true);
        let stride = st.critic_states.stride(big_n);
        for t in 0..=big_n {
            if t < big_n && t % stride == 0 {
                let k = t / stride;
                ws.partial[k * rows..(k + 1) * rows].copy_from_slice(&ws.returns[..rows]);
            }
            let discount = st.gamma.powi(t as i32);
            let so = ws.state_block(t);
            let ao = ws.action_block(t);
            for (dst, src) in ws.states_t[so..so + rows * n].iter_mut().zip(&ws.states[so..so + rows * n]) {
                *dst = T::from_f64(*src);
            }
            let x = MatRef::from_column_major_slice(&ws.states_t[so..so + rows * n], rows, n);
            actor.net.forward_with(&ws.params_t, x, &mut ws.tapes[t]);
            actor.squash_outputs(&ws.tapes[t], &mut ws.actions[ao..ao + rows * m]);
            if t == big_n {
                break;
            }
            let no = ws.noise_block(t);
            let so_next = ws.state_block(t + 1);
            for i in 0..rows {
                gather(&ws.states[so..so + rows * n], rows, i, &mut ws.s);
                gather(&ws.actions[ao..ao + rows * m], rows, i, &mut ws.a);
                let xi = &ws.noise[no + i * q..no + (i + 1) * q];
                sys.step(&ws.s, &ws.a, xi, &mut ws.next);
                ws.returns[i] += discount * sys.reward(&ws.s[..], &ws.a[..]);
                let h = sys.constraint(&ws.next[..]);
                ws.safe[i] &= h < 0.0;
                ws.costs[i] += sigmoid(st.eta * h);
                if h > ws.worst[i].0 {
                    ws.worst[i] = (h, t + 1);
                }
                scatter(&mut ws.states[so_next..so_next + rows * n], rows, i, &ws.next);
            }
        }
        if st.cost == ConstraintCost::WorstStep {
            for i in 0..rows {
                ws.costs[i] = sigmoid(st.eta * ws.worst[i].0);
            }
        }
        self.fit_critic(ws, critic, rows);
    }

    /// The critic at `(s_N, a_N)` and at the fitted states, its targets and
    /// its semi-gradient: the forward phase's last part.
    fn fit_critic<T: NetScalar>(&self, ws: &mut Workspace<T>, critic: &Critic, rows: usize) {
        let st = &self.settings;
        let (n, m, big_n) = (ws.n, ws.m, st.horizon);
        let stride = st.critic_states.stride(big_n);
        let count = st.critic_states.count(big_n);
        let fitted = rows * count;
        let ao_n = ws.action_block(big_n);
        let so_n = ws.state_block(big_n);
        for k in 0..count {
            let (so, ao) = (ws.state_block(k * stride), ws.action_block(k * stride));
            for j in 0..n + m {
                let src = if j < n {
                    &ws.states[so + j * rows..][..rows]
                } else {
                    &ws.actions[ao + (j - n) * rows..][..rows]
                };
                ws.critic_in0[j * fitted + k * rows..][..rows].copy_from_slice(src);
            }
        }
        concat_columns(
            &ws.states[so_n..so_n + rows * n],
            &ws.actions[ao_n..ao_n + rows * m],
            &mut ws.critic_in_n[..rows * (n + m)],
        );
        let in0 = MatRef::from_column_major_slice(&ws.critic_in0[..fitted * (n + m)], fitted, n + m);
        let in_n = MatRef::from_column_major_slice(&ws.critic_in_n[..rows * (n + m)], rows, n + m);
        critic.net.forward(in0, &mut ws.critic_tape0);
        critic.net.forward(in_n, &mut ws.critic_tape_n);

        let mut reward_sum = 0.0;
        let mut critic_loss_sum = 0.0;
        let inv_rows = 1.0 / (st.trajectories as f64 * count as f64);
        for k in 0..count {
            let t = k * stride;
            let (to_go, tail) = (st.gamma.powi(t as i32), st.gamma.powi((big_n - t) as i32));
            for i in 0..rows {
                let r = k * rows + i;
                let target = (ws.returns[i] - ws.partial[r]) / to_go + tail * ws.critic_tape_n.output()[i];
                let err = ws.critic_tape0.output()[r] - target;
                if k == 0 {
                    reward_sum += target;
                }
                critic_loss_sum += 0.5 * err * err / count as f64;
                ws.dout[r] = err * inv_rows;
            }
        }
        ws.reward_sum = reward_sum;
        ws.critic_loss_sum = critic_loss_sum;
        ws.critic_grad.fill(0.0);
        critic.net.backward(
            in0,
            &ws.critic_tape0,
            &ws.dout[..fitted],
            Some(&mut ws.critic_grad),
            None,
            &mut ws.critic_scratch,
        );
    }

    /// Whether step `t`'s `h(s_t)` enters trajectory `i`'s smoothed cost.
    fn counts_cost<T>(&self, ws: &Workspace<T>, i: usize, t: usize) -> bool {
        match self.settings.cost {
            ConstraintCost::EveryStep => true,
            ConstraintCost::WorstStep => ws.worst[i].1 == t,
        }
    }

    /// The adjoint pass for every head over one chunk; the gradients are left
    /// in `ws.head_grads`.
    fn reverse<T: NetScalar>(&self, ws: &mut Workspace<T>, actor: &Actor, critic: &Critic, heads: &[Head]) {
        let sys = self.system;
        let st = &self.settings;
        let (n, m, q, big_n) = (ws.n, ws.m, ws.q, st.horizon);
        let inv_m = 1.0 / st.trajectories as f64;
        let eta = st.eta;
        let rows = ws.rows;
        let discount_n = st.gamma.powi(st.horizon as i32);
        let mut grads = std::mem::take(&mut ws.head_grads);
        for g in &mut grads {
            g.fill(T::default());
        }
        let needs_reward = heads.iter().any(|h| h.alpha != 0.0);
        let needs_cost = heads.iter().any(|h| h.beta != 0.0);

        // Terminal state: critic term and the cost of s_N.
        let in_n = MatRef::from_column_major_slice(&ws.critic_in_n[..rows * (n + m)], rows, n + m);
        let so_n = ws.state_block(big_n);
        for (k, head) in heads.iter().enumerate() {
            if head.alpha != 0.0 {
                ws.dout[..rows].fill(head.alpha * discount_n * inv_m);
                critic.net.backward(
                    in_n,
                    &ws.critic_tape_n,
                    &ws.dout[..rows],
                    None,
                    Some(&mut ws.dq[..rows * (n + m)]),
                    &mut ws.critic_scratch,
                );
                ws.lam[k][..rows * n].copy_from_slice(&ws.dq[..rows * n]);
                ws.g[k][..rows * m].copy_from_slice(&ws.dq[rows * n..rows * (n + m)]);
            } else {
                ws.lam[k][..rows * n].fill(0.0);
                ws.g[k][..rows * m].fill(0.0);
            }
        }
        if needs_cost {
            for i in 0..rows {
                if !self.counts_cost(ws, i, big_n) {
                    continue;
                }
                gather(&ws.states[so_n..so_n + rows * n], rows, i, &mut ws.s);
                let h = ws.jac.constraint(sys, &ws.s, &mut ws.hs);
                let sg = sigmoid(eta * h);
                let w = sg * (1.0 - sg) * eta * inv_m;
                for (k, head) in heads.iter().enumerate() {
                    for j in 0..n {
                        ws.lam[k][i + j * rows] += head.beta * w * ws.hs[j];
                    }
                }
            }
        }
        self.actor_vjp(ws, actor, big_n, rows, &mut grads[..heads.len()]);

        for t in (0..big_n).rev() {
            let discount = st.gamma.powi(t as i32);
            let so = ws.state_block(t);
            let ao = ws.action_block(t);
            let no = ws.noise_block(t);
            for i in 0..rows {
                gather(&ws.states[so..so + rows * n], rows, i, &mut ws.s);
                gather(&ws.actions[ao..ao + rows * m], rows, i, &mut ws.a);
                let xi = &ws.noise[no + i * q..no + (i + 1) * q];
                let want_cost = needs_cost && t >= 1 && self.counts_cost(ws, i, t);
                ws.jac.local(sys, &ws.s, &ws.a, xi, needs_reward, want_cost, &mut ws.local);
                let cost_w = if want_cost {
                    let sg = sigmoid(eta * ws.local.constraint);
                    sg * (1.0 - sg) * eta * inv_m
                } else {
                    0.0
                };
                for (k, head) in heads.iter().enumerate() {
                    let lam = &mut ws.lam[k];
                    let rw = head.alpha * discount * inv_m;
                    for kk in 0..m {
                        let mut v = if head.alpha != 0.0 { rw * ws.local.ra[kk] } else { 0.0 };
                        for j in 0..n {
                            v += lam[i + j * rows] * ws.local.fa[j * m + kk];
                        }
                        ws.g[k][i + kk * rows] = v;
                    }
                    for j in 0..n {
                        let mut v = if head.alpha != 0.0 { rw * ws.local.rs[j] } else { 0.0 };
                        for l in 0..n {
                            v += lam[i + l * rows] * ws.local.fs[l * n + j];
                        }
                        if cost_w != 0.0 {
                            v += head.beta * cost_w * ws.local.hs[j];
                        }
                        ws.lam_new[j] = v;
                    }
                    for j in 0..n {
                        lam[i + j * rows] = ws.lam_new[j];
                    }
                }
            }
            self.actor_vjp(ws, actor, t, rows, &mut grads[..heads.len()]);
        }
        ws.head_grads = grads;
    }

    /// For every head: pulls the action cotangent `g` at step `t` through
    /// the squash and the actor, adding the weight gradient to `grads[k]`
    /// and `g dpi/ds` to `lam[k]`.
    fn actor_vjp<T: NetScalar>(
        &self,
        ws: &mut Workspace<T>,
        actor: &Actor,
        t: usize,
        rows: usize,
        grads: &mut [Vec<T>],
    ) {
        let (n, m) = (ws.n, ws.m);
        let so = ws.state_block(t);
        let ao = ws.action_block(t);
        let x = MatRef::from_column_major_slice(&ws.states_t[so..so + rows * n], rows, n);
        let squash = actor.squash();
        for (k, grad) in grads.iter_mut().enumerate() {
            let g = &ws.g[k][..rows * m];
            let actions = &ws.actions[ao..ao + rows * m];
            for (idx, (gt, (gv, av))) in ws.g_t[..rows * m].iter_mut().zip(g.iter().zip(actions)).enumerate() {
                *gt = T::from_f64(gv * squash.derivative_from_output(idx / rows, *av));
            }
            actor.net.backward_with(
                &ws.params_t,
                x,
                &ws.tapes[t],
                &ws.g_t[..rows * m],
                Some(grad),
                Some(&mut ws.dx[..rows * n]),
                &mut ws.actor_scratch,
            );
            for (l, d) in ws.lam[k][..rows * n].iter_mut().zip(&ws.dx[..rows * n]) {
                *l += d.to_f64();
            }
        }
    }
}

/// `[a | b]` for column-major blocks with the same row count.
fn concat_columns(a: &[f64], b: &[f64], out: &mut [f64]) {
    out[..a.len()].copy_from_slice(a);
    out[a.len()..a.len() + b.len()].copy_from_slice(b);
}

fn add_into(acc: &mut [f64], x: &[f64]) {
    for (a, b) in acc.iter_mut().zip(x) {
        *a += b;
    }
}
