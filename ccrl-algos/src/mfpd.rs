//! MF-PD: the model-free primal-dual baseline (Paternain, Calvo-Fullana,
//! Chamon and Ribeiro, "Safe Policies for Reinforcement Learning via
//! Primal-Dual Methods", 2019), as the CCAC paper compares against it.
//!
//! A stochastic Gaussian policy `u ~ N(mu_theta(s), sigma_k^2)`, squashed
//! into the action box, explores; the policy gradient is the likelihood
//! ratio (score function) `grad log pi(u|s) * advantage`, with learned value
//! baselines for the discounted reward-to-go and the cost-to-go. The chance
//! constraint is replaced by Boole's bound
//! `J_c = E[sum_t 1{h(s_{t+1}) >= 0}] <= delta`, handled by the Lagrangian
//! `J_r - lambda (J_c - delta)` with projected dual ascent on `lambda >= 0`.
//!
//! # Requirements on the problem
//! Only a [`Simulator`]: the plant is stepped on `f64` and never
//! differentiated. MF-PD is generic over `Simulator`, which exposes no
//! dual-number evaluation, so it cannot use model gradients by construction.
//!
//! # Reference
//! Paternain et al. 2019; CCAC paper section IV (baseline "MF-PD"). The
//! policy is evaluated deterministically, by its mean action.

use crate::executor::StopRule;
use crate::network::NetworkConfig;
use crate::record::{named, relative_change, IterationRecord};
use crate::trainer::Trainer;
use crate::{Error, Result};
use ccrl_core::adam::Adam;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::mlp::{Mlp, MlpScratch, MlpTape};
use ccrl_core::noise::standard_normal;
use ccrl_core::policy::Actor;
use ccrl_core::rng::{stream, Purpose, StreamRng};
use ccrl_core::rollout::{simulate, RolloutSettings, StepPolicy, Trajectories};
use ccrl_core::scalar::Precision;
use ccrl_core::schedule::Schedule;
use ccrl_core::simulator::Simulator;
use faer::MatRef;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Every hyper-parameter of MF-PD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MfpdConfig {
    /// Allowed failure probability; the Boole bound is `J_c <= delta`.
    pub delta: f64,
    /// Trajectories per iteration.
    pub trajectories: usize,
    /// Rollout length and constraint horizon `N`.
    pub horizon: usize,
    /// Trajectories per parallel chunk.
    #[serde(default = "default_chunk_size")]
    pub chunk_size: usize,
    /// Discount factor.
    pub gamma: f64,
    /// Mean network's hidden layers.
    #[serde(default)]
    pub actor: NetworkConfig,
    /// Hidden layers of each value baseline.
    #[serde(default)]
    pub value: NetworkConfig,
    /// Standard deviation of the exploration noise, in the units of the
    /// network's raw (pre-squash) output, per iteration.
    pub exploration_std: Schedule,
    /// Actor learning rate per iteration.
    pub actor_lr: Schedule,
    /// Value-baseline learning rate per iteration.
    pub value_lr: Schedule,
    /// Step size of the dual ascent on `lambda`.
    pub dual_lr: f64,
    /// Starting multiplier `lambda_0 >= 0`.
    #[serde(default)]
    pub initial_multiplier: f64,
    /// When to stop.
    pub stop: StopRule,
}

fn default_chunk_size() -> usize {
    256
}

