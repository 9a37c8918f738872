//! What a scenario is: its sections, their defaults and its errors.

use std::str::FromStr;
use std::sync::Arc;

use indexmap::IndexMap;
use pkm_control::ControllerConfig;
use pkm_model::{PlantConfig, RobotDescription};
use serde::{Deserialize, Deserializer, Serialize};

pub use crate::invalid::{dotted, inv, io_words, Invalid};
use crate::reference::TrajectoryChecks;
use crate::robot::{ActuatorConfig, DisturbanceConfig, IntegratorConfig, SensorConfig};
use crate::scenario::locate::locate_path;

/// The built-in scenarios: (name, TOML text).
pub const BUILTIN: [(&str, &str); 4] = [
    ("paper-s1", include_str!("../../../../scenarios/paper-s1.toml")),
    ("paper-s2", include_str!("../../../../scenarios/paper-s2.toml")),
    (
        "pick-and-place",
        include_str!("../../../../scenarios/pick-and-place.toml"),
    ),
    ("excitation", include_str!("../../../../scenarios/excitation.toml")),
];

/// Trajectory choice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectoryConfig {
    /// T2: closed-form periodic (docs/paper.md, "The trajectories").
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
    /// Timed poses joined by a clamped cubic spline (what a CSV trajectory becomes in the
    /// self-contained `scenario.toml` of a run directory).
    Spline {
        /// Times (s), from 0, increasing.
        times: Vec<f64>,
        /// Poses (m, rad), one per time.
        poses: Vec<Vec<f64>>,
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

/// `[start, end]`: exactly two numbers (serde's fixed-size arrays would accept a third).
fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    match v[..] {
        [a, b] => Ok([a, b]),
        _ => Err(serde::de::Error::custom(format!(
            "expected [start, end] (2 numbers), got {} number{}",
            v.len(),
            if v.len() == 1 { "" } else { "s" }
        ))),
    }
}

fn opt_pair<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    pair(d).map(Some)
}

/// The robot of a scenario: a built-in name (`veloce`, `delta`), the path of a robot TOML file
/// (relative to the scenario file), or the description itself as an inline table (what a run
/// directory's self-contained `scenario.toml` holds for a robot file).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum RobotSpec {
    /// A built-in name or a file path.
    Named(String),
    /// The description itself.
    Inline(Box<RobotDescription>),
}

impl<'de> Deserialize<'de> for RobotSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = RobotSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a robot name (`veloce`, `delta`), a robot file path, or an inline robot description table")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<RobotSpec, E> {
                Ok(RobotSpec::Named(v.to_string()))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<RobotSpec, A::Error> {
                RobotDescription::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(|d| RobotSpec::Inline(Box::new(d)))
            }
        }
        d.deserialize_any(V)
    }
}

impl From<&str> for RobotSpec {
    fn from(s: &str) -> Self {
        RobotSpec::Named(s.to_string())
    }
}

impl Default for RobotSpec {
    fn default() -> Self {
        RobotSpec::Named("veloce".into())
    }
}

impl std::fmt::Display for RobotSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            RobotSpec::Named(n) => f.write_str(n),
            RobotSpec::Inline(d) => write!(f, "{} (inline description)", d.name),
        }
    }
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
    #[serde(deserialize_with = "opt_pair", skip_serializing_if = "Option::is_none")]
    pub window: Option<[f64; 2]>,
    /// A second window for the same metrics, typically after the adaptation transient
    /// (the paper scenarios use [80, 100] s); default none.
    #[serde(deserialize_with = "opt_pair", skip_serializing_if = "Option::is_none")]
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
    /// Zoom window of the error and torque plots (s); default [85, 90] (the paper's). A run
    /// that ends before the window's end is shown over its last `end − start` seconds instead,
    /// and the figure says so.
    #[serde(deserialize_with = "pair")]
    pub zoom: [f64; 2],
    /// The 3D replay: `"html"` writes `replay.html` (the default), `"none"` skips it.
    pub replay: ReplayFormat,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            csv: true,
            full_rate: false,
            plots: true,
            zoom: [85.0, 90.0],
            replay: ReplayFormat::Html,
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
    /// Actuator friction (the defaults of docs/paper.md).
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
    /// The paper table this scenario reproduces (`"Table III"`), if any: only such scenarios
    /// are labelled as the paper's tables, and only when run for their whole duration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper: Option<String>,
    /// `veloce`, `delta`, a robot TOML file (relative to the scenario file), or an inline
    /// description table.
    #[serde(default)]
    pub robot: RobotSpec,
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
    /// What `pkm rt --tune` lets a live client change (docs/live.md).
    #[serde(default, skip_serializing_if = "pkm_control::TuningSection::is_default")]
    pub tuning: pkm_control::TuningSection,
    /// Where the scenario came from (for line numbers in later errors); not part of the data.
    #[serde(skip)]
    pub source: Source,
}

