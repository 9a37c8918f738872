//! `pkm.Scenario`: a whole experiment as TOML, read, edited key by key and validated by the
//! same loader as `pkm simulate`.

use std::path::{Path, PathBuf};

use pkm_sim::scenario::{self, Scenario};
use pkm_study::edit;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{dict_to_toml, guarded, input_err, json_to_py, py_to_toml};
use crate::robot::{looks_like_toml, PyRobot};

/// A scenario: robot, plant deviations, sensors, actuators, trajectory, duration, rate,
/// controllers with their gains, metrics, outputs, seed (``docs/simulation.md``). Every edit
/// is checked as ``pkm simulate`` checks a file: a bad value raises :class:`pkm.InputError`
/// naming the key, the value and what is allowed, and leaves the scenario as it was.
#[pyclass(module = "pkm", name = "Scenario", frozen)]
pub struct PyScenario {
    state: std::sync::RwLock<State>,
}

#[derive(Clone)]
pub(crate) struct State {
    /// The TOML text (edits keep its comments and layout).
    pub text: String,
    /// Where it came from (`builtin:paper-s1`, a file name, `<string>`), for the errors.
    pub origin: String,
    /// The directory relative paths inside it are resolved against.
    pub base: Option<PathBuf>,
    /// The parsed, validated scenario.
    pub scenario: Scenario,
}

fn scenario_err(e: scenario::ScenarioError) -> PyErr {
    input_err(e)
}

impl PyScenario {
    pub(crate) fn from_state(state: State) -> Self {
        Self {
            state: std::sync::RwLock::new(state),
        }
    }

    pub(crate) fn state(&self) -> State {
        self.state.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub(crate) fn load(spec: &str) -> PyResult<State> {
        if let Some(text) = scenario::builtin_text(spec) {
            let origin = format!("builtin:{spec}");
            let sc = scenario::load_str(text, &origin).map_err(scenario_err)?;
            return Ok(State {
                text: text.to_string(),
                origin,
                base: None,
                scenario: sc,
            });
        }
        if looks_like_toml(spec) && !Path::new(spec).is_file() {
            let origin = "<string>".to_string();
            let sc = scenario::load_str(spec, &origin).map_err(scenario_err)?;
            return Ok(State {
                text: spec.to_string(),
                origin,
                base: None,
                scenario: sc,
            });
        }
        let (sc, base) = scenario::load(spec).map_err(scenario_err)?;
        let text =
            std::fs::read_to_string(spec).map_err(|e| input_err(format!("{spec}: {}", scenario::io_words(&e))))?;
        Ok(State {
            text,
            origin: spec.to_string(),
            base,
            scenario: sc,
        })
    }
}

#[pymethods]
impl PyScenario {
    /// A built-in scenario: ``"paper-s1"`` (Table III), ``"paper-s2"`` (Table IV, 0.5 kg
    /// payload), ``"pick-and-place"`` or ``"excitation"`` (the identification experiment).
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<Self> {
        guarded(|| {
            let text = scenario::builtin_text(name).ok_or_else(|| {
                scenario_err(scenario::ScenarioError::NotFound(
                    name.into(),
                    scenario::builtin_names(),
                ))
            })?;
            let origin = format!("builtin:{name}");
            let sc = scenario::load_str(text, &origin).map_err(scenario_err)?;
            Ok(Self::from_state(State {
                text: text.to_string(),
                origin,
                base: None,
                scenario: sc,
            }))
        })
    }

    /// A scenario from a TOML file (relative paths inside it are resolved against its
    /// directory) or from the TOML text itself; a built-in name works too.
    #[staticmethod]
    fn from_toml(path_or_text: &str) -> PyResult<Self> {
        guarded(|| Ok(Self::from_state(Self::load(path_or_text)?)))
    }

    /// Restores a pickled scenario (its text, origin and base directory).
    #[staticmethod]
    #[pyo3(name = "_restore")]
    fn restore(text: &str, origin: &str, base: Option<PathBuf>) -> PyResult<Self> {
        guarded(|| {
            let sc = scenario::load_str(text, origin).map_err(scenario_err)?;
            Ok(Self::from_state(State {
                text: text.to_string(),
                origin: origin.to_string(),
                base,
                scenario: sc,
            }))
        })
    }