impl MfpdConfig {
    /// Checks every range; errors name the field under `field`.
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |f: &str, m: String| Err(Error::out_of_range(format!("{field}.{f}"), m));
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return bad("delta", format!("must lie in (0, 1), got {}", self.delta));
        }
        for (f, v) in [("trajectories", self.trajectories), ("horizon", self.horizon), ("chunk_size", self.chunk_size)]
        {
            if v == 0 {
                return bad(f, "must be at least 1".into());
            }
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("gamma", format!("must lie in (0, 1], got {}", self.gamma));
        }
        if !(self.dual_lr.is_finite() && self.dual_lr >= 0.0) {
            return bad("dual_lr", format!("must be non-negative, got {}", self.dual_lr));
        }
        if !(self.initial_multiplier.is_finite() && self.initial_multiplier >= 0.0) {
            return bad("initial_multiplier", format!("must be non-negative, got {}", self.initial_multiplier));
        }
        self.actor.validate(&format!("{field}.actor"))?;
        self.value.validate(&format!("{field}.value"))?;
        for (f, s) in
            [("exploration_std", &self.exploration_std), ("actor_lr", &self.actor_lr), ("value_lr", &self.value_lr)]
        {
            s.validate(&format!("{field}.{f}")).map_err(|e| match e {
                ccrl_core::Error::Config(e) => Error::Config(e),
                other => other.into(),
            })?;
        }
        self.stop.validate(&format!("{field}.stop"))
    }
}

/// Everything that determines the rest of an MF-PD run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MfpdState {
    /// Mean policy.
    pub actor: Actor,
    /// Baseline for the discounted reward-to-go, `V_r(s)`.
    pub reward_value: Mlp,
    /// Baseline for the cost-to-go, `V_c(s, t / N)`.
    pub cost_value: Mlp,
    /// Optimiser of the actor.
    pub actor_opt: Adam,
    /// Optimiser of `V_r`.
    pub reward_value_opt: Adam,
    /// Optimiser of `V_c`.
    pub cost_value_opt: Adam,
    /// Lagrange multiplier.
    pub multiplier: f64,
    /// Iterations done.
    pub iteration: u64,
}

/// The estimates and gradients of one MF-PD rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct MfpdEstimate {
    /// Joint safe probability of the stochastic policy.
    pub safe_probability: f64,
    /// `mean(sum_{t<N} gamma^t r_t + gamma^N V_r(s_N))`.
    pub reward_objective: f64,
    /// `mean(sum_{t<N} 1{h(s_{t+1}) >= 0})`, the Boole bound.
    pub constraint_objective: f64,
    /// Score-function estimate of `grad_theta (J_r - lambda J_c)`.
    pub actor_gradient: Vec<f64>,
    /// Gradient of the reward baseline's squared error.
    pub reward_value_gradient: Vec<f64>,
    /// Gradient of the cost baseline's squared error.
    pub cost_value_gradient: Vec<f64>,
    /// Mean squared error of the reward baseline.
    pub reward_value_loss: f64,
}

/// One chunk's trajectories, exploration draws, baselines' tapes and share
/// of the estimates, reused across iterations.
struct Chunk {
    cap: usize,
    paths: Trajectories,
    explore: Exploration,
    rv_tapes: Vec<MlpTape>,
    cv_inputs: Vec<f64>,
    cv_tapes: Vec<MlpTape>,
    scratch_actor: MlpScratch,
    scratch_rv: MlpScratch,
    scratch_cv: MlpScratch,
    cot: Vec<f64>,
    rv_cot: Vec<f64>,
    cv_cot: Vec<f64>,
    actor_grad: Vec<f64>,
    rv_grad: Vec<f64>,
    cv_grad: Vec<f64>,
    /// Sums of the returns, the costs, the reward baseline's squared
    /// errors and the safe trajectories.
    sums: [f64; 4],
}

/// The Gaussian policy's mean outputs and draws `u = mu + sigma z` (raw,
/// before the squash), per step column-major `cap x m` blocks, and the mean
/// network's tapes.
struct Exploration {
    cap: usize,
    raw: Vec<f64>,
    mean: Vec<f64>,
    tapes: Vec<MlpTape>,
}

/// The stochastic policy, as the shared forward pass steps it.
struct Exploring<'c> {
    actor: &'c Actor,
    sigma: f64,
    draws: &'c mut Exploration,
}

