//! The chunked forward pass, the same for every method: one chunk's
//! trajectories from its own random stream.
//!
//! Draw order: the chunk's initial states, then per step the policy's own
//! draws (exploration, if any) and each trajectory's noise in row order. A
//! policy that draws nothing leaves the noise in (step, row) order, so a
//! chunk simulated again from the same stream is the same bit for bit.

use super::trajectories::{scatter, Trajectories};
use crate::initial::InitialDistribution;
use crate::phase_meter::{self, Phase};
use crate::rng::StreamRng;
use crate::simulator::Simulator;

/// What picks the actions in a forward pass.
pub trait StepPolicy {
    /// Writes step `t`'s actions (`rows x m`, column-major) for its states
    /// (`rows x n`, column-major), drawing from `rng` if it explores. It is
    /// called for `t = 0..=N`; at `t = N` the actions only feed a terminal
    /// value, and a policy that needs none may leave them.
    fn act(&mut self, t: usize, states: &[f64], rows: usize, actions: &mut [f64], rng: &mut StreamRng);
}

/// Simulates `rows` trajectories of `plant` under `policy` into `paths`:
/// states, actions, noise, rewards, constraint values and safety flags.
pub fn simulate<P: Simulator + ?Sized>(
    plant: &P,
    initial: &InitialDistribution,
    rng: &mut StreamRng,
    rows: usize,
    policy: &mut impl StepPolicy,
    paths: &mut Trajectories,
) {
    assert!(rows <= paths.cap, "a chunk holds at most {} trajectories", paths.cap);
    paths.rows = rows;
    let (n, m) = (paths.n, paths.m);
    for i in 0..rows {
        initial.sample(rng, &mut paths.row.0);
        scatter(&mut paths.states[..rows * n], rows, i, &paths.row.0);
    }
    paths.safe[..rows].fill(true);
    for t in 0..=paths.horizon {
        let states = &paths.states[t * paths.cap * n..][..rows * n];
        let actions = &mut paths.actions[t * paths.cap * m..][..rows * m];
        policy.act(t, states, rows, actions, rng);
        if t == paths.horizon {
            break;
        }
        step(plant, rng, t, paths);
    }
}

/// Steps every trajectory from `s_t` to `s_{t+1}`, recording the reward,
/// the constraint value and the noise drawn.
fn step<P: Simulator + ?Sized>(plant: &P, rng: &mut StreamRng, t: usize, paths: &mut Trajectories) {
    let _span = phase_meter::span(Phase::Plant);
    let (cap, rows, n, m, q) = (paths.cap, paths.rows, paths.n, paths.m, paths.q);
    let (s, a, next) = &mut paths.row;
    for i in 0..rows {
        super::trajectories::gather(&paths.states[t * cap * n..][..rows * n], rows, i, s);
        super::trajectories::gather(&paths.actions[t * cap * m..][..rows * m], rows, i, a);
        let xi = &mut paths.noise[t * cap * q + i * q..][..q];
        plant.draw_noise(rng, xi);
        plant.simulate(s, a, xi, next);
        paths.rewards[t * cap + i] = plant.reward_of(s, a);
        let h = plant.constraint_of(next);
        paths.constraints[t * cap + i] = h;
        // A NaN constraint value counts as unsafe.
        paths.safe[i] &= h < 0.0;
        scatter(&mut paths.states[(t + 1) * cap * n..][..rows * n], rows, i, next);
    }
}
