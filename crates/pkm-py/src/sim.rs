//! `pkm.simulate`: the Rust simulator, with the GIL released, and its results.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use numpy::PyArrayDyn;
use pkm_sim::experiment::{prepare_scenarios, RunOptions, ScenarioReport};
use pkm_sim::output::{summary_json, timing_json};
use pkm_sim::run::SimError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{array, guarded, input_err, json_to_py, run_err};
use crate::scenario::{PyScenario, State};

/// One controller's run: its status, the metrics of ``summary.json`` and the time series at
/// the record rate as numpy arrays.
#[pyclass(module = "pkm", name = "Run", frozen)]
pub struct PyRun {
    label: String,
    controller: String,
    summary: Py<PyDict>,
    wall_time_s: f64,
    t: Py<PyArrayDyn<f64>>,
    q_des: Py<PyArrayDyn<f64>>,
    q: Py<PyArrayDyn<f64>>,
    x_des: Py<PyArrayDyn<f64>>,
    x: Py<PyArrayDyn<f64>>,
    tau: Py<PyArrayDyn<f64>>,
    theta: Option<Py<PyArrayDyn<f64>>>,
}

impl PyRun {
    fn field<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        match self.summary.bind(py).get_item(key)? {
            Some(v) => Ok(v),
            None => Ok(py.None().into_bound(py)),
        }
    }
}

#[pymethods]
impl PyRun {
    /// The controller's label in the scenario.
    #[getter]
    fn label(&self) -> String {
        self.label.clone()
    }

    /// The law (``"adaptive-tsm"``, …).
    #[getter]
    fn controller(&self) -> String {
        self.controller.clone()
    }

    /// How the run ended: ``"completed"``, ``"diverged"``, ``"plant-failure"``,
    /// ``"controller-error"``, ``"interrupted"`` or ``"not-started"`` (details, with the time
    /// and the cause, in :attr:`status_text` and ``summary["status"]``).
    #[getter]
    fn status(&self, py: Python<'_>) -> PyResult<String> {
        guarded(|| self.field(py, "status")?.get_item("status")?.extract())
    }

    /// The status in words (``"diverged at t = 0.0400 s: joint 2 error …"``).
    #[getter]
    fn status_text(&self, py: Python<'_>) -> PyResult<String> {
        guarded(|| self.field(py, "status_text")?.extract())
    }

    /// True if the run completed.
    #[getter]
    fn completed(&self, py: Python<'_>) -> PyResult<bool> {
        guarded(|| Ok(self.status(py)? == "completed"))
    }

