//! An online QP with soft tightened rows: its layout, its value buffers and
//! its solver, filled by one walk ([`RowWriter`]).

use super::layout::Layout;
use super::rows::{RowWriter, Values};
use crate::qp::{Qp, QpSettings, QpStatus, SparsePattern};

/// Slack above which a tightened row counts as relaxed.
pub const SOFT_TOLERANCE: f64 = 1e-5;

/// A QP of fixed structure with exact-L1 soft tightened rows.
#[derive(Debug)]
pub struct SoftQp {
    layout: Layout,
    z: f64,
    qp: Qp,
    p: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl SoftQp {
    /// The QP whose entries `write` declares (called once, with a pattern
    /// writer), with tightening factor `z` and solver settings `settings`.
    pub fn new(layout: Layout, z: f64, settings: QpSettings, write: impl FnOnce(&mut RowWriter<'_>)) -> Self {
        let vars = layout.variables();
        let mut p = SparsePattern::new(vars, vars);
        let mut a = SparsePattern::new(layout.rows(), vars);
        write(&mut RowWriter::pattern(layout, &mut p, &mut a));
        let (np, na) = (p.len(), a.len());
        Self {
            layout,
            z,
            qp: Qp::new(p, a, layout.equalities, settings),
            p: vec![0.0; np],
            q: vec![0.0; vars],
            a: vec![0.0; na],
            b: vec![0.0; layout.rows()],
        }
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Writes this step's values: `q` and `b` start at zero, then `write`
    /// walks the entries in the order it declared them.
    pub fn fill(&mut self, write: impl FnOnce(&mut RowWriter<'_>)) {
        self.q.iter_mut().for_each(|v| *v = 0.0);
        self.b.iter_mut().for_each(|v| *v = 0.0);
        let values = Values {
            patterns: self.qp.patterns(),
            p: &mut self.p,
            q: &mut self.q,
            a: &mut self.a,
            b: &mut self.b,
            next: (0, 0),
        };
        let mut writer = RowWriter::values(self.layout, self.z, values);
        write(&mut writer);
        debug_assert!(writer.complete(), "fewer entries written than declared");
    }

    /// Solves with the values of the last fill.
    pub fn solve(&mut self) -> QpStatus {
        self.qp.solve(&self.p, &self.q, &self.a, &self.b)
    }

    /// The last solution (valid after [`QpStatus::Solved`]).
    pub fn solution(&self) -> &[f64] {
        self.qp.solution()
    }

    /// Whether the last solution relaxed some tightened row.
    pub fn softened(&self) -> bool {
        self.solution()[self.layout.slack(0)..].iter().any(|&t| t > SOFT_TOLERANCE)
    }

    /// Solver iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.qp.iterations()
    }

    /// Forgets the built solver ([`Qp::reset`]).
    pub fn reset(&mut self) {
        self.qp.reset();
    }
}
