//! CCAC's objective on a rollout: the discounted return with the critic's
//! value at `s_N`, the smoothed constraint cost, and the critic's
//! bootstrapped targets ([`CcacObjective`], an
//! [`Objective`](ccrl_core::rollout::Objective) of the rollout engine).
//!
//! - `J_r = mean(sum_{t<N} gamma^t r_t + gamma^N Q(s_N, pi(s_N)))`;
//! - `J_c = mean(sum_{t<N} sigmoid(eta h(s_{t+1})))`, or of each
//!   trajectory's worst step only ([`ConstraintCost`]);
//! - the critic's semi-gradient on the N-step target at `(s_0, a_0)`, or on
//!   the reward-to-go targets
//!   `sum_{t<=k<N} gamma^(k-t) r_k + gamma^(N-t) Q(s_N, a_N)` at every
//!   `stride`-th state along the trajectories ([`CriticStates`]).
//!
//! A reverse pass differentiates `alpha J_r + beta J_c` ([`Head`]).

use ccrl_core::mlp::{MlpScratch, MlpTape};
use ccrl_core::phase_meter::{self, Phase};
use ccrl_core::policy::Critic;
use ccrl_core::rollout::{Objective, RolloutSettings, Trajectories};
use ccrl_core::{Error, Result};
use faer::MatRef;
use serde::{Deserialize, Serialize};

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

/// CCAC's constants on a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectiveSettings {
    /// Discount factor `gamma`.
    pub gamma: f64,
    /// Sigmoid sharpness `eta` of the smoothed constraint cost.
    pub eta: f64,
    /// Where the critic is fitted.
    pub critic_states: CriticStates,
    /// How the smoothed cost counts a trajectory's steps near the boundary.
    pub cost: ConstraintCost,
}

impl ObjectiveSettings {
    /// Checks ranges: `0 < gamma <= 1`, `eta > 0`, a positive stride.
    pub fn validate(&self) -> Result<()> {
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(Error::out_of_range("gamma", format!("must lie in (0, 1], got {}", self.gamma)));
        }
        if !(self.eta > 0.0 && self.eta.is_finite()) {
            return Err(Error::out_of_range("eta", format!("must be positive, got {}", self.eta)));
        }
        if self.critic_states == CriticStates::Every(0) {
            return Err(Error::out_of_range("critic_states", "the stride of Every must be at least 1"));
        }
        Ok(())
    }
}

/// The logistic function, CCAC's smooth step.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// One reverse pass: the gradient of `alpha J_r + beta J_c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Head {
    /// Weight of `J_r`.
    pub alpha: f64,
    /// Weight of `J_c`.
    pub beta: f64,
}

/// CCAC's objective for one run: its constants, the rollout's sizes and
/// the critic as it is this iteration.
pub struct CcacObjective<'r> {
    settings: &'r ObjectiveSettings,
    trajectories: usize,
    horizon: usize,
    critic: &'r Critic,
}

impl<'r> CcacObjective<'r> {
    /// The objective of a rollout of `sizes` with `critic`.
    pub fn new(settings: &'r ObjectiveSettings, sizes: &RolloutSettings, critic: &'r Critic) -> Self {
        Self { settings, trajectories: sizes.trajectories, horizon: sizes.horizon, critic }
    }

    fn inv_m(&self) -> f64 {
        1.0 / self.trajectories as f64
    }
}

/// What CCAC keeps per chunk.
pub struct CcacChunk {
    critic_shape: Vec<usize>,
    returns: Vec<f64>,
    /// Discounted return before each fitted state, `count x cap`.
    partial: Vec<f64>,
    costs: Vec<f64>,
    /// Each trajectory's largest `h(s_t)`, `t >= 1`, and its step.
    worst: Vec<(f64, usize)>,
    critic_in0: Vec<f64>,
    critic_in_n: Vec<f64>,
    critic_tape0: MlpTape,
    critic_tape_n: MlpTape,
    critic_scratch: MlpScratch,
    dout: Vec<f64>,
    dq: Vec<f64>,
    reward_sum: f64,
    critic_loss_sum: f64,
    critic_grad: Vec<f64>,
}

/// CCAC's measurements summed over the chunks.
#[derive(Debug, Clone, PartialEq)]
pub struct CcacTotals {
    /// Sum of the trajectories' `sum_t gamma^t r_t + gamma^N Q(s_N, a_N)`.
    pub reward_sum: f64,
    /// Sum of the trajectories' smoothed costs.
    pub cost_sum: f64,
    /// Sum of the chunks' critic losses (each already divided by the
    /// number of fitted states per trajectory).
    pub loss_sum: f64,
    /// The critic's semi-gradient.
    pub critic_gradient: Vec<f64>,
}

