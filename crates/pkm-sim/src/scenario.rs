//! Scenarios: the whole experiment as one TOML file (robot, plant deviations, sensors,
//! actuators, trajectory, duration, rate, controllers with their gains, metrics, outputs,
//! seed). Built-ins are embedded from `scenarios/*.toml` and printable with
//! `pkm scenario show NAME`.
//!
//! Every table rejects unknown keys; after parsing, [`Scenario::validate`] checks values and
//! reports the key path, which [`load_str`] turns into a line number of the file.

use indexmap::IndexMap;
use pkm_control::ControllerConfig;
use pkm_model::PlantConfig;
use serde::{Deserialize, Serialize};

use crate::reference::TrajectoryChecks;
use crate::robot::{ActuatorConfig, DisturbanceConfig, IntegratorConfig, SensorConfig};

/// The built-in scenarios: (name, TOML text).
pub const BUILTIN: [(&str, &str); 4] = [
    ("paper-s1", include_str!("../../../scenarios/paper-s1.toml")),
    ("paper-s2", include_str!("../../../scenarios/paper-s2.toml")),
    ("pick-and-place", include_str!("../../../scenarios/pick-and-place.toml")),
    ("excitation", include_str!("../../../scenarios/excitation.toml")),
];

/// Trajectory choice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectoryConfig {
    /// T2: closed-form periodic (spec §6).
    T2 {
        /// Semi-axis x (m).
        #[serde(default = "d_a")]
        a: f64,
        /// Semi-axis y (m).
        #[serde(default = "d_a")]
        b: f64,
        /// Vertical amplitude (m).
        #[serde(default = "d_c")]
        c: f64,
        /// Centre height (m).
        #[serde(default = "d_z0")]
        z0: f64,
        /// α amplitude (deg).
        #[serde(default = "d_alpha")]
        alpha_amp_deg: f64,
        /// Frequency of the path after start-up (Hz).
        #[serde(default = "d_freq")]
        frequency_hz: f64,
        /// Start-up time (s).
        #[serde(default = "d_ramp")]
        ramp: f64,
    },
    /// T1: pick-and-place cycle.
    PickAndPlace {
        /// Centre (m).
        #[serde(default = "d_centre")]
        centre: [f64; 3],
        /// Travel along y (m).
        #[serde(default = "d_travel")]
        travel: f64,
        /// Rise/descent (m).
        #[serde(default = "d_height")]
        height: f64,
        /// α turn during the travel (deg).
        #[serde(default = "d_turn")]
        turn_deg: f64,
        /// Travel time (s).
        #[serde(default = "d_tt")]
        travel_time: f64,
        /// Dwell at each end (s).
        #[serde(default = "d_dwell")]
        dwell: f64,
    },
    /// Timed Cartesian waypoints with rest-to-rest quintic segments.
    Waypoints {
        /// Times (s), from 0, increasing.
        times: Vec<f64>,
        /// Poses (m, rad), one per time.
        poses: Vec<Vec<f64>>,
    },
    /// `t, x, y, z[, alpha]` samples from a CSV file (relative to the scenario file).
    Csv {
        /// Path of the CSV file.
        path: String,
    },
    /// A finite Fourier series per pose coordinate (the excitation trajectory of
    /// `pkm identify`): `X = centre + Σ_l (sin[l] sin(2π l τ/period) + cos[l] cos(2π l τ/period))`
    /// on the start-up-warped time τ of `t2`.
    Fourier {
        /// Fundamental period (s).
        period: f64,
        /// Start-up time (s).
        #[serde(default = "d_ramp")]
        ramp: f64,
        /// Centre pose (m, rad).
        centre: Vec<f64>,
        /// Sine coefficients: one pose vector (m, rad) per harmonic 1, 2, ….
        sin: Vec<Vec<f64>>,
        /// Cosine coefficients, likewise; default none.
        #[serde(default)]
        cos: Vec<Vec<f64>>,
    },
}

