//! The hardware boundary: [`RobotInterface`], what the real-time loop talks to.
//!
//! Implementations here: [`crate::UdpClient`] (a remote plant over the [`crate::protocol`]) and
//! [`NullRobot`] (constant measurement, for benchmarks); the simulated robot in-process,
//! one period per command, is `pkm_plant::SimPlant`. A user wraps their own drives
//! (EtherCAT, a vendor SDK) by implementing the trait: `read` must not block, `write` may wait
//! a bounded time (for example for the drive's answer), and neither may allocate in steady
//! state.

use std::time::Duration;

use pkm_control::JointState;
use pkm_model::Vector;
use serde::{Deserialize, Serialize};

use crate::protocol::RejectCounts;

/// One measurement from the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement<const N: usize> {
    /// Joint positions and velocities.
    pub state: JointState<N>,
    /// Plant sample index: a measurement is *fresh* when its tick is newer than the last one
    /// the loop used (the watchdog counts periods without a fresh one).
    pub tick: u64,
    /// The plant is braking and no longer applies commands (its own command timeout, or the
    /// end of the session).
    pub brake: bool,
    /// The plant failed (simulation error, drive fault).
    pub fault: bool,
    /// Command-to-measurement round trip (ns) when the interface measured one.
    pub round_trip_ns: Option<u64>,
}

impl<const N: usize> Measurement<N> {
    /// A healthy measurement of `state` at `tick`.
    pub fn new(state: JointState<N>, tick: u64) -> Self {
        Self {
            state,
            tick,
            brake: false,
            fault: false,
            round_trip_ns: None,
        }
    }
}

/// One torque command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command<const N: usize> {
    /// The loop's cycle index (time `cycle · T_s`).
    pub cycle: u64,
    /// Joint torques (N·m).
    pub torque: Vector<N>,
    /// Tick of the measurement the command was computed from.
    pub ack_tick: u64,
    /// A safe-stop torque (after the supervisor stopped the controller).
    pub safe: bool,
}

/// What the link was doing when it failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkOp {
    /// Resolving the plant's address.
    Resolve,
    /// Binding the local socket.
    Bind,
    /// Connecting the socket to the plant's address.
    Connect,
    /// Setting a socket option.
    Configure,
    /// Sending a datagram.
    Send,
    /// Receiving or waiting for a datagram.
    Receive,
}

impl std::fmt::Display for LinkOp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LinkOp::Resolve => "cannot resolve the plant's address (HOST:PORT)",
            LinkOp::Bind => "cannot bind a local UDP socket",
            LinkOp::Connect => "cannot connect the UDP socket",
            LinkOp::Configure => "cannot configure the UDP socket",
            LinkOp::Send => "cannot send",
            LinkOp::Receive => "cannot receive",
        })
    }
}

/// An OS error in words (`None`: the error kind's words).
fn os_words(kind: std::io::ErrorKind, os_code: Option<i32>) -> String {
    match os_code {
        Some(c) => std::io::Error::from_raw_os_error(c).to_string(),
        None => kind.to_string(),
    }
}

/// An interface failure (the loop stops safely on it). `Copy` and allocation-free, like
/// [`crate::StopCause`]: the words are produced when it is displayed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// The plant did not answer the session start.
    #[error("no answer from the plant within {waited_ms} ms ({rejected} datagrams received and rejected): is `pkm plant serve` running there, not busy with another controller, for a robot with {joints} joints?")]
    NoAnswer {
        /// How long it waited.
        waited_ms: u64,
        /// Datagrams received meanwhile but rejected (another session, another robot, …).
        rejected: u64,
        /// The robot's joints.
        joints: usize,
    },
    /// Lockstep: a command was not answered in time (a lockstep run never retries).
    #[error("no answer to command {seq} within {waited_ms} ms (lockstep: every command must be answered)")]
    NoReply {
        /// The command's sequence number.
        seq: u32,
        /// How long it waited.
        waited_ms: u64,
    },
    /// The simulated plant could not be integrated.
    #[error("plant failure at t = {t:.4} s: {error}")]
    Plant {
        /// Plant time (s).
        t: f64,
        /// Why.
        error: pkm_model::PlantError,
    },
    /// A socket or device error that the interface cannot ride out.
    #[error("{op}: {}", os_words(*kind, *os_code))]
    Link {
        /// What failed.
        op: LinkOp,
        /// The OS error's kind.
        kind: std::io::ErrorKind,
        /// The OS error number, if any.
        os_code: Option<i32>,
    },
    /// A fieldbus or drive failure (an EtherCAT interface), on the axis named when known.
    #[error("{}{fault}", axis.map(|a| format!("{a}: ")).unwrap_or_default())]
    Bus {
        /// The axis (its name in the hardware description).
        axis: Option<&'static str>,
        /// What failed.
        fault: BusFault,
    },
}