impl CcacObjective<'_> {
    /// Each trajectory's discounted return (and its value before every
    /// fitted state) and smoothed cost.
    fn returns_and_costs(&self, paths: &Trajectories, ch: &mut CcacChunk) {
        let (st, rows) = (self.settings, paths.rows());
        ch.returns[..rows].fill(0.0);
        ch.costs[..rows].fill(0.0);
        ch.worst[..rows].fill((f64::NEG_INFINITY, 0));
        let stride = st.critic_states.stride(self.horizon);
        for t in 0..self.horizon {
            if t % stride == 0 {
                let k = t / stride;
                ch.partial[k * rows..(k + 1) * rows].copy_from_slice(&ch.returns[..rows]);
            }
            let discount = st.gamma.powi(t as i32);
            for i in 0..rows {
                ch.returns[i] += discount * paths.reward(t, i);
                let h = paths.constraint(t, i);
                ch.costs[i] += sigmoid(st.eta * h);
                if h > ch.worst[i].0 {
                    ch.worst[i] = (h, t + 1);
                }
            }
        }
        if st.cost == ConstraintCost::WorstStep {
            for i in 0..rows {
                ch.costs[i] = sigmoid(st.eta * ch.worst[i].0);
            }
        }
    }

    /// The critic's inputs: `(s_t, a_t)` at the fitted states, stacked
    /// step by step, and `(s_N, a_N)`.
    fn critic_inputs(&self, paths: &Trajectories, ch: &mut CcacChunk) {
        let ((n, m, _), rows) = (paths.dims(), paths.rows());
        let stride = self.settings.critic_states.stride(self.horizon);
        let count = self.settings.critic_states.count(self.horizon);
        let fitted = rows * count;
        for k in 0..count {
            let (states, actions) = (paths.states(k * stride), paths.actions(k * stride));
            for j in 0..n + m {
                let src = if j < n { &states[j * rows..][..rows] } else { &actions[(j - n) * rows..][..rows] };
                ch.critic_in0[j * fitted + k * rows..][..rows].copy_from_slice(src);
            }
        }
        let (states, actions) = (paths.states(self.horizon), paths.actions(self.horizon));
        ch.critic_in_n[..rows * n].copy_from_slice(states);
        ch.critic_in_n[rows * n..rows * (n + m)].copy_from_slice(actions);
    }

    /// The critic at `(s_N, a_N)` and at the fitted states, its targets and
    /// its semi-gradient.
    fn fit_critic(&self, paths: &Trajectories, ch: &mut CcacChunk) {
        let _span = phase_meter::span(Phase::Critic);
        let ((n, m, _), rows) = (paths.dims(), paths.rows());
        let (st, big_n) = (self.settings, self.horizon);
        let (stride, count) = (st.critic_states.stride(big_n), st.critic_states.count(big_n));
        let fitted = rows * count;
        let in0 = MatRef::from_column_major_slice(&ch.critic_in0[..fitted * (n + m)], fitted, n + m);
        let in_n = MatRef::from_column_major_slice(&ch.critic_in_n[..rows * (n + m)], rows, n + m);
        let (net, scratch) = (&self.critic.net, &mut ch.critic_scratch);
        net.forward_kept(net.params(), in0, &mut ch.critic_tape0, scratch);
        net.forward_kept(net.params(), in_n, &mut ch.critic_tape_n, scratch);

        let mut reward_sum = 0.0;
        let mut critic_loss_sum = 0.0;
        let inv_rows = 1.0 / (self.trajectories as f64 * count as f64);
        for k in 0..count {
            let t = k * stride;
            let (to_go, tail) = (st.gamma.powi(t as i32), st.gamma.powi((big_n - t) as i32));
            for i in 0..rows {
                let r = k * rows + i;
                let target = (ch.returns[i] - ch.partial[r]) / to_go + tail * ch.critic_tape_n.output()[i];
                let err = ch.critic_tape0.output()[r] - target;
                if k == 0 {
                    reward_sum += target;
                }
                critic_loss_sum += 0.5 * err * err / count as f64;
                ch.dout[r] = err * inv_rows;
            }
        }
        ch.reward_sum = reward_sum;
        ch.critic_loss_sum = critic_loss_sum;
        ch.critic_grad.fill(0.0);
        let (tape, scratch) = (&ch.critic_tape0, &mut ch.critic_scratch);
        self.critic.net.backward(in0, tape, &ch.dout[..fitted], Some(&mut ch.critic_grad), None, scratch);
    }
}

