//! Design points of the noise sequence: for each failure time `t`, the
//! most likely noise sequence (least norm in the noise's standard
//! coordinates) that brings `h(s_t)` to zero.
//!
//! Each is found by Hasofer–Lind–Rackwitz–Fiessler steps on
//! `g(xi_0..xi_{t-1}) = h(s_t)`, whose gradient comes from one adjoint pass
//! through the closed loop: the plant's `df/ds`, `df/da`, `df/dxi` and
//! `dh/ds` are exact dual-number derivatives ([`crate::jacobian`]); the
//! controller's `da/ds` is a central finite difference of
//! [`Policy::act_one`] on a fresh episode, since online controllers (SMPC,
//! the shield) have no derivative to offer. The start `s_0` is moved to the
//! corner of a uniform box that the linearised `g` favours; other initial
//! distributions stay at their mean. How well the points are found affects
//! only the variance of importance sampling, never its bias: the weights
//! are exact for whatever proposal the points define.

use crate::initial::InitialDistribution;
use crate::jacobian::{write_row_major, JacobianWorkspace, Transition};
use crate::noise::normal_cdf;
use crate::noise_density::NoiseDensity;
use crate::policy::Policy;
use crate::System;

/// HLRF steps for the first failure time, started from zero noise.
const FIRST_STEPS: usize = 30;
/// HLRF steps for each later time, warm-started from the previous point.
const WARM_STEPS: usize = 8;
/// The iterations stop once `|h(s_t)|` is below this share of `|dh/du|`
/// (a distance of 1e-3 standard deviations from the limit state).
const CONVERGED: f64 = 1e-3;

/// The design points of every failure time that was reached.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignPoints {
    /// Failure time `t` (1-based) of each point.
    pub times: Vec<usize>,
    /// Reliability index of each point: `|u*|`, plus the linearised
    /// distance still left to `h = 0` where truncation stopped the search.
    pub betas: Vec<f64>,
    /// The points, `horizon * q` values each, zero after step `t - 1`.
    pub points: Vec<Vec<f64>>,
    /// Start `s_0` each point was found at.
    pub starts: Vec<Vec<f64>>,
    /// Plant steps simulated in the search.
    pub steps: u64,
}

impl DesignPoints {
    /// `ln Phi(-beta)`, the first-order log failure probability of point `i`.
    pub fn log_tail(&self, i: usize) -> f64 {
        log_normal_tail(self.betas[i])
    }
}

/// `ln Phi(-beta)`, by its asymptotic series far in the tail where `Phi`
/// underflows.
pub fn log_normal_tail(beta: f64) -> f64 {
    if beta < 8.0 {
        normal_cdf(-beta).ln()
    } else {
        -0.5 * beta * beta - (beta * (2.0 * std::f64::consts::PI).sqrt()).ln() + (1.0 - 1.0 / (beta * beta)).ln()
    }
}

/// Finds the design point of every failure time `1..=horizon`.
pub fn find<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &InitialDistribution,
    horizon: usize,
    density: NoiseDensity,
) -> DesignPoints {
    let q = system.noise_dim();
    let mut lin = Linearisation::new(system, policy, horizon);
    let mut found = DesignPoints { times: vec![], betas: vec![], points: vec![], starts: vec![], steps: 0 };
    let mut u = vec![0.0; horizon * q];
    let mut start = initial.moments().0;
    for t in 1..=horizon {
        if t > 1 {
            // The next time's point is near this one delayed by a step.
            u.copy_within(0..(t - 1) * q, q);
            u[..q].iter_mut().for_each(|x| *x = 0.0);
        }
        let steps = if t == 1 { FIRST_STEPS } else { WARM_STEPS };
        let Some(gap) = hlrf(&mut lin, initial, density, t, steps, &mut u, &mut start) else {
            continue;
        };
        found.steps += lin.steps;
        lin.steps = 0;
        let norm = u[..t * q].iter().map(|x| x * x).sum::<f64>().sqrt();
        found.times.push(t);
        found.betas.push(norm + gap);
        found.points.push(u.iter().enumerate().map(|(i, x)| if i < t * q { *x } else { 0.0 }).collect());
        found.starts.push(start.clone());
    }
    found
}

/// HLRF iterations for time `t` from `u`; returns the linearised distance
/// still left to the limit state `h(s_t) = 0` (zero once on it or beyond;
/// positive where the noise's truncation holds the point back), or `None`
/// where the gradient vanished or the loop broke down.
fn hlrf<S: System, P: Policy>(
    lin: &mut Linearisation<'_, S, P>,
    initial: &InitialDistribution,
    density: NoiseDensity,
    t: usize,
    steps: usize,
    u: &mut [f64],
    start: &mut [f64],
) -> Option<f64> {
    let q = lin.system.noise_dim();
    let len = t * q;
    for _ in 0..steps {
        let g = lin.gradient(start, u, t);
        let norm2: f64 = lin.grad_u[..len].iter().map(|x| x * x).sum();
        if !g.is_finite() || !norm2.is_finite() || norm2 <= 0.0 {
            return None;
        }
        if g.abs() <= CONVERGED * norm2.sqrt() {
            break;
        }
        let dot: f64 = lin.grad_u[..len].iter().zip(&u[..len]).map(|(a, b)| a * b).sum();
        let scale = (dot - g) / norm2;
        for (x, d) in u[..len].iter_mut().zip(&lin.grad_u[..len]) {
            *x = density.admissible_shift(scale * d);
        }
        worst_corner(initial, &lin.grad_s0, start);
    }
    let g = lin.gradient(start, u, t);
    let norm: f64 = lin.grad_u[..len].iter().map(|x| x * x).sum::<f64>().sqrt();
    (g.is_finite() && norm > 0.0).then(|| (-g).max(0.0) / norm)
}

