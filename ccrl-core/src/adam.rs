//! The Adam optimiser on flat parameter vectors.

use serde::{Deserialize, Serialize};

/// Adam (Kingma and Ba, 2015) with bias correction, for **ascent** or
/// descent as the caller chooses by the sign of the gradient it passes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    beta1: f64,
    beta2: f64,
    epsilon: f64,
    step: u64,
    m: Vec<f64>,
    v: Vec<f64>,
}

impl Adam {
    /// Adam with the usual constants `beta1 = 0.9`, `beta2 = 0.999`,
    /// `epsilon = 1e-8` for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self::with_constants(n, 0.9, 0.999, 1e-8)
    }

    /// Adam with chosen constants.
    pub fn with_constants(n: usize, beta1: f64, beta2: f64, epsilon: f64) -> Self {
        Self { beta1, beta2, epsilon, step: 0, m: vec![0.0; n], v: vec![0.0; n] }
    }

    /// Number of parameters it optimises.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether it optimises no parameter at all.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Moves `params` one step **down** `grad` with learning rate `lr`
    /// (pass the negated gradient to ascend).
    ///
    /// # Panics
    /// If the lengths differ from the optimiser's size.
    pub fn descend(&mut self, params: &mut [f64], grad: &[f64], lr: f64) {
        assert_eq!(params.len(), self.m.len(), "parameter count");
        assert_eq!(grad.len(), self.m.len(), "gradient length");
        self.step += 1;
        let t = self.step as i32;
        let c1 = 1.0 - self.beta1.powi(t);
        let c2 = 1.0 - self.beta2.powi(t);
        let (b1, b2, eps) = (self.beta1, self.beta2, self.epsilon);
        for (((p, g), m), v) in params.iter_mut().zip(grad).zip(&mut self.m).zip(&mut self.v) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= lr * (*m / c1) / ((*v / c2).sqrt() + eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_learning_rate_against_the_gradient() {
        let mut adam = Adam::new(2);
        let mut p = [1.0, -1.0];
        adam.descend(&mut p, &[3.0, -0.5], 0.1);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] + 0.9).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut adam = Adam::new(1);
        let mut p = [5.0];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.5)];
            adam.descend(&mut p, &g, 0.05);
        }
        assert!((p[0] - 1.5).abs() < 1e-3, "{p:?}");
    }
}
