//! # pkm-py
//!
//! The native module `pkm._pkm` of the Python package `pkm` (the package itself, with the
//! exception classes, the Dask sweep and the type stubs, is under `python/pkm/`). Each class
//! and function is a thin skin over the Rust crates, with the same names and the same errors in
//! words:
//!
//! | Python | Rust |
//! |---|---|
//! | `Robot.builtin`, `Robot.from_toml`, `ik`, `fk` | `pkm_model::{RobotDescription, AnyRobot}`, `Robot::ik`, `Robot::fk_cold` |
//! | `Robot.jacobian`, `dynamics` | `pkm_sim::model_report` (what `pkm model … --json` prints) |
//! | `Scenario.builtin`, `from_toml`, `set`, `to_toml` | `pkm_sim::scenario::{builtin_text, load, load_str}` (an edit goes through `pkm_study::edit::set_value`, the studies' own, then `load_str` validates it) |
//! | `simulate` | `pkm_sim::experiment::prepare_scenarios` + `PreparedBatch::run_in_memory`, `pkm_sim::output::summary_json` |
//! | `Controller` | `pkm_control::{build, Controller}` |
//! | `Plant` | `pkm_sim::run::Prepared` + `pkm_sim::robot::SimRobot` |
//! | `sweep` (with `python/pkm/_sweep.py`) | `pkm_study::study::Study`, `pkm_study::exec::run_study`, `pkm_study::merge::merge` |

mod control;
mod convert;
mod robot;
mod scenario;
mod sim;
mod study;

use pyo3::prelude::*;

/// Loads numpy's C API now, while `pkm` is imported. The numpy crate loads it on first use and
/// panics when that fails; a first use inside a call would import numpy's core module there,
/// and a Ctrl-C arriving during that import made the call end in a `PanicException` ("Failed
/// to access NumPy array API capsule"). Here a failed import is an ordinary exception of
/// `import pkm` (a `KeyboardInterrupt` stays one), and once loaded the API is never imported
/// again.
///
/// The only Python code the numpy crate runs while it loads the API is its choice of the core
/// module (`numpy.lib.NumpyVersion`); [`numpy::get_array_module`] makes that choice and returns
/// its error, so a Ctrl-C landing there is the `KeyboardInterrupt` it raised, not a panic
/// turned into an `ImportError`. What runs after it is C only (the module is imported by then),
/// where Python does not look at its signals.
fn load_numpy_api(py: Python<'_>) -> PyResult<()> {
    let version: String = py.import("numpy")?.getattr("__version__")?.extract()?;
    numpy::get_array_module(py)?;
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // the array API, and the borrow-checking API a read-only view takes
        let a = numpy::PyArray1::<f64>::zeros(py, 0, false);
        let _ = numpy::PyArrayMethods::readonly(&a);
    }))
    .map_err(|_| pyo3::exceptions::PyImportError::new_err(format!("pkm: could not load the C API of numpy {version}")))
}

/// The native part of the `pkm` package (import `pkm`, not this).
#[pymodule]
fn _pkm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    load_numpy_api(m.py())?;
    m.add_class::<robot::PyRobot>()?;
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<sim::PySimulation>()?;
    m.add_class::<sim::PyRun>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<control::PyPlant>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(study::_study_load, m)?)?;
    m.add_function(wrap_pyfunction!(study::_sweep_run, m)?)?;
    m.add_function(wrap_pyfunction!(study::_sweep_merge, m)?)?;
    m.add_function(wrap_pyfunction!(study::_shard_files, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