/// Moves `start` to the corner of a uniform initial box where the
/// linearised `h` is largest; other distributions keep their start.
fn worst_corner(initial: &InitialDistribution, grad: &[f64], start: &mut [f64]) {
    if let InitialDistribution::UniformBox { low, high } = initial {
        for (j, x) in start.iter_mut().enumerate() {
            *x = if grad[j] > 0.0 {
                high[j]
            } else if grad[j] < 0.0 {
                low[j]
            } else {
                *x
            };
        }
    }
}

/// The closed loop linearised along one trajectory, and its adjoint.
struct Linearisation<'a, S: System, P: Policy> {
    system: &'a S,
    policy: &'a P,
    scratch: P::Scratch,
    work: JacobianWorkspace,
    trans: Transition,
    /// Closed-loop `ds_{k+1}/ds_k` per step, `n x n` row-major.
    closed: Vec<f64>,
    /// `df/dxi` per step, `n x q` row-major.
    fxi: Vec<f64>,
    gain: Vec<f64>,
    state: Vec<f64>,
    action: Vec<f64>,
    probe: Vec<f64>,
    probe_action: Vec<f64>,
    adjoint: Vec<f64>,
    adjoint_next: Vec<f64>,
    grad_u: Vec<f64>,
    grad_s0: Vec<f64>,
    steps: u64,
}

impl<'a, S: System, P: Policy> Linearisation<'a, S, P> {
    fn new(system: &'a S, policy: &'a P, horizon: usize) -> Self {
        let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
        let work = JacobianWorkspace::new(system);
        let trans = work.new_transition();
        Self {
            system,
            policy,
            scratch: policy.scratch(1),
            work,
            trans,
            closed: vec![0.0; horizon * n * n],
            fxi: vec![0.0; horizon * n * q],
            gain: vec![0.0; m * n],
            state: vec![0.0; n],
            action: vec![0.0; m],
            probe: vec![0.0; n],
            probe_action: vec![0.0; m],
            adjoint: vec![0.0; n],
            adjoint_next: vec![0.0; n],
            grad_u: vec![0.0; horizon * q],
            grad_s0: vec![0.0; n],
            steps: 0,
        }
    }

    /// `h(s_t)` from `start` under noise `u`, with `dh/du` into `grad_u`
    /// (first `t * q` values) and `dh/ds_0` into `grad_s0`.
    fn gradient(&mut self, start: &[f64], u: &[f64], t: usize) -> f64 {
        let (n, m, q) = (self.system.state_dim(), self.system.action_dim(), self.system.noise_dim());
        self.state.copy_from_slice(start);
        for k in 0..t {
            self.policy_gain();
            let xi = &u[k * q..(k + 1) * q];
            self.work.transition(self.system, &self.state, &self.action, xi, &mut self.trans);
            let closed = &mut self.closed[k * n * n..(k + 1) * n * n];
            for i in 0..n {
                for j in 0..n {
                    let via_action: f64 = (0..m).map(|l| self.trans.fa[(i, l)] * self.gain[l * n + j]).sum();
                    closed[i * n + j] = self.trans.fs[(i, j)] + via_action;
                }
            }
            write_row_major(self.trans.fxi.as_ref(), &mut self.fxi[k * n * q..(k + 1) * n * q]);
            self.state.copy_from_slice(&self.trans.next);
        }
        self.steps += t as u64;
        let h = self.work.constraint(self.system, &self.state, &mut self.adjoint);
        for k in (0..t).rev() {
            let fxi = &self.fxi[k * n * q..(k + 1) * n * q];
            for l in 0..q {
                self.grad_u[k * q + l] = (0..n).map(|i| fxi[i * q + l] * self.adjoint[i]).sum();
            }
            let closed = &self.closed[k * n * n..(k + 1) * n * n];
            for j in 0..n {
                self.adjoint_next[j] = (0..n).map(|i| closed[i * n + j] * self.adjoint[i]).sum();
            }
            std::mem::swap(&mut self.adjoint, &mut self.adjoint_next);
        }
        self.grad_s0.copy_from_slice(&self.adjoint);
        h
    }

    /// The action at `state` into `action`, and `da/ds` (`m x n`) into
    /// `gain` by central differences, each call a fresh episode.
    fn policy_gain(&mut self) {
        let (n, m) = (self.state.len(), self.action.len());
        self.policy.start_episodes(&mut self.scratch, 1);
        self.policy.act_one(&self.state, &mut self.action, &mut self.scratch);
        for j in 0..n {
            let h = 1e-6 * self.state[j].abs().max(1.0);
            self.probe.copy_from_slice(&self.state);
            self.probe[j] += h;
            self.policy.start_episodes(&mut self.scratch, 1);
            self.policy.act_one(&self.probe, &mut self.probe_action, &mut self.scratch);
            for l in 0..m {
                self.gain[l * n + j] = self.probe_action[l];
            }
            self.probe[j] -= 2.0 * h;
            self.policy.start_episodes(&mut self.scratch, 1);
            self.policy.act_one(&self.probe, &mut self.probe_action, &mut self.scratch);
            for l in 0..m {
                self.gain[l * n + j] = (self.gain[l * n + j] - self.probe_action[l]) / (2.0 * h);
            }
        }
    }
}
