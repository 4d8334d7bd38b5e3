//! Where the variables and rows of an online controller's QP go.
//!
//! Every online QP has the same frame around its own part:
//!
//! ```text
//! variables:  [ decisions (the bounded ones first) | slacks t_0 .. t_{R-1} ]
//! rows:       [ equalities | tightened rows | -t_i <= 0 | bound rows ]
//! ```
//!
//! with one slack per tightened row and two bound rows (`v <= high`,
//! `-v <= -low`) per bounded decision. The controller declares the sizes;
//! [`Layout`] turns them into indices.

/// Sizes of an online QP; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Decision variables (actions, predicted states, ...), slacks excluded.
    pub decisions: usize,
    /// The first `bounded` decisions are actions inside the action box;
    /// decision `j` has the bounds of action component `j % m`.
    pub bounded: usize,
    /// Equality rows, which come first.
    pub equalities: usize,
    /// Tightened (soft) rows, each with its own slack.
    pub soft_rows: usize,
}

impl Layout {
    /// Number of variables.
    pub fn variables(&self) -> usize {
        self.decisions + self.soft_rows
    }

    /// Number of constraint rows.
    pub fn rows(&self) -> usize {
        self.equalities + 2 * self.soft_rows + 2 * self.bounded
    }

    /// Variable index of the slack of tightened row `i`.
    pub fn slack(&self, i: usize) -> usize {
        self.decisions + i
    }

    /// Row index of tightened row `i`.
    pub fn tightened_row(&self, i: usize) -> usize {
        self.equalities + i
    }

    /// Row index of `-t_i <= 0`.
    pub fn slack_row(&self, i: usize) -> usize {
        self.equalities + self.soft_rows + i
    }

    /// Row index of the upper bound of decision `j`; the lower bound is the
    /// next row.
    pub fn bound_row(&self, j: usize) -> usize {
        self.equalities + 2 * self.soft_rows + 2 * j
    }
}
