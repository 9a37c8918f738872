//! Typed errors of the model layer.
//!
//! Configuration problems are [`ModelError`]; numerical outcomes of an evaluation (an
//! unreachable pose, a forward solve that does not converge, a singular configuration) are
//! [`KinematicsError`], a small `Copy` type that the real-time paths can carry around cheaply.

use thiserror::Error;

/// A description could not be loaded or is not valid.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// A field has a value outside what is allowed.
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    Invalid {
        /// Dotted path of the field (e.g. `inertia.forearm_mass`, `leg[2].pivot[0]`).
        field: String,
        /// The offending value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The geometry cannot be assembled.
    #[error("the robot cannot be assembled: {message}")]
    Assembly {
        /// What failed.
        message: String,
    },
    /// The TOML text could not be parsed.
    #[error("{file}: {message}")]
    Parse {
        /// Source of the text.
        file: String,
        /// Parser message (with line and column).
        message: String,
    },
    /// A file could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The path.
        file: String,
        /// The OS error.
        message: String,
    },
    /// An error located in a file.
    #[error("{file}: {source}")]
    InFile {
        /// The file.
        file: String,
        /// The error.
        #[source]
        source: Box<ModelError>,
    },
}

impl ModelError {
    pub(crate) fn invalid(field: &str, value: f64, allowed: &str) -> Self {
        Self::Invalid {
            field: field.to_string(),
            value: format!("{value}"),
            allowed: allowed.to_string(),
        }
    }

    /// Attaches a file name to a validation error (parse and I/O errors already carry one).
    pub fn in_file(self, file: &str) -> Self {
        match self {
            e @ (Self::Parse { .. } | Self::Io { .. } | Self::InFile { .. }) => e,
            e => Self::InFile {
                file: file.to_string(),
                source: Box::new(e),
            },
        }
    }
}

/// A kinematic evaluation failed. Carries the pose as a fixed array (padded with zeros for
/// 3-DOF robots) so the error stays `Copy` and allocation-free.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum KinematicsError {
    /// Leg `leg` (0-based) cannot reach pose `x`: the pose is too far from its actuator (the
    /// forearm is `excess` metres too short to get there) or too close to it (the forearm is
    /// `excess` metres too long to fold that far).
    #[error("leg {} cannot reach X = {}: {}", leg + 1, fmt_pose(x, *dof), describe_reach(*reach, *excess))]
    Unreachable {
        /// 0-based leg index.
        leg: usize,
        /// The pose.
        x: [f64; 4],
        /// Number of meaningful entries in `x`.
        dof: usize,
        /// By how much the forearm misses (m): the shortest distance from the plate point to
        /// the elbow's circle minus the forearm length (too far), or the forearm length minus
        /// the longest such distance (too close).
        excess: f64,
        /// Which way the pose is out of reach.
        reach: Reach,
    },
    /// The forward model converged to a pose outside the robot's working mode (the assembly
    /// mode of its home pose, every leg elbow-out): the inverse model at that pose gives other
    /// joint angles.
    #[error("the forward model found X = {} for q = {}, outside the robot's working mode: {}", fmt_pose(x, *dof), fmt_pose(q, *dof), describe_mode(*elbow_in, *plate_flipped, *dof))]
    OtherAssemblyMode {
        /// Joint positions.
        q: [f64; 4],
        /// The pose found.
        x: [f64; 4],
        /// Number of meaningful entries.
        dof: usize,
        /// Bit `i` set: leg `i` (0-based) is elbow-in there.
        elbow_in: u8,
        /// The plate is across a parallel singularity from the home pose (`det J_x` has the
        /// other sign).
        plate_flipped: bool,
    },
    /// Newton's method on f(q, X) = 0 did not reach the tolerance.
    #[error("forward model did not converge at q = {} after {iterations} iterations: residual {residual:.3e} m on leg {}", fmt_pose(q, *dof), leg + 1)]
    NoConvergence {
        /// Joint positions.
        q: [f64; 4],
        /// Number of meaningful entries in `q`.
        dof: usize,
        /// Last residual (m): max over legs of |‖B−C‖² − L²| / 2L.
        residual: f64,
        /// Leg with the largest residual.
        leg: usize,
        /// Iterations performed.
        iterations: usize,
    },
    /// The configuration is singular (J_x or J_q not invertible).
    #[error("singular configuration at X = {}: {kind}", fmt_pose(x, *dof))]
    Singular {
        /// The pose.
        x: [f64; 4],
        /// Number of meaningful entries.
        dof: usize,
        /// Which singularity.
        kind: SingularityKind,
    },
    /// An input was NaN or infinite.
    #[error("non-finite input: {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
}

/// Which way a pose is out of a leg's reach.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reach {
    /// The plate point is farther from the elbow's circle than the forearm is long.
    TooFar,
    /// The plate point is closer to every point of the elbow's circle than the forearm is long.
    TooClose,
}

/// A length for a person: millimetres from 1 mm to 1 m, metres above, micrometres below.
pub(crate) fn fmt_length(m: f64) -> String {
    let a = m.abs();
    if !a.is_finite() || a >= 1e4 {
        format!("{m:.3e} m")
    } else if a >= 1.0 {
        format!("{m:.4} m")
    } else if a >= 1e-3 {
        format!("{:.3} mm", m * 1e3)
    } else if a >= 1e-9 {
        format!("{:.3} µm", m * 1e6)
    } else {
        format!("{m:.1e} m")
    }
}

fn describe_reach(reach: Reach, by: f64) -> String {
    match reach {
        Reach::TooFar => format!(
            "the pose is too far from that leg's actuator, its forearm is {} too short to get there",
            fmt_length(by)
        ),
        Reach::TooClose => format!(
            "the pose is too close to that leg's actuator, its forearm is {} too long to fold that far",
            fmt_length(by)
        ),
    }
}

fn describe_mode(elbow_in: u8, plate_flipped: bool, dof: usize) -> String {
    let legs: Vec<String> = (0..dof)
        .filter(|i| elbow_in >> i & 1 == 1)
        .map(|i| format!("{}", i + 1))
        .collect();
    let mut parts = Vec::new();
    match legs.len() {
        0 => {}
        1 => parts.push(format!("leg {} is elbow-in", legs[0])),
        _ => parts.push(format!("legs {} are elbow-in", legs.join(", "))),
    }
    if plate_flipped {
        parts.push("the plate is across a parallel singularity from the home pose".to_string());
    }
    format!(
        "{} (the inverse model at that pose gives other joint angles)",
        parts.join(" and ")
    )
}

/// The kind of a singularity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SingularityKind {
    /// Serial (type 1): some `J_q,ii = 0`, a leg fully stretched or folded.
    Serial,
    /// Parallel (type 2): `det J_x = 0`.
    Parallel,
}

impl std::fmt::Display for SingularityKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Serial => write!(f, "serial singularity (J_q not invertible)"),
            Self::Parallel => write!(f, "parallel singularity (J_x not invertible)"),
        }
    }
}

fn fmt_pose(x: &[f64; 4], dof: usize) -> String {
    let parts: Vec<String> = x[..dof.min(4)]
        .iter()
        .map(|v| {
            if v.abs() < 1e6 {
                format!("{v:.6}")
            } else {
                format!("{v:.3e}")
            }
        })
        .collect();
    format!("({})", parts.join(", "))
}

pub(crate) fn pad<const N: usize>(v: &nalgebra::SVector<f64, N>) -> [f64; 4] {
    let mut a = [0.0; 4];
    for i in 0..N.min(4) {
        a[i] = v[i];
    }
    a
}