    /// The metrics over the scenario's metric window, as in ``summary.json`` (``rmse_c_mm``,
    /// ``rmse_r_deg``, ``rmse_q_deg``, ``e_tau``, …), or None without a sample.
    #[getter]
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| self.field(py, "metrics"))
    }

    /// The same metrics over the steady window, if the scenario has one.
    #[getter]
    fn steady_metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| self.field(py, "steady_metrics"))
    }

    /// How the adaptive estimates converged (adaptive laws; None otherwise), as in
    /// ``summary.json``.
    #[getter]
    fn estimates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| self.field(py, "estimates"))
    }

    /// Shares of the steps at the torque and speed limits.
    #[getter]
    fn saturation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| self.field(py, "saturation"))
    }

    /// Warnings in words (shares at the limits above 1 %).
    #[getter]
    fn warnings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| self.field(py, "warnings"))
    }

    /// Control steps run.
    #[getter]
    fn steps(&self, py: Python<'_>) -> PyResult<u64> {
        guarded(|| self.field(py, "steps")?.extract())
    }

    /// Simulated time reached (s).
    #[getter]
    fn t_end_s(&self, py: Python<'_>) -> PyResult<f64> {
        guarded(|| self.field(py, "t_end_s")?.extract())
    }

    /// This run's entry of ``summary.json``, as a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> Py<PyDict> {
        self.summary.clone_ref(py)
    }

    /// Wall-clock time of the run loop (s), as ``wall_time_s`` in ``timing.json``.
    #[getter]
    fn wall_time_s(&self) -> f64 {
        self.wall_time_s
    }

    /// Times of the recorded samples (s), shape ``(m,)``.
    #[getter]
    fn t(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.t.clone_ref(py)
    }

    /// Desired joints ``q_d`` (rad), shape ``(m, n)``.
    #[getter]
    fn q_des(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.q_des.clone_ref(py)
    }

    /// Measured joints (rad), shape ``(m, n)``.
    #[getter]
    fn q(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.q.clone_ref(py)
    }

    /// Desired pose ``X_d`` (m, rad), shape ``(m, n)``.
    #[getter]
    fn x_des(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.x_des.clone_ref(py)
    }

    /// Pose from the forward model of the measured joints (m, rad) — what a real robot would
    /// see — shape ``(m, n)``.
    #[getter]
    fn x(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.x.clone_ref(py)
    }

    /// Applied (saturated) torques (N·m), shape ``(m, n)``.
    #[getter]
    fn tau(&self, py: Python<'_>) -> Py<PyArrayDyn<f64>> {
        self.tau.clone_ref(py)
    }

    /// Estimates Θ̂ = (m_p, I_p, I_a, m_a r_Ga), shape ``(m, 4)``, for adaptive laws; None
    /// otherwise.
    #[getter]
    fn theta(&self, py: Python<'_>) -> Option<Py<PyArrayDyn<f64>>> {
        self.theta.as_ref().map(|t| t.clone_ref(py))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        guarded(|| {
            Ok(format!(
                "pkm.Run({:?}, {}, {})",
                self.label,
                self.controller,
                self.status_text(py)?
            ))
        })
    }
}

/// The results of one scenario: a mapping from controller label to :class:`pkm.Run`, with
/// the scenario's ``summary.json`` and ``timing.json`` as dicts.
#[pyclass(module = "pkm", name = "Simulation", frozen)]
pub struct PySimulation {
    labels: Vec<String>,
    runs: Vec<Py<PyRun>>,
    summary: Py<PyDict>,
    timing: Py<PyDict>,
    tables: String,
    out: Option<PathBuf>,
}

#[pymethods]
impl PySimulation {
    fn __getitem__(&self, py: Python<'_>, key: &Bound<'_, PyAny>) -> PyResult<Py<PyRun>> {
        guarded(|| {
            if let Ok(i) = key.extract::<isize>() {
                let n = self.runs.len() as isize;
                let j = if i < 0 { i + n } else { i };
                if (0..n).contains(&j) {
                    return Ok(self.runs[j as usize].clone_ref(py));
                }
                return Err(pyo3::exceptions::PyIndexError::new_err(format!("run {i} of {n}")));
            }
            let label: String = key.extract()?;
            self.labels
                .iter()
                .position(|l| *l == label)
                .map(|i| self.runs[i].clone_ref(py))
                .ok_or_else(|| {
                    pyo3::exceptions::PyKeyError::new_err(format!(
                        "no run `{label}` (the runs: {})",
                        self.labels.join(", ")
                    ))
                })
        })
    }

    fn __len__(&self) -> usize {
        self.runs.len()
    }

    fn __contains__(&self, label: &str) -> bool {
        self.labels.iter().any(|l| l == label)
    }

    fn __iter__(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        guarded(|| Ok(PyList::new(py, &self.labels)?.try_iter()?.into_any().unbind()))
    }

    /// The controller labels, in the scenario's order.
    fn keys(&self) -> Vec<String> {
        self.labels.clone()
    }

    /// The runs, in the scenario's order.
    fn values(&self, py: Python<'_>) -> Vec<Py<PyRun>> {
        self.runs.iter().map(|r| r.clone_ref(py)).collect()
    }

