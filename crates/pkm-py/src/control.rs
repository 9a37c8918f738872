//! `pkm.Controller` and `pkm.Plant`: a control law and the simulated robot, for users who write
//! their own loop.

use std::sync::{Arc, Mutex};

use numpy::PyArrayDyn;
use pkm_control::{ControlError, Controller, JointState, Reference, Snapshot};
use pkm_model::{AnyRobot, Regressor, Vector, NPARAM};
use pkm_sim::reference::ReferenceTable;
use pkm_sim::robot::{PeriodEnd, SimRobot};
use pkm_sim::run::Prepared;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, guarded, input_err, run_err, vector, vector_unchecked, Array};
use crate::robot::PyRobot;
use crate::scenario::{controller_toml, PyScenario, State};

enum AnyLaw {
    Three(Box<dyn Controller<3>>),
    Four(Box<dyn Controller<4>>),
}

/// A control law for one robot and one sample time: the same code as in ``pkm simulate`` and
/// ``pkm rt``, stepped by your own loop.
///
/// ``config``: a dict or TOML text with the keys of a scenario's ``[controllers.*]`` table —
/// ``controller`` (the law: ``pd``, ``pid``, ``computed-torque``, ``augmented-pd``,
/// ``slotine-li``, ``standard-tsm``, ``tsm``, ``adaptive-tsm``) and any gains to change (the
/// others take their defaults, the paper's Table II where it applies).
/// ``sample_time``: the control period (s), e.g. 1e-4 at 10 kHz.
#[pyclass(module = "pkm", name = "Controller", frozen)]
pub struct PyController {
    law: Mutex<AnyLaw>,
    name: &'static str,
    robot: Py<PyRobot>,
    config: String,
    ts: f64,
    dof: usize,
}

fn control_err(e: ControlError) -> PyErr {
    match e {
        ControlError::NonFiniteInput { .. } => input_err(e),
        _ => run_err(e),
    }
}

fn to_array<'py, const N: usize>(py: Python<'py>, v: &Vector<N>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    array(py, v.as_slice().to_vec(), &[N])
}

#[pymethods]
impl PyController {
    #[new]
    fn new(py: Python<'_>, robot: Py<PyRobot>, config: &Bound<'_, PyAny>, sample_time: f64) -> PyResult<Self> {
        guarded(|| {
            let text = controller_toml(config)?;
            let cfg = pkm_control::ControllerConfig::from_toml(&text).map_err(|e| input_err(e.to_string()))?;
            let (law, dof) = match &robot.get().inner {
                AnyRobot::Three(r) => (
                    AnyLaw::Three(pkm_control::build(&cfg, r, sample_time).map_err(input_err)?),
                    3,
                ),
                AnyRobot::Four(r) => (
                    AnyLaw::Four(pkm_control::build(&cfg, r, sample_time).map_err(input_err)?),
                    4,
                ),
            };
            let _ = py;
            Ok(Self {
                law: Mutex::new(law),
                name: cfg.law(),
                robot,
                config: text,
                ts: sample_time,
                dof,
            })
        })
    }

