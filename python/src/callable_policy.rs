//! Any Python callable as a ccrl policy, so that the evaluator runs a
//! user's NumPy or PyTorch policy on the very streams it uses for ccrl's
//! own controllers.

use crate::arrays::{check_finite, clip_rows, float64_array, read_rows, to_column_major, RowCount};
use ccrl_cli::batch_plant::BatchPolicy;
use ccrl_core::bounds::ActionBounds;
use faer::MatRef;
use numpy::{PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::sync::Mutex;

/// A Python callable from a batch of states `(B, n)` to actions `(B, m)`
/// (or `(B,)` when `m = 1`). Actions outside the bounds are clipped into
/// them; non-finite actions, wrong shapes and exceptions stop the
/// evaluation, which then raises the first of them.
pub struct CallablePolicy {
    callable: Py<PyAny>,
    n: usize,
    m: usize,
    bounds: ActionBounds,
    error: Mutex<Option<PyErr>>,
}

impl CallablePolicy {
    /// The policy calling `callable` for a plant of state dimension `n`
    /// and action bounds `bounds`.
    pub fn new(callable: Py<PyAny>, n: usize, bounds: ActionBounds) -> Self {
        Self { callable, n, m: bounds.dim(), bounds, error: Mutex::new(None) }
    }

    /// The first error the callable raised, if any.
    pub fn take_error(&self) -> Option<PyErr> {
        self.error.lock().map(|mut e| e.take()).unwrap_or(None)
    }

    fn failed(&self) -> bool {
        self.error.lock().map(|e| e.is_some()).unwrap_or(true)
    }

    /// Calls the callable on the column-major `states` and writes its
    /// checked, clipped actions into `actions`, column-major.
    fn call(&self, py: Python<'_>, states: MatRef<'_, f64>, actions: &mut [f64]) -> PyResult<()> {
        let rows = states.nrows();
        let obs = PyArray2::<f64>::zeros(py, [rows, self.n], false);
        {
            let mut w = obs.readwrite();
            let dst = w.as_slice_mut().expect("a new array is contiguous");
            for i in 0..rows {
                for j in 0..self.n {
                    dst[i * self.n + j] = states[(i, j)];
                }
            }
        }
        let mut result = self.callable.bind(py).call1((obs,))?;
        if result.cast::<PyArrayDyn<f64>>().is_err() {
            // Lists, float32 arrays, CPU tensors: whatever numpy reads.
            result = py.import("numpy")?.call_method1("asarray", (result, "float64"))?;
        }
        let array = float64_array(&result, "policy output")?;
        let mut row_major = Vec::with_capacity(rows * self.m);
        if self.m == 1 && array.shape() == [rows] {
            row_major.extend(array.as_array().iter().copied());
            check_finite(&row_major, "policy output", 1)?;
        } else {
            read_rows(&array, "policy output", self.m, RowCount::Exactly(rows), &mut row_major)?;
        }
        clip_rows(&mut row_major, self.bounds.low(), self.bounds.high());
        let mut cols = Vec::new();
        to_column_major(&row_major, rows, self.m, &mut cols);
        actions.copy_from_slice(&cols);
        Ok(())
    }
}

impl BatchPolicy for CallablePolicy {
    fn state_dim(&self) -> usize {
        self.n
    }

    fn action_dim(&self) -> usize {
        self.m
    }

    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64]) {
        if self.failed() {
            actions.fill(0.0);
            return;
        }
        let outcome = Python::attach(|py| self.call(py, states, actions));
        if let Err(e) = outcome {
            actions.fill(0.0);
            if let Ok(mut slot) = self.error.lock() {
                slot.get_or_insert(e);
            }
        }
    }
}
