//! The robot model's answers as data: what `pkm model ik|fk|jacobian|dynamics --json` prints
//! and what the Python package's `Robot.ik`, `fk`, `jacobian` and `dynamics` return, computed
//! in one place. Each report keeps the fixed-size values; [`IkReport::json`] and its siblings
//! give the JSON object with the command line's keys.
//!
//! Every number in a JSON object is finite: a result that overflows or is NaN at the given
//! inputs is a [`NonFinite`] error naming the quantity, never a NaN in the output (a condition
//! number, and `J` at a parallel singularity, are `null` there: that is the answer).

use nalgebra::SMatrix;
use pkm_model::{Friction, KinematicsError, Matrix, ModelError, Payload, Plant, PlantConfig, Robot, Theta, Vector};
use serde_json::{json, Map, Value};

/// A quantity of a report is NaN or infinite at the given inputs.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the model's `{key}` is not finite (NaN or infinite) at these inputs: they are beyond what the model can evaluate in double precision"
)]
pub struct NonFinite {
    /// The JSON key of the quantity.
    pub key: &'static str,
}

/// The output object; every vector, matrix and number put into it is checked to be finite.
struct Out(Map<String, Value>);

impl Out {
    fn finite(key: &'static str, vals: &[f64]) -> Result<(), NonFinite> {
        if vals.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(NonFinite { key })
        }
    }

    fn vec<const N: usize>(&mut self, key: &'static str, v: &Vector<N>) -> Result<(), NonFinite> {
        Self::finite(key, v.as_slice())?;
        self.0
            .insert(key.into(), json!(v.iter().copied().collect::<Vec<f64>>()));
        Ok(())
    }

    fn mat<const R: usize, const C: usize>(
        &mut self,
        key: &'static str,
        m: &SMatrix<f64, R, C>,
    ) -> Result<(), NonFinite> {
        Self::finite(key, m.as_slice())?;
        let rows: Vec<Vec<f64>> = (0..R).map(|r| (0..C).map(|c| m[(r, c)]).collect()).collect();
        self.0.insert(key.into(), json!(rows));
        Ok(())
    }

    fn num(&mut self, key: &'static str, v: f64) -> Result<(), NonFinite> {
        Self::finite(key, &[v])?;
        self.0.insert(key.into(), json!(v));
        Ok(())
    }

    fn put(&mut self, key: &'static str, v: Value) {
        self.0.insert(key.into(), v);
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// Where the robot is: a pose (solved by the inverse model) or joint positions (solved by the
/// forward model from a cold start, in the robot's working mode only: another assembly mode is
/// an error naming it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Configuration<const N: usize> {
    /// A pose `X` (m, rad).
    Pose(Vector<N>),
    /// Joint positions `q` (rad).
    Joints(Vector<N>),
}

impl<const N: usize> Configuration<N> {
    /// `(q, X)`.
    pub fn solve(&self, robot: &Robot<N>) -> Result<(Vector<N>, Vector<N>), KinematicsError> {
        match self {
            Configuration::Pose(x) => Ok((robot.ik(x)?, *x)),
            Configuration::Joints(q) => Ok((*q, robot.fk_cold(q)?.x)),
        }
    }
}

/// The inverse geometric model at one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkReport<const N: usize> {
    /// The pose (m, rad).
    pub x: Vector<N>,
    /// Its joint positions (rad).
    pub q: Vector<N>,
}

/// `q` of pose `x`.
pub fn ik<const N: usize>(robot: &Robot<N>, x: &Vector<N>) -> Result<IkReport<N>, KinematicsError> {
    Ok(IkReport { x: *x, q: robot.ik(x)? })
}

impl<const N: usize> IkReport<N> {
    /// Keys `X`, `q`.
    pub fn json(&self) -> Result<Map<String, Value>, NonFinite> {
        let mut out = Out(Map::new());
        out.vec("X", &self.x)?;
        out.vec("q", &self.q)?;
        Ok(out.0)
    }
}

/// The forward geometric model at one joint configuration (cold start).
#[derive(Clone, Debug, PartialEq)]
pub struct FkReport<const N: usize> {
    /// The joint positions (rad).
    pub q: Vector<N>,
    /// Their pose (m, rad).
    pub x: Vector<N>,
    /// Newton iterations used.
    pub iterations: usize,
    /// Final residual of the loop-closure equations (m).
    pub residual: f64,
    /// The assembly mode of the solution, in words.
    pub assembly_mode: String,
}

