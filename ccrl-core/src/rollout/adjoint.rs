//! The adjoint pass over one chunk, backwards from `s_N`: for every head,
//! `lam_t = dL/ds_t` and the action cotangent `g_t`, from the plant's
//! exact local derivatives and the cotangents the [`Objective`] supplies.

use super::actor::ActorPasses;
use super::objective::Objective;
use super::trajectories::Trajectories;
use crate::affine::AffineParts;
use crate::elementwise::wide;
use crate::jacobian::{JacobianWorkspace, LocalDerivatives};
use crate::phase_meter::{self, Phase};
use crate::policy::Actor;
use crate::scalar::NetScalar;
use crate::System;

/// The reverse pass's buffers for one chunk.
pub(super) struct Adjoint<T> {
    cap: usize,
    /// Per head: `lam` (`rows x n`) and `g` (`rows x m`), column-major.
    lam: Vec<Vec<f64>>,
    g: Vec<Vec<f64>>,
    /// Per head: the actor's weight gradient over the chunk.
    pub(super) grads: Vec<Vec<T>>,
    /// Per head: this step's `dL/dr_t`, and `beta`.
    rho: Vec<Option<f64>>,
    beta: Vec<f64>,
    jac: JacobianWorkspace,
    /// The derivatives at the current step; the parts the plant declares
    /// affine are filled once, in [`Adjoint::new`], and never rewritten.
    local: LocalDerivatives,
    affine: AffineParts,
    s: Vec<f64>,
    a: Vec<f64>,
    hs: Vec<f64>,
    lam_new: Vec<f64>,
    /// For a wholly affine plant: every trajectory's `c'(h)` at this step
    /// (zero where the step is not counted), and the next `lam` being
    /// built (`rows x n`), swapped with the head's once complete.
    cost_slopes: Vec<f64>,
    lam_next: Vec<f64>,
}

/// What every part of one chunk's reverse pass reads.
pub(super) struct Inputs<'r, S, O: Objective> {
    pub(super) system: &'r S,
    pub(super) objective: &'r O,
    pub(super) heads: &'r [O::Head],
    pub(super) actor: &'r Actor,
    pub(super) paths: &'r Trajectories,
}

impl<T: NetScalar> Adjoint<T> {
    /// Buffers for `cap` trajectories of `system` under `actor`.
    pub(super) fn new<S: System>(system: &S, actor: &Actor, cap: usize) -> Self {
        let n = system.state_dim();
        let mut jac = JacobianWorkspace::new(system);
        let affine = system.affine();
        let mut local = jac.new_local();
        if affine != AffineParts::NONE {
            let (zero_s, zero_a, zero_xi) =
                (vec![0.0; n], vec![0.0; system.action_dim()], vec![0.0; system.noise_dim()]);
            jac.local(system, &zero_s, &zero_a, &zero_xi, true, true, &mut local);
        }
        Self {
            cap,
            lam: Vec::new(),
            g: Vec::new(),
            grads: Vec::new(),
            rho: Vec::new(),
            beta: Vec::new(),
            local,
            affine,
            jac,
            s: vec![0.0; n],
            a: vec![0.0; system.action_dim()],
            hs: vec![0.0; n],
            lam_new: vec![0.0; n],
            cost_slopes: vec![0.0; cap],
            lam_next: vec![0.0; cap * n],
        }
        .with_heads(2, actor.net.num_params())
    }

    /// Room for `heads` heads (at least), with zeroed gradients.
    fn with_heads(mut self, heads: usize, params: usize) -> Self {
        self.reset(heads, params);
        self
    }

    fn reset(&mut self, heads: usize, params: usize) {
        let (n, m) = (self.s.len(), self.a.len());
        while self.lam.len() < heads {
            self.lam.push(vec![0.0; self.cap * n]);
            self.g.push(vec![0.0; self.cap * m]);
            self.grads.push(vec![T::default(); params]);
        }
        for g in &mut self.grads {
            g.fill(T::default());
        }
    }

    /// The whole pass; the gradients are left in `self.grads[..heads]`.
    pub(super) fn run<S: System, O: Objective>(
        &mut self,
        inputs: &Inputs<'_, S, O>,
        passes: &mut ActorPasses<T>,
        chunk: &mut O::Chunk,
    ) {
        let (objective, heads) = (inputs.objective, inputs.heads);
        self.reset(heads.len(), inputs.actor.net.num_params());
        self.beta.clear();
        self.beta.extend(heads.iter().map(|h| objective.constraint_scale(h)));
        let needs_cost = self.beta.iter().any(|b| *b != 0.0);
        let horizon = inputs.paths.horizon();
        self.terminal(inputs, chunk, needs_cost);
        self.pull_back(inputs, passes, horizon);
        for t in (0..horizon).rev() {
            self.step(inputs, chunk, t, needs_cost);
            self.pull_back(inputs, passes, t);
        }
    }

