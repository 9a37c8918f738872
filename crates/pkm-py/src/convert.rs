//! Conversions at the boundary: errors as the package's exception classes, numpy arrays in and
//! out (one value or a batch), JSON and TOML values to and from Python objects.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple, PyType};
use serde_json::Value;

/// An exception of `pkm._errors` (`InputError`: bad input, nothing ran; `RunError`: a failure
/// while running or writing) with the message of the Rust error, in the same words as the
/// command line.
fn raise(kind: &str, message: String) -> PyErr {
    Python::attach(|py| {
        let cls = py
            .import("pkm._errors")
            .and_then(|m| m.getattr(kind))
            .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
        match cls {
            Ok(cls) => PyErr::from_type(cls, message),
            Err(e) => e,
        }
    })
}

/// `pkm.InputError` (a `ValueError`): bad input, nothing ran.
pub fn input_err(message: impl std::fmt::Display) -> PyErr {
    raise("InputError", message.to_string())
}

/// `pkm.RunError` (a `RuntimeError`): a failure while running or writing.
pub fn run_err(message: impl std::fmt::Display) -> PyErr {
    raise("RunError", message.to_string())
}

/// Runs the body of an exported function: a panic (a bug of pkm) becomes a `RunError` that
/// says so, never a `pyo3_runtime.PanicException` (which `except Exception` does not catch).
/// The last line of defence: the inputs are checked before anything runs.
pub fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown cause".into());
            Err(run_err(format!(
                "internal error in pkm (a bug, please report it): {what}"
            )))
        }
    }
}

/// A refusal of the boundary checks shared with the C ABI (`pkm_model::checks`), as
/// `pkm.InputError`.
pub fn refused(e: pkm_model::checks::Refusal) -> PyErr {
    input_err(e)
}

/// A numpy array of floats, bound to the interpreter.
pub type Array<'py> = Bound<'py, PyArrayDyn<f64>>;

/// Values of one vector or a batch of them, row-major.
pub struct Batch {
    /// `rows × width` values.
    pub data: Vec<f64>,
    /// Number of rows (1 for a single vector).
    pub rows: usize,
    /// True when the input was one vector (shape `(width,)`), not a batch.
    pub single: bool,
}

impl Batch {
    /// Row `i`, or the single row for every `i` (broadcast).
    pub fn row(&self, i: usize, width: usize) -> &[f64] {
        let i = if self.rows == 1 { 0 } else { i };
        &self.data[i * width..(i + 1) * width]
    }
}

/// Any array-like of floats (a list, a tuple, a numpy array of any dtype) as a contiguous
/// float64 array: its values and shape.
pub fn float_array(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let np = py.import("numpy")?;
    let arr = np.call_method1("ascontiguousarray", (obj, "float64")).map_err(|e| {
        // a KeyboardInterrupt (or another BaseException) goes through as it is
        if e.is_instance_of::<pyo3::exceptions::PyException>(py) {
            input_err(format!("{what}: not an array of numbers ({e})"))
        } else {
            e
        }
    })?;
    let arr: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    let shape = arr.shape().to_vec();
    let data = arr
        .as_slice()
        .map(|s| s.to_vec())
        .unwrap_or_else(|_| arr.as_array().iter().copied().collect());
    Ok((data, shape))
}

/// One vector of `width` finite values (shape `(width,)`) or a batch (shape `(m, width)`).
pub fn batch(py: Python<'_>, obj: &Bound<'_, PyAny>, width: usize, what: &str) -> PyResult<Batch> {
    let (data, shape) = float_array(py, obj, what)?;
    let (rows, single) = match shape[..] {
        [w] if w == width => (1, true),
        [m, w] if w == width => (m, false),
        _ => {
            return Err(input_err(format!(
                "{what}: shape {shape:?}, expected ({width},) for one or (m, {width}) for a batch"
            )))
        }
    };
    if single {
        pkm_model::checks::finite(&data, what).map_err(refused)?;
    } else {
        for (r, row) in data.chunks_exact(width).enumerate() {
            pkm_model::checks::finite(row, &format!("{what}[{r}]")).map_err(refused)?;
        }
    }
    Ok(Batch { data, rows, single })
}