    /// One control step at time ``t`` (s): measured joints ``q`` (rad) and velocities ``qd``
    /// (rad/s), the reference ``q_d``, ``qd_d``, ``qdd_d`` and pose ``x_d`` (consistent with
    /// ``q_d``), and optionally ``Y_d`` precomputed (shape ``(n, 4)``; laws that need it
    /// compute it otherwise). Returns the torques (N·m), shape ``(n,)``.
    #[pyo3(signature = (t, q, qd, q_d, qd_d, qdd_d, x_d, y_d=None))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        q_d: &Bound<'py, PyAny>,
        qd_d: &Bound<'py, PyAny>,
        qdd_d: &Bound<'py, PyAny>,
        x_d: &Bound<'py, PyAny>,
        y_d: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let n = self.dof;
            let v = |o: &Bound<'py, PyAny>, what: &str| vector_unchecked(py, o, n, what);
            let (q, qd, q_d, qd_d, qdd_d, x_d) = (
                v(q, "q")?,
                v(qd, "qd")?,
                v(q_d, "q_d")?,
                v(qd_d, "qd_d")?,
                v(qdd_d, "qdd_d")?,
                v(x_d, "x_d")?,
            );
            let yd = match y_d {
                Some(y) => {
                    let (data, shape) = crate::convert::float_array(py, y, "y_d")?;
                    if shape != [n, NPARAM] {
                        return Err(input_err(format!("y_d: shape {shape:?}, expected ({n}, {NPARAM})")));
                    }
                    Some(data)
                }
                None => None,
            };
            let mut law = self.law.lock().unwrap_or_else(|p| p.into_inner());
            macro_rules! go {
                ($l:expr, $N:literal) => {{
                    let m = JointState {
                        q: Vector::<$N>::from_column_slice(&q),
                        qd: Vector::<$N>::from_column_slice(&qd),
                    };
                    let r = Reference {
                        q: Vector::<$N>::from_column_slice(&q_d),
                        qd: Vector::<$N>::from_column_slice(&qd_d),
                        qdd: Vector::<$N>::from_column_slice(&qdd_d),
                        x: Vector::<$N>::from_column_slice(&x_d),
                        yd: yd.as_deref().map(Regressor::<$N>::from_row_slice),
                    };
                    let mut tau = Vector::<$N>::zeros();
                    $l.step(t, &m, &r, &mut tau).map_err(control_err)?;
                    to_array(py, &tau)
                }};
            }
            match &mut *law {
                AnyLaw::Three(l) => go!(l, 3),
                AnyLaw::Four(l) => go!(l, 4),
            }
        })
    }

    /// Back to the initial state (integrators cleared, estimates at their initial values).
    fn reset(&self) {
        match &mut *self.law.lock().unwrap_or_else(|p| p.into_inner()) {
            AnyLaw::Three(l) => l.reset(),
            AnyLaw::Four(l) => l.reset(),
        }
    }

    /// The current estimates Θ̂ = (m_p, I_p, I_a, m_a r_Ga) of an adaptive law, shape ``(4,)``;
    /// None for a law that does not adapt.
    #[getter]
    fn estimates<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        guarded(|| {
            let est = match &*self.law.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyLaw::Three(l) => l.estimates(),
                AnyLaw::Four(l) => l.estimates(),
            };
            est.map(|th| array(py, th.as_slice().to_vec(), &[NPARAM])).transpose()
        })
    }

    /// The last sliding variable ``s``, for laws that have one.
    #[getter]
    fn sliding_variable<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        guarded(|| {
            let s = match &*self.law.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyLaw::Three(l) => l.sliding_variable().map(|v| v.as_slice().to_vec()),
                AnyLaw::Four(l) => l.sliding_variable().map(|v| v.as_slice().to_vec()),
            };
            s.map(|v| array(py, v, &[self.dof])).transpose()
        })
    }

    /// The law's configuration name (``"adaptive-tsm"``, …).
    #[getter]
    fn law(&self) -> &'static str {
        self.name
    }

    /// The configuration as TOML text.
    #[getter]
    fn config(&self) -> String {
        self.config.clone()
    }

    /// The control period (s).
    #[getter]
    fn sample_time(&self) -> f64 {
        self.ts
    }

    /// The robot.
    #[getter]
    fn robot(&self, py: Python<'_>) -> Py<PyRobot> {
        self.robot.clone_ref(py)
    }

    fn __repr__(&self) -> String {
        format!("pkm.Controller({:?}, sample_time={})", self.name, self.ts)
    }

    /// Pickles through the robot, the configuration's TOML and the state (steps, estimates,
    /// integrator): an adaptive law travels with its estimates.
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Py<PyRobot>, String, f64, u64, Vec<f64>, Vec<f64>))> {
        guarded(|| {
            let me = slf.get();
            let (steps, theta, integral) = match &*me.law.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyLaw::Three(l) => {
                    let s = l.snapshot();
                    (s.steps, s.theta.as_slice().to_vec(), s.integral.as_slice().to_vec())
                }
                AnyLaw::Four(l) => {
                    let s = l.snapshot();
                    (s.steps, s.theta.as_slice().to_vec(), s.integral.as_slice().to_vec())
                }
            };
            Ok((
                slf.get_type().getattr("_restore")?,
                (me.robot.clone_ref(py), me.config.clone(), me.ts, steps, theta, integral),
            ))
        })
    }

    /// Restores a pickled controller.
    #[staticmethod]
    #[pyo3(name = "_restore")]
    fn restore(
        py: Python<'_>,
        robot: Py<PyRobot>,
        config: String,
        sample_time: f64,
        steps: u64,
        theta: Vec<f64>,
        integral: Vec<f64>,
    ) -> PyResult<Self> {
        guarded(|| {
            let text = pyo3::types::PyString::new(py, &config).into_any();
            let c = Self::new(py, robot, &text, sample_time)?;
            {
                let mut law = c.law.lock().unwrap_or_else(|p| p.into_inner());
                macro_rules! put {
                    ($l:expr, $N:literal) => {{
                        if theta.len() != NPARAM || integral.len() != $N {
                            return Err(input_err("a controller's pickled state has the wrong size"));
                        }
                        let snap = Snapshot {
                            law: $l.law(),
                            steps,
                            integral: Vector::<$N>::from_column_slice(&integral),
                            theta: pkm_model::Theta::from_column_slice(&theta),
                            x_guess: None,
                            warm_start: None,
                        };
                        $l.restore(&snap).map_err(control_err)?;
                    }};
                }
                match &mut *law {
                    AnyLaw::Three(l) => put!(l, 3),
                    AnyLaw::Four(l) => put!(l, 4),
                }
            }
            Ok(c)
        })
    }
}

