//! # pkm-traj
//!
//! What a closed loop needs besides the robot and the controller, shared by the simulator
//! (`pkm-sim`) and the real-time runner (`pkm-rt`), with no I/O and no heavy dependencies:
//!
//! * [`trajectory`]: Cartesian references `X(t)` with analytic `Ẋ`, `Ẍ` (T2, pick-and-place,
//!   waypoints, splines through CSV samples; docs/simulation.md);
//! * [`reference`](mod@reference): the trajectory turned, before a run, into a checked table of
//!   `q_d, q̇_d, q̈_d, X_d, Y_d` at the control rate ([`ReferenceTable`]);
//! * [`metrics`]: the paper's performance criteria (eq 23-26) accumulated as a run streams;
//! * [`recorder`]: what a closed loop records per sample for those metrics
//!   ([`TrackingRecorder`]), the same for the simulator, the real-time runner and the plant
//!   server.
//!
//! ```
//! use pkm_model::{Robot, RobotDescription};
//! use pkm_traj::{ReferenceTable, TrajectoryChecks, T2};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let table = ReferenceTable::build(&robot, &T2::default(), 1e-3, 5_000, &TrajectoryChecks::default()).unwrap();
//! assert!(table.is_periodic());
//! let r = table.reference(4_321);
//! assert!(r.yd.is_some());
//! ```
#![deny(missing_docs)]

pub mod metrics;
pub mod recorder;
pub mod reference;
pub mod trajectory;

pub use metrics::{improvement, EstimateSummary, Metrics, MetricsAccumulator};
pub use recorder::{Recorded, RecorderConfig, TrackingRecorder};
pub use reference::{RefSample, ReferenceError, ReferenceTable, TrajectoryChecks};
pub use trajectory::{PickAndPlace, Spline, Trajectory, Waypoints, T2};
