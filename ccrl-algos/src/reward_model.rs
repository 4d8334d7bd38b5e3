//! A local quadratic model of a plant's reward, for the QPs of the online
//! controllers: value, gradient and Hessian in `(s, a)` by hyper-dual numbers.

use ccrl_core::dual_seed::{constants, pairs};
use ccrl_core::System;
use num_dual::HyperDual64;

/// Buffers for [`RewardModel::expand`]; `w = (s, a)` has `n + m` entries.
#[derive(Debug, Clone)]
pub struct RewardModel {
    n: usize,
    m: usize,
    s: Vec<HyperDual64>,
    a: Vec<HyperDual64>,
    /// `∂r/∂w` after [`RewardModel::expand`].
    pub gradient: Vec<f64>,
    /// `∂²r/∂w²`, `(n + m) x (n + m)` row-major, after [`RewardModel::expand`].
    pub hessian: Vec<f64>,
    /// Room for a curvature matrix derived from the Hessian (same shape),
    /// so callers need no buffer of their own.
    pub curvature: Vec<f64>,
}

impl RewardModel {
    /// Buffers sized for `system`.
    pub fn new<S: System>(system: &S) -> Self {
        let (n, m) = (system.state_dim(), system.action_dim());
        let zero = HyperDual64::from(0.0);
        Self {
            n,
            m,
            s: vec![zero; n],
            a: vec![zero; m],
            gradient: vec![0.0; n + m],
            hessian: vec![0.0; (n + m) * (n + m)],
            curvature: vec![0.0; (n + m) * (n + m)],
        }
    }

    /// Fills [`RewardModel::gradient`] and [`RewardModel::hessian`] at
    /// `(s, a)` and returns `r(s, a)`: one hyper-dual pass per pair of inputs.
    pub fn expand<S: System>(&mut self, system: &S, s: &[f64], a: &[f64]) -> f64 {
        let k = self.n + self.m;
        constants(&mut self.s, s);
        constants(&mut self.a, a);
        let mut value = system.reward(&self.s, &self.a).re;
        let (gradient, hessian) = (&mut self.gradient, &mut self.hessian);
        pairs(&mut self.s, &mut self.a, |i, j, s, a| {
            let r = system.reward(s, a);
            value = r.re;
            gradient[i] = r.eps1;
            hessian[i * k + j] = r.eps1eps2;
            hessian[j * k + i] = r.eps1eps2;
        });
        value
    }
}

/// Makes the symmetric `k x k` matrix `q` (row-major) positive
/// semi-definite by the smallest uniform diagonal shift Gershgorin's
/// theorem proves sufficient; it is untouched if already diagonally dominant.
pub fn make_psd(q: &mut [f64], k: usize) {
    let mut shift: f64 = 0.0;
    for r in 0..k {
        let off: f64 = (0..k).filter(|&c| c != r).map(|c| q[r * k + c].abs()).sum();
        shift = shift.max(off - q[r * k + r]);
    }
    if shift > 0.0 {
        for r in 0..k {
            q[r * k + r] += shift;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_core::bounds::ActionBounds;
    use ccrl_core::Real;
    use rand::Rng;

    struct Quadratic(ActionBounds);

    impl System for Quadratic {
        fn state_dim(&self) -> usize {
            2
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn noise_dim(&self) -> usize {
            1
        }
        fn action_bounds(&self) -> &ActionBounds {
            &self.0
        }
        fn step<D: Real>(&self, s: &[D], _a: &[D], _xi: &[D], next: &mut [D]) {
            next.copy_from_slice(s);
        }
        fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
            s[0] * s[1] * 3.0 - a[0] * a[0] + s[0].sin()
        }
        fn constraint<D: Real>(&self, s: &[D]) -> D {
            s[0]
        }
        fn sample_noise<R: Rng + ?Sized>(&self, _rng: &mut R, xi: &mut [f64]) {
            xi[0] = 0.0;
        }
    }

    #[test]
    fn gradient_and_hessian_are_exact() {
        let plant = Quadratic(ActionBounds::new(vec![-1.0], vec![1.0]).unwrap());
        let mut model = RewardModel::new(&plant);
        let (s, a) = ([0.3, -2.0], [0.5]);
        let r = model.expand(&plant, &s, &a);
        assert!((r - (0.3 * -2.0 * 3.0 - 0.25 + 0.3f64.sin())).abs() < 1e-14);
        let g = [-2.0 * 3.0 + 0.3f64.cos(), 0.3 * 3.0, -1.0];
        for (x, e) in model.gradient.iter().zip(g) {
            assert!((x - e).abs() < 1e-13, "{:?}", model.gradient);
        }
        let h = [-(0.3f64.sin()), 3.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, -2.0];
        for (x, e) in model.hessian.iter().zip(h) {
            assert!((x - e).abs() < 1e-13, "{:?}", model.hessian);
        }
    }

    #[test]
    fn psd_shift_makes_eigenvalues_non_negative() {
        // [[1, 3], [3, 1]] has eigenvalues 4 and -2; the shift adds 2.
        let mut q = [1.0, 3.0, 3.0, 1.0];
        make_psd(&mut q, 2);
        assert_eq!(q, [3.0, 3.0, 3.0, 3.0]);
        let mut dominant = [2.0, 1.0, 1.0, 2.0];
        make_psd(&mut dominant, 2);
        assert_eq!(dominant, [2.0, 1.0, 1.0, 2.0]);
    }
}
