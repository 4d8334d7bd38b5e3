//! One chunk's trajectories, as the forward pass leaves them.
//!
//! Per step, states and actions are column-major `rows x dim` blocks at
//! offset `t * cap * dim` (`cap` the chunk's capacity), so that a step's
//! states are the matrix a network's batched pass reads; one trajectory's
//! row is read with stride `rows`. Noise is kept trajectory by trajectory
//! (`q` values each), in the order it is drawn; rewards and constraint
//! values are `cap`-long blocks per step.

use crate::simulator::Simulator;

/// States, actions, noise, rewards and constraint values of up to `cap`
/// trajectories of `N` steps, and which stayed safe.
#[derive(Debug, Clone)]
pub struct Trajectories {
    pub(super) cap: usize,
    pub(super) rows: usize,
    pub(super) horizon: usize,
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) q: usize,
    /// `s_0 .. s_N`.
    pub(super) states: Vec<f64>,
    /// `a_0 .. a_N` (`a_N` only when the policy computes one).
    pub(super) actions: Vec<f64>,
    /// `xi_0 .. xi_{N-1}`.
    pub(super) noise: Vec<f64>,
    /// `r(s_t, a_t)`, `t < N`.
    pub(super) rewards: Vec<f64>,
    /// `h(s_{t+1})`, `t < N`.
    pub(super) constraints: Vec<f64>,
    pub(super) safe: Vec<bool>,
    /// One trajectory's `s_t`, `a_t` and `s_{t+1}` while it is stepped.
    pub(super) row: (Vec<f64>, Vec<f64>, Vec<f64>),
}

impl Trajectories {
    /// Room for `cap` trajectories of `horizon` steps of a plant with `n`
    /// states, `m` actions and `q` noise inputs.
    pub fn new(n: usize, m: usize, q: usize, horizon: usize, cap: usize) -> Self {
        Self {
            cap,
            rows: 0,
            horizon,
            n,
            m,
            q,
            states: vec![0.0; (horizon + 1) * cap * n],
            actions: vec![0.0; (horizon + 1) * cap * m],
            noise: vec![0.0; horizon * cap * q],
            rewards: vec![0.0; horizon * cap],
            constraints: vec![0.0; horizon * cap],
            safe: vec![true; cap],
            row: (vec![0.0; n], vec![0.0; m], vec![0.0; n]),
        }
    }

    /// Room for `cap` trajectories of `horizon` steps of `plant`.
    pub fn for_system<P: Simulator + ?Sized>(plant: &P, horizon: usize, cap: usize) -> Self {
        Self::new(plant.state_dim(), plant.action_dim(), plant.noise_dim(), horizon, cap)
    }

    /// About the bytes [`Trajectories::new`] allocates for plant dimensions
    /// `(n, m, q)`.
    pub fn bytes((n, m, q): (usize, usize, usize), horizon: usize, cap: usize) -> f64 {
        let (n, m, q, big_n, cap) = (n as f64, m as f64, q as f64, horizon as f64, cap as f64);
        8.0 * ((big_n + 1.0) * cap * (n + m) + big_n * cap * (q + 2.0))
    }

    /// Trajectories simulated in the last forward pass.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Steps `N`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// State, action and noise dimensions.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.n, self.m, self.q)
    }

    /// `s_t` of every trajectory, column-major `rows x n`.
    pub fn states(&self, t: usize) -> &[f64] {
        &self.states[t * self.cap * self.n..][..self.rows * self.n]
    }

    /// `a_t` of every trajectory, column-major `rows x m`.
    pub fn actions(&self, t: usize) -> &[f64] {
        &self.actions[t * self.cap * self.m..][..self.rows * self.m]
    }

    /// Trajectory `i`'s `s_t`, into `out` (length n).
    pub fn state(&self, t: usize, i: usize, out: &mut [f64]) {
        gather(self.states(t), self.rows, i, out);
    }

    /// Trajectory `i`'s `a_t`, into `out` (length m).
    pub fn action(&self, t: usize, i: usize, out: &mut [f64]) {
        gather(self.actions(t), self.rows, i, out);
    }

    /// Trajectory `i`'s `xi_t`.
    pub fn noise(&self, t: usize, i: usize) -> &[f64] {
        &self.noise[t * self.cap * self.q + i * self.q..][..self.q]
    }

    /// Trajectory `i`'s `r(s_t, a_t)`, `t < N`.
    pub fn reward(&self, t: usize, i: usize) -> f64 {
        self.rewards[t * self.cap + i]
    }

    /// Trajectory `i`'s `h(s_{t+1})`, `t < N`.
    pub fn constraint(&self, t: usize, i: usize) -> f64 {
        self.constraints[t * self.cap + i]
    }

    /// Per trajectory, whether `h(s_t) < 0` for all `t = 1..N`.
    pub fn safe(&self) -> &[bool] {
        &self.safe[..self.rows]
    }
}

/// Copies row `i` of a column-major `rows x cols` block into `out`.
#[inline]
pub(super) fn gather(block: &[f64], rows: usize, i: usize, out: &mut [f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        *o = block[i + j * rows];
    }
}

/// Writes `row` into row `i` of a column-major `rows x cols` block.
#[inline]
pub(super) fn scatter(block: &mut [f64], rows: usize, i: usize, row: &[f64]) {
    for (j, v) in row.iter().enumerate() {
        block[i + j * rows] = *v;
    }
}
