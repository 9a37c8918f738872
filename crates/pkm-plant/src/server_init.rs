//! The plant server's fresh robot, recorder, summary and state.

use std::collections::VecDeque;

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_rt::protocol::SeqTracker;
use pkm_sim::robot::SimRobot;
use pkm_traj::recorder::TrackingRecorder;

use crate::server::PlantServer;
use crate::server_config::ServerSummary;
use crate::server_state::{Mode, State};

impl<const N: usize> PlantServer<'_, N> {
    pub(crate) fn period_s(&self) -> f64 {
        1.0 / self.cfg.rate_hz as f64
    }

    /// The plant's recorder: the simulator's, without estimates (the plant does not see them).
    pub(crate) fn recorder(&self) -> TrackingRecorder<N> {
        let sc = &self.prepared.scenario;
        let every = ((self.cfg.rate_hz as f64 / sc.metrics.record_rate).round() as u64).max(1);
        self.prepared.recorder(None, every)
    }

    pub(crate) fn fresh_robot(&self) -> SimRobot<N> {
        // lockstep reproduces the simulator, computation delay included; in real time the
        // delay is real (the network and the zero-order hold)
        self.prepared
            .sim_robot(if self.cfg.lockstep { None } else { Some(0) })
            .expect("checked by PlantServer::bind; delay 0 is always valid")
    }

    /// The summary before the first datagram.
    pub(crate) fn new_summary(&self) -> ServerSummary {
        ServerSummary {
            addr: self.addr.to_string(),
            rate_hz: self.cfg.rate_hz,
            lockstep: self.cfg.lockstep,
            wait: if self.cfg.lockstep {
                "lockstep".into()
            } else {
                self.cfg.wait.describe()
            },
            ..Default::default()
        }
    }

    /// The state before the first datagram: the robot at its start, parked.
    pub(crate) fn new_state(&self) -> State<N> {
        let sim = self.fresh_robot();
        State {
            meas: JointState { q: sim.q, qd: sim.qd },
            sim,
            mode: Mode::Parked,
            session: None,
            client: None,
            rx: SeqTracker::new(),
            tick: 0,
            held: Vector::<N>::zeros(),
            last_cmd_ns: 0,
            reply_seq: 0,
            reply_count: 0,
            delayed: VecDeque::with_capacity(256),
            logged_rejects: 0,
            ended: false,
            reported: true,
            rec: self.recorder(),
            rec_until: 0.0,
            session_ticks: 0,
            session_applied: 0,
            diverged_at: None,
            recording: false,
            observer: None,
            tick_late_ns: 0,
            last_tick_ns: 0,
        }
    }
}