fn d_a() -> f64 {
    0.1
}
fn d_c() -> f64 {
    0.025
}
fn d_z0() -> f64 {
    -0.55
}
fn d_alpha() -> f64 {
    45.0
}
fn d_freq() -> f64 {
    1.0
}
fn d_ramp() -> f64 {
    2.0
}
fn d_centre() -> [f64; 3] {
    [0.0, 0.0, -0.55]
}
fn d_travel() -> f64 {
    0.305
}
fn d_height() -> f64 {
    0.025
}
fn d_turn() -> f64 {
    90.0
}
fn d_tt() -> f64 {
    0.3
}
fn d_dwell() -> f64 {
    0.2
}

/// Metric settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// Window `[start, end]` (s) over which the metrics are computed; default the whole run.
    pub window: Option<[f64; 2]>,
    /// A second window for the same metrics, typically after the adaptation transient
    /// (the paper scenarios use [80, 100] s); default none.
    pub steady_window: Option<[f64; 2]>,
    /// Rate at which samples are recorded for the metrics and the logs (Hz); default 1000.
    /// The paper's E_τ magnitude (≈ 4e5 N·m over 100 s) matches 1 kHz records.
    pub record_rate: f64,
    /// Joint error (rad) beyond which a run is declared diverged; default 0.2.
    pub divergence_joint_error: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            window: None,
            steady_window: None,
            record_rate: 1000.0,
            divergence_joint_error: 0.2,
        }
    }
}

/// Output settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// Write time series CSV files; default true.
    pub csv: bool,
    /// Write the CSV at the full control rate instead of the record rate; default false.
    pub full_rate: bool,
    /// Draw the plots (PNG and SVG); default true.
    pub plots: bool,
    /// Zoom window of the error and torque plots (s); default [85, 90] (the paper's).
    pub zoom: [f64; 2],
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            csv: true,
            full_rate: false,
            plots: true,
            zoom: [85.0, 90.0],
        }
    }
}

/// The plant: model deviations plus the disturbance.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSection {
    /// Inertial parameter deviations from the robot description.
    pub mismatch: pkm_model::InertiaAdjust,
    /// Payload on the tool (unknown to the controllers).
    pub payload: pkm_model::Payload,
    /// Actuator friction (spec §4 defaults).
    pub friction: pkm_model::Friction,
    /// Additive disturbance Γ_d.
    pub disturbance: DisturbanceConfig,
}

impl PlantSection {
    /// The model part as a [`PlantConfig`].
    pub fn model(&self) -> PlantConfig {
        PlantConfig {
            mismatch: self.mismatch,
            payload: self.payload,
            friction: self.friction,
        }
    }
}

/// A whole experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (used for the run directory).
    pub name: String,
    /// One-line description.
    #[serde(default)]
    pub description: String,
    /// `veloce`, `delta` or a robot TOML file (relative to the scenario file).
    #[serde(default = "d_robot")]
    pub robot: String,
    /// Duration (s).
    pub duration: f64,
    /// Control rate (Hz); default 10000.
    #[serde(default = "d_rate")]
    pub control_rate: f64,
    /// Seed of every random source (sensor noise).
    #[serde(default)]
    pub seed: u64,
    /// Plant deviations.
    #[serde(default)]
    pub plant: PlantSection,
    /// Sensors.
    #[serde(default)]
    pub sensors: SensorConfig,
    /// Actuators.
    #[serde(default)]
    pub actuators: ActuatorConfig,
    /// Integrator.
    #[serde(default)]
    pub integrator: IntegratorConfig,
    /// Trajectory.
    pub trajectory: TrajectoryConfig,
    /// Trajectory checks.
    #[serde(default)]
    pub checks: TrajectoryChecks,
    /// Metrics.
    #[serde(default)]
    pub metrics: MetricsConfig,
    /// Outputs.
    #[serde(default)]
    pub outputs: OutputConfig,
    /// Controllers to compare, by label, in order.
    pub controllers: IndexMap<String, ControllerConfig>,
}