/// `X` of joint positions `q`.
pub fn fk<const N: usize>(robot: &Robot<N>, q: &Vector<N>) -> Result<FkReport<N>, KinematicsError> {
    let sol = robot.fk_cold(q)?;
    let mode = robot.assembly_mode(&robot.kinematics(q, &sol.x));
    Ok(FkReport {
        q: *q,
        x: sol.x,
        iterations: sol.iterations,
        residual: sol.residual,
        assembly_mode: mode.describe(N),
    })
}

impl<const N: usize> FkReport<N> {
    /// Keys `q`, `X`, `assembly_mode`, `iterations`, `residual_m`.
    pub fn json(&self) -> Result<Map<String, Value>, NonFinite> {
        let mut out = Out(Map::new());
        out.vec("q", &self.q)?;
        out.vec("X", &self.x)?;
        out.put("assembly_mode", json!(self.assembly_mode));
        out.put("iterations", json!(self.iterations));
        out.num("residual_m", self.residual)?;
        Ok(out.0)
    }
}

/// The Jacobians and singularity measures at one configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JacobianReport<const N: usize> {
    /// Joint positions (rad).
    pub q: Vector<N>,
    /// Pose (m, rad).
    pub x: Vector<N>,
    /// `J_x`.
    pub jx: Matrix<N>,
    /// `J_q` (diagonal).
    pub jq: Matrix<N>,
    /// `J = −J_x⁻¹ J_q` (`Ẋ = J q̇`).
    pub j: Matrix<N>,
    /// Condition number of `J_x` (infinite at a parallel singularity).
    pub cond_jx: f64,
    /// Condition number of `J`.
    pub cond_j: f64,
    /// `det J_x`.
    pub det_jx: f64,
    /// Serial singularity measure.
    pub serial: f64,
    /// Parallel singularity measure.
    pub parallel: f64,
}

/// Jacobians at a configuration.
pub fn jacobian<const N: usize>(robot: &Robot<N>, at: &Configuration<N>) -> Result<JacobianReport<N>, KinematicsError> {
    let (q, x) = at.solve(robot)?;
    let kin = robot.kinematics(&q, &x);
    let m = robot.singularity_measures(&kin);
    Ok(JacobianReport {
        q,
        x,
        jx: kin.jx,
        jq: Matrix::<N>::from_diagonal(&kin.jq),
        j: kin.j,
        cond_jx: m.cond_jx,
        cond_j: m.cond_j,
        det_jx: m.det_jx,
        serial: m.serial,
        parallel: m.parallel,
    })
}

impl<const N: usize> JacobianReport<N> {
    /// Keys `q`, `X`, `Jx`, `Jq`, `J` (null at a parallel singularity, where it has no finite
    /// value), `cond_Jx`, `cond_J` (null when infinite), `det_Jx`, `serial_measure`,
    /// `parallel_measure`.
    pub fn json(&self) -> Result<Map<String, Value>, NonFinite> {
        let mut out = Out(Map::new());
        out.vec("q", &self.q)?;
        out.vec("X", &self.x)?;
        out.mat("Jx", &self.jx)?;
        out.mat("Jq", &self.jq)?;
        if self.j.iter().all(|v| v.is_finite()) {
            out.mat("J", &self.j)?;
        } else {
            out.put("J", Value::Null);
        }
        out.put("cond_Jx", finite_or_null(self.cond_jx));
        out.put("cond_J", finite_or_null(self.cond_j));
        out.num("det_Jx", self.det_jx)?;
        out.num("serial_measure", self.serial)?;
        out.num("parallel_measure", self.parallel)?;
        Ok(out.0)
    }
}

/// The plant the dynamics report evaluates besides the nominal model.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantChoice {
    /// Add the simulated robot's default actuator friction (f_v = 0.05, f_c = 0.1, v_s = 1e-3).
    pub friction: bool,
    /// Payload mass on the tool (kg).
    pub payload: f64,
}

impl PlantChoice {
    /// The plant of `robot` with these choices (an invalid payload is an error).
    pub fn plant<const N: usize>(&self, robot: &Robot<N>) -> Result<Plant<N>, ModelError> {
        let cfg = PlantConfig {
            friction: if self.friction {
                Friction::default()
            } else {
                Friction::NONE
            },
            payload: Payload {
                mass: self.payload,
                inertia: 0.0,
            },
            ..PlantConfig::ideal()
        };
        Plant::new(robot, &cfg)
    }
}

