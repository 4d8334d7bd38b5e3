//! Seeding dual numbers, in one place: the forward-mode passes behind
//! every exact derivative of a plant.
//!
//! In the spirit of num-dual's `jacobian`, `gradient` and `hessian`
//! functions, but in place, allocation-free and over the argument slices a
//! plant's functions take (`s`, `a`, `xi`), so that the per-step loops that
//! call them allocate nothing:
//!
//! - [`constants`] loads values with every derivative part zero;
//! - [`columns`] runs one pass per input of one argument with that input
//!   seeded: with [`Dual64`], each pass gives one column of a Jacobian (one
//!   entry of a gradient);
//! - [`pairs`] runs one pass per pair of inputs across two arguments: with
//!   [`HyperDual64`], each gives a first derivative and one entry of the
//!   Hessian's upper triangle.

use num_dual::{Dual64, HyperDual64};

/// A dual number whose derivative directions can be seeded.
pub trait Seed: Copy {
    /// Sets the derivative part of direction `slot` (0 or 1; a number with
    /// one direction ignores `slot`) to `v`.
    fn seed(&mut self, slot: usize, v: f64);
}

impl Seed for Dual64 {
    fn seed(&mut self, _slot: usize, v: f64) {
        self.eps = v;
    }
}

impl Seed for HyperDual64 {
    fn seed(&mut self, slot: usize, v: f64) {
        if slot == 0 {
            self.eps1 = v;
        } else {
            self.eps2 = v;
        }
    }
}

/// Loads `x` into `dst` as constants: every derivative part zero.
pub fn constants<D: From<f64>>(dst: &mut [D], x: &[f64]) {
    for (d, &v) in dst.iter_mut().zip(x) {
        *d = D::from(v);
    }
}

/// For every input `j` of `x`: seeds it, calls `f(j, x)`, and unseeds it,
/// so `x` is left as it was.
pub fn columns<D: Seed>(x: &mut [D], mut f: impl FnMut(usize, &[D])) {
    for j in 0..x.len() {
        x[j].seed(0, 1.0);
        f(j, x);
        x[j].seed(0, 0.0);
    }
}

/// For every pair `i <= j` of inputs of the concatenation `(x, y)`: seeds
/// `i` in the first direction and `j` in the second, calls `f(i, j, x, y)`,
/// and unseeds both: `k (k + 1) / 2` passes for `k` inputs.
pub fn pairs<D: Seed>(x: &mut [D], y: &mut [D], mut f: impl FnMut(usize, usize, &[D], &[D])) {
    let k = x.len() + y.len();
    for i in 0..k {
        entry(x, y, i).seed(0, 1.0);
        for j in i..k {
            entry(x, y, j).seed(1, 1.0);
            f(i, j, x, y);
            entry(x, y, j).seed(1, 0.0);
        }
        entry(x, y, i).seed(0, 0.0);
    }
}

/// Input `j` of the concatenation `(x, y)`.
fn entry<'d, D>(x: &'d mut [D], y: &'d mut [D], j: usize) -> &'d mut D {
    if j < x.len() {
        &mut x[j]
    } else {
        &mut y[j - x.len()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_give_a_jacobian_and_pairs_a_hessian() {
        let mut x = [Dual64::from(0.0); 2];
        constants(&mut x, &[2.0, 3.0]);
        let mut jac = [0.0; 2];
        columns(&mut x, |j, x| jac[j] = (x[0] * x[0] * x[1]).eps);
        assert_eq!(jac, [12.0, 4.0]);
        assert!(x.iter().all(|d| d.eps == 0.0), "inputs are left unseeded");

        let (mut s, mut a) = ([HyperDual64::from(2.0)], [HyperDual64::from(3.0)]);
        let mut hess = [[0.0; 2]; 2];
        pairs(&mut s, &mut a, |i, j, s, a| hess[i][j] = (s[0] * s[0] * a[0]).eps1eps2);
        assert_eq!(hess, [[6.0, 4.0], [0.0, 0.0]]);
    }
}
