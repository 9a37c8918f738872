//! The checks at pkm's foreign boundaries, in one place: the C ABI (`crates/pkm-ffi`) and the Python
//! package (`crates/pkm-py`) evaluate the robot model through these functions, so that both
//! refuse the same inputs with the same words and neither hands back a NaN.
//!
//! Each evaluation checks that its inputs are finite, that a configuration `(q, X)` is one
//! (the loop closure holds), and that its results are finite: finite but absurd inputs (`1e300`
//! rad/s) whose results overflow are refused, never answered with NaN or infinity. Nothing here
//! allocates unless it refuses (the message is built then).

use std::fmt;

use crate::{KinematicsError, Regressor, Robot, Vector};

/// Relative tolerance of the loop closure of a configuration `(q, X)` given from outside:
/// every leg's `|‖B_i − C_i‖² − L²|` at most this times `L²` (a forearm length error of about
/// half of it, relative: 0.27 µm on Veloce's 0.53 m forearm). The forward model's own solutions
/// close to about 10⁻¹² m².
pub const CLOSURE_TOLERANCE: f64 = 1e-6;

/// Why a boundary check refused an evaluation.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// An input value is NaN or infinite.
    NonFiniteInput {
        /// The argument (`"x"`, `"poses[3]"`).
        what: String,
        /// The index within it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The kinematic evaluation failed (an unreachable pose, a forward model that does not
    /// converge, a singular configuration).
    Kinematics(KinematicsError),
    /// `X` is not the pose of `q`: the loop closure of a leg does not hold.
    NotAConfiguration {
        /// 1-based leg.
        leg: usize,
        /// Its residual `‖B_i − C_i‖² − L²` (m²).
        residual: f64,
        /// The tolerance it exceeds (m²).
        tolerance: f64,
    },
    /// Finite inputs whose result is not finite: they are too large for the model.
    NonFiniteResult {
        /// What was evaluated (`"the regressor"`).
        what: &'static str,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteInput { what, index, value } => write!(f, "{what}[{index}] is not finite ({value})"),
            Self::Kinematics(e) => write!(f, "{e}"),
            Self::NotAConfiguration {
                leg,
                residual,
                tolerance,
            } => write!(
                f,
                "x is not the pose of q: leg {leg} does not close (residual {residual:.3e} m², allowed: at most {tolerance:.3e} m²; compute x with the forward model of q)"
            ),
            Self::NonFiniteResult { what } => write!(
                f,
                "{what} is not finite at these inputs: they are too large for the model (finite inputs of the robot's range give finite results)"
            ),
        }
    }
}

impl std::error::Error for Refusal {}

impl From<KinematicsError> for Refusal {
    fn from(e: KinematicsError) -> Self {
        Self::Kinematics(e)
    }
}

/// Every value of `values` finite, or the first one that is not, named `what[i]`.
pub fn finite(values: &[f64], what: &str) -> Result<(), Refusal> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Refusal::NonFiniteInput {
            what: what.to_string(),
            index,
            value: values[index],
        }),
    }
}

fn finite_result(values: &[f64], what: &'static str) -> Result<(), Refusal> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Refusal::NonFiniteResult { what })
    }
}

/// The inverse geometric model: `q` of the pose `x`.
pub fn ik<const N: usize>(robot: &Robot<N>, x: &Vector<N>, what: &str) -> Result<Vector<N>, Refusal> {
    finite(x.as_slice(), what)?;
    let q = robot.ik(x)?;
    finite_result(q.as_slice(), "the inverse model")?;
    Ok(q)
}

/// The forward geometric model: the pose of `q`, from `guess` (warm start) or cold.
pub fn fk<const N: usize>(
    robot: &Robot<N>,
    q: &Vector<N>,
    guess: Option<&Vector<N>>,
    what: &str,
) -> Result<Vector<N>, Refusal> {
    finite(q.as_slice(), what)?;
    if let Some(g) = guess {
        finite(g.as_slice(), "x_guess")?;
    }
    let sol = match guess {
        Some(g) => robot.fk(q, g),
        None => robot.fk_cold(q),
    }?;
    finite_result(sol.x.as_slice(), "the forward model")?;
    Ok(sol.x)
}

