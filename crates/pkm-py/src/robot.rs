//! `pkm.Robot`: a robot description with its kinematics and dynamics, one pose or a batch.

use std::path::Path;

use numpy::PyArrayDyn;
use pkm_model::checks::{self, Refusal};
use pkm_model::{AnyRobot, ModelError, Robot, RobotDescription, Vector, NPARAM};
use pkm_sim::model_report::{self, Configuration, PlantChoice};
use pkm_sim::robot_file;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde_json::{Map, Value};

use crate::convert::{array, batch, guarded, input_err, json_to_py, Array, Batch};

/// Runs `$body` with `$r` bound to the robot at its size (`Robot<3>` or `Robot<4>`).
macro_rules! with_robot {
    ($any:expr, $r:ident => $body:expr) => {
        match $any {
            AnyRobot::Three(boxed) => {
                let $r: &Robot<3> = boxed;
                $body
            }
            AnyRobot::Four(boxed) => {
                let $r: &Robot<4> = boxed;
                $body
            }
        }
    };
}

/// A robot: a validated description (Veloce, Delta or your own TOML), its kinematics, its
/// nominal dynamic model with the regressor, and the high-fidelity plant.
///
/// Every method takes one pose or state as a vector of shape ``(n,)`` (``n`` = 4 for Veloce,
/// 3 for Delta) or a batch as an array of shape ``(m, n)``, and answers with the same keys as
/// ``pkm model ... --json``.
#[pyclass(module = "pkm", name = "Robot", frozen)]
pub struct PyRobot {
    pub(crate) inner: AnyRobot,
}

fn model_err(e: ModelError) -> PyErr {
    input_err(e)
}

/// Whether an argument is TOML text rather than a file path or a name.
pub(crate) fn looks_like_toml(s: &str) -> bool {
    s.contains('\n') || s.contains('=')
}

impl PyRobot {
    pub(crate) fn dof_n(&self) -> usize {
        match &self.inner {
            AnyRobot::Three(_) => 3,
            AnyRobot::Four(_) => 4,
        }
    }

    /// The home pose as a one-row batch (the template of an empty batch's result).
    fn home_batch(&self) -> Batch {
        let data = with_robot!(&self.inner, r => r.home.as_slice().to_vec());
        Batch {
            data,
            rows: 1,
            single: false,
        }
    }

    fn configuration_batch(
        &self,
        py: Python<'_>,
        pose: Option<&Bound<'_, PyAny>>,
        joints: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(Batch, bool)> {
        let n = self.dof_n();
        match (pose, joints) {
            (Some(p), None) => Ok((batch(py, p, n, "pose")?, true)),
            (None, Some(j)) => Ok((batch(py, j, n, "joints")?, false)),
            (Some(_), Some(_)) => Err(input_err("give pose or joints, not both")),
            (None, None) => Err(input_err("give pose=[x, y, z(, alpha)] or joints=[q1, q2, ...]")),
        }
    }

    /// The reports of each row as a dict: one row gives numpy arrays and numbers, a batch stacks
    /// every key along a first axis of length m (a JSON null, a non-finite condition number,
    /// is NaN in a batch). With `empty`, `rows` holds one template row (at the home pose) and
    /// every key is an empty array of shape `(0, …)`.
    fn reports<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<Map<String, Value>>,
        single: bool,
        empty: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let np = py.import("numpy")?;
        let out = PyDict::new(py);
        out.set_item("robot", self.inner.description().name.as_str())?;
        let Some(first) = rows.first() else {
            return Ok(out);
        };
        if empty {
            // an empty batch: every key as an empty array of the shape one row would have
            for (key, v) in first {
                let one = np.call_method1("asarray", (json_to_py(py, v)?, "float64"))?;
                let shape: Vec<usize> = one.getattr("shape")?.extract()?;
                let shape: Vec<usize> = std::iter::once(0).chain(shape).collect();
                out.set_item(key, np.call_method1("zeros", (shape, "float64"))?)?;
            }
            return Ok(out);
        }
        for key in first.keys() {
            if single {
                let v = &first[key];
                let obj = json_to_py(py, v)?;
                if v.is_array() {
                    out.set_item(key, np.call_method1("asarray", (obj, "float64"))?)?;
                } else {
                    out.set_item(key, obj)?;
                }
            } else {
                let list = pyo3::types::PyList::empty(py);
                for r in &rows {
                    list.append(json_to_py(py, r.get(key).unwrap_or(&Value::Null))?)?;
                }
                out.set_item(key, np.call_method1("asarray", (list, "float64"))?)?;
            }
        }
        Ok(out)
    }
}

