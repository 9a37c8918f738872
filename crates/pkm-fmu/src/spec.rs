//! What an FMU is: its kind (one controller of a scenario, or the scenario's simulated robot),
//! the self-contained scenario it carries, and the table of its variables — value references,
//! names, units, causality — from which both the model description and the running instance
//! are made, so that the two cannot disagree.

use pkm_control::ControllerConfig;
use pkm_model::AnyRobot;
use pkm_sim::run::{load_robot, Prepared};
use pkm_sim::scenario::{load_str, Scenario};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::FmuError;

/// Name of the FMU description file in the archive's `resources/`.
pub const FMU_TOML: &str = "fmu.toml";
/// Name of the self-contained scenario in the archive's `resources/`.
pub const SCENARIO_TOML: &str = "scenario.toml";

/// Which part of the experiment the FMU is.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum FmuKind {
    /// One controller of the scenario (by its label): reference trajectory, velocity filter and
    /// control law; measured joints in, torques out.
    Controller {
        /// The label of the scenario's `[controllers.*]` table.
        label: String,
    },
    /// The scenario's simulated robot: plant, sensors and actuators; torques in, measured
    /// joints, true joints and true pose out.
    Plant,
}

/// An FMU's full description: its kind and the scenario (self-contained: robot and trajectory
/// inline), as stored in its `resources/`.
#[derive(Clone, Debug)]
pub struct FmuSpec {
    /// Controller or plant.
    pub kind: FmuKind,
    /// The scenario (resolved).
    pub scenario: Scenario,
    /// The scenario's TOML text, as stored.
    pub scenario_toml: String,
}

/// Causality of a variable (FMI 3.0 names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    /// The independent variable (time).
    Independent,
    /// Set by the importer before initialization.
    Parameter,
    /// Set by the importer at every step.
    Input,
    /// Computed by the FMU.
    Output,
}

impl Causality {
    /// The FMI attribute value.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Independent => "independent",
            Self::Parameter => "parameter",
            Self::Input => "input",
            Self::Output => "output",
        }
    }
}

/// What a variable is inside the instance.
#[derive(Clone, Debug, PartialEq)]
pub enum Role {
    /// Time (s).
    Time,
    /// Input number `i` (0-based joint).
    Input(usize),
    /// An output signal, element `i`.
    Output(Signal, usize),
    /// A parameter: where its value goes when the model is built.
    Param(Target, Vec<Seg>),
}

/// The output signals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// Controller: commanded joint torques (N·m).
    Torque,
    /// Controller: the sliding variable `s`.
    Sliding,
    /// Controller: the estimates Θ̂ (m_p, I_p, I_a, m_a r_Ga).
    Estimate,
    /// Controller: the desired joints `q_d` (rad).
    Desired,
    /// Plant: measured (quantized) joints (rad).
    MeasuredJoint,
    /// Plant: the sensors' velocity estimate (rad/s).
    MeasuredVelocity,
    /// Plant: true joints (rad).
    TrueJoint,
    /// Plant: true pose (m, m, m, rad).
    TruePose,
    /// Plant: the torque the actuators accepted (saturated) at the last step (N·m).
    AppliedTorque,
}

/// Where a parameter's value is written when the model is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// Into the controller's configuration.
    Controller,
    /// Into the scenario.
    Scenario,
}

/// One step of a path into a JSON value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Seg {
    /// A table key.
    Key(String),
    /// A list index.
    Index(usize),
}

/// One variable of the FMU.
#[derive(Clone, Debug)]
pub struct Var {
    /// Its name (flat naming convention).
    pub name: String,
    /// Its value reference.
    pub vr: u32,
    /// Causality.
    pub causality: Causality,
    /// FMI variability: `continuous`, `discrete` or `fixed`.
    pub variability: &'static str,
    /// Start value (every variable has one inside the instance).
    pub start: f64,
    /// Whether the start value is written into the description (`initial="exact"`); outputs
    /// computed at initialization are `calculated` and have none.
    pub exact: bool,
    /// Unit name from the description's unit definitions, if any.
    pub unit: Option<&'static str>,
    /// Description, with the unit in words for gains.
    pub description: String,
    /// What it is inside the instance.
    pub role: Role,
}

