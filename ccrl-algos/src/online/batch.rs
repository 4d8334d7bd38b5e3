//! Batches for online controllers, which act one state at a time: gather a
//! row of the column-major batch, act, scatter the action back.

use faer::MatRef;

/// Buffers for one row of a batch.
#[derive(Debug, Clone, Default)]
pub struct RowBuffers {
    state: Vec<f64>,
    action: Vec<f64>,
}

impl RowBuffers {
    /// Buffers for states of `n` and actions of `m` components.
    pub fn new(n: usize, m: usize) -> Self {
        Self { state: vec![0.0; n], action: vec![0.0; m] }
    }

    /// Calls `act(r, s_r, a_r)` for every row `r` of `states`, and writes
    /// each `a_r` into the column-major `actions` (`rows x m`).
    pub fn each_row(
        &mut self,
        states: MatRef<'_, f64>,
        actions: &mut [f64],
        mut act: impl FnMut(usize, &[f64], &mut [f64]),
    ) {
        let rows = states.nrows();
        for r in 0..rows {
            for (j, s) in self.state.iter_mut().enumerate() {
                *s = states[(r, j)];
            }
            act(r, &self.state, &mut self.action);
            scatter(&self.action, actions, rows, r);
        }
    }
}

/// Row `r` of the column-major `batch` (`rows x out.len()`) into `out`.
pub fn gather(batch: &[f64], rows: usize, r: usize, out: &mut [f64]) {
    for (k, v) in out.iter_mut().enumerate() {
        *v = batch[r + k * rows];
    }
}

/// `row` into row `r` of the column-major `batch` (`rows x row.len()`).
pub fn scatter(row: &[f64], batch: &mut [f64], rows: usize, r: usize) {
    for (k, &v) in row.iter().enumerate() {
        batch[r + k * rows] = v;
    }
}
