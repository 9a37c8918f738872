//! How a run ended, with its typed cause: [`RunStatus`]. Words are made only when reporting
//! ([`RunStatus::describe`], [`RunStatus::short`]; in `summary.json` each cause is written as
//! its words, `"cause": "joint 2 error 0.2013 rad exceeds 0.2 rad"`).

use pkm_control::ControlError;
use pkm_model::{KinematicsError, PlantError};
use serde::{Serialize, Serializer};

/// The divergence check's verdict: a joint's true error beyond the scenario's
/// `metrics.divergence_joint_error`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Divergence {
    /// The joint (0-based; words name it 1-based).
    pub joint: usize,
    /// Its true error (rad).
    pub error: f64,
    /// The threshold (rad).
    pub threshold: f64,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "joint {} error {:.4} rad exceeds {} rad",
            self.joint + 1,
            self.error,
            self.threshold
        )
    }
}

/// Why the simulated robot could not go on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlantCause {
    /// The plant's integration failed (a pose it cannot evaluate, a singular mass matrix, a
    /// non-finite state).
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The forward model could not place the measured joints (for the recorded pose).
    #[error("forward model of the measured joints: {0}")]
    MeasuredPose(KinematicsError),
}

fn as_words<S: Serializer, T: std::fmt::Display>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "kebab-case")]
pub enum RunStatus {
    /// Ran to the end.
    Completed,
    /// The joint error exceeded the divergence threshold.
    Diverged {
        /// Time (s).
        t: f64,
        /// Which joint, by how much.
        #[serde(serialize_with = "as_words")]
        cause: Divergence,
    },
    /// The plant could not be evaluated (forward model failure, singular mass matrix, NaN).
    PlantFailure {
        /// Time (s).
        t: f64,
        /// Cause.
        #[serde(serialize_with = "as_words")]
        cause: PlantCause,
    },
    /// The controller returned an error (non-finite input or output, model failure).
    ControllerError {
        /// Time (s).
        t: f64,
        /// The controller's error.
        #[serde(serialize_with = "as_words")]
        cause: ControlError,
    },
    /// Stopped on request (Ctrl-C, SIGTERM, or the caller's stop flag) at time `t`.
    Interrupted {
        /// Time (s).
        t: f64,
    },
    /// The stop request came before the run started: nothing ran.
    NotStarted,
}
impl RunStatus {
    /// True for [`RunStatus::Completed`].
    pub fn is_completed(&self) -> bool {
        matches!(self, RunStatus::Completed)
    }

    /// One-line description.
    pub fn describe(&self) -> String {
        match self {
            RunStatus::Completed => "completed".into(),
            RunStatus::Diverged { t, cause } => format!("diverged at t = {t:.4} s: {cause}"),
            RunStatus::PlantFailure { t, cause } => {
                format!("plant failure at t = {t:.4} s: {cause}")
            }
            RunStatus::ControllerError { t, cause } => {
                format!("controller error at t = {t:.4} s: {cause}")
            }
            RunStatus::Interrupted { t } => format!("interrupted at t = {t:.4} s"),
            RunStatus::NotStarted => "not started (interrupted before it began)".into(),
        }
    }

    /// A short form for a table cell: "diverged at t = 0.0400 s", "interrupted at t = 3.2000 s".
    pub fn short(&self) -> String {
        match self {
            RunStatus::Completed => "completed".into(),
            RunStatus::Diverged { t, .. } => format!("diverged at t = {t:.4} s"),
            RunStatus::PlantFailure { t, .. } => format!("plant failure at t = {t:.4} s"),
            RunStatus::ControllerError { t, .. } => format!("controller error at t = {t:.4} s"),
            RunStatus::Interrupted { t } => format!("interrupted at t = {t:.4} s"),
            RunStatus::NotStarted => "not started (interrupted)".into(),
        }
    }

    /// True for [`RunStatus::Interrupted`] and [`RunStatus::NotStarted`].
    pub fn is_interrupted(&self) -> bool {
        matches!(self, RunStatus::Interrupted { .. } | RunStatus::NotStarted)
    }
}