fn d_robot() -> String {
    "veloce".into()
}
fn d_rate() -> f64 {
    10000.0
}

/// A scenario problem: file, line (when known), key, value, what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Syntax or an unknown key / wrong type (the TOML parser's message has line and column).
    #[error("{file}: {message}")]
    Parse {
        /// File.
        file: String,
        /// Message.
        message: String,
    },
    /// A value outside what is allowed.
    #[error("{file}{}: invalid value for `{key}`: {value} (allowed: {allowed})", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// File.
        file: String,
        /// 1-based line, when the key appears in the file.
        line: Option<usize>,
        /// Dotted key path.
        key: String,
        /// Value.
        value: String,
        /// Allowed range.
        allowed: String,
    },
    /// Unknown built-in name and no such file.
    #[error("no scenario `{0}`: not a built-in ({1}) and not a readable file")]
    NotFound(String, String),
}

/// A validation failure before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Dotted key path.
    pub key: String,
    /// Value.
    pub value: String,
    /// Allowed.
    pub allowed: String,
}

fn inv(key: &str, value: impl std::fmt::Display, allowed: &str) -> Invalid {
    Invalid {
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

impl Scenario {
    /// Checks the values that serde's types cannot.
    pub fn validate(&self) -> Result<(), Invalid> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(inv(k, v, "a finite value > 0"))
            }
        };
        let nonneg = |k: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(inv(k, v, "a finite value ≥ 0"))
            }
        };
        pos("duration", self.duration)?;
        pos("control_rate", self.control_rate)?;
        if self.duration * self.control_rate > 1e9 {
            return Err(inv(
                "duration",
                self.duration,
                "at most 1e9 control steps (duration × control_rate)",
            ));
        }
        pos("sensors.counts_per_rev", self.sensors.counts_per_rev)?;
        nonneg("sensors.velocity_cutoff_hz", self.sensors.velocity_cutoff_hz)?;
        nonneg("sensors.noise_std", self.sensors.noise_std)?;
        pos("actuators.torque_limit", self.actuators.torque_limit)?;
        pos("actuators.speed_limit_rpm", self.actuators.speed_limit_rpm)?;
        nonneg("actuators.current_lag", self.actuators.current_lag)?;
        if self.actuators.delay_samples > crate::robot::MAX_DELAY {
            return Err(inv(
                "actuators.delay_samples",
                self.actuators.delay_samples,
                &format!("0 to {}", crate::robot::MAX_DELAY),
            ));
        }
        if self.integrator.substeps == 0 || self.integrator.substeps > 1000 {
            return Err(inv("integrator.substeps", self.integrator.substeps, "1 to 1000"));
        }
        pos("metrics.record_rate", self.metrics.record_rate)?;
        if self.metrics.record_rate > self.control_rate {
            return Err(inv(
                "metrics.record_rate",
                self.metrics.record_rate,
                "at most control_rate",
            ));
        }
        pos("metrics.divergence_joint_error", self.metrics.divergence_joint_error)?;
        if let Some([a, b]) = self.metrics.window {
            if !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a) {
                return Err(inv(
                    "metrics.window",
                    format!("[{a}, {b}]"),
                    "[start, end] with 0 ≤ start < end",
                ));
            }
        }
        let [z0, z1] = self.outputs.zoom;
        if !(z0.is_finite() && z1.is_finite() && z1 > z0) {
            return Err(inv(
                "outputs.zoom",
                format!("[{z0}, {z1}]"),
                "[start, end] with start < end",
            ));
        }
        nonneg("plant.payload.mass", self.plant.payload.mass)?;
        nonneg("plant.payload.inertia", self.plant.payload.inertia)?;
        nonneg("plant.friction.viscous", self.plant.friction.viscous)?;
        nonneg("plant.friction.coulomb", self.plant.friction.coulomb)?;
        pos(
            "plant.friction.smoothing_velocity",
            self.plant.friction.smoothing_velocity,
        )?;
        for (k, v) in [
            ("plant.disturbance.constant", &self.plant.disturbance.constant),
            ("plant.disturbance.amplitude", &self.plant.disturbance.amplitude),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(inv(k, format!("{v:?}"), "finite values (N·m), one per joint"));
            }
        }
        match &self.trajectory {
            TrajectoryConfig::T2 { frequency_hz, ramp, .. } => {
                pos("trajectory.frequency_hz", *frequency_hz)?;
                nonneg("trajectory.ramp", *ramp)?;
            }
            TrajectoryConfig::PickAndPlace { travel_time, dwell, .. } => {
                pos("trajectory.travel_time", *travel_time)?;
                nonneg("trajectory.dwell", *dwell)?;
            }
            TrajectoryConfig::Waypoints { times, poses } => {
                if times.len() != poses.len() || times.len() < 2 {
                    return Err(inv(
                        "trajectory.times",
                        format!("{} times, {} poses", times.len(), poses.len()),
                        "at least 2, one pose per time",
                    ));
                }
            }
            TrajectoryConfig::Csv { .. } => {}
            TrajectoryConfig::Fourier { period, ramp, .. } => {
                pos("trajectory.period", *period)?;
                nonneg("trajectory.ramp", *ramp)?;
            }
        }
        if self.controllers.is_empty() {
            return Err(inv("controllers", "none", "at least one [controllers.LABEL] table"));
        }
        for (label, c) in &self.controllers {
            if label.is_empty() || label.contains(['/', '\\']) {
                return Err(inv("controllers", format!("`{label}`"), "labels without '/' or '\\'"));
            }
            let _ = c;
        }
        Ok(())
    }

    /// The scenario as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("scenarios serialize")
    }

    /// A stable hash (SHA-256 of the resolved TOML), hex.
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let d = Sha256::digest(self.to_toml().as_bytes());
        d.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Run length in control steps.
    pub fn steps(&self) -> usize {
        (self.duration * self.control_rate).round() as usize
    }
}

