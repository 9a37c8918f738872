//! # pkm-model
//!
//! The model layer of pkm: descriptions of Delta-like parallel kinematic manipulators, their
//! exact kinematics, the controllers' nominal dynamic model with its linear-in-parameters
//! regressor, and the richer high-fidelity plant that the simulator integrates.
//!
//! Key types:
//!
//! * [`RobotDescription`]: plain data (built-ins [`RobotDescription::veloce`],
//!   [`RobotDescription::delta`], or a TOML file, which `pkm_sim::robot_file` reads: this crate
//!   does no I/O); [`Robot<N>`](Robot) is its validated, immutable form with `N` legs = `N`
//!   degrees of freedom (3 or 4).
//! * [`KinState`]: everything about one configuration `(q, X)` — `J_x`, `J_q`, `J` and the
//!   LU factors of `J_x` — computed once and reused by the dynamics (the model/data split);
//!   [`AssemblyMode`] says whether it is the robot's working mode.
//! * [`PoseGeometry`]: the legs' geometry at a pose in lane form (all legs at once, one SIMD
//!   lane per leg), what the task-space plant needs; the simulator reuses it across RK4 stages.
//! * [`NominalTerms`], [`Robot::regressor`], [`Robot::inverse_dynamics_with`]: the paper's
//!   model `M q̈ + C q̇ + G = Y Θ` (eq 5-13).
//! * [`Plant`]: `M_t q̈ + h_t = Γ − Γ_f + Γ_d`, with exact forearm rods, the two-part plate,
//!   payload, friction and parameter mismatch (docs/model.md §4).
//!
//! Every per-leg computation (the leg's inverse model, its arm, its row of `J_x`, its rate
//! terms) is written once, in the private module `leg`, and used by every model above. Every
//! evaluation uses fixed-size nalgebra types and never allocates. Files: `kinematics/`
//! (`inverse`, `state`, `rates`, `forward`), `dynamics.rs`, `plant/` (`config`, `joint`,
//! `task`), `linalg.rs`, `robot.rs`, `error.rs`, and `mjcf.rs` ([`Robot::to_mjcf`]: the
//! plant as MuJoCo MJCF text).
//!
//! ```
//! use pkm_model::{Robot, RobotDescription, Vector};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
//! let q = robot.ik(&x).unwrap();
//! let fk = robot.fk(&q, &robot.home).unwrap();
//! assert!((fk.x - x).norm() < 1e-10);
//!
//! let kin = robot.kinematics(&q, &x);
//! let qd = Vector::<4>::new(0.3, -0.2, 0.5, 0.1);
//! let qdd = Vector::<4>::new(10.0, -5.0, 3.0, 2.0);
//! let y = robot.regressor(&kin, &qd, &qdd);
//! let tau = y * robot.theta_nominal;
//! assert!((tau[0] - (-0.823466413)).abs() < 1e-8);
//! ```
#![deny(missing_docs)]
// `!(a <= b)` is how this crate says "not ≤, or NaN" (reachability, pivots): deliberate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod checks;
pub mod dynamics;
pub mod error;
pub mod kinematics;
mod lanes;
mod leg;
pub mod linalg;
pub mod markdown;
pub mod mjcf;
pub mod plant;
pub mod robot;
mod robot_legs;

pub use dynamics::{NominalTerms, PARAM_NAMES, PARAM_UNITS};
pub use error::{KinematicsError, ModelError, Reach, SingularityKind};
pub use kinematics::{AssemblyMode, FkSolution, KinState, PoseGeometry, SingularityMeasures, FK_TOLERANCE};
pub use mjcf::MjcfOptions;
pub use plant::{Adjust, Friction, InertiaAdjust, Payload, Plant, PlantConfig, PlantError, PlantTerms};
pub use robot::{AnyRobot, Inertia, Leg, PlateDescription, PlatePart, Robot, RobotDescription, GRAVITY};

/// A column vector of `N` reals (joint or pose space).
pub type Vector<const N: usize> = nalgebra::SVector<f64, N>;
/// An `N × N` real matrix.
pub type Matrix<const N: usize> = nalgebra::SMatrix<f64, N, N>;
/// Number of dynamic parameters in Θ.
pub const NPARAM: usize = 4;
/// The parameter vector Θ = (m_p, I_p, I_a, m_a r_Ga) (kg, kg·m², kg·m², kg·m).
pub type Theta = nalgebra::SVector<f64, NPARAM>;
/// The regressor `Y` (`N × 4`).
pub type Regressor<const N: usize> = nalgebra::SMatrix<f64, N, NPARAM>;
