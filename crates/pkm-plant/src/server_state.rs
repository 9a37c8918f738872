//! The plant server's state between datagrams.

use std::collections::VecDeque;
use std::net::SocketAddr;

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_rt::protocol::{SeqTracker, MAX_DATAGRAM};
use pkm_sim::robot::SimRobot;
use pkm_traj::recorder::TrackingRecorder;

/// What the plant is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Mode {
    /// No session yet, or frozen: nothing to integrate.
    Parked,
    /// Applying commands.
    Active,
    /// Brake behaviour (command timeout or STOP).
    Braking,
    /// The simulation failed; state frozen.
    Faulted,
}

/// The server's state between datagrams: the simulated robot, the session and its counters.
pub(crate) struct State<const N: usize> {
    pub(crate) sim: SimRobot<N>,
    pub(crate) mode: Mode,
    pub(crate) session: Option<u32>,
    pub(crate) client: Option<SocketAddr>,
    pub(crate) rx: SeqTracker,
    pub(crate) tick: u64,
    pub(crate) meas: JointState<N>,
    pub(crate) held: Vector<N>,
    pub(crate) last_cmd_ns: u64,
    pub(crate) reply_seq: u32,
    pub(crate) reply_count: u64,
    pub(crate) delayed: VecDeque<(u64, SocketAddr, usize, [u8; MAX_DATAGRAM])>,
    pub(crate) logged_rejects: u64,
    pub(crate) ended: bool,
    pub(crate) reported: bool,
    pub(crate) rec: TrackingRecorder<N>,
    /// Control time reached by the recorded periods (s).
    pub(crate) rec_until: f64,
    pub(crate) session_ticks: u64,
    pub(crate) session_applied: u64,
    pub(crate) diverged_at: Option<f64>,
    /// The session's metrics are being recorded (until the controller's safe stop).
    pub(crate) recording: bool,
    /// Where every period goes (`--live` / `--record`), if anywhere.
    pub(crate) observer: Option<Box<dyn TickObserver<N>>>,
    /// The lateness of the tick being processed (ns).
    pub(crate) tick_late_ns: u64,
    /// When the last period observed started (monotonic ns; 0: none yet).
    pub(crate) last_tick_ns: u64,
}

/// One period of the plant, as it integrated it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantTick<const N: usize> {
    /// Periods integrated by the server so far, every session (this one's index).
    pub cycle: u64,
    /// The session's id (0: none).
    pub session: u32,
    /// The period's index in its session.
    pub tick: u64,
    /// Its plant time `tick · T` (s).
    pub t: f64,
    /// Whether the brake behaviour drives it (else the controller's command).
    pub braking: bool,
    /// True joints at the period's start (rad).
    pub q: Vector<N>,
    /// True joint velocities at the period's start (rad/s).
    pub qd: Vector<N>,
    /// True pose at the period's start (m, m, m, rad).
    pub x: Vector<N>,
    /// The torque applied over the period (N·m).
    pub tau: Vector<N>,
    /// How late the tick was processed (ns; 0 in lockstep).
    pub lateness_ns: u64,
    /// From the previous period's processing to this one's (ns; 0 in lockstep and at a
    /// session's first period).
    pub period_ns: u64,
    /// The integration of the period (ns).
    pub step_ns: u64,
}

/// Receives every period of the plant (on the server's thread: never block, never allocate).
pub trait TickObserver<const N: usize>: Send {
    /// One period.
    fn tick(&mut self, t: &PlantTick<N>);
}