/// Line (1-based) of a dotted key path in a TOML text, if present.
pub fn locate(text: &str, key: &str) -> Option<usize> {
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut span = None;
    for part in key.split('.') {
        let part = part.split('[').next().unwrap_or(part);
        let tbl = item.as_table_like()?;
        let (k, it) = tbl.get_key_value(part)?;
        span = k.span().or_else(|| it.span());
        item = it;
    }
    let offset = span?.start;
    Some(text[..offset.min(text.len())].matches('\n').count() + 1)
}

/// Parses and validates a scenario text from `origin` (a file name or `builtin:NAME`).
pub fn load_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    let sc: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
        file: origin.into(),
        message: e.to_string().trim_end().to_string(),
    })?;
    sc.validate().map_err(|e| ScenarioError::Invalid {
        file: origin.into(),
        line: locate(text, &e.key),
        key: e.key,
        value: e.value,
        allowed: e.allowed,
    })?;
    Ok(sc)
}

/// A built-in scenario's text.
pub fn builtin_text(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of the built-ins.
pub fn builtin_names() -> String {
    BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Loads a built-in by name or a file by path; returns the scenario and its directory (for
/// relative paths inside it).
pub fn load(spec: &str) -> Result<(Scenario, Option<std::path::PathBuf>), ScenarioError> {
    if let Some(t) = builtin_text(spec) {
        return Ok((load_str(t, &format!("builtin:{spec}"))?, None));
    }
    let p = std::path::Path::new(spec);
    let text = std::fs::read_to_string(p).map_err(|_| ScenarioError::NotFound(spec.into(), builtin_names()))?;
    let sc = load_str(&text, spec)?;
    Ok((sc, p.parent().map(|d| d.to_path_buf())))
}