/// Unit definitions: name and SI base-unit exponents (kg, m, s, rad).
pub const UNITS: [(&str, [i32; 4]); 8] = [
    ("s", [0, 0, 1, 0]),
    ("rad", [0, 0, 0, 1]),
    ("rad/s", [0, 0, -1, 1]),
    ("N.m", [1, 2, -2, 0]),
    ("m", [0, 1, 0, 0]),
    ("kg", [1, 0, 0, 0]),
    ("Hz", [0, 0, -1, 0]),
    ("N.m.s/rad", [1, 2, -1, -1]),
];

/// Value-reference base of each block of variables: the element `i` of a signal is
/// `base + 1 + i`.
fn signal_base(s: Signal) -> u32 {
    match s {
        Signal::Torque | Signal::MeasuredJoint => 100,
        Signal::Sliding | Signal::MeasuredVelocity => 200,
        Signal::Estimate | Signal::TrueJoint => 300,
        Signal::Desired | Signal::TruePose => 400,
        Signal::AppliedTorque => 500,
    }
}

/// First value reference of the parameters.
pub const PARAM_BASE: u32 = 1000;

/// The JSON form of a controller configuration's numeric leaves: `(path, value)` pairs in the
/// configuration's order (booleans, strings and the law's name are not parameters).
fn numeric_leaves(v: &Value, path: &mut Vec<Seg>, out: &mut Vec<(Vec<Seg>, f64)>) {
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((path.clone(), x));
            }
        }
        Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                path.push(Seg::Index(i));
                numeric_leaves(item, path, out);
                path.pop();
            }
        }
        Value::Object(map) => {
            for (k, item) in map {
                if k == "controller" {
                    continue;
                }
                path.push(Seg::Key(k.clone()));
                numeric_leaves(item, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

/// A path as a variable name: `k1`, `xi.m_p`, `theta[2]` (1-based as FMI arrays are shown).
fn path_name(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{}]", i + 1)),
        }
    }
    s
}

/// Writes `x` at `path` in `v` (the path exists: it was read from the same form).
pub fn set_at(v: &mut Value, path: &[Seg], x: f64) -> Result<(), String> {
    let mut cur = v;
    for seg in path {
        cur = match seg {
            Seg::Key(k) => cur.get_mut(k.as_str()),
            Seg::Index(i) => cur.get_mut(*i),
        }
        .ok_or_else(|| format!("no `{}` to set", path_name(path)))?;
    }
    *cur = serde_json::Number::from_f64(x)
        .map(Value::Number)
        .ok_or_else(|| format!("{} = {x}: a finite number is required", path_name(path)))?;
    Ok(())
}

impl FmuSpec {
    /// A spec from a scenario (resolved here, so that the FMU depends on no file) and a kind,
    /// checked: the scenario prepares (robot, trajectory, every controller) and a controller
    /// label exists.
    pub fn new(kind: FmuKind, scenario: &Scenario, base: Option<&std::path::Path>) -> Result<Self, FmuError> {
        let resolved = scenario.resolved(base).map_err(|e| FmuError::Scenario(e.to_string()))?;
        if let FmuKind::Controller { label } = &kind {
            if !resolved.controllers.contains_key(label) {
                return Err(FmuError::Scenario(format!(
                    "no controller `{label}` in scenario {} (it has: {})",
                    resolved.name,
                    resolved.controllers.keys().cloned().collect::<Vec<_>>().join(", ")
                )));
            }
        }
        let text = resolved.to_toml();
        Self::from_texts(&toml::to_string(&kind).expect("kinds serialize"), &text)
    }