impl StepPolicy for Exploring<'_> {
    fn act(&mut self, t: usize, states: &[f64], rows: usize, actions: &mut [f64], rng: &mut StreamRng) {
        // MF-PD has no terminal value: `s_N` is only its baselines'.
        if t == self.draws.tapes.len() {
            return;
        }
        let (n, m) = (self.actor.net.input_dim(), self.actor.net.output_dim());
        let x = MatRef::from_column_major_slice(states, rows, n);
        self.actor.net.forward(x, &mut self.draws.tapes[t]);
        let mo = t * self.draws.cap * m;
        let (mean, raw) = (&mut self.draws.mean[mo..mo + rows * m], &mut self.draws.raw[mo..mo + rows * m]);
        mean.copy_from_slice(self.draws.tapes[t].output());
        for (r, mu) in raw.iter_mut().zip(mean.iter()) {
            *r = mu + self.sigma * standard_normal(rng);
        }
        let squash = self.actor.squash();
        for (v, (a, r)) in actions.iter_mut().zip(raw.iter()).enumerate() {
            *a = squash.apply(v / rows, *r);
        }
    }
}

/// What every chunk's estimate reads.
struct Estimating<'e> {
    state: &'e MfpdState,
    gamma: f64,
    sigma: f64,
    trajectories: usize,
}

/// Boole's bound counts a step as failed unless `h < 0` (NaN fails).
fn violation(h: f64) -> f64 {
    if h < 0.0 {
        0.0
    } else {
        1.0
    }
}

impl Chunk {
    fn new(st: &MfpdState, (n, m, q): (usize, usize, usize), horizon: usize, cap: usize) -> Self {
        let explore = Exploration {
            cap,
            raw: vec![0.0; horizon * cap * m],
            mean: vec![0.0; horizon * cap * m],
            tapes: (0..horizon).map(|_| st.actor.net.new_tape(cap)).collect(),
        };
        Chunk {
            cap,
            paths: Trajectories::new(n, m, q, horizon, cap),
            explore,
            rv_tapes: (0..=horizon).map(|_| st.reward_value.new_tape(cap)).collect(),
            cv_inputs: vec![0.0; horizon * cap * (n + 1)],
            cv_tapes: (0..horizon).map(|_| st.cost_value.new_tape(cap)).collect(),
            scratch_actor: st.actor.net.new_scratch(cap),
            scratch_rv: st.reward_value.new_scratch(cap),
            scratch_cv: st.cost_value.new_scratch(cap),
            cot: vec![0.0; cap * m],
            rv_cot: vec![0.0; cap],
            cv_cot: vec![0.0; cap],
            actor_grad: vec![0.0; st.actor.net.num_params()],
            rv_grad: vec![0.0; st.reward_value.num_params()],
            cv_grad: vec![0.0; st.cost_value.num_params()],
            sums: [0.0; 4],
        }
    }

    /// Both baselines at every visited state.
    fn baselines(&mut self, st: &MfpdState) {
        let ((n, _, _), rows, big_n) = (self.paths.dims(), self.paths.rows(), self.paths.horizon());
        for t in 0..=big_n {
            let x = MatRef::from_column_major_slice(self.paths.states(t), rows, n);
            st.reward_value.forward(x, &mut self.rv_tapes[t]);
            if t < big_n {
                let co = t * self.cap * (n + 1);
                let block = &mut self.cv_inputs[co..co + rows * (n + 1)];
                block[..rows * n].copy_from_slice(self.paths.states(t));
                block[rows * n..].fill(t as f64 / big_n as f64);
                let xc = MatRef::from_column_major_slice(&self.cv_inputs[co..co + rows * (n + 1)], rows, n + 1);
                st.cost_value.forward(xc, &mut self.cv_tapes[t]);
            }
        }
    }

    /// Returns-to-go backwards in time, and the score-function and baseline
    /// gradients step by step.
    fn gradients(&mut self, e: &Estimating<'_>) {
        let (rows, big_n) = (self.paths.rows(), self.paths.horizon());
        self.actor_grad.fill(0.0);
        self.rv_grad.fill(0.0);
        self.cv_grad.fill(0.0);
        let mut y_r: Vec<f64> = self.rv_tapes[big_n].output().to_vec();
        let mut y_c = vec![0.0; rows];
        let (mut rv_loss, mut cost_sum) = (0.0, 0.0);
        for t in (0..big_n).rev() {
            self.cotangents(e, t, (&mut y_r, &mut y_c), &mut rv_loss);
            self.backward(e.state, t);
        }
        cost_sum += y_c.iter().sum::<f64>();
        let safe = self.paths.safe().iter().filter(|s| **s).count() as f64;
        self.sums = [y_r.iter().sum(), cost_sum, rv_loss, safe];
    }