    /// ``(label, run)`` pairs.
    fn items(&self, py: Python<'_>) -> Vec<(String, Py<PyRun>)> {
        self.labels
            .iter()
            .cloned()
            .zip(self.runs.iter().map(|r| r.clone_ref(py)))
            .collect()
    }

    /// The scenario's ``summary.json`` (what ``pkm simulate`` writes), as a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> Py<PyDict> {
        self.summary.clone_ref(py)
    }

    /// The wall-clock figures (``timing.json``), as a dict.
    #[getter]
    fn timing(&self, py: Python<'_>) -> Py<PyDict> {
        self.timing.clone_ref(py)
    }

    /// The tables in the paper's layout and every controller's row, in Markdown (what
    /// ``tables.md`` holds).
    #[getter]
    fn tables(&self) -> String {
        self.tables.clone()
    }

    /// The run directory written when ``simulate`` was given ``out``; None otherwise.
    #[getter]
    fn out(&self) -> Option<PathBuf> {
        self.out.clone()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        guarded(|| {
            let name: String = self
                .summary
                .bind(py)
                .get_item("scenario")?
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or_default();
            Ok(format!("pkm.Simulation({name:?}, runs: {})", self.labels.join(", ")))
        })
    }
}

fn sim_err(e: SimError) -> PyErr {
    if e.is_input() {
        input_err(e)
    } else {
        run_err(e)
    }
}

fn series<'py>(py: Python<'py>, data: Vec<f64>, width: usize) -> PyResult<Py<PyArrayDyn<f64>>> {
    let rows = data.len().checked_div(width).unwrap_or(0);
    Ok(array(py, data, &[rows, width])?.unbind())
}

fn build(py: Python<'_>, rep: ScenarioReport, out: Option<PathBuf>) -> PyResult<PySimulation> {
    let summary = summary_json(&rep);
    let timing = timing_json(&rep);
    let tables = rep.tables_markdown();
    let run_entries = summary["runs"].as_array().cloned().unwrap_or_default();
    let mut labels = Vec::new();
    let mut runs = Vec::new();
    for (r, entry) in rep.results.into_iter().zip(run_entries) {
        let d = r.series_data.unwrap_or_default();
        let n = d.dof;
        let rows = d.len();
        let run = PyRun {
            label: r.label.clone(),
            controller: r.law.clone(),
            summary: json_to_py(py, &entry)?.cast_into::<PyDict>()?.unbind(),
            wall_time_s: r.wall_s,
            t: array(py, d.t, &[rows])?.unbind(),
            q_des: series(py, d.q_des, n)?,
            q: series(py, d.q, n)?,
            x_des: series(py, d.x_des, n)?,
            x: series(py, d.x, n)?,
            tau: series(py, d.tau, n)?,
            theta: d.theta.map(|v| series(py, v, pkm_model::NPARAM)).transpose()?,
        };
        labels.push(r.label);
        runs.push(Py::new(py, run)?);
    }
    if !rep.write_failures.is_empty() {
        let what: Vec<String> = rep.write_failures.iter().map(|(p, m)| format!("{p}: {m}")).collect();
        let warnings = py.import("warnings")?;
        warnings.call_method1("warn", (format!("could not write {}", what.join("; ")),))?;
    }
    Ok(PySimulation {
        labels,
        runs,
        summary: json_to_py(py, &summary)?.cast_into::<PyDict>()?.unbind(),
        timing: json_to_py(py, &timing)?.cast_into::<PyDict>()?.unbind(),
        tables,
        out,
    })
}

/// A scenario given as a :class:`pkm.Scenario` or as a built-in name, a file path or TOML text.
pub(crate) fn scenario_state(scenario: &Bound<'_, PyAny>) -> PyResult<State> {
    if let Ok(s) = scenario.cast::<PyScenario>() {
        return Ok(s.get().state());
    }
    if let Ok(spec) = scenario.extract::<String>() {
        return PyScenario::load(&spec);
    }
    Err(input_err(format!(
        "scenario: a pkm.Scenario, or a built-in name ({}), a file path or TOML text",
        pkm_sim::scenario::builtin_names()
    )))
}

