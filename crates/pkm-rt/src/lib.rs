//! # pkm-rt
//!
//! The real-time runner of pkm: runs the `pkm-control` controllers in a periodic loop on
//! Linux (10 kHz, as the paper's xPC target), against a robot behind a hardware boundary, and
//! reports how well the timing held.
//!
//! Key types:
//!
//! * [`RobotInterface`]: the hardware boundary (read a measurement without blocking, write a
//!   command within a bounded time). Implementations: [`UdpClient`] (a remote plant speaking the
//!   [`protocol`]), [`NullRobot`]; the simulated robot in-process and its UDP plant server are
//!   in the `pkm-plant` crate. Wrap your own drives by implementing the trait.
//! * [`Runner`]: the loop — absolute-deadline [`Scheduler`] on a mockable [`Clock`], waiting
//!   as the [`wait`] calibration chose for this machine, or in lockstep (no clock, one plant
//!   period per answered command); the [`Supervisor`] between controller and robot (limits,
//!   watchdog, safe stop), the [`OverrunPolicy`], [`Telemetry`] (lateness, period, compute
//!   time, plant I/O and round-trip histograms, deadline misses) and the simulator's tracking
//!   metrics ([`pkm_traj::recorder`]).
//! * [`frames`]: one fixed-size [`Frame`] per cycle into a wait-free ring
//!   ([`Runner::with_frames`]; a full ring drops and counts), for a reader on another thread
//!   (the `pkm-live` crate: the live view and the MCAP recording).
//! * [`tuning`]: gain changes into a running loop through a second wait-free ring
//!   ([`Runner::new_tunable`]), applied at a cycle boundary and ramped, acknowledged with the
//!   cycle.
//! * [`rt_setup`]: memory locking, SCHED_FIFO, CPU affinity and timer slack, each reported as
//!   applied or refused; [`report`]: the JSON report and the exit summary; [`config`]: the
//!   checks every configuration goes through.
//!
//! The crate depends on neither the simulator nor its plotting and progress-bar dependencies
//! (`cargo tree -p pkm-rt -e normal`): a runner that drives real motors compiles only what it
//! needs. The OS calls live in one module ([`sys`]), the only one allowed `unsafe`.
//!
//! ```
//! use pkm_control::{build, ControllerConfig, JointState, Reference};
//! use pkm_model::{Robot, RobotDescription, Vector};
//! use pkm_rt::{ConstantReference, Limits, NoSleepClock, NullRobot, Runner, RunnerConfig, RunStatus, SafeTorque, Supervisor};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let q = robot.ik(&robot.home).unwrap();
//! let reference = ConstantReference(Reference::at_rest(q, robot.home));
//! let mut ctrl = build(&ControllerConfig::default_for("pd").unwrap(), &robot, 1e-4).unwrap();
//! let limits = Limits {
//!     q_min: q.add_scalar(-0.5),
//!     q_max: q.add_scalar(0.5),
//!     qd_max: 50.0,
//!     torque_max: 127.0,
//!     torque_rate_max: 1e7,
//!     tracking_max: 0.2,
//! };
//! let supervisor = Supervisor::new(limits, SafeTorque::Damping { gain: 2.0 }, 1e-4).unwrap();
//! let plant = NullRobot::new(JointState { q, qd: Vector::<4>::zeros() });
//! // 1000 cycles at 10 kHz, as fast as possible (NoSleepClock): the loop's own cost
//! let mut runner = Runner::new(RunnerConfig::new(10_000, 1_000), ctrl.as_mut(), plant, NoSleepClock, &reference, supervisor).unwrap();
//! let outcome = runner.run().unwrap();
//! assert_eq!(outcome.status, RunStatus::Completed);
//! println!("compute p99 {:.2} µs", outcome.telemetry.compute.summary().p99_us);
//! ```
#![deny(missing_docs)]

pub mod clock;
pub mod config;
pub mod frames;
pub mod histogram;
pub mod interface;
pub mod protocol;
pub mod report;
pub mod rt_setup;
pub mod runner;
pub mod supervisor;
pub mod sys;
pub mod tuning;
pub mod udp;
pub mod wait;

pub use clock::{Clock, MockClock, MonotonicClock, NoSleepClock, Scheduler};
pub use config::ConfigError;
pub use frames::{frame_ring, Frame, FrameSink, FrameSource, SupervisorState};
pub use histogram::{HistogramSummary, LogHistogram};
pub use interface::{BusFault, Command, LinkOp, LinkStats, Measurement, NullRobot, RobotError, RobotInterface};
pub use report::{RtReport, TrackingReport};
pub use rt_setup::{RtItem, RtRequest};
pub use runner::{
    ConstantReference, OverrunAction, OverrunPolicy, Record, ReferenceSource, RunOutcome, RunStatus, Runner,
    RunnerConfig, StopEvent, Telemetry,
};
pub use supervisor::{Limits, PlantFault, SafeTorque, StopCause, Supervisor};
pub use tuning::{tuning_ring, Applied, GainChange, TuningRx, TuningTx};
pub use udp::{UdpClient, UdpClientConfig};
pub use wait::{WaitChoice, WaitMode, WaitRequest};

/// Installs the SIGINT / SIGTERM handler: the loop (with `RunnerConfig::watch_signals`) and
/// the plant server stop cleanly on the next cycle.
pub fn install_stop_signals() {
    sys::install_stop_signals();
}

/// Whether SIGINT / SIGTERM arrived (after [`install_stop_signals`]).
pub fn stop_requested() -> bool {
    sys::signal_pending()
}

/// `CLOCK_MONOTONIC` (ns).
pub fn monotonic_ns() -> u64 {
    sys::monotonic_ns()
}