/// What failed on a fieldbus (the EtherCAT interface of `pkm-ethercat`). `Copy` and
/// allocation-free, like [`RobotError`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusFault {
    /// The drive reports a fault (statusword bit 3): its error code (0x603F) in words.
    #[error("drive fault, error code {code:#06x} ({words})")]
    DriveFault {
        /// The drive's error code.
        code: u16,
        /// The code's words.
        words: &'static str,
    },
    /// The drive left operation enabled without being asked (its CiA 402 state).
    #[error("the drive left operation enabled: now {state}")]
    Disabled {
        /// The state's name.
        state: &'static str,
    },
    /// The process data's working counter was not the expected one.
    #[error("wrong working counter {got} (expected {expected}): a SubDevice did not exchange its process data")]
    WorkingCounter {
        /// Received.
        got: u16,
        /// Expected.
        expected: u16,
    },
    /// A SubDevice left OP.
    #[error("the SubDevice left OP: now {state} (AL status code {al_code:#06x})")]
    LeftOp {
        /// Its AL state.
        state: &'static str,
        /// Its AL status code.
        al_code: u16,
    },
    /// Cycles in a row without an answer beyond the budget.
    #[error("{lost} process-data frames lost in a row (budget {budget}): is the link down?")]
    FramesLost {
        /// Lost in a row.
        lost: u32,
        /// Tolerated.
        budget: u32,
    },
}

impl RobotError {
    /// A link error from an I/O error.
    pub fn link(op: LinkOp, e: &std::io::Error) -> Self {
        RobotError::Link {
            op,
            kind: e.kind(),
            os_code: e.raw_os_error(),
        }
    }
}

/// Counters of a communication link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkStats {
    /// Datagrams sent.
    pub sent: u64,
    /// Socket errors (for example "connection refused" once the plant process is gone).
    pub link_errors: u64,
    /// Datagrams received.
    pub received: u64,
    /// Accepted datagrams (valid, in order, not stale).
    pub accepted: u64,
    /// Measurements handed to the loop with a new plant tick (fresh).
    pub fresh: u64,
    /// Measurements handed to the loop with no new tick (the plant had not advanced).
    pub repeated: u64,
    /// Replies that arrived after the bounded wait of the cycle that sent the command.
    pub late_replies: u64,
    /// Answers flagged STALE by the plant: the command they answer was not applied.
    #[serde(default)]
    pub stale_commands: u64,
    /// Rejected datagrams by reason.
    pub rejected: RejectCounts,
}

/// The robot as seen by the real-time loop.
pub trait RobotInterface<const N: usize> {
    /// What this is ("in-process simulation", "udp://127.0.0.1:5500").
    fn describe(&self) -> String;

    /// Starts a session and returns the first measurement; may block up to `timeout`. Called
    /// once, before the loop.
    fn start(&mut self, timeout: Duration) -> Result<Measurement<N>, RobotError>;

    /// The newest measurement received since the last call, `None` if nothing new. Never
    /// blocks. `cycle` is the loop's cycle index (implementations that simulate time use it).
    fn read(&mut self, cycle: u64) -> Result<Option<Measurement<N>>, RobotError>;

    /// Sends a command. May wait a bounded time (for the answer), never longer than the
    /// interface's configured bound.
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError>;

    /// Ends the session with a last command; the plant's brake behaviour takes over.
    fn stop(&mut self, cmd: &Command<N>) -> Result<(), RobotError>;

    /// Link counters, for interfaces with a link.
    fn link_stats(&self) -> Option<LinkStats> {
        None
    }
}

impl<const N: usize, R: RobotInterface<N> + ?Sized> RobotInterface<N> for Box<R> {
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn start(&mut self, timeout: Duration) -> Result<Measurement<N>, RobotError> {
        (**self).start(timeout)
    }
    #[inline]
    fn read(&mut self, cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        (**self).read(cycle)
    }
    #[inline]
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        (**self).write(cmd)
    }
    fn stop(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        (**self).stop(cmd)
    }
    fn link_stats(&self) -> Option<LinkStats> {
        (**self).link_stats()
    }
}

/// A robot that always measures the same state (a new tick per read) and ignores commands:
/// the loop's own cost in benchmarks.
#[derive(Clone, Debug)]
pub struct NullRobot<const N: usize> {
    state: JointState<N>,
    tick: u64,
    /// Last command written.
    pub last: Option<Command<N>>,
}

impl<const N: usize> NullRobot<N> {
    /// A robot frozen at `state`.
    pub fn new(state: JointState<N>) -> Self {
        Self {
            state,
            tick: 0,
            last: None,
        }
    }
}

impl<const N: usize> RobotInterface<N> for NullRobot<N> {
    fn describe(&self) -> String {
        "null robot".into()
    }

    fn start(&mut self, _timeout: Duration) -> Result<Measurement<N>, RobotError> {
        self.tick = 0;
        Ok(Measurement::new(self.state, 0))
    }

    #[inline]
    fn read(&mut self, _cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        self.tick += 1;
        Ok(Some(Measurement::new(self.state, self.tick)))
    }

    #[inline]
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        self.last = Some(*cmd);
        Ok(())
    }

    fn stop(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        self.last = Some(*cmd);
        Ok(())
    }
}