    /// `lam_N` and `g_N`: the objective's terminal cotangents, plus the
    /// cost of `h(s_N)`.
    fn terminal<S: System, O: Objective>(&mut self, inputs: &Inputs<'_, S, O>, chunk: &mut O::Chunk, needs_cost: bool) {
        let paths = inputs.paths;
        let ((n, m, _), rows, horizon) = (paths.dims(), paths.rows(), paths.horizon());
        for (k, head) in inputs.heads.iter().enumerate() {
            inputs.objective.terminal(chunk, paths, head, &mut self.lam[k][..rows * n], &mut self.g[k][..rows * m]);
        }
        if !needs_cost {
            return;
        }
        let _span = phase_meter::span(Phase::Plant);
        for i in 0..rows {
            if !inputs.objective.counts_constraint(chunk, i, horizon) {
                continue;
            }
            paths.state(horizon, i, &mut self.s);
            let h = self.jac.constraint(inputs.system, &self.s, &mut self.hs);
            let w = inputs.objective.constraint_cotangent(h);
            for (lam, beta) in self.lam.iter_mut().zip(&self.beta) {
                for j in 0..n {
                    lam[i + j * rows] += beta * w * self.hs[j];
                }
            }
        }
    }

    /// One step back, from `lam_{t+1}` to `lam_t` and `g_t`, before the
    /// actor's part of `lam_t` is added.
    fn step<S: System, O: Objective>(
        &mut self,
        inputs: &Inputs<'_, S, O>,
        chunk: &O::Chunk,
        t: usize,
        needs_cost: bool,
    ) {
        let _span = phase_meter::span(Phase::Plant);
        let (objective, paths) = (inputs.objective, inputs.paths);
        self.rho.clear();
        self.rho.extend(inputs.heads.iter().map(|h| objective.reward_cotangent(h, t)));
        if self.affine == AffineParts::ALL {
            self.step_columns(inputs, chunk, t, needs_cost);
            return;
        }
        let needs_reward = self.rho.iter().any(Option::is_some);
        for i in 0..paths.rows() {
            paths.state(t, i, &mut self.s);
            paths.action(t, i, &mut self.a);
            let want_cost = needs_cost && t >= 1 && objective.counts_constraint(chunk, i, t);
            self.derivatives(inputs, t, i, needs_reward, want_cost);
            let cost_w = if want_cost { objective.constraint_cotangent(self.local.constraint) } else { 0.0 };
            for k in 0..inputs.heads.len() {
                self.step_row(k, i, paths.rows(), cost_w);
            }
        }
    }

    /// [`Adjoint::step`] for a plant whose dynamics, reward and constraint
    /// are all affine: every derivative is a constant, so each head's step
    /// is a few whole-column passes. Each element gets the operations of
    /// [`Adjoint::step_row`] in the same order, so the results are the same
    /// bit for bit.
    fn step_columns<S, O: Objective>(
        &mut self,
        inputs: &Inputs<'_, S, O>,
        chunk: &O::Chunk,
        t: usize,
        needs_cost: bool,
    ) {
        let (objective, paths) = (inputs.objective, inputs.paths);
        let rows = paths.rows();
        if rows == 0 {
            return;
        }
        for (i, w) in self.cost_slopes[..rows].iter_mut().enumerate() {
            let counted = needs_cost && t >= 1 && objective.counts_constraint(chunk, i, t);
            // An affine constraint's value is the forward pass's `h(s_t)`.
            *w = if counted { objective.constraint_cotangent(paths.constraint(t - 1, i)) } else { 0.0 };
        }
        for k in 0..inputs.heads.len() {
            self.columns_step(k, rows);
            std::mem::swap(&mut self.lam[k], &mut self.lam_next);
        }
    }