    /// Sets a key by its dotted path, e.g. ``sc.set("plant.payload.mass", 0.5)`` or
    /// ``sc.set('controllers."Adaptive TSM".k1', 800.0)``; the edited scenario is parsed and
    /// validated again (as ``pkm simulate`` would), and on error nothing changes. Values:
    /// bool, int, float, str, lists and dicts of them.
    fn set(&self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        guarded(|| {
            let v = py_to_toml(value, key)?;
            let mut st = self.state.write().unwrap_or_else(|p| p.into_inner());
            let mut doc: toml_edit::DocumentMut = st
                .text
                .parse()
                .map_err(|e: toml_edit::TomlError| input_err(format!("{}: {}", st.origin, e.message())))?;
            let path = edit::KeyPath::parse(key).map_err(input_err)?;
            edit::set_value(&mut doc, &path, v).map_err(|e| input_err(format!("cannot set `{key}`: {e}")))?;
            let text = doc.to_string();
            let sc = scenario::load_str(&text, &st.origin).map_err(scenario_err)?;
            st.text = text;
            st.scenario = sc;
            Ok(())
        })
    }

    /// The value of a key by its dotted path, defaults included (``sc.get("control_rate")``);
    /// tables are dicts.
    fn get<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        guarded(|| {
            let st = self.state();
            let json = serde_json::to_value(&st.scenario).map_err(|e| input_err(e.to_string()))?;
            let keys =
                toml_edit::Key::parse(key).map_err(|e| input_err(format!("`{key}`: not a dotted key path ({e})")))?;
            let mut v = &json;
            for k in &keys {
                v = v.get(k.get()).ok_or_else(|| {
                    pyo3::exceptions::PyKeyError::new_err(format!(
                        "`{key}`: no such key in scenario {}",
                        st.scenario.name
                    ))
                })?;
            }
            json_to_py(py, v)
        })
    }

    /// The scenario as TOML text: the text it was read from with the edits made by
    /// :meth:`set` (comments kept). ``pkm simulate`` runs it as a file.
    fn to_toml(&self) -> String {
        self.state().text
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.state().scenario.name
    }

    /// Duration (s).
    #[getter]
    fn duration(&self) -> f64 {
        self.state().scenario.duration
    }

    /// Control period (s).
    #[getter]
    fn sample_time(&self) -> f64 {
        1.0 / self.state().scenario.control_rate
    }

    /// The controller labels, in order.
    #[getter]
    fn controllers(&self) -> Vec<String> {
        self.state().scenario.controllers.keys().cloned().collect()
    }

    /// The configuration of a controller of the scenario as a dict (``controller`` = the law,
    /// then its gains), for :class:`pkm.Controller`. ``label`` is a label or a law name.
    fn controller<'py>(&self, py: Python<'py>, label: &str) -> PyResult<Bound<'py, PyDict>> {
        guarded(|| {
            let st = self.state();
            let (_, c) = st
                .scenario
                .controllers
                .iter()
                .find(|(l, c)| l.as_str() == label || c.law() == label)
                .ok_or_else(|| {
                    input_err(format!(
                        "no controller `{label}` in scenario {} (it has: {})",
                        st.scenario.name,
                        st.scenario.controllers.keys().cloned().collect::<Vec<_>>().join(", ")
                    ))
                })?;
            let mut v = serde_json::to_value(c).map_err(|e| input_err(e.to_string()))?;
            // an option left at its default is a JSON null: left out, so that the dict is the
            // configuration's TOML table (which has no null) and `pkm.Controller` takes it
            drop_nulls(&mut v);
            Ok(json_to_py(py, &v)?.cast_into::<PyDict>()?)
        })
    }

    /// The scenario's robot.
    fn robot(&self) -> PyResult<PyRobot> {
        guarded(|| {
            let st = self.state();
            let inner = pkm_sim::run::load_robot(&st.scenario, st.base.as_deref()).map_err(input_err)?;
            Ok(PyRobot { inner })
        })
    }

    fn __repr__(&self) -> String {
        let st = self.state();
        format!("pkm.Scenario({:?}, from {})", st.scenario.name, st.origin)
    }

    /// Pickles through the TOML text (with its origin and base directory).
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String, String, Option<PathBuf>))> {
        guarded(|| {
            let st = slf.get().state();
            Ok((slf.get_type().getattr("_restore")?, (st.text, st.origin, st.base)))
        })
    }
}

/// Removes the null members of every object in `v`, recursively.
fn drop_nulls(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|_, x| !x.is_null());
            m.values_mut().for_each(drop_nulls);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(drop_nulls),
        _ => {}
    }
}

/// The TOML text of a controller configuration given as a dict or as text.
pub(crate) fn controller_toml(config: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(d) = config.cast::<PyDict>() {
        dict_to_toml(d, "config")
    } else if let Ok(s) = config.extract::<String>() {
        Ok(s)
    } else {
        Err(input_err(
            "config: a dict or the TOML text of a controller configuration (the body of a scenario's [controllers.*] table)",
        ))
    }
}