    /// Step `t`'s returns-to-go (updated in place) and the actor's and the
    /// baselines' output cotangents; the reward baseline's squared errors
    /// are added to `rv_loss`, one running sum over steps and trajectories.
    fn cotangents(&mut self, e: &Estimating<'_>, t: usize, (y_r, y_c): (&mut [f64], &mut [f64]), rv_loss: &mut f64) {
        let ((_, m, _), rows, big_n) = (self.paths.dims(), self.paths.rows(), self.paths.horizon());
        let (inv_m, inv_mn) = (1.0 / e.trajectories as f64, 1.0 / (e.trajectories * big_n) as f64);
        let (discount, lambda, sigma) = (e.gamma.powi(t as i32), e.state.multiplier, e.sigma);
        let mo = t * self.cap * m;
        for i in 0..rows {
            y_r[i] = self.paths.reward(t, i) + e.gamma * y_r[i];
            y_c[i] += violation(self.paths.constraint(t, i));
            let (vr, vc) = (self.rv_tapes[t].output()[i], self.cv_tapes[t].output()[i]);
            let advantage = discount * (y_r[i] - vr) - lambda * (y_c[i] - vc);
            for k in 0..m {
                let v = i + k * rows;
                let noise = self.explore.raw[mo + v] - self.explore.mean[mo + v];
                self.cot[v] = noise / (sigma * sigma) * advantage * inv_m;
            }
            self.rv_cot[i] = (vr - y_r[i]) * inv_mn;
            self.cv_cot[i] = (vc - y_c[i]) * inv_mn;
            *rv_loss += (vr - y_r[i]).powi(2);
        }
    }

    /// The three networks' reverse passes at step `t`.
    fn backward(&mut self, st: &MfpdState, t: usize) {
        let ((n, m, _), rows) = (self.paths.dims(), self.paths.rows());
        let x = MatRef::from_column_major_slice(self.paths.states(t), rows, n);
        let (cot, grad) = (&self.cot[..rows * m], Some(&mut self.actor_grad[..]));
        st.actor.net.backward(x, &self.explore.tapes[t], cot, grad, None, &mut self.scratch_actor);
        let (cot, grad) = (&self.rv_cot[..rows], Some(&mut self.rv_grad[..]));
        st.reward_value.backward(x, &self.rv_tapes[t], cot, grad, None, &mut self.scratch_rv);
        let co = t * self.cap * (n + 1);
        let xc = MatRef::from_column_major_slice(&self.cv_inputs[co..co + rows * (n + 1)], rows, n + 1);
        let (cot, grad) = (&self.cv_cot[..rows], Some(&mut self.cv_grad[..]));
        st.cost_value.backward(xc, &self.cv_tapes[t], cot, grad, None, &mut self.scratch_cv);
    }
}

/// The MF-PD trainer on simulator `P`.
pub struct Mfpd<'a, P: Simulator> {
    plant: &'a P,
    initial: &'a InitialDistribution,
    config: MfpdConfig,
    seed: u64,
    state: MfpdState,
    chunks: Vec<Chunk>,
}