/// Runs every controller of a scenario on the Rust simulator, as ``pkm simulate`` does (in
/// parallel, one thread per core), with the GIL released; Ctrl-C stops the runs within a
/// fraction of a second and raises ``KeyboardInterrupt``.
///
/// ``scenario``: a :class:`pkm.Scenario`, a built-in name, a file path or TOML text.
/// ``controllers``: only these labels or law names (default: all). ``duration``: override (s).
/// ``out``: also write the run directory ``pkm simulate --out`` writes (summary.json,
/// tables.md, CSV series, plots, report.md, replay.html); by default nothing is written.
///
/// Returns a :class:`pkm.Simulation`: ``sim["Adaptive TSM"].metrics`` are the values of
/// ``summary.json``, ``sim["Adaptive TSM"].x`` the measured pose at the record rate.
/// Bad input raises :class:`pkm.InputError` with the command line's message.
#[pyfunction]
#[pyo3(signature = (scenario, controllers=None, duration=None, out=None))]
pub fn simulate(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    controllers: Option<&Bound<'_, PyAny>>,
    duration: Option<f64>,
    out: Option<PathBuf>,
) -> PyResult<PySimulation> {
    guarded(|| {
        let st = scenario_state(scenario)?;
        let controllers: Vec<String> = match controllers {
            None => Vec::new(),
            Some(c) => match c.extract::<String>() {
                Ok(one) => vec![one],
                Err(_) => c.extract()?,
            },
        };
        let stop = Arc::new(AtomicBool::new(false));
        let opts = RunOptions {
            controllers,
            duration,
            quiet: true,
            stop: Some(stop.clone()),
            keep_series: true,
        };
        let dir = out.clone().unwrap_or_default();
        let batch = prepare_scenarios(&[(st.scenario, st.base, dir)], &opts).map_err(sim_err)?;
        let write = out.is_some();
        let outcome = run_detached(
            py,
            &stop,
            move || {
                if write {
                    batch.run()
                } else {
                    batch.run_in_memory()
                }
            },
        )?;
        let reports = outcome.map_err(sim_err)?;
        let rep = reports
            .into_iter()
            .next()
            .ok_or_else(|| run_err("internal error: no report"))?;
        build(py, rep, out)
    })
}

/// Runs `work` on a thread of its own while this one waits with the GIL released, looking at
/// Python's signals every 100 ms: on Ctrl-C it sets `stop` (the runs stop within a fraction of
/// a second and write what they finished), waits for the thread and raises
/// ``KeyboardInterrupt``. A thread that ends without a result (a panic) is a `RunError`.
pub fn run_detached<T: Send + 'static>(
    py: Python<'_>,
    stop: &Arc<AtomicBool>,
    work: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    let done: Arc<(Mutex<Option<T>>, Condvar)> = Arc::new((Mutex::new(None), Condvar::new()));
    let slot = done.clone();
    let worker = std::thread::spawn(move || {
        let r = work();
        *slot.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
        slot.1.notify_all();
    });
    let wait = |timeout: Duration| {
        let (lock, cv) = &*done;
        let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
        let t0 = std::time::Instant::now();
        while g.is_none() && t0.elapsed() < timeout {
            g = cv
                .wait_timeout(g, timeout - t0.elapsed())
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        g.take()
    };
    loop {
        if let Some(r) = py.detach(|| wait(Duration::from_millis(100))) {
            let _ = worker.join();
            return Ok(r);
        }
        if worker.is_finished() {
            return match done.0.lock().unwrap_or_else(|p| p.into_inner()).take() {
                Some(r) => Ok(r),
                // finished without a result: it panicked
                None => Err(run_err("internal error: the worker thread stopped unexpectedly")),
            };
        }
        if let Err(e) = py.check_signals() {
            stop.store(true, Ordering::Relaxed);
            let _ = py.detach(|| worker.join());
            return Err(e);
        }
    }
}