    /// The spec stored in an FMU's resources: `fmu.toml` and `scenario.toml`.
    pub fn from_texts(fmu_toml: &str, scenario_toml: &str) -> Result<Self, FmuError> {
        let kind: FmuKind =
            toml::from_str(fmu_toml).map_err(|e| FmuError::Resources(format!("{FMU_TOML}: {}", e.message())))?;
        let scenario = load_str(scenario_toml, SCENARIO_TOML).map_err(|e| FmuError::Scenario(e.to_string()))?;
        Ok(Self {
            kind,
            scenario,
            scenario_toml: scenario_toml.to_string(),
        })
    }

    /// `fmu.toml`'s text.
    pub fn kind_toml(&self) -> String {
        toml::to_string(&self.kind).expect("kinds serialize")
    }

    /// The instantiation token: a hash of both resource texts, so that a model description
    /// and a binary's resources that do not belong together are refused.
    pub fn token(&self) -> String {
        let mut h = Sha256::new();
        h.update(self.kind_toml().as_bytes());
        h.update([0u8]);
        h.update(self.scenario_toml.as_bytes());
        let d = h.finalize();
        let hex: String = d.iter().take(16).map(|b| format!("{b:02x}")).collect();
        format!("{{pkm-{hex}}}")
    }

    /// The FMU's model identifier (the binary's file name without extension).
    pub fn model_identifier(&self) -> &'static str {
        match self.kind {
            FmuKind::Controller { .. } => "pkm_controller",
            FmuKind::Plant => "pkm_plant",
        }
    }

    /// A human model name.
    pub fn model_name(&self) -> String {
        match &self.kind {
            FmuKind::Controller { label } => format!("pkm {} controller ({})", label, self.scenario.name),
            FmuKind::Plant => format!("pkm simulated {} ({})", robot_name(&self.scenario), self.scenario.name),
        }
    }

    /// The control period (s).
    pub fn ts(&self) -> f64 {
        1.0 / self.scenario.control_rate
    }

    /// The controller's configuration (controller FMUs).
    pub fn controller_config(&self) -> Option<&ControllerConfig> {
        match &self.kind {
            FmuKind::Controller { label } => self.scenario.controllers.get(label),
            FmuKind::Plant => None,
        }
    }

    /// The robot of the scenario.
    pub fn robot(&self) -> Result<AnyRobot, FmuError> {
        load_robot(&self.scenario, None).map_err(|e| FmuError::Scenario(e.to_string()))
    }

    /// The table of variables. `q0` are the joints of the reference's first sample (the
    /// inputs' start values of a controller), `n` the number of joints, `adapts` and `slides`
    /// whether the law has estimates and a sliding variable.
    pub fn variables(&self, n: usize, q0: &[f64], adapts: bool, slides: bool) -> Vec<Var> {
        let mut v = vec![Var {
            name: "time".into(),
            vr: 0,
            causality: Causality::Independent,
            variability: "continuous",
            start: 0.0,
            exact: false,
            unit: Some("s"),
            description: "simulation time".into(),
            role: Role::Time,
        }];
        match &self.kind {
            FmuKind::Controller { .. } => self.controller_variables(&mut v, n, q0, adapts, slides),
            FmuKind::Plant => self.plant_variables(&mut v, n),
        }
        v
    }

    /// A controller's variables: the measured joints in, the torques, sliding variables,
    /// estimates and desired joints out, the law's gains and the velocity filter as parameters.
    fn controller_variables(&self, v: &mut Vec<Var>, n: usize, q0: &[f64], adapts: bool, slides: bool) {
        let joint = |i: usize| i + 1;
        for i in 0..n {
            v.push(Var {
                name: format!("q_meas_{}", joint(i)),
                vr: 1 + i as u32,
                causality: Causality::Input,
                variability: "discrete",
                start: q0.get(i).copied().unwrap_or(0.0),
                exact: true,
                unit: Some("rad"),
                description: format!("measured position of joint {} (the encoder's)", joint(i)),
                role: Role::Input(i),
            });
        }
        push_signals(
            v,
            Signal::Torque,
            "tau_",
            n,
            Some("N.m"),
            "discrete",
            "commanded torque",
            true,
        );
        if slides {
            push_signals(v, Signal::Sliding, "s_", n, None, "discrete", "sliding variable", true);
        }
        if adapts {
            push_signals(v, Signal::Estimate, "theta_hat_", 4, None, "discrete", "estimate", true);
        }
        push_signals(
            v,
            Signal::Desired,
            "q_d_",
            n,
            Some("rad"),
            "discrete",
            "desired position",
            true,
        );
        let cfg = self.controller_config().expect("a controller FMU has a configuration");
        let value = serde_json::to_value(cfg).expect("configurations serialize");
        let mut leaves = Vec::new();
        numeric_leaves(&value, &mut Vec::new(), &mut leaves);
        let mut vr = PARAM_BASE + 1;
        for (path, x) in leaves {
            let head = match &path[0] {
                Seg::Key(k) => k.clone(),
                Seg::Index(_) => String::new(),
            };
            v.push(Var {
                name: path_name(&path),
                vr,
                causality: Causality::Parameter,
                variability: "fixed",
                start: x,
                exact: true,
                unit: None,
                description: format!(
                    "{} `{}`: {}",
                    cfg.law(),
                    path_name(&path),
                    pkm_control::gains::meaning(&head).unwrap_or("gain of the law (see docs/controllers.md)")
                ),
                role: Role::Param(Target::Controller, path),
            });
            vr += 1;
        }
        v.push(Var {
            name: "velocity_cutoff_hz".into(),
            vr,
            causality: Causality::Parameter,
            variability: "fixed",
            start: self.scenario.sensors.velocity_cutoff_hz,
            exact: true,
            unit: Some("Hz"),
            description: "cut-off of the velocity filter (backward difference + first-order low-pass; 0 = none)".into(),
            role: Role::Param(
                Target::Scenario,
                vec![Seg::Key("sensors".into()), Seg::Key("velocity_cutoff_hz".into())],
            ),
        });
    }

    /// The plant's variables: the torques in, its measurements, true state and applied
    /// torques out, its payload and friction as parameters.
    fn plant_variables(&self, v: &mut Vec<Var>, n: usize) {
        let joint = |i: usize| i + 1;
        for i in 0..n {
            v.push(Var {
                name: format!("tau_{}", joint(i)),
                vr: 1 + i as u32,
                causality: Causality::Input,
                variability: "discrete",
                start: 0.0,
                exact: true,
                unit: Some("N.m"),
                description: format!(
                    "torque command of joint {} (saturated and delayed by the actuators)",
                    joint(i)
                ),
                role: Role::Input(i),
            });
        }
        push_signals(
            v,
            Signal::MeasuredJoint,
            "q_meas_",
            n,
            Some("rad"),
            "discrete",
            "measured position",
            false,
        );
        push_signals(
            v,
            Signal::MeasuredVelocity,
            "qd_meas_",
            n,
            Some("rad/s"),
            "discrete",
            "estimated velocity",
            false,
        );
        push_signals(
            v,
            Signal::TrueJoint,
            "q_",
            n,
            Some("rad"),
            "continuous",
            "true position",
            false,
        );
        push_signals(
            v,
            Signal::TruePose,
            "x_",
            n,
            None,
            "continuous",
            "true tool pose (m; alpha in rad)",
            false,
        );
        push_signals(
            v,
            Signal::AppliedTorque,
            "tau_applied_",
            n,
            Some("N.m"),
            "discrete",
            "torque accepted by the actuator",
            true,
        );
        let sc = &self.scenario;
        let params: [(&str, &str, f64, &'static str, &str); 3] = [
            (
                "payload_mass",
                "payload.mass",
                sc.plant.payload.mass,
                "kg",
                "payload mass on the tool (unknown to the controllers)",
            ),
            (
                "friction_viscous",
                "friction.viscous",
                sc.plant.friction.viscous,
                "N.m.s/rad",
                "viscous friction coefficient of each actuator",
            ),
            (
                "friction_coulomb",
                "friction.coulomb",
                sc.plant.friction.coulomb,
                "N.m",
                "Coulomb friction level of each actuator",
            ),
        ];
        for (i, (name, key, x, unit, what)) in params.into_iter().enumerate() {
            let mut path = vec![Seg::Key("plant".into())];
            path.extend(key.split('.').map(|k| Seg::Key(k.into())));
            v.push(Var {
                name: name.into(),
                vr: PARAM_BASE + 1 + i as u32,
                causality: Causality::Parameter,
                variability: "fixed",
                start: x,
                exact: true,
                unit: Some(unit),
                description: format!("{what} (scenario key plant.{key})"),
                role: Role::Param(Target::Scenario, path),
            });
        }
    }

    /// Prepares the scenario with the parameters' values applied (`edits`: target, path,
    /// value), returning the scenario and the controller configuration in effect.
    pub fn edited(&self, edits: &[(Target, &[Seg], f64)]) -> Result<(Scenario, Option<ControllerConfig>), FmuError> {
        let mut sc = self.scenario.clone();
        let mut scv = serde_json::to_value(&sc).map_err(|e| FmuError::Scenario(e.to_string()))?;
        let mut cfgv = self
            .controller_config()
            .map(|c| serde_json::to_value(c).expect("configurations serialize"));
        let mut scenario_changed = false;
        for (target, path, x) in edits {
            match target {
                Target::Scenario => {
                    set_at(&mut scv, path, *x).map_err(FmuError::Parameter)?;
                    scenario_changed = true;
                }
                Target::Controller => {
                    let c = cfgv
                        .as_mut()
                        .ok_or_else(|| FmuError::Parameter("no controller".into()))?;
                    set_at(c, path, *x).map_err(FmuError::Parameter)?;
                }
            }
        }
        if scenario_changed {
            let source = sc.source.clone();
            sc = serde_json::from_value(scv).map_err(|e| FmuError::Parameter(e.to_string()))?;
            sc.source = source;
            sc.validate()
                .map_err(|e| FmuError::Parameter(sc.located(e).to_string()))?;
        }
        let cfg = match cfgv {
            Some(v) => {
                Some(serde_json::from_value::<ControllerConfig>(v).map_err(|e| FmuError::Parameter(e.to_string()))?)
            }
            None => None,
        };
        Ok((sc, cfg))
    }
}

