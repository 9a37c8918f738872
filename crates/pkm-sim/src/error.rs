//! The errors of a scenario run ([`SimError`]): bad input (exit code 2) apart from a failure
//! while writing results (exit code 1).

use std::path::{Path, PathBuf};

use pkm_traj::reference::ReferenceError;
use pkm_traj::trajectory::TrajectoryError;

/// Errors of a scenario run. [`SimError::is_input`] tells bad input (exit code 2: nothing ran)
/// from a failure while running or writing (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot could not be loaded.
    #[error("robot: {0}")]
    Robot(#[from] pkm_model::ModelError),
    /// A scenario value is invalid (with file, line and key when known).
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// A controller's gains are invalid.
    #[error("controller `{label}`: {source}")]
    Controller {
        /// Label.
        label: String,
        /// Cause.
        source: pkm_control::ConfigError,
    },
    /// The trajectory was rejected.
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// The trajectory definition is unusable.
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    /// A pose of the trajectory has the wrong number of values for the robot.
    #[error("trajectory: {key} has {got} values, the robot needs {need}")]
    PoseLength {
        /// The scenario key (`trajectory.sin[1] (harmonic 2)`).
        key: String,
        /// Values given.
        got: usize,
        /// Values the robot needs (its degrees of freedom).
        need: usize,
    },
    /// An output directory cannot be used (it exists with files in it, another run holds it,
    /// it cannot be created).
    #[error("{}: {reason}", dir.display())]
    RunDir {
        /// The directory.
        dir: PathBuf,
        /// Why, in words.
        reason: String,
    },
    /// A series rate that does not divide the scenario's record rate.
    #[error("series rate {hz} Hz: allowed a rate that divides scenario {scenario}'s record rate of {record} Hz ({record} Hz itself, {} Hz, {} Hz, …)", record / 2.0, record / 10.0)]
    SeriesRate {
        /// The rate asked for (Hz).
        hz: f64,
        /// The scenario.
        scenario: String,
        /// Its record rate (Hz).
        record: f64,
    },
    /// A duration that replaces the scenario's and is refused by its check.
    #[error("--duration {value}: invalid value (allowed: {allowed})")]
    Duration {
        /// The duration asked for (s).
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// A controller asked for that the scenario does not have.
    #[error("--controller {name}: not in scenario {scenario} (it has: {})", known.join(", "))]
    NoSuchController {
        /// The label or law asked for.
        name: String,
        /// The scenario.
        scenario: String,
        /// What it has: `label (law)` each.
        known: Vec<String>,
    },
    /// A file could not be read (input) — a missing CSV trajectory, an unreadable robot file.
    #[error("{}: {source}", path.display())]
    Read {
        /// Path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Writing results failed (disk full, permission lost): the runs happened, some files were
    /// not written. `kept` lists what is on disk and readable.
    #[error("{}", describe_write_failure(failures, kept))]
    Write {
        /// `(path, OS error in words)` for every failed write.
        failures: Vec<(String, String)>,
        /// Files written and readable.
        kept: Vec<String>,
    },
}

fn describe_write_failure(failures: &[(String, String)], kept: &[String]) -> String {
    let f: Vec<String> = failures.iter().map(|(p, m)| format!("{p}: {m}")).collect();
    let k = if kept.is_empty() {
        "nothing".to_string()
    } else {
        kept.join(", ")
    };
    format!("could not write {} (kept: {k})", f.join("; "))
}

impl SimError {
    /// True for bad input (arguments, files, values): nothing was run. False for a failure
    /// while writing results.
    pub fn is_input(&self) -> bool {
        !matches!(self, SimError::Write { .. })
    }

    /// A write failure of one file.
    pub fn write(path: &Path, e: &std::io::Error) -> Self {
        SimError::Write {
            failures: vec![(path.display().to_string(), e.to_string())],
            kept: Vec::new(),
        }
    }
}

/// Why a figure could not be drawn or encoded (a figure that fails is reported with the file it
/// was for, and the other figures are still drawn).
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// The plotting backend refused a drawing operation (plotters' error, in its words: its
    /// type depends on the backend).
    #[error("plotting: {0}")]
    Plot(String),
    /// The PNG encoder failed.
    #[error("PNG encoding: {0}")]
    Png(#[from] image::ImageError),
}

impl DrawError {
    /// A plotters drawing-area error of any backend.
    pub fn plot<E: std::error::Error + Send + Sync>(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Self::Plot(e.to_string())
    }
}