/// The text a scenario was read from and its origin (a file name or `builtin:NAME`), kept so
/// that errors found after parsing (a controller's gains, a robot-dependent length) still name
/// the file and the line. Compares equal to any other source: it is not part of the data.
#[derive(Clone, Default)]
pub struct Source(Option<Arc<(String, String)>>);

impl Source {
    /// A source: `origin` (file name) and its text.
    pub fn new(origin: &str, text: &str) -> Self {
        Source(Some(Arc::new((origin.to_string(), text.to_string()))))
    }

    /// The origin (file name, `builtin:NAME`), or `scenario` when unknown.
    pub fn origin(&self) -> &str {
        self.0.as_ref().map(|s| s.0.as_str()).unwrap_or("scenario")
    }

    /// The line of a key path, when the text is known and holds it.
    pub fn line_of(&self, path: &[&str]) -> Option<usize> {
        self.0.as_ref().and_then(|s| locate_path(&s.1, path))
    }
}

impl PartialEq for Source {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "Source({})", self.origin())
    }
}

fn d_rate() -> f64 {
    10000.0
}

/// A scenario problem: file, line (when known), key, value, what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Syntax or an unknown key / wrong type, at a line and column of the file.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}:{}", column.unwrap_or(1))).unwrap_or_default())]
    Parse {
        /// File.
        file: String,
        /// 1-based line, when known.
        line: Option<usize>,
        /// 1-based column, when known.
        column: Option<usize>,
        /// Message, on one line.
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
    /// A file named by the scenario could not be read.
    #[error("{file}{}: `{key}` = {path}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Unreadable {
        /// The scenario file.
        file: String,
        /// Line of the key.
        line: Option<usize>,
        /// The key (`robot`, `trajectory.path`).
        key: String,
        /// The path as resolved.
        path: String,
        /// The OS error, in words ("No such file or directory").
        message: String,
    },
}

/// Whether a scenario writes a replay (`outputs.replay` in a scenario, `--replay` on the
/// command line).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReplayFormat {
    /// One self-contained `replay.html` per scenario (the default).
    #[default]
    Html,
    /// No replay.
    None,
}

impl FromStr for ReplayFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "html" => Ok(Self::Html),
            "none" => Ok(Self::None),
            other => Err(format!("replay format `{other}` (allowed: html, none)")),
        }
    }
}

/// The longest label slug (file-name form of a controller label) accepted: 64 characters.
pub const MAX_LABEL_SLUG: usize = 64;

impl Scenario {
    /// The scenario as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("scenarios serialize")
    }

    /// A stable hash (SHA-256 of the TOML), hex. On a [`Scenario::resolved`] scenario it covers
    /// everything that determines the result, the robot description and the trajectory
    /// samples included.
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let d = Sha256::digest(self.to_toml().as_bytes());
        d.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Run length in control steps.
    pub fn steps(&self) -> usize {
        (self.duration * self.control_rate).round() as usize
    }

    /// Control steps between two recorded samples (`control_rate / metrics.record_rate`).
    pub fn record_every(&self) -> usize {
        ((self.control_rate / self.metrics.record_rate).round() as usize).max(1)
    }
}
