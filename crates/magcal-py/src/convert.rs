//! NumPy in, NumPy out.
//!
//! Input: a C-contiguous, aligned, native-endian float64 array of the
//! expected shape is *borrowed* — the Rust core reads NumPy's buffer
//! directly (`as_slice()` → `as_chunks::<3>()`, no copy). Anything else that
//! NumPy can turn into real numbers (float32, integers, F-ordered or strided
//! views, nested lists) is converted once with
//! `numpy.ascontiguousarray(x, dtype=float64)`: a documented copy. Wrong
//! shapes raise `ValueError` naming the expected shape; non-numeric dtypes
//! (complex, strings, objects) raise `TypeError`.
//!
//! Output: fresh NumPy arrays that the caller owns; matrices are row-major
//! (`out[i, j]` is row `i`, column `j`, whatever nalgebra's storage).

use magcal_core::Axis;
use magcal_core::calibration::matrix_rows;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use numpy::{
    PyArray1, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PyString};

/// The shape an argument must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// `(N, 3)`: samples, one row each.
    Rows3,
    /// `(3,)`: one sample or vector.
    Vec3,
    /// `(3,)` or `(N, 3)`.
    Vec3OrRows3,
    /// `(3, 3)`.
    Mat3,
    /// `(n, n)`, any n ≥ 1.
    Square,
    /// `(n,)`, any n.
    Vector,
}

impl Shape {
    fn text(self) -> &'static str {
        match self {
            Shape::Rows3 => "(N, 3)",
            Shape::Vec3 => "(3,)",
            Shape::Vec3OrRows3 => "(3,) or (N, 3)",
            Shape::Mat3 => "(3, 3)",
            Shape::Square => "(n, n)",
            Shape::Vector => "(n,)",
        }
    }

    fn accepts(self, shape: &[usize]) -> bool {
        match self {
            Shape::Rows3 => shape.len() == 2 && shape[1] == 3,
            Shape::Vec3 => shape == [3],
            Shape::Vec3OrRows3 => shape == [3] || (shape.len() == 2 && shape[1] == 3),
            Shape::Mat3 => shape == [3, 3],
            Shape::Square => shape.len() == 2 && shape[0] == shape[1] && shape[0] > 0,
            Shape::Vector => shape.len() == 1,
        }
    }
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A float64 array of a checked shape, borrowed from the caller's object or
/// converted from it.
pub struct F64Array<'py> {
    array: PyReadonlyArrayDyn<'py, f64>,
    /// `true` when the input had to be converted (a copy was made).
    pub copied: bool,
}

impl<'py> F64Array<'py> {
    /// The shape.
    pub fn shape(&self) -> &[usize] {
        self.array.shape()
    }

    /// The elements in C order.
    ///
    /// # Errors
    /// Never in practice: the array is C-contiguous by construction.
    pub fn flat(&self) -> PyResult<&[f64]> {
        self.array
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("internal: array not contiguous: {e}")))
    }

    /// The rows of an `(N, 3)` array (or the one row of a `(3,)` array),
    /// without a copy.
    ///
    /// # Errors
    /// As [`F64Array::flat`].
    pub fn rows(&self) -> PyResult<&[[f64; 3]]> {
        Ok(self.flat()?.as_chunks::<3>().0)
    }

    /// A `(3,)` array as a vector.
    ///
    /// # Errors
    /// As [`F64Array::flat`].
    pub fn vector3(&self) -> PyResult<Vector3<f64>> {
        let f = self.flat()?;
        Ok(Vector3::new(f[0], f[1], f[2]))
    }

    /// A `(3, 3)` array as a matrix (row-major input).
    ///
    /// # Errors
    /// As [`F64Array::flat`].
    pub fn matrix3(&self) -> PyResult<Matrix3<f64>> {
        let f = self.flat()?;
        Ok(Matrix3::from_row_slice(f))
    }

    /// An `(n, n)` array as a matrix (row-major input).
    ///
    /// # Errors
    /// As [`F64Array::flat`].
    pub fn dmatrix(&self) -> PyResult<DMatrix<f64>> {
        let n = self.shape()[0];
        Ok(DMatrix::from_row_slice(n, n, self.flat()?))
    }

    /// An `(n,)` array as a vector.
    ///
    /// # Errors
    /// As [`F64Array::flat`].
    pub fn dvector(&self) -> PyResult<DVector<f64>> {
        Ok(DVector::from_column_slice(self.flat()?))
    }
}

fn numpy(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    py.import("numpy")
}