enum AnyPlant {
    Three(Box<SimRobot<3>>, Arc<ReferenceTable<3>>),
    Four(Box<SimRobot<4>>, Arc<ReferenceTable<4>>),
}

/// The simulated robot of a scenario — the high-fidelity plant behind its sensors (quantized
/// encoders, filtered velocities) and actuators (delay, saturation) — with the scenario's
/// checked reference, for users who step it themselves. It starts at rest on the reference's
/// first sample, as in ``pkm simulate``. The loop of ``pkm simulate`` (the same torques to the
/// last bit) is::
///
///     q, qd = plant.measure()                  # the sensors at t_0, once
///     for k in range(plant.steps):
///         r = plant.reference(k)
///         tau = controller.step(k * ts, q, qd, r["q"], r["qd"], r["qdd"], r["x"], r["yd"])
///         applied, q, qd = plant.step(k, tau)  # one control period, then the sensors at t_k+1
///
/// :meth:`step` is the simulator's own control period; ``set_carrying``, ``command``,
/// ``advance`` and ``measure`` are its parts, for users who need to act between them.
/// Pickling a Plant gives a new one at its initial state (its simulation state is not carried).
#[pyclass(module = "pkm", name = "Plant", frozen)]
pub struct PyPlant {
    inner: Mutex<AnyPlant>,
    scenario: State,
    steps: usize,
    ts: f64,
}