/// Exactly `width` finite values.
pub fn vector(py: Python<'_>, obj: &Bound<'_, PyAny>, width: usize, what: &str) -> PyResult<Vec<f64>> {
    let b = batch(py, obj, width, what)?;
    if !b.single {
        return Err(input_err(format!(
            "{what}: one vector of {width} values expected, got a batch"
        )));
    }
    Ok(b.data)
}

/// Exactly `width` values, finite or not (for a controller step, whose law checks its inputs
/// itself and says which one is not finite).
pub fn vector_unchecked(py: Python<'_>, obj: &Bound<'_, PyAny>, width: usize, what: &str) -> PyResult<Vec<f64>> {
    let (data, shape) = float_array(py, obj, what)?;
    if shape != [width] {
        return Err(input_err(format!("{what}: shape {shape:?}, expected ({width},)")));
    }
    Ok(data)
}

/// A numpy array of `shape` holding `data` (row-major), without a copy.
pub fn array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, data).reshape(shape.to_vec())
}

/// A JSON value as Python objects: objects as dicts, arrays as lists, null as None.
pub fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json_to_py(py, x)?)?;
            }
            l.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A Python value as a TOML value: bool, int, float, str, and lists/tuples and dicts of them.
pub fn py_to_toml(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<toml_edit::Value> {
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml_edit::Value::from(obj.extract::<bool>()?));
    }
    if obj.is_instance_of::<PyInt>() {
        let i = obj
            .extract::<i64>()
            .map_err(|_| input_err(format!("{what}: {obj} does not fit a 64-bit integer")))?;
        return Ok(toml_edit::Value::from(i));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml_edit::Value::from(obj.extract::<f64>()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(toml_edit::Value::from(obj.extract::<String>()?));
    }
    if obj.is_instance_of::<PyDict>() {
        let d = obj.cast::<PyDict>()?;
        let mut t = toml_edit::InlineTable::new();
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| input_err(format!("{what}: the keys must be strings, got {k:?}")))?;
            if v.is_none() {
                continue;
            }
            let val = py_to_toml(&v, &format!("{what}.{key}"))?;
            t.insert(&key, val);
        }
        return Ok(toml_edit::Value::InlineTable(t));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() || obj.hasattr("tolist")? {
        let items = if obj.hasattr("tolist")? {
            obj.call_method0("tolist")?
        } else {
            obj.clone()
        };
        // a numpy scalar's tolist() is a plain number
        if !(items.is_instance_of::<PyList>() || items.is_instance_of::<PyTuple>()) {
            return py_to_toml(&items, what);
        }
        let mut a = toml_edit::Array::new();
        for (i, v) in items.try_iter()?.enumerate() {
            a.push(py_to_toml(&v?, &format!("{what}[{i}]"))?);
        }
        return Ok(toml_edit::Value::Array(a));
    }
    Err(input_err(format!(
        "{what}: {} cannot be written in TOML (allowed: bool, int, float, str, and lists and dicts of them)",
        obj.get_type().name()?
    )))
}

/// A Python dict as the TOML text of a table body (`key = value` lines). A key whose value is
/// None is left out (TOML has no null: the key takes its default).
pub fn dict_to_toml(d: &Bound<'_, PyDict>, what: &str) -> PyResult<String> {
    let mut doc = toml_edit::DocumentMut::new();
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| input_err(format!("{what}: the keys must be strings, got {k:?}")))?;
        if v.is_none() {
            continue;
        }
        doc[&key] = toml_edit::value(py_to_toml(&v, &format!("{what}.{key}"))?);
    }
    Ok(doc.to_string())
}