/// Borrows or converts `obj` to a float64 array of shape `shape`; `name` is
/// the argument's name in messages.
///
/// # Errors
/// `TypeError` for a non-numeric dtype or a string, `ValueError` for a
/// wrong shape or something NumPy cannot make an array of.
pub fn f64_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    shape: Shape,
) -> PyResult<F64Array<'py>> {
    let py = obj.py();
    let expect = shape.text();
    if obj.is_none() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be an array of shape {expect}, got None"
        )));
    }
    if obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyBytes>() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be an array of numbers of shape {expect}, got a string"
        )));
    }
    let (arr, mut copied) = match obj.cast::<PyUntypedArray>() {
        Ok(a) => (a.clone(), false),
        Err(_) => {
            let a = numpy(py)?.call_method1("asarray", (obj,)).map_err(|e| {
                PyValueError::new_err(format!(
                    "{name} must be an array of numbers of shape {expect}: {}",
                    e.value(py)
                ))
            })?;
            (a.cast_into::<PyUntypedArray>()?, true)
        }
    };
    let kind = arr.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u') {
        let dtype = arr.dtype().str()?.to_string();
        let what = match kind {
            b'c' => "complex numbers",
            b'b' => "booleans",
            b'U' | b'S' => "strings",
            b'O' => "Python objects (a ragged or mixed list?)",
            _ => "values of another kind",
        };
        return Err(PyTypeError::new_err(format!(
            "{name} must be an array of real numbers (float64 preferred) of shape {expect}, got dtype {dtype} ({what})"
        )));
    }
    if !shape.accepts(arr.shape()) {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape {expect}, got shape {}",
            shape_text(arr.shape())
        )));
    }
    let f64_view = match arr.cast::<PyArrayDyn<f64>>() {
        Ok(a) if a.is_c_contiguous() && a.is_aligned() => Some(a.clone()),
        _ => None,
    };
    let array = match f64_view {
        Some(a) => a,
        None => {
            copied = true;
            let np = numpy(py)?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("dtype", np.getattr("float64")?)?;
            np.call_method("ascontiguousarray", (&arr,), Some(&kwargs))?
                .cast_into::<PyArrayDyn<f64>>()?
        }
    };
    let array = array.try_readonly().map_err(|e| {
        PyValueError::new_err(format!("{name} cannot be read (it is being written): {e}"))
    })?;
    Ok(F64Array { array, copied })
}

/// Optional `(N, 3)` channel.
///
/// # Errors
/// As [`f64_array`].
pub fn opt_rows<'py>(
    obj: Option<&Bound<'py, PyAny>>,
    name: &str,
) -> PyResult<Option<F64Array<'py>>> {
    match obj {
        Some(o) if !o.is_none() => Ok(Some(f64_array(o, name, Shape::Rows3)?)),
        _ => Ok(None),
    }
}

/// Turn labels: a sequence (list, tuple, NumPy array) of `'x'`, `'y'`,
/// `'z'` (either case) or `''` / `None` for samples outside a turn.
///
/// # Errors
/// `TypeError` for a string or a non-string label, `ValueError` for an
/// unknown label.
pub fn turns(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Option<Axis>>> {
    if obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyBytes>() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a sequence with one label per sample ('x', 'y', 'z' or ''), not a single string"
        )));
    }
    if let Some(out) = unicode_array_turns(obj, name)? {
        return Ok(out);
    }
    let iter = obj.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must be a sequence with one label per sample ('x', 'y', 'z' or ''), got {}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })?;
    let mut out = Vec::new();
    for (i, item) in iter.enumerate() {
        let item = item?;
        if item.is_none() {
            out.push(None);
            continue;
        }
        let text: String = if let Ok(b) = item.cast::<PyBytes>() {
            String::from_utf8_lossy(b.as_bytes()).into_owned()
        } else if let Ok(s) = item.extract::<String>() {
            s
        } else {
            return Err(PyTypeError::new_err(format!(
                "{name}[{i}] must be a string ('x', 'y', 'z' or ''), got {}",
                item.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            )));
        };
        match Axis::parse_label(&text) {
            Ok(a) => out.push(a),
            Err(bad) => {
                return Err(PyValueError::new_err(format!(
                    "{name}[{i}] is '{bad}': a turn label is 'x', 'y', 'z' or '' (not in a turn)"
                )));
            }
        }
    }
    Ok(out)
}

/// Optional turn labels.
///
/// # Errors
/// As [`turns`].
pub fn opt_turns(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
) -> PyResult<Option<Vec<Option<Axis>>>> {
    match obj {
        Some(o) if !o.is_none() => Ok(Some(turns(o, name)?)),
        _ => Ok(None),
    }
}