/// The `k` outputs of signal `s`, named `prefix` + the joint's number (or the pose's or the
/// parameter's name).
#[allow(clippy::too_many_arguments)]
fn push_signals(
    v: &mut Vec<Var>,
    s: Signal,
    prefix: &str,
    k: usize,
    unit: Option<&'static str>,
    variability: &'static str,
    what: &str,
    exact: bool,
) {
    let names = ["x", "y", "z", "alpha"];
    for i in 0..k {
        let name = if s == Signal::TruePose {
            format!("{prefix}{}", names[i])
        } else if s == Signal::Estimate {
            format!("{prefix}{}", pkm_model::PARAM_NAMES[i])
        } else {
            format!("{prefix}{}", i + 1)
        };
        let description = if s == Signal::Estimate || s == Signal::TruePose {
            format!("{what}: {}", &name[prefix.len()..])
        } else {
            format!("{what} of joint {}", i + 1)
        };
        v.push(Var {
            description,
            name,
            vr: signal_base(s) + 1 + i as u32,
            causality: Causality::Output,
            variability,
            start: 0.0,
            exact,
            unit,
            role: Role::Output(s, i),
        });
    }
}

/// The scenario's robot, in words.
fn robot_name(sc: &Scenario) -> String {
    match &sc.robot {
        pkm_sim::scenario::RobotSpec::Named(n) => n.clone(),
        pkm_sim::scenario::RobotSpec::Inline(d) => d.name.clone(),
    }
}

/// Prepares a scenario for robot `robot` (3 or 4 joints).
pub fn prepare<const N: usize>(robot: pkm_model::Robot<N>, sc: &Scenario) -> Result<Prepared<N>, FmuError> {
    Prepared::new(robot, sc, None).map_err(|e| FmuError::Scenario(e.to_string()))
}
