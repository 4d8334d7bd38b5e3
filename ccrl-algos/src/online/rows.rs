//! The row builder: one walk over a QP's entries that writes either the
//! sparsity pattern or the values, so the two cannot disagree.
//!
//! A controller writes its QP in one function taking a [`RowWriter`]. It is
//! called once with a pattern writer, when the solver is built, and at
//! every step with a value writer. The value writer checks (in debug
//! builds) that every entry lands where the pattern put it.

use super::layout::Layout;
use crate::qp::SparsePattern;
use ccrl_core::bounds::ActionBounds;

/// Writes the entries of `P` (upper triangle), `q`, `A` and `b` of an
/// online QP, in one fixed order. See the module documentation.
#[derive(Debug)]
pub struct RowWriter<'a> {
    layout: Layout,
    z: f64,
    target: Target<'a>,
}

/// Which matrix an entry belongs to.
#[derive(Debug, Clone, Copy)]
enum Matrix {
    P,
    A,
}

#[derive(Debug)]
enum Target<'a> {
    Pattern { p: &'a mut SparsePattern, a: &'a mut SparsePattern },
    Values(Values<'a>),
}

/// The value buffers of one fill, and the patterns they must follow.
#[derive(Debug)]
pub(crate) struct Values<'a> {
    pub(crate) patterns: (&'a SparsePattern, &'a SparsePattern),
    pub(crate) p: &'a mut [f64],
    pub(crate) q: &'a mut [f64],
    pub(crate) a: &'a mut [f64],
    pub(crate) b: &'a mut [f64],
    pub(crate) next: (usize, usize),
}

impl<'a> RowWriter<'a> {
    /// A writer that declares entries in `p` and `a`.
    pub(crate) fn pattern(layout: Layout, p: &'a mut SparsePattern, a: &'a mut SparsePattern) -> Self {
        Self { layout, z: 0.0, target: Target::Pattern { p, a } }
    }

    /// A writer of values, with tightening factor `z`.
    pub(crate) fn values(layout: Layout, z: f64, values: Values<'a>) -> Self {
        Self { layout, z, target: Target::Values(values) }
    }

    /// Whether every declared entry has been written (always true for a
    /// pattern writer).
    pub(crate) fn complete(&self) -> bool {
        match &self.target {
            Target::Pattern { .. } => true,
            Target::Values(x) => x.next == (x.patterns.0.len(), x.patterns.1.len()),
        }
    }

    /// The QP's layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Entry `(row, col)` of `P` (`row <= col`) with value `v`; repeated
    /// entries are summed.
    pub fn objective(&mut self, row: usize, col: usize, v: f64) {
        self.put(Matrix::P, row, col, v);
    }

    /// Entry `(row, col)` of `A` with value `v`.
    pub fn entry(&mut self, row: usize, col: usize, v: f64) {
        self.put(Matrix::A, row, col, v);
    }

    /// Declares entry `(row, col)` of `P` or `A`, or writes its value at the
    /// next handle, checking that the handle is that entry's.
    fn put(&mut self, matrix: Matrix, row: usize, col: usize, v: f64) {
        match (&mut self.target, matrix) {
            (Target::Pattern { p, .. }, Matrix::P) => {
                p.add(row, col);
            }
            (Target::Pattern { a, .. }, Matrix::A) => {
                a.add(row, col);
            }
            (Target::Values(x), matrix) => {
                let (pattern, values, next) = match matrix {
                    Matrix::P => (x.patterns.0, &mut *x.p, &mut x.next.0),
                    Matrix::A => (x.patterns.1, &mut *x.a, &mut x.next.1),
                };
                debug_assert_eq!(pattern.entry(*next), (row, col), "{matrix:?} entry out of step with the pattern");
                values[*next] = v;
                *next += 1;
            }
        }
    }

    /// Sets `q[i] = v` (`q` starts at zero at every fill).
    pub fn set_linear(&mut self, i: usize, v: f64) {
        if let Target::Values(x) = &mut self.target {
            x.q[i] = v;
        }
    }

    /// Adds `v` to `q[i]`.
    pub fn add_linear(&mut self, i: usize, v: f64) {
        if let Target::Values(x) = &mut self.target {
            x.q[i] += v;
        }
    }

    /// Sets `b[row] = v` (`b` starts at zero at every fill).
    pub fn rhs(&mut self, row: usize, v: f64) {
        if let Target::Values(x) = &mut self.target {
            x.b[row] = v;
        }
    }

    /// Tightened row `i`, linearised at `w̄`:
    /// `Σ_j c_j w_j - t_i <= -h̄_i - z σ_i + Σ_j c_j w̄_j`, i.e.
    /// `h̄_i + c (w - w̄) + z σ_i <= t_i`, from the terms `(variable, c_j, w̄_j)`.
    pub fn tightened(&mut self, i: usize, h: f64, sigma: f64, terms: impl IntoIterator<Item = (usize, f64, f64)>) {
        let row = self.layout.tightened_row(i);
        let mut rhs = -h - self.z * sigma;
        for (col, c, point) in terms {
            self.entry(row, col, c);
            rhs += c * point;
        }
        self.entry(row, self.layout.slack(i), -1.0);
        self.rhs(row, rhs);
    }

    /// The frame every online QP shares: `t_i >= 0` with the exact L1
    /// penalty `penalty` on each slack, and the action box on the bounded
    /// decisions.
    pub fn slacks_and_bounds(&mut self, bounds: &ActionBounds, penalty: f64) {
        let layout = self.layout;
        for i in 0..layout.soft_rows {
            self.entry(layout.slack_row(i), layout.slack(i), -1.0);
            self.set_linear(layout.slack(i), penalty);
        }
        let m = bounds.dim();
        for j in 0..layout.bounded {
            let row = layout.bound_row(j);
            self.entry(row, j, 1.0);
            self.entry(row + 1, j, -1.0);
            self.rhs(row, bounds.high()[j % m]);
            self.rhs(row + 1, -bounds.low()[j % m]);
        }
    }
}