/// The labels of a one-dimensional NumPy unicode array (dtype kind `U`,
/// what `magcal.simulate` returns and `np.array(["x", ...])` makes), read
/// from its buffer of UCS-4 code points: the same labels and errors as
/// iterating it, without one Python string per sample (10⁶ of them cost
/// more than condensing and calibrating the samples). `None` for anything
/// else (lists, object arrays, bytes), which [`turns`] iterates.
fn unicode_array_turns(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Option<Vec<Option<Axis>>>> {
    let Ok(dtype) = obj.getattr("dtype") else {
        return Ok(None);
    };
    let is_unicode = dtype
        .getattr("kind")
        .and_then(|k| k.extract::<String>())
        .is_ok_and(|k| k == "U");
    let one_dim = obj
        .getattr("ndim")
        .and_then(|d| d.extract::<usize>())
        .is_ok_and(|d| d == 1);
    if !is_unicode || !one_dim {
        return Ok(None);
    }
    let item = dtype.getattr("itemsize")?.extract::<usize>()?;
    // Native byte order (`<U` on every platform magcal is built for).
    let order = dtype.getattr("byteorder")?.extract::<String>()?;
    if item == 0 || item % 4 != 0 || !(order == "=" || order == "<" || order == "|") {
        return Ok(None);
    }
    let bytes = obj.call_method0("tobytes")?;
    let bytes = bytes.cast::<PyBytes>()?.as_bytes();
    let mut out = Vec::with_capacity(bytes.len() / item);
    let mut text = String::new();
    for (i, cell) in bytes.chunks_exact(item).enumerate() {
        text.clear();
        for cp in cell.chunks_exact(4) {
            let c = u32::from_le_bytes([cp[0], cp[1], cp[2], cp[3]]);
            text.push(char::from_u32(c).unwrap_or(char::REPLACEMENT_CHARACTER));
        }
        // NumPy pads with NUL and drops the trailing NULs on access.
        text.truncate(text.trim_end_matches('\0').len());
        match Axis::parse_label(&text) {
            Ok(a) => out.push(a),
            Err(bad) => {
                return Err(PyValueError::new_err(format!(
                    "{name}[{i}] is '{bad}': a turn label is 'x', 'y', 'z' or '' (not in a turn)"
                )));
            }
        }
    }
    Ok(Some(out))
}

/// Turn labels as a NumPy array of dtype `<U1` (`''` outside the turns).
///
/// # Errors
/// Only if NumPy fails.
pub fn turns_to_py<'py>(py: Python<'py>, labels: &[Option<Axis>]) -> PyResult<Bound<'py, PyAny>> {
    let list = PyList::new(
        py,
        labels.iter().map(|l| l.map(|a| a.as_str()).unwrap_or("")),
    )?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "<U1")?;
    numpy(py)?.call_method("array", (list,), Some(&kwargs))
}

/// `(N, 3)` array from rows.
///
/// # Errors
/// Only if NumPy fails.
pub fn rows_to_py<'py>(py: Python<'py>, rows: &[[f64; 3]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_slice(py, rows.as_flattened()).reshape([rows.len(), 3])
}

/// `(3,)` array.
pub fn vec3_to_py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// `(n,)` array.
pub fn slice_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// `(3, 3)` array, row-major.
///
/// # Errors
/// Only if NumPy fails.
pub fn mat3_to_py<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    rows_to_py(py, &matrix_rows(m))
}

/// `(n, n)` array, row-major.
///
/// # Errors
/// Only if NumPy fails.
pub fn dmat_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (r, c) = m.shape();
    let flat: Vec<f64> = (0..r)
        .flat_map(|i| (0..c).map(move |j| m[(i, j)]))
        .collect();
    PyArray1::from_vec(py, flat).reshape([r, c])
}

/// A JSON value as Python objects (`null` → `None`, numbers → `int` or
/// `float`, arrays → `list`, objects → `dict` in document order).
///
/// # Errors
/// Only if Python fails.
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let d = PyDict::new(py);
            for (k, item) in map {
                d.set_item(k, json_to_py(py, item)?)?;
            }
            d.into_any()
        }
    })
}

/// Any serde value as Python objects through JSON.
///
/// # Errors
/// `ValueError` if it does not serialise.
pub fn serde_to_py<'py, T: serde::Serialize>(
    py: Python<'py>,
    v: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let value = serde_json::to_value(v)
        .map_err(|e| PyValueError::new_err(format!("internal: cannot serialise: {e}")))?;
    json_to_py(py, &value)
}