impl<'a, P: Simulator> Mfpd<'a, P> {
    /// A trainer with freshly initialised networks.
    pub fn new(plant: &'a P, initial: &'a InitialDistribution, config: MfpdConfig, seed: u64) -> Result<Self> {
        config.validate("algorithm")?;
        initial.validate(plant.state_dim())?;
        let (n, m) = (plant.state_dim(), plant.action_dim());
        let mut rng = stream(seed, Purpose::Init, 0, 0);
        let actor = Actor::new(config.actor.build(n, m, &mut rng)?, plant.action_bounds().clone())?;
        let reward_value = config.value.build(n, 1, &mut rng)?;
        let cost_value = config.value.build(n + 1, 1, &mut rng)?;
        let state = MfpdState {
            actor_opt: Adam::new(actor.net.num_params()),
            reward_value_opt: Adam::new(reward_value.num_params()),
            cost_value_opt: Adam::new(cost_value.num_params()),
            actor,
            reward_value,
            cost_value,
            multiplier: config.initial_multiplier,
            iteration: 0,
        };
        Ok(Self { plant, initial, config, seed, state, chunks: Vec::new() })
    }

    /// Continues from a saved state.
    pub fn from_state(
        plant: &'a P,
        initial: &'a InitialDistribution,
        config: MfpdConfig,
        seed: u64,
        state: MfpdState,
    ) -> Result<Self> {
        let mut t = Self::new(plant, initial, config, seed)?;
        let actor = state.actor.clone().validate()?;
        let fits = actor.net.sizes() == t.state.actor.net.sizes()
            && state.reward_value.sizes() == t.state.reward_value.sizes()
            && state.cost_value.sizes() == t.state.cost_value.sizes()
            && state.actor_opt.len() == actor.net.num_params()
            && state.reward_value_opt.len() == state.reward_value.num_params()
            && state.cost_value_opt.len() == state.cost_value.num_params()
            && state.iteration <= t.config.stop.max_iterations;
        if !fits {
            return Err(Error::mismatch("checkpoint", "its networks or optimisers do not match the experiment"));
        }
        t.state = MfpdState { actor, ..state };
        Ok(t)
    }

    /// The state a checkpoint needs.
    pub fn state(&self) -> &MfpdState {
        &self.state
    }

    /// The mean policy (what is evaluated).
    pub fn actor(&self) -> &Actor {
        &self.state.actor
    }

    /// The mean policy, mutable (tests set parameters directly).
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.state.actor
    }

    /// One rollout of the stochastic policy at iteration `iteration` and the
    /// gradients it gives, without updating anything.
    pub fn estimate(&mut self, iteration: u64) -> Result<MfpdEstimate> {
        let cfg = &self.config;
        let dims = (self.plant.state_dim(), self.plant.action_dim(), self.plant.noise_dim());
        let layout = RolloutSettings {
            trajectories: cfg.trajectories,
            horizon: cfg.horizon,
            chunk_size: cfg.chunk_size,
            precision: Precision::F64,
        };
        if self.chunks.len() != layout.chunks() {
            let st = &self.state;
            self.chunks = (0..layout.chunks()).map(|_| Chunk::new(st, dims, cfg.horizon, cfg.chunk_size)).collect();
        }
        let sigma = cfg.exploration_std.at(iteration);
        let e = Estimating { state: &self.state, gamma: cfg.gamma, sigma, trajectories: cfg.trajectories };
        let (plant, initial, seed) = (self.plant, self.initial, self.seed);
        self.chunks.par_iter_mut().enumerate().for_each(|(c, ch)| {
            let mut rng = stream(seed, Purpose::Train, iteration, c as u64);
            let mut policy = Exploring { actor: &e.state.actor, sigma, draws: &mut ch.explore };
            simulate(plant, initial, &mut rng, layout.rows(c), &mut policy, &mut ch.paths);
            ch.baselines(e.state);
            ch.gradients(&e);
        });
        Ok(self.sum_chunks())
    }

    /// The chunks' estimates summed in chunk order, then averaged.
    fn sum_chunks(&self) -> MfpdEstimate {
        let mut est = MfpdEstimate {
            safe_probability: 0.0,
            reward_objective: 0.0,
            constraint_objective: 0.0,
            actor_gradient: vec![0.0; self.state.actor.net.num_params()],
            reward_value_gradient: vec![0.0; self.state.reward_value.num_params()],
            cost_value_gradient: vec![0.0; self.state.cost_value.num_params()],
            reward_value_loss: 0.0,
        };
        for ch in &self.chunks {
            est.reward_objective += ch.sums[0];
            est.constraint_objective += ch.sums[1];
            est.reward_value_loss += ch.sums[2];
            est.safe_probability += ch.sums[3];
            for (acc, g) in [
                (&mut est.actor_gradient, &ch.actor_grad),
                (&mut est.reward_value_gradient, &ch.rv_grad),
                (&mut est.cost_value_gradient, &ch.cv_grad),
            ] {
                for (a, v) in acc.iter_mut().zip(g.iter()) {
                    *a += v;
                }
            }
        }
        let total = self.config.trajectories as f64;
        est.reward_objective /= total;
        est.constraint_objective /= total;
        est.safe_probability /= total;
        est.reward_value_loss /= total * self.config.horizon as f64;
        est
    }
}