    /// Head `k`'s `g_t` into `g` and `lam_t` into `lam_next`, a column at a
    /// time, from the constant derivatives in `self.local`.
    fn columns_step(&mut self, k: usize, rows: usize) {
        let (n, m) = (self.s.len(), self.a.len());
        let (rho, beta, local) = (self.rho[k], self.beta[k], &self.local);
        let (lam, g) = (&self.lam[k][..rows * n], &mut self.g[k][..rows * m]);
        let (slopes, next) = (&self.cost_slopes[..rows], &mut self.lam_next[..rows * n]);
        wide(
            #[inline(always)]
            || {
                for (kk, out) in g.chunks_exact_mut(rows).enumerate() {
                    out.fill(rho.map_or(0.0, |rho| rho * local.ra[kk]));
                    add_scaled_columns(out, lam, rows, local.fa.col_as_slice(kk));
                }
                for (j, out) in next.chunks_exact_mut(rows).enumerate() {
                    out.fill(rho.map_or(0.0, |rho| rho * local.rs[j]));
                    add_scaled_columns(out, lam, rows, local.fs.col_as_slice(j));
                    let hs = local.hs[j];
                    for (v, &w) in out.iter_mut().zip(slopes) {
                        if w != 0.0 {
                            *v += beta * w * hs;
                        }
                    }
                }
            },
        );
    }

    /// Trajectory `i`'s derivatives at step `t` into `self.local`: all in
    /// one set of dual passes, or, for a plant with affine dynamics, only
    /// the reward's and the constraint's that are not constant. An affine
    /// constraint's value is the forward pass's `h(s_t)`, the same number.
    fn derivatives<S: System, O: Objective>(
        &mut self,
        inputs: &Inputs<'_, S, O>,
        t: usize,
        i: usize,
        want_reward: bool,
        want_cost: bool,
    ) {
        let (system, local) = (inputs.system, &mut self.local);
        if !self.affine.dynamics {
            let xi = inputs.paths.noise(t, i);
            self.jac.local(system, &self.s, &self.a, xi, want_reward, want_cost, local);
            return;
        }
        if want_reward && !self.affine.reward {
            self.jac.reward(system, &self.s, &self.a, &mut local.rs, &mut local.ra);
        }
        if want_cost {
            local.constraint = if self.affine.constraint {
                inputs.paths.constraint(t - 1, i)
            } else {
                self.jac.constraint(system, &self.s, &mut local.hs)
            };
        }
    }

    /// Head `k`, trajectory `i`: `g_t = rho dr/da + lam_{t+1} df/da` and
    /// `lam_t = rho dr/ds + lam_{t+1} df/ds + beta c' dh/ds`.
    fn step_row(&mut self, k: usize, i: usize, rows: usize, cost_w: f64) {
        let (n, m) = (self.s.len(), self.a.len());
        let (rho, beta, local) = (self.rho[k], self.beta[k], &self.local);
        let (lam, g) = (&mut self.lam[k], &mut self.g[k]);
        for kk in 0..m {
            let fa = local.fa.col_as_slice(kk);
            let mut v = rho.map_or(0.0, |rho| rho * local.ra[kk]);
            for j in 0..n {
                v += lam[i + j * rows] * fa[j];
            }
            g[i + kk * rows] = v;
        }
        for j in 0..n {
            let fs = local.fs.col_as_slice(j);
            let mut v = rho.map_or(0.0, |rho| rho * local.rs[j]);
            for l in 0..n {
                v += lam[i + l * rows] * fs[l];
            }
            if cost_w != 0.0 {
                v += beta * cost_w * local.hs[j];
            }
            self.lam_new[j] = v;
        }
        for j in 0..n {
            lam[i + j * rows] = self.lam_new[j];
        }
    }

    /// Every head's `g_t` through the actor at step `t`.
    fn pull_back<S, O: Objective>(&mut self, inputs: &Inputs<'_, S, O>, passes: &mut ActorPasses<T>, t: usize) {
        let paths = inputs.paths;
        let ((n, m, _), rows) = (paths.dims(), paths.rows());
        for k in 0..inputs.heads.len() {
            let (g, lam) = (&self.g[k][..rows * m], &mut self.lam[k][..rows * n]);
            passes.pull_back(inputs.actor, (t, rows), paths.actions(t), g, &mut self.grads[k], lam);
        }
    }
}

/// `out += sum_l lam[:, l] coefficients[l]` over the columns of the
/// `rows`-row column-major `lam`, one column after another.
#[inline(always)]
fn add_scaled_columns(out: &mut [f64], lam: &[f64], rows: usize, coefficients: &[f64]) {
    for (column, &c) in lam.chunks_exact(rows).zip(coefficients) {
        out.iter_mut().zip(column).for_each(|(v, l)| *v += l * c);
    }
}
