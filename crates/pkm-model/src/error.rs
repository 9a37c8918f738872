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
    /// Leg `leg` (0-based) cannot reach pose `x`: |K| exceeds √(a² + b²) by `excess` (m).
    #[error("leg {} cannot reach X = {}: the forearm is {excess:.3e} m too short (|K| > √(a²+b²))", leg + 1, fmt_pose(x, *dof))]
    Unreachable {
        /// 0-based leg index.
        leg: usize,
        /// The pose.
        x: [f64; 4],
        /// Number of meaningful entries in `x`.
        dof: usize,
        /// By how much the reach is exceeded (m).
        excess: f64,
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
    let parts: Vec<String> = x[..dof.min(4)].iter().map(|v| format!("{v:.6}")).collect();
    format!("({})", parts.join(", "))
}

pub(crate) fn pad<const N: usize>(v: &nalgebra::SVector<f64, N>) -> [f64; 4] {
    let mut a = [0.0; 4];
    for i in 0..N.min(4) {
        a[i] = v[i];
    }
    a
}