impl Objective for CcacObjective<'_> {
    type Chunk = CcacChunk;
    type Totals = CcacTotals;
    type Head = Head;

    fn new_chunk(&self, cap: usize) -> CcacChunk {
        let net = &self.critic.net;
        let fitted = cap * self.settings.critic_states.count(self.horizon);
        let width = net.input_dim();
        CcacChunk {
            critic_shape: net.sizes().to_vec(),
            returns: vec![0.0; cap],
            partial: vec![0.0; fitted],
            costs: vec![0.0; cap],
            worst: vec![(f64::NEG_INFINITY, 0); cap],
            critic_in0: vec![0.0; fitted * width],
            critic_in_n: vec![0.0; cap * width],
            critic_tape0: net.new_lean_tape(fitted),
            critic_tape_n: net.new_lean_tape(cap),
            critic_scratch: net.new_scratch(fitted),
            dout: vec![0.0; fitted],
            dq: vec![0.0; cap * width],
            reward_sum: 0.0,
            critic_loss_sum: 0.0,
            critic_grad: vec![0.0; net.num_params()],
        }
    }

    fn fits(&self, chunk: &CcacChunk) -> bool {
        chunk.critic_shape == self.critic.net.sizes()
    }

    fn chunk_bytes(&self, cap: usize) -> f64 {
        let fitted = (cap * self.settings.critic_states.count(self.horizon)) as f64;
        let net = &self.critic.net;
        8.0 * (fitted + cap as f64) * (net.input_dim() + net.tape_width(true)) as f64
    }

    fn measure(&self, paths: &Trajectories, chunk: &mut CcacChunk) {
        self.returns_and_costs(paths, chunk);
        self.critic_inputs(paths, chunk);
        self.fit_critic(paths, chunk);
    }

    fn totals(&self) -> CcacTotals {
        let critic_gradient = vec![0.0; self.critic.net.num_params()];
        CcacTotals { reward_sum: 0.0, cost_sum: 0.0, loss_sum: 0.0, critic_gradient }
    }

    fn accumulate(&self, totals: &mut CcacTotals, paths: &Trajectories, chunk: &CcacChunk) {
        totals.reward_sum += chunk.reward_sum;
        totals.cost_sum += chunk.costs[..paths.rows()].iter().sum::<f64>();
        totals.loss_sum += chunk.critic_loss_sum;
        for (a, b) in totals.critic_gradient.iter_mut().zip(&chunk.critic_grad) {
            *a += b;
        }
    }

    fn reward_cotangent(&self, head: &Head, t: usize) -> Option<f64> {
        (head.alpha != 0.0).then(|| head.alpha * self.settings.gamma.powi(t as i32) * self.inv_m())
    }

    fn constraint_scale(&self, head: &Head) -> f64 {
        head.beta
    }

    fn counts_constraint(&self, chunk: &CcacChunk, i: usize, t: usize) -> bool {
        match self.settings.cost {
            ConstraintCost::EveryStep => true,
            ConstraintCost::WorstStep => chunk.worst[i].1 == t,
        }
    }

    fn constraint_cotangent(&self, h: f64) -> f64 {
        let (eta, sg) = (self.settings.eta, sigmoid(self.settings.eta * h));
        sg * (1.0 - sg) * eta * self.inv_m()
    }

    /// `alpha gamma^N dQ/d(s_N, a_N) / M`, through the critic's reverse pass.
    fn terminal(&self, ch: &mut CcacChunk, paths: &Trajectories, head: &Head, lam: &mut [f64], g: &mut [f64]) {
        if head.alpha == 0.0 {
            lam.fill(0.0);
            g.fill(0.0);
            return;
        }
        let _span = phase_meter::span(Phase::Critic);
        let ((n, m, _), rows) = (paths.dims(), paths.rows());
        let discount_n = self.settings.gamma.powi(self.horizon as i32);
        ch.dout[..rows].fill(head.alpha * discount_n * self.inv_m());
        let in_n = MatRef::from_column_major_slice(&ch.critic_in_n[..rows * (n + m)], rows, n + m);
        let dq = &mut ch.dq[..rows * (n + m)];
        self.critic.net.backward(in_n, &ch.critic_tape_n, &ch.dout[..rows], None, Some(dq), &mut ch.critic_scratch);
        lam.copy_from_slice(&ch.dq[..rows * n]);
        g.copy_from_slice(&ch.dq[rows * n..rows * (n + m)]);
    }
}