fn at<const N: usize>(b: &Batch, i: usize, is_pose: bool) -> Configuration<N> {
    let v = Vector::<N>::from_column_slice(b.row(i, N));
    if is_pose {
        Configuration::Pose(v)
    } else {
        Configuration::Joints(v)
    }
}

/// `(q, X)` of row `i`: the pose's inverse model or the joints' forward model (cold start),
/// through the checks shared with the C ABI.
fn solve<const N: usize>(r: &Robot<N>, b: &Batch, i: usize, is_pose: bool) -> Result<(Vector<N>, Vector<N>), Refusal> {
    let v = Vector::<N>::from_column_slice(b.row(i, N));
    if is_pose {
        Ok((checks::ik(r, &v, "pose")?, v))
    } else {
        Ok((v, checks::fk(r, &v, None, "joints")?))
    }
}

fn row_err(single: bool, what: &str, i: usize, e: impl std::fmt::Display) -> PyErr {
    if single {
        input_err(e)
    } else {
        input_err(format!("{what}[{i}]: {e}"))
    }
}

fn ik_rows<const N: usize>(r: &Robot<N>, data: &[f64]) -> Result<Vec<f64>, (usize, Refusal)> {
    let mut out = Vec::with_capacity(data.len());
    for (i, x) in data.chunks_exact(N).enumerate() {
        let q = checks::ik(r, &Vector::<N>::from_column_slice(x), "poses").map_err(|e| (i, e))?;
        out.extend_from_slice(q.as_slice());
    }
    Ok(out)
}

fn fk_rows<const N: usize>(r: &Robot<N>, data: &[f64], guess: Option<&[f64]>) -> Result<Vec<f64>, (usize, Refusal)> {
    let mut out = Vec::with_capacity(data.len());
    let guess = guess.map(Vector::<N>::from_column_slice);
    for (i, q) in data.chunks_exact(N).enumerate() {
        let q = Vector::<N>::from_column_slice(q);
        let x = checks::fk(r, &q, guess.as_ref(), "joints").map_err(|e| (i, e))?;
        out.extend_from_slice(x.as_slice());
    }
    Ok(out)
}

#[pymethods]
impl PyRobot {
    /// A built-in robot: ``"veloce"`` (the paper's 4-DOF robot) or ``"delta"`` (3-DOF).
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<Self> {
        guarded(|| {
            let desc = RobotDescription::builtin(name).ok_or_else(|| {
                model_err(ModelError::Invalid {
                    field: "robot".into(),
                    value: name.to_string(),
                    allowed: "veloce, delta".into(),
                })
            })?;
            Ok(Self {
                inner: AnyRobot::from_description(desc).map_err(model_err)?,
            })
        })
    }

    /// A robot from a TOML description: the path of a file, or the text itself (the format of
    /// ``pkm robot show veloce`` and of :meth:`to_toml`).
    #[staticmethod]
    fn from_toml(path_or_text: &str) -> PyResult<Self> {
        guarded(|| {
            let inner = if !looks_like_toml(path_or_text) || Path::new(path_or_text).is_file() {
                robot_file::load(path_or_text).map_err(model_err)?
            } else {
                let desc = robot_file::parse(path_or_text, "<string>").map_err(model_err)?;
                AnyRobot::from_description(desc).map_err(|e| model_err(e.in_file("<string>")))?
            };
            Ok(Self { inner })
        })
    }

    /// The description as TOML (what ``pkm robot show`` prints; :meth:`from_toml` reads it).
    fn to_toml(&self) -> String {
        robot_file::to_toml(self.inner.description())
    }

