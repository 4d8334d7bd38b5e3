//! Checked reading of numpy arrays handed in from Python: dtype, shape and
//! finiteness are checked before a value is used, and each error says what
//! was expected, so bad input is a Python exception, never a crash.

use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// How many rows an input must have.
#[derive(Debug, Clone, Copy)]
pub enum RowCount {
    /// One vector `(width,)` or a batch `(B, width)`, any `B >= 1`.
    Any,
    /// A batch of exactly this many rows `(rows, width)`; one row may also
    /// come as `(width,)`.
    Exactly(usize),
}

/// The float64 array `obj`, borrowed for reading; a `TypeError` naming the
/// dtype or type otherwise.
pub fn float64_array<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        return a.try_readonly().map_err(|e| PyValueError::new_err(format!("{what}: {e}")));
    }
    if let Ok(u) = obj.cast::<PyUntypedArray>() {
        return Err(PyTypeError::new_err(format!("{what}: expected dtype float64, got {}", u.dtype())));
    }
    Err(PyTypeError::new_err(format!(
        "{what}: expected a numpy array of dtype float64, got {}",
        obj.get_type().name()?
    )))
}

/// Copies the rows of `a` (shape `(width,)` or `(rows, width)`) into `out`,
/// row-major, after checking the shape against `rows` and that every value
/// is finite. Returns the row count and whether `a` was one vector.
pub fn read_rows(
    a: &PyReadonlyArrayDyn<'_, f64>,
    what: &str,
    width: usize,
    rows: RowCount,
    out: &mut Vec<f64>,
) -> PyResult<(usize, bool)> {
    let shape = a.shape();
    let expected = || match rows {
        RowCount::Any => format!("({width},) or (B, {width})"),
        RowCount::Exactly(1) => format!("({width},) or (1, {width})"),
        RowCount::Exactly(r) => format!("({r}, {width})"),
    };
    let (count, single) = match (shape, rows) {
        ([w], RowCount::Any | RowCount::Exactly(1)) if *w == width => (1, true),
        ([r, w], RowCount::Any) if *w == width && *r >= 1 => (*r, false),
        ([r, w], RowCount::Exactly(e)) if *w == width && *r == e => (*r, false),
        _ => {
            return Err(PyValueError::new_err(format!(
                "{what}: expected shape {}, got {}",
                expected(),
                shape_text(shape)
            )))
        }
    };
    out.clear();
    match a.as_slice() {
        Ok(s) => out.extend_from_slice(s),
        Err(_) => out.extend(a.as_array().iter().copied()),
    }
    check_finite(out, what, width)?;
    Ok((count, single))
}

/// A `ValueError` naming the first non-finite value of the row-major
/// `values` (`width` per row).
pub fn check_finite(values: &[f64], what: &str, width: usize) -> PyResult<()> {
    match values.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{what}: value {} at row {}, column {} is not finite",
            values[i],
            i / width,
            i % width
        ))),
    }
}

/// A shape as numpy prints it: `(3,)`, `(4, 2)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!("({})", shape.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    }
}

/// Clips every action row of `actions` (row-major, `width` per row) into
/// `[low, high]`; returns whether any value was moved.
pub fn clip_rows(actions: &mut [f64], low: &[f64], high: &[f64]) -> bool {
    let mut clipped = false;
    for row in actions.chunks_exact_mut(low.len()) {
        for ((a, l), h) in row.iter_mut().zip(low).zip(high) {
            let c = a.clamp(*l, *h);
            clipped |= c != *a;
            *a = c;
        }
    }
    clipped
}

/// Row-major `rows x width` into column-major.
pub fn to_column_major(row_major: &[f64], rows: usize, width: usize, out: &mut Vec<f64>) {
    out.clear();
    out.resize(rows * width, 0.0);
    for (i, row) in row_major.chunks_exact(width).enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[i + j * rows] = *v;
        }
    }
}

/// Column-major `rows x width` into row-major.
pub fn to_row_major(col_major: &[f64], rows: usize, width: usize, out: &mut [f64]) {
    for (j, col) in col_major.chunks_exact(rows).enumerate() {
        for (i, v) in col.iter().enumerate() {
            out[i * width + j] = *v;
        }
    }
}