impl<P: Simulator> Trainer for Mfpd<'_, P> {
    fn name(&self) -> &str {
        "MF-PD"
    }

    fn headline(&self) -> Option<(&'static str, &'static str)> {
        Some(("multiplier", "lambda"))
    }

    fn iteration(&self) -> u64 {
        self.state.iteration
    }

    fn next_iter(&mut self) -> Result<IterationRecord> {
        let k = self.state.iteration;
        let est = self.estimate(k)?;
        let finite = |what: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(Error::Diverged { iteration: k, quantity: what.into() })
            }
        };
        finite("reward objective J_r", &[est.reward_objective])?;
        finite("actor gradient", &est.actor_gradient)?;
        finite("value gradients", &est.reward_value_gradient)?;
        finite("value gradients", &est.cost_value_gradient)?;
        let cfg = &self.config;
        let (actor_lr, value_lr) = (cfg.actor_lr.at(k), cfg.value_lr.at(k));
        let before = [
            self.state.actor.net.params().to_vec(),
            self.state.reward_value.params().to_vec(),
            self.state.cost_value.params().to_vec(),
        ];
        let ascent: Vec<f64> = est.actor_gradient.iter().map(|g| -g).collect();
        let st = &mut self.state;
        st.actor_opt.descend(st.actor.net.params_mut(), &ascent, actor_lr);
        st.reward_value_opt.descend(st.reward_value.params_mut(), &est.reward_value_gradient, value_lr);
        st.cost_value_opt.descend(st.cost_value.params_mut(), &est.cost_value_gradient, value_lr);
        st.multiplier = dual_step(st.multiplier, cfg.dual_lr, est.constraint_objective, cfg.delta);
        finite("actor parameters", st.actor.net.params())?;
        let after = [st.actor.net.params(), st.reward_value.params(), st.cost_value.params()];
        let update_size = before.iter().zip(after).map(|(b, a)| relative_change(b, a)).fold(0.0, f64::max);
        st.iteration += 1;
        Ok(IterationRecord {
            iteration: k,
            wall_seconds: 0.0,
            safe_probability: est.safe_probability,
            reward_objective: est.reward_objective,
            constraint_objective: est.constraint_objective,
            values: named(&[
                ("dual_lr", cfg.dual_lr),
                ("multiplier", st.multiplier),
                ("value_loss", est.reward_value_loss),
                ("actor_lr", actor_lr),
                ("value_lr", value_lr),
            ]),
            update_size,
        })
    }
}

/// Projected dual ascent: `max(0, lambda + step (J_c - delta))`.
pub fn dual_step(lambda: f64, step: f64, constraint_objective: f64, delta: f64) -> f64 {
    (lambda + step * (constraint_objective - delta)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::dual_step;

    #[test]
    fn dual_ascent_rises_on_violation_falls_otherwise_and_stays_non_negative() {
        assert!((dual_step(1.0, 0.5, 0.3, 0.1) - 1.1).abs() < 1e-15);
        assert!((dual_step(1.0, 0.5, 0.0, 0.1) - 0.95).abs() < 1e-15);
        assert_eq!(dual_step(0.02, 0.5, 0.0, 0.1), 0.0);
        assert_eq!(dual_step(0.0, 10.0, 0.1, 0.1), 0.0);
    }
}