/// The nominal model and the plant at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicsReport<const N: usize> {
    /// Joint positions (rad).
    pub q: Vector<N>,
    /// Pose (m, rad).
    pub x: Vector<N>,
    /// Joint velocities (rad/s).
    pub qd: Vector<N>,
    /// Joint accelerations (rad/s²).
    pub qdd: Vector<N>,
    /// `J̇ q̇`.
    pub jdot_qd: Vector<N>,
    /// Nominal mass matrix `M`.
    pub m: Matrix<N>,
    /// Nominal `C q̇`.
    pub c_qd: Vector<N>,
    /// Nominal gravity `G`.
    pub g: Vector<N>,
    /// Regressor `Y`.
    pub y: pkm_model::Regressor<N>,
    /// Nominal parameters Θ.
    pub theta: Theta,
    /// `Y Θ`.
    pub tau_nominal: Vector<N>,
    /// Plant mass matrix `M_t`.
    pub m_plant: Matrix<N>,
    /// Plant bias `h_t`.
    pub h_plant: Vector<N>,
    /// Plant inverse dynamics `M_t q̈ + h_t + Γ_f`.
    pub tau_plant: Vector<N>,
    /// With torques given: `Γ` and the plant's forward dynamics `q̈` (or why it failed).
    pub forward: Option<(Vector<N>, Result<Vector<N>, pkm_model::PlantError>)>,
}

/// Why a dynamics report could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsReportError {
    /// The configuration could not be solved.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The plant could not be built.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The plant's forward dynamics failed.
    #[error(transparent)]
    Plant(#[from] pkm_model::PlantError),
    /// A quantity is not finite.
    #[error(transparent)]
    NonFinite(#[from] NonFinite),
}

/// Nominal dynamics (M, C q̇, G, Y, Y·Θ) and the plant's (M_t, h_t, Γ, and q̈ for given
/// torques) at a configuration and joint velocities and accelerations.
pub fn dynamics<const N: usize>(
    robot: &Robot<N>,
    at: &Configuration<N>,
    qd: &Vector<N>,
    qdd: &Vector<N>,
    torques: Option<&Vector<N>>,
    plant: &PlantChoice,
) -> Result<DynamicsReport<N>, DynamicsReportError> {
    let (q, x) = at.solve(robot)?;
    let plant = plant.plant(robot)?;
    Ok(dynamics_with(robot, &plant, &q, &x, qd, qdd, torques))
}

/// [`dynamics`] with the plant built once (for many states) and the configuration solved.
pub fn dynamics_with<const N: usize>(
    robot: &Robot<N>,
    plant: &Plant<N>,
    q: &Vector<N>,
    x: &Vector<N>,
    qd: &Vector<N>,
    qdd: &Vector<N>,
    torques: Option<&Vector<N>>,
) -> DynamicsReport<N> {
    let kin = robot.kinematics(q, x);
    let th = robot.theta_nominal;
    let terms = robot.nominal_terms(&kin, qd, qdd, &th);
    let pt = plant.terms(&kin, qd);
    let forward = torques.map(|tau| (*tau, plant.acceleration(&kin, qd, tau, &Vector::<N>::zeros())));
    DynamicsReport {
        q: *q,
        x: *x,
        qd: *qd,
        qdd: *qdd,
        jdot_qd: terms.jdot_qd,
        m: terms.m,
        c_qd: terms.c_qd,
        g: terms.g,
        y: terms.y,
        theta: th,
        tau_nominal: terms.y * th,
        m_plant: pt.m,
        h_plant: pt.h,
        tau_plant: plant.inverse_dynamics(&kin, qd, qdd),
        forward,
    }
}

impl<const N: usize> DynamicsReport<N> {
    /// Keys `q`, `X`, `qd`, `qdd`, `Jdot_qd`, `M`, `C_qd`, `G`, `Y`, `theta`, `tau_nominal`,
    /// `M_plant`, `h_plant`, `tau_plant`, and with torques `torques`, `qdd_plant` (the
    /// quantities are checked in this order; a failed forward dynamics is the error after them).
    pub fn json(&self) -> Result<Map<String, Value>, DynamicsReportError> {
        let mut out = Out(Map::new());
        out.vec("q", &self.q)?;
        out.vec("X", &self.x)?;
        out.vec("qd", &self.qd)?;
        out.vec("qdd", &self.qdd)?;
        out.vec("Jdot_qd", &self.jdot_qd)?;
        out.mat("M", &self.m)?;
        out.vec("C_qd", &self.c_qd)?;
        out.vec("G", &self.g)?;
        out.mat("Y", &self.y)?;
        out.vec("theta", &self.theta)?;
        out.vec("tau_nominal", &self.tau_nominal)?;
        out.mat("M_plant", &self.m_plant)?;
        out.vec("h_plant", &self.h_plant)?;
        out.vec("tau_plant", &self.tau_plant)?;
        if let Some((tau, qdd_p)) = &self.forward {
            out.vec("torques", tau)?;
            out.vec("qdd_plant", qdd_p.as_ref().map_err(|e| *e)?)?;
        }
        Ok(out.0)
    }
}