/// The inverse models: the joint reference `(q, q̇, q̈)` of a Cartesian one `(X, Ẋ, Ẍ)`.
pub fn inverse_models<const N: usize>(
    robot: &Robot<N>,
    x: &Vector<N>,
    xd: &Vector<N>,
    xdd: &Vector<N>,
) -> Result<(Vector<N>, Vector<N>, Vector<N>), Refusal> {
    finite(x.as_slice(), "x")?;
    finite(xd.as_slice(), "xd")?;
    finite(xdd.as_slice(), "xdd")?;
    let (kin, qd, qdd) = robot.inverse_models(x, xd, xdd)?;
    finite_result(kin.q.as_slice(), "the inverse model")?;
    finite_result(qd.as_slice(), "the joint velocity")?;
    finite_result(qdd.as_slice(), "the joint acceleration")?;
    Ok((kin.q, qd, qdd))
}

/// `(q, X)` is a configuration: each leg's loop closure holds within [`CLOSURE_TOLERANCE`].
pub fn configuration<const N: usize>(robot: &Robot<N>, q: &Vector<N>, x: &Vector<N>) -> Result<(), Refusal> {
    finite(q.as_slice(), "q")?;
    finite(x.as_slice(), "x")?;
    let tolerance = CLOSURE_TOLERANCE * robot.big_l * robot.big_l;
    let f = robot.constraints(q, x);
    // a NaN residual is no closure either
    match f.iter().position(|r| r.is_nan() || r.abs() > tolerance) {
        None => Ok(()),
        Some(i) => Err(Refusal::NotAConfiguration {
            leg: i + 1,
            residual: f[i],
            tolerance,
        }),
    }
}

/// The regressor `Y(q, q̇, q̈)` of the nominal model at the configuration `(q, X)`.
pub fn regressor<const N: usize>(
    robot: &Robot<N>,
    q: &Vector<N>,
    x: &Vector<N>,
    qd: &Vector<N>,
    qdd: &Vector<N>,
) -> Result<Regressor<N>, Refusal> {
    configuration(robot, q, x)?;
    finite(qd.as_slice(), "qd")?;
    finite(qdd.as_slice(), "qdd")?;
    let kin = robot.kinematics(q, x);
    let y = robot.regressor(&kin, qd, qdd);
    finite_result(y.as_slice(), "the regressor")?;
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RobotDescription;

    fn veloce() -> Robot<4> {
        Robot::<4>::new(RobotDescription::veloce()).unwrap()
    }

    #[test]
    fn huge_but_finite_inputs_are_refused_not_answered_with_nan() {
        let r = veloce();
        let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
        let q = ik(&r, &x, "x").unwrap();
        let big = Vector::<4>::repeat(1e300);
        let e = regressor(&r, &q, &x, &big, &Vector::zeros()).unwrap_err();
        assert!(matches!(e, Refusal::NonFiniteResult { .. }), "{e}");
        let e = inverse_models(&r, &x, &big, &big).unwrap_err();
        assert!(matches!(e, Refusal::NonFiniteResult { .. }), "{e}");
        // without the check, the model answers NaN or infinity there
        let kin = r.kinematics(&q, &x);
        assert!(r.regressor(&kin, &big, &Vector::zeros()).iter().any(|v| !v.is_finite()));
    }

    #[test]
    fn a_pose_that_is_not_the_pose_of_q_is_refused() {
        let r = veloce();
        let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
        let q = ik(&r, &x, "x").unwrap();
        assert!(regressor(&r, &q, &x, &Vector::zeros(), &Vector::zeros()).is_ok());
        let off = x + Vector::<4>::new(1e-3, 0.0, 0.0, 0.0);
        let e = regressor(&r, &q, &off, &Vector::zeros(), &Vector::zeros()).unwrap_err();
        assert!(matches!(e, Refusal::NotAConfiguration { .. }), "{e}");
        assert!(e.to_string().contains("x is not the pose of q"), "{e}");
        // a forward-model solution closes well within the tolerance
        let x2 = fk(&r, &(q + Vector::<4>::repeat(0.01)), None, "q").unwrap();
        configuration(&r, &(q + Vector::<4>::repeat(0.01)), &x2).unwrap();
    }

    #[test]
    fn non_finite_inputs_are_named() {
        let r = veloce();
        let e = ik(&r, &Vector::<4>::new(0.0, f64::NAN, -0.55, 0.0), "poses[3]").unwrap_err();
        assert_eq!(e.to_string(), "poses[3][1] is not finite (NaN)");
    }
}