#[pymethods]
impl PyPlant {
    #[new]
    fn new(scenario: &Bound<'_, PyAny>) -> PyResult<Self> {
        guarded(|| {
            let st = crate::sim::scenario_state(scenario)?;
            let base = st.base.as_deref();
            let sc = st.scenario.resolved(base).map_err(input_err)?;
            let robot = pkm_sim::run::load_robot(&sc, base).map_err(input_err)?;
            let ts = 1.0 / sc.control_rate;
            macro_rules! make {
                ($r:expr, $variant:ident) => {{
                    let p = Prepared::new(*$r, &sc, base).map_err(input_err)?;
                    let sim = p.sim_robot(None).map_err(input_err)?;
                    AnyPlant::$variant(Box::new(sim), p.table.clone())
                }};
            }
            let inner = match robot {
                AnyRobot::Three(r) => make!(r, Three),
                AnyRobot::Four(r) => make!(r, Four),
            };
            Ok(Self {
                inner: Mutex::new(inner),
                steps: sc.steps(),
                scenario: st,
                ts,
            })
        })
    }

    /// Sample ``k`` of the checked reference: a dict with ``t``, ``q``, ``qd``, ``qdd``, ``x``,
    /// ``yd`` (``Y(q_d, q̇_d, q̈_d)``, shape ``(n, 4)``) and ``carrying`` (pick-and-place).
    fn reference<'py>(&self, py: Python<'py>, k: i64) -> PyResult<Bound<'py, PyDict>> {
        guarded(|| {
            let k = sample_index(k, self.steps)?;
            let d = PyDict::new(py);
            d.set_item("t", k as f64 * self.ts)?;
            macro_rules! fill {
                ($table:expr, $N:literal) => {{
                    let s = $table.sample(k);
                    d.set_item("q", to_array(py, &s.q)?)?;
                    d.set_item("qd", to_array(py, &s.qd)?)?;
                    d.set_item("qdd", to_array(py, &s.qdd)?)?;
                    d.set_item("x", to_array(py, &s.x)?)?;
                    let mut y = Vec::with_capacity($N * NPARAM);
                    for i in 0..$N {
                        for j in 0..NPARAM {
                            y.push(s.yd[(i, j)]);
                        }
                    }
                    d.set_item("yd", array(py, y, &[$N, NPARAM])?)?;
                    d.set_item("carrying", s.carrying)?;
                }};
            }
            match &*self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyPlant::Three(_, t) => fill!(t, 3),
                AnyPlant::Four(_, t) => fill!(t, 4),
            }
            Ok(d)
        })
    }

    /// Number of control steps of the scenario (its duration × control rate).
    #[getter]
    fn steps(&self) -> usize {
        self.steps
    }

    /// The control period (s).
    #[getter]
    fn sample_time(&self) -> f64 {
        self.ts
    }

    /// The measurement at the current sample: ``(q, qd)``, encoder-quantized positions and
    /// filtered velocity estimates (each call is one sample of the sensors).
    fn measure<'py>(&self, py: Python<'py>) -> PyResult<(Array<'py>, Array<'py>)> {
        guarded(|| match &mut *self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
            AnyPlant::Three(s, _) => {
                let m = s.measure();
                Ok((to_array(py, &m.q)?, to_array(py, &m.qd)?))
            }
            AnyPlant::Four(s, _) => {
                let m = s.measure();
                Ok((to_array(py, &m.q)?, to_array(py, &m.qd)?))
            }
        })
    }

    /// Whether the payload is carried (pick-and-place; the reference says when).
    fn set_carrying(&self, carrying: bool) {
        match &mut *self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
            AnyPlant::Three(s, _) => s.set_carrying(carrying),
            AnyPlant::Four(s, _) => s.set_carrying(carrying),
        }
    }

    /// Hands a torque command (N·m) to the actuators; returns it saturated. It is applied after
    /// the scenario's computation delay.
    fn command<'py>(&self, py: Python<'py>, torque: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let n = match &*self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyPlant::Three(..) => 3,
                AnyPlant::Four(..) => 4,
            };
            let tau = vector(py, torque, n, "torque")?;
            match &mut *self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyPlant::Three(s, _) => to_array(py, &s.command(&Vector::<3>::from_column_slice(&tau))),
                AnyPlant::Four(s, _) => to_array(py, &s.command(&Vector::<4>::from_column_slice(&tau))),
            }
        })
    }

    /// One control period from sample ``k`` (``t = k * sample_time``), as the simulator runs
    /// it: the payload as reference sample ``k`` says, ``torque`` (N·m) through the actuators
    /// (saturation, delay), the plant integrated over the period, then the sensors at the next
    /// sample. Returns ``(applied, q, qd)``: the saturated command and the new measurement. A
    /// numerical failure raises :class:`pkm.RunError` with its cause.
    fn step<'py>(
        &self,
        py: Python<'py>,
        k: i64,
        torque: &Bound<'py, PyAny>,
    ) -> PyResult<(Array<'py>, Array<'py>, Array<'py>)> {
        guarded(|| {
            let k = sample_index(k, self.steps)?;
            let t = k as f64 * self.ts;
            let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
            let n = match &*inner {
                AnyPlant::Three(..) => 3,
                AnyPlant::Four(..) => 4,
            };
            let tau = vector(py, torque, n, "torque")?;
            macro_rules! period {
                ($s:expr, $table:expr, $N:literal) => {{
                    let mut applied = Vector::<$N>::zeros();
                    let carrying = $table.sample(k as usize).carrying;
                    let end = $s
                        .period(t, carrying, &Vector::<$N>::from_column_slice(&tau), |_, a| {
                            applied = *a;
                            std::ops::ControlFlow::<std::convert::Infallible>::Continue(())
                        })
                        .map_err(|e| run_err(format!("plant failure at t = {t:.4} s: {e}")))?;
                    let m = match end {
                        PeriodEnd::Measured(m) => m,
                        PeriodEnd::Stopped(never) => match never {},
                    };
                    Ok((to_array(py, &applied)?, to_array(py, &m.q)?, to_array(py, &m.qd)?))
                }};
            }
            match &mut *inner {
                AnyPlant::Three(s, table) => period!(s, table, 3),
                AnyPlant::Four(s, table) => period!(s, table, 4),
            }
        })
    }

    /// Integrates the plant over one control period starting at time ``t`` (s). A numerical
    /// failure raises :class:`pkm.RunError` with its cause.
    fn advance(&self, t: f64) -> PyResult<()> {
        guarded(|| {
            match &mut *self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
                AnyPlant::Three(s, _) => s.advance(t),
                AnyPlant::Four(s, _) => s.advance(t),
            }
            .map_err(|e| run_err(format!("plant failure at t = {t:.4} s: {e}")))
        })
    }

    /// The true joint positions (rad), not quantized.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| match &*self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
            AnyPlant::Three(s, _) => to_array(py, &s.q),
            AnyPlant::Four(s, _) => to_array(py, &s.q),
        })
    }

    /// The true pose (m, rad).
    #[getter]
    fn true_pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| match &*self.inner.lock().unwrap_or_else(|p| p.into_inner()) {
            AnyPlant::Three(s, _) => to_array(py, &s.true_pose()),
            AnyPlant::Four(s, _) => to_array(py, &s.true_pose()),
        })
    }

    fn __repr__(&self) -> String {
        format!("pkm.Plant({:?})", self.scenario.scenario.name)
    }

    /// Pickles as its scenario: the copy is a new plant at the initial state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Py<PyScenario>,))> {
        guarded(|| {
            let sc = Py::new(py, PyScenario::from_state(slf.get().scenario.clone()))?;
            Ok((slf.get_type().into_any(), (sc,)))
        })
    }
}

/// Sample `k` of a reference of `steps` samples, or the error a user reads.
fn sample_index(k: i64, steps: usize) -> PyResult<usize> {
    usize::try_from(k).ok().filter(|&k| k < steps).ok_or_else(|| {
        input_err(format!(
            "k = {k}: the reference has {steps} samples (0 to {})",
            steps.saturating_sub(1)
        ))
    })
}