    /// The robot's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.description().name.clone()
    }

    /// Number of joints = degrees of freedom (4 for Veloce, 3 for Delta).
    #[getter]
    fn dof(&self) -> usize {
        self.dof_n()
    }

    /// The nominal parameters Θ = (m_p, I_p, I_a, m_a r_Ga) of the controllers' model
    /// (kg, kg·m², kg·m², kg·m).
    #[getter]
    fn theta_nominal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let th = with_robot!(&self.inner, r => r.theta_nominal);
            array(py, th.as_slice().to_vec(), &[NPARAM])
        })
    }

    /// The home pose (m, rad).
    #[getter]
    fn home<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let v = with_robot!(&self.inner, r => r.home.as_slice().to_vec());
            array(py, v, &[self.dof_n()])
        })
    }

    /// The working box as ``(lower, upper)`` corners (m, rad).
    #[getter]
    fn workspace<'py>(&self, py: Python<'py>) -> PyResult<(Array<'py>, Array<'py>)> {
        guarded(|| {
            let (lo, hi) = with_robot!(&self.inner, r => (r.workspace_min.as_slice().to_vec(), r.workspace_max.as_slice().to_vec()));
            Ok((array(py, lo, &[self.dof_n()])?, array(py, hi, &[self.dof_n()])?))
        })
    }

    /// Inverse geometric model: joint positions (rad) of poses ``(x, y, z[, alpha])`` (m, rad),
    /// shape ``(n,)`` or ``(m, n)``; the same values as ``pkm model ik --json``'s ``q``. An
    /// unreachable pose raises :class:`pkm.InputError` naming the leg (and the row of a batch).
    fn ik<'py>(&self, py: Python<'py>, poses: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let n = self.dof_n();
            let b = batch(py, poses, n, "poses")?;
            let res = py.detach(|| with_robot!(&self.inner, r => ik_rows(r, &b.data)));
            let q = res.map_err(|(i, e)| row_err(b.single, "poses", i, e))?;
            let shape = if b.single { vec![n] } else { vec![b.rows, n] };
            array(py, q, &shape)
        })
    }

    /// Forward geometric model: poses of joint positions, shape ``(n,)`` or ``(m, n)``. From a
    /// cold start (as ``pkm model fk``), or by Newton's method from ``guess`` (one pose) when
    /// given.
    #[pyo3(signature = (joints, guess=None))]
    fn fk<'py>(
        &self,
        py: Python<'py>,
        joints: &Bound<'py, PyAny>,
        guess: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let n = self.dof_n();
            let b = batch(py, joints, n, "joints")?;
            let g = guess.map(|g| crate::convert::vector(py, g, n, "guess")).transpose()?;
            let res = py.detach(|| with_robot!(&self.inner, r => fk_rows(r, &b.data, g.as_deref())));
            let x = res.map_err(|(i, e)| row_err(b.single, "joints", i, e))?;
            let shape = if b.single { vec![n] } else { vec![b.rows, n] };
            array(py, x, &shape)
        })
    }

    /// Jacobians ``Jx``, ``Jq``, ``J``, condition numbers and singularity measures at a pose or
    /// joint configuration: a dict with the keys of ``pkm model jacobian --json``.
    #[pyo3(signature = (pose=None, joints=None))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        pose: Option<&Bound<'py, PyAny>>,
        joints: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guarded(|| {
            let (b, is_pose) = self.configuration_batch(py, pose, joints)?;
            let what = if is_pose { "pose" } else { "joints" };
            let home = self.home_batch();
            let (b, empty, is_pose) = if b.rows == 0 {
                (&home, true, true)
            } else {
                (&b, false, is_pose)
            };
            let mut rows = Vec::with_capacity(b.rows);
            for i in 0..b.rows {
                let m = with_robot!(&self.inner, r => {
                    let rep = model_report::jacobian(r, &at(b, i, is_pose)).map_err(|e| row_err(b.single, what, i, e))?;
                    rep.json().map_err(|e| row_err(b.single, what, i, e))?
                });
                rows.push(m);
            }
            self.reports(py, rows, b.single, empty)
        })
    }

    /// Nominal dynamics (``M``, ``C_qd``, ``G``, ``Y``, ``tau_nominal``) and the plant's
    /// (``M_plant``, ``h_plant``, ``tau_plant``, and ``qdd_plant`` for given ``torques``) at a
    /// pose or joint configuration with joint velocities and accelerations (default 0): a dict
    /// with the keys of ``pkm model dynamics --json``. ``friction`` adds the simulated robot's default
    /// actuator friction to the plant, ``payload`` a mass on the tool (kg). In a batch, each of
    /// ``velocities``, ``accelerations``, ``torques`` is one vector for all rows or one per row.
    #[pyo3(signature = (pose=None, joints=None, velocities=None, accelerations=None, torques=None, friction=false, payload=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn dynamics<'py>(
        &self,
        py: Python<'py>,
        pose: Option<&Bound<'py, PyAny>>,
        joints: Option<&Bound<'py, PyAny>>,
        velocities: Option<&Bound<'py, PyAny>>,
        accelerations: Option<&Bound<'py, PyAny>>,
        torques: Option<&Bound<'py, PyAny>>,
        friction: bool,
        payload: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        guarded(|| {
            let n = self.dof_n();
            let (b, is_pose) = self.configuration_batch(py, pose, joints)?;
            let what = if is_pose { "pose" } else { "joints" };
            let opt = |v: Option<&Bound<'py, PyAny>>, name: &str| -> PyResult<Batch> {
                let vb = match v {
                    Some(v) => batch(py, v, n, name)?,
                    None => Batch {
                        data: vec![0.0; n],
                        rows: 1,
                        single: true,
                    },
                };
                if vb.rows != 1 && vb.rows != b.rows {
                    return Err(input_err(format!(
                        "{name}: {} rows for {} configurations (give one vector, or one per configuration)",
                        vb.rows, b.rows
                    )));
                }
                Ok(vb)
            };
            let mut qd = opt(velocities, "velocities")?;
            let mut qdd = opt(accelerations, "accelerations")?;
            let mut tau = torques.map(|t| opt(Some(t), "torques")).transpose()?;
            let single = b.single && qd.single && qdd.single && tau.as_ref().is_none_or(|t| t.single);
            // every other batch has one row or b's: b's rows are the rows. An empty batch gives an
            // empty result, its keys' shapes those of a row at the home pose, at rest.
            let empty = b.rows == 0;
            let (b, is_pose) = if empty {
                let zero = || Batch {
                    data: vec![0.0; n],
                    rows: 1,
                    single: false,
                };
                qd = zero();
                qdd = zero();
                tau = tau.map(|_| zero());
                (self.home_batch(), true)
            } else {
                (b, is_pose)
            };
            let rows_n = b.rows;
            let choice = PlantChoice { friction, payload };
            let mut rows = Vec::with_capacity(rows_n);
            with_robot!(&self.inner, r => {
                let plant = choice.plant(r).map_err(model_err)?;
                for i in 0..rows_n {
                    let (q, x) = solve(r, &b, i, is_pose).map_err(|e| row_err(single, what, i, e))?;
                    let v = |bb: &Batch| Vector::from_column_slice(bb.row(i, r.dof()));
                    let t = tau.as_ref().map(v);
                    let rep = model_report::dynamics_with(r, &plant, &q, &x, &v(&qd), &v(&qdd), t.as_ref());
                    rows.push(rep.json().map_err(|e| row_err(single, what, i, e))?);
                }
            });
            self.reports(py, rows, single, empty)
        })
    }

    /// The regressor ``Y(q, q̇, q̈)`` of the nominal model (``Y Θ = M q̈ + C q̇ + G``), shape
    /// ``(n, 4)`` or ``(m, n, 4)``, at a pose or joint configuration with joint velocities and
    /// accelerations (default 0).
    #[pyo3(signature = (pose=None, joints=None, velocities=None, accelerations=None))]
    fn regressor<'py>(
        &self,
        py: Python<'py>,
        pose: Option<&Bound<'py, PyAny>>,
        joints: Option<&Bound<'py, PyAny>>,
        velocities: Option<&Bound<'py, PyAny>>,
        accelerations: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        guarded(|| {
            let n = self.dof_n();
            let (b, is_pose) = self.configuration_batch(py, pose, joints)?;
            let what = if is_pose { "pose" } else { "joints" };
            let zero = || Batch {
                data: vec![0.0; n],
                rows: 1,
                single: true,
            };
            let qd = velocities
                .map(|v| batch(py, v, n, "velocities"))
                .transpose()?
                .unwrap_or_else(zero);
            let qdd = accelerations
                .map(|v| batch(py, v, n, "accelerations"))
                .transpose()?
                .unwrap_or_else(zero);
            for (bb, name) in [(&qd, "velocities"), (&qdd, "accelerations")] {
                if bb.rows != 1 && bb.rows != b.rows {
                    return Err(input_err(format!(
                        "{name}: {} rows for {} configurations (give one vector, or one per configuration)",
                        bb.rows, b.rows
                    )));
                }
            }
            let single = b.single && qd.single && qdd.single;
            // every other batch has one row or b's: b's rows are the rows (0: an empty result)
            let rows_n = b.rows;
            let mut out = Vec::with_capacity(rows_n * n * NPARAM);
            with_robot!(&self.inner, r => {
                for i in 0..rows_n {
                    let (q, x) = solve(r, &b, i, is_pose).map_err(|e| row_err(single, what, i, e))?;
                    let v = |bb: &Batch| Vector::from_column_slice(bb.row(i, r.dof()));
                    let y = checks::regressor(r, &q, &x, &v(&qd), &v(&qdd)).map_err(|e| row_err(single, what, i, e))?;
                    for row in 0..r.dof() {
                        for col in 0..NPARAM {
                            out.push(y[(row, col)]);
                        }
                    }
                }
            });
            let shape = if single {
                vec![n, NPARAM]
            } else {
                vec![rows_n, n, NPARAM]
            };
            array(py, out, &shape)
        })
    }

    fn __repr__(&self) -> String {
        format!("pkm.Robot({:?}, dof={})", self.inner.description().name, self.dof_n())
    }

    /// Pickles through the TOML description.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        guarded(|| {
            let ctor = slf.get_type().getattr("from_toml")?;
            Ok((ctor, (slf.get().to_toml(),)))
        })
    }
}
