//! # pkm-ident
//!
//! Identification of a parallel robot's dynamic parameters from its logs, with the
//! regressor of the controllers' model (`Y(q, q̇, q̈) Θ = τ`, docs/model.md §3) put to work: the
//! parameters `Θ = (m_p, I_p, I_a, m_a r_Ga)` that the model-based laws (`tsm`,
//! `computed-torque`, …) take, plus viscous and Coulomb friction per actuator.
//!
//! The pipeline, one module per step, no file I/O (the `pkm identify` command reads and
//! writes the files):
//!
//! 1. [`log`]: a CSV text of joint positions and applied torques at a fixed rate — pkm's own
//!    series or a real robot's — parsed into a [`JointLog`] with one-line errors naming
//!    file, line, column and value;
//! 2. [`signals`]: zero-phase low-pass filtering ([`filter`]), differentiation to `q̇, q̈`,
//!    the torque re-timed for the actuators' delay and hold, trimming and decimation;
//! 3. [`identify`](mod@identify): the stacked regressor, weighted least squares
//!    ([`lsq`]: SVD, condition number, the undetermined directions named, standard
//!    errors), cross-validation on the held-out end of the log;
//! 4. [`report`]: the identified parameters as a scenario snippet that TSM uses directly,
//!    and a Markdown report.
//!
//! ```
//! use pkm_ident::{identify, preprocess, parse_log, Preprocessing, Settings};
//! use pkm_model::{Robot, RobotDescription, Vector};
//!
//! // A synthetic log: Veloce moving along a smooth path, torques from its nominal model.
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let mut csv = String::from("t,q1,q2,q3,q4,tau1,tau2,tau3,tau4\n");
//! for k in 0..4000 {
//!     let t = k as f64 * 1e-3;
//!     let w = 2.0 * std::f64::consts::PI;
//!     let (s, c) = (w * t).sin_cos();
//!     let x = Vector::<4>::new(0.08 * s, 0.06 * (2.0 * w * t).sin(), -0.55 + 0.03 * c, 0.6 * (1.5 * w * t).sin());
//!     let xd = Vector::<4>::new(0.08 * w * c, 0.12 * w * (2.0 * w * t).cos(), -0.03 * w * s, 0.9 * w * (1.5 * w * t).cos());
//!     let xdd = Vector::<4>::new(-0.08 * w * w * s, -0.24 * w * w * (2.0 * w * t).sin(), -0.03 * w * w * c, -1.35 * w * w * (1.5 * w * t).sin());
//!     let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).unwrap();
//!     let tau = robot.regressor(&kin, &qd, &qdd) * robot.theta_nominal;
//!     let q = kin.q;
//!     csv += &format!("{t},{},{},{},{},{},{},{},{}\n", q[0], q[1], q[2], q[3], tau[0], tau[1], tau[2], tau[3]);
//! }
//! let log = parse_log::<4>(&csv, "synthetic.csv").unwrap();
//! let signals = preprocess(&log, &Preprocessing::default()).unwrap();
//! let id = identify(&robot, &signals, &Settings::default()).unwrap();
//! let m_p = id.estimate("m_p").unwrap();
//! assert!((m_p.value - robot.theta_nominal[0]).abs() < 1e-3 * robot.theta_nominal[0]);
//! assert!(id.unidentifiable.is_empty());
//! ```
#![deny(missing_docs)]
// `!(a <= b)` is how this crate says "not ≤, or NaN": deliberate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod digits;
pub mod filter;
pub mod fit;
pub mod identify;
pub mod log;
pub mod lsq;
pub mod report;
pub mod signals;

pub use fit::{identify, plant_signals};
pub use identify::{
    Columns, DetectedOffset, Estimate, Excitation, FitSeries, FitStats, FrictionModel, Identification, Settings,
    Unidentifiable,
};
pub use log::{parse_log, JointLog, LogError};
pub use report::{Comparison, ReportContext};
pub use signals::{preprocess, Preprocessing, Signals};

/// Why an identification could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentError {
    /// The log cannot be used.
    #[error(transparent)]
    Log(#[from] LogError),
    /// A setting is outside what is allowed.
    #[error("invalid value for `{key}`: {value} (allowed: {allowed})")]
    Setting {
        /// The setting (field name of [`Preprocessing`] or [`Settings`]).
        key: &'static str,
        /// The value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// Not enough data.
    #[error("too few samples: {samples} {what} (allowed: at least {needed})")]
    TooShort {
        /// Samples available.
        samples: usize,
        /// Samples needed.
        needed: usize,
        /// Which samples.
        what: String,
    },
    /// The forward model failed on a filtered sample (a log of another robot, or a glitch).
    #[error("{origin}:{line}: t = {t} s: the forward model of the filtered joint positions failed: {source}")]
    Kinematics {
        /// The log.
        origin: String,
        /// Line of the sample.
        line: usize,
        /// Time of the sample (s).
        t: f64,
        /// The kinematic failure.
        source: pkm_model::KinematicsError,
    },
    /// The log does not excite the robot's dynamics: nothing in it can be identified.
    #[error("{origin}: the log does not excite the robot's dynamics, nothing can be identified from it: {why} (allowed: a motion whose accelerations carry at least 0.1 % of the torque, e.g. `pkm simulate excitation`)")]
    NotExcited {
        /// The log.
        origin: String,
        /// The figures that say why.
        why: String,
    },
    /// The least squares failed.
    #[error(transparent)]
    Ls(#[from] lsq::LsError),
}
