//! The plant server behind `pkm plant serve`: the simulated robot of a scenario answering
//! every command datagram with a measurement, in real time or in lockstep.
//!
//! **Real time** (default). The plant advances on its own absolute-deadline clock, one tick
//! per period: the held torque is applied (zero-order hold) and the plant is integrated over
//! the period; a command received during a period is applied from the next tick. Each
//! accepted command is answered at once with the measurement of the last tick. How the
//! server waits between ticks is its [`WaitMode`]: `sleep` sleeps in `ppoll` on the socket
//! until the next tick; `spin=M` expects the next command one period after the last one (the
//! controller sends on its own absolute schedule), sleeps until `M` before it and busy-polls
//! the socket until it has been answered, so that the answer does not wait for the server's
//! own wake-up (a silent controller ends the session after the command timeout, so the
//! polling never outlasts the kernel's real-time budget); `poll` busy-polls all the time while a session is active. Before a
//! command is handled, the ticks that are due are processed, so that its answer carries the
//! latest state however late the server woke; the tick stays on its absolute schedule in
//! every mode.
//!
//! **Lockstep** ([`ServerConfig::lockstep`]). No clock: the plant advances exactly one period
//! for each applied command and answers with the new state; the simulated robot has the
//! scenario's computation delay, so a lockstep session reproduces `pkm simulate` bit for bit.
//!
//! Sessions: a command with the START flag starts a session (the plant resets to its initial
//! state, at rest at the reference's first sample; START's torque is not applied: the plant
//! holds zero torque until the first command). A session belongs to its id (never 0) *and*
//! the sender's address. While a session is live (commands within `command_timeout`), a START
//! from another address is rejected (`wrong_session`); one from the same address replaces it
//! (a new id, or the same id with a newer sequence number — an old or duplicated START is
//! rejected as `duplicate` / `out_of_order`, so a delayed copy can never reset the plant). STOP
//! ends the session (its torque is not applied). If no valid command arrives for
//! `command_timeout`, the plant applies its brake behaviour ([`BrakeMode`]), says so, and
//! stays braked (answering with the BRAKE flag, applying nothing) until a new session starts
//! (in lockstep it simply stops advancing). Rejected datagrams are counted by reason and never
//! applied; a stale command (computed from a measurement more than `stale` old) is not
//! applied but still answered, with the STALE flag, so that the controller sees it in-band and
//! gets a fresh measurement.
//!
//! Per session the server records the tracking metrics of the true plant with the
//! [`TrackingRecorder`](pkm_traj::recorder::TrackingRecorder) (the same recorder as the simulator's), from the session's start to
//! its end or the controller's first SAFE command (its safe stop): [`SessionReport`].

use std::convert::Infallible;
use std::net::{SocketAddr, UdpSocket};
use std::ops::ControlFlow;
use std::os::fd::AsRawFd;

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_sim::robot::{PeriodEnd, SimRobot};
use pkm_sim::run::Prepared;

pub use crate::server_config::{BindError, BrakeMode, ServerConfig, ServerSummary, SessionReport};
use crate::server_state::{Mode, State};
pub use crate::server_state::{PlantTick, TickObserver};
use crate::server_timing::{wait_plan, PhaseTracker};
use pkm_rt::clock::Scheduler;
use pkm_rt::config::ConfigError;
use pkm_rt::histogram::LogHistogram;
use pkm_rt::protocol::{
    decode_command, encode_measurement, MeasurementMsg, Reject, CMD_SAFE, CMD_START, CMD_STOP, MAX_DATAGRAM,
    MEAS_BRAKE, MEAS_FAULT, MEAS_RESET, MEAS_STALE,
};
use pkm_rt::sys;
use pkm_rt::wait::{SpinBudget, WaitMode};

/// The plant server.
pub struct PlantServer<'p, const N: usize> {
    pub(crate) prepared: &'p Prepared<N>,
    pub(crate) cfg: ServerConfig,
    sock: UdpSocket,
    pub(crate) addr: SocketAddr,
    pub(crate) observer: Option<Box<dyn TickObserver<N>>>,
}

/// One log line of the server (events, not per-datagram traffic).
pub type Log<'a> = &'a mut dyn FnMut(&str);

/// How long a lockstep server busy-polls after a datagram before it sleeps in `ppoll`.
const LOCKSTEP_SPIN_NS: u64 = 100_000;

impl<'p, const N: usize> PlantServer<'p, N> {
    /// Checks the configuration and binds the socket.
    pub fn bind(prepared: &'p Prepared<N>, cfg: ServerConfig) -> Result<Self, BindError> {
        cfg.validate()?;
        // the simulated robot's settings, checked once (the prepared scenario is borrowed
        // for the server's life: every later session builds the same robot)
        prepared.sim_robot(None)?;
        let sock = UdpSocket::bind(&cfg.bind).map_err(|e| BindError::Io {
            bind: cfg.bind.clone(),
            source: e,
        })?;
        let io = |e: std::io::Error| BindError::Io {
            bind: cfg.bind.clone(),
            source: e,
        };
        sock.set_nonblocking(true).map_err(io)?;
        let addr = sock.local_addr().map_err(io)?;
        Ok(Self {
            prepared,
            cfg,
            sock,
            addr,
            observer: None,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sets how to wait between ticks (chosen after binding, once the serving thread's
    /// real-time setup is done and its wake-up lateness measured).
    pub fn set_wait(&mut self, wait: WaitMode) -> Result<(), ConfigError> {
        let cfg = ServerConfig {
            wait,
            ..self.cfg.clone()
        };
        cfg.validate()?;
        self.cfg = cfg;
        Ok(())
    }

    /// Serves until SIGINT/SIGTERM (with [`pkm_rt::install_stop_signals`]), the end of the
    /// first session with `once`, or `max_run_s`.
    ///
    /// It is one piece: the server's event loop, whose branches (queued datagrams, lockstep,
    /// due ticks, waiting) each read and update the same timing state (the schedule and its
    /// tick index, the controller's expected phase, the spin budget); what does not touch that
    /// state is in functions of its own (`handle`, `timed_tick`,
    /// `check_timeout`, `wait_plan`).
    pub fn run(&mut self, log: Log<'_>) -> ServerSummary {
        let mut sum = self.new_summary();
        let mut lateness = LogHistogram::new();
        let mut st = self.new_state();
        st.observer = self.observer.take();
        let t_start = sys::monotonic_ns();
        let mut sched = Scheduler::new(t_start, self.cfg.rate_hz, 0);
        let mut k: u64 = 1;
        let period_ns = sched.period_ns();
        // a SCHED_FIFO server keeps its spin margin within the kernel's real-time budget
        let mut budget = match self.cfg.wait {
            WaitMode::Spin { margin_ns } if !self.cfg.lockstep => Some(SpinBudget::new(margin_ns, period_ns)),
            _ => None,
        };
        let mut last_note = t_start;
        let mut last_datagram: u64 = 0;
        let mut buf = [0u8; 512];
        // real time, spin mode: the controller sends on its own absolute schedule, so its
        // commands arrive at a fixed phase of the plant's period; the earliest phase of the
        // last 16 (the later ones were received late) predicts the next, and the server
        // busy-polls from `margin` before it until it has been answered
        let mut phases = PhaseTracker::default();
        let mut expected_cmd: Option<u64> = None;
        loop {
            if sys::signal_pending() {
                if st.mode == Mode::Active {
                    log(&format!(
                        "stopping (signal) with session {:08x} live: no more measurements for the controller (as if the plug were pulled)",
                        st.session.unwrap_or(0)
                    ));
                } else {
                    log("stopping (signal)");
                }
                break;
            }
            if self.cfg.once && st.ended {
                break;
            }
            let now = sys::monotonic_ns();
            if let Some(m) = self.cfg.max_run_s {
                if (now - t_start) as f64 * 1e-9 > m {
                    log("stopping (--max-run reached)");
                    break;
                }
            }
            // delayed replies that are due
            while let Some((rel, _, _, _)) = st.delayed.front() {
                if *rel > now {
                    break;
                }
                if let Some((_, to, len, b)) = st.delayed.pop_front() {
                    if self.sock.send_to(&b[..len], to).is_ok() {
                        sum.replies += 1;
                    }
                }
            }
            // every datagram queued, first: before each, the ticks that are due (so that the
            // answer carries the latest state); a plant that was itself descheduled finds the
            // controller's commands waiting, which are not a silence of the controller
            loop {
                match self.sock.recv_from(&mut buf) {
                    Ok((len, from)) => {
                        let now = sys::monotonic_ns();
                        last_datagram = now;
                        if !self.cfg.lockstep {
                            while self.ticking(&st) && now >= sched.deadline(k) {
                                self.timed_tick(&mut st, &mut sum, &mut lateness, &sched, &mut k, now, false, log);
                            }
                        }
                        let was_ticking = self.ticking(&st);
                        let applied = sum.applied;
                        let started = self.handle(&mut st, &mut sum, &buf[..len], from, now, log);
                        if started || (!was_ticking && st.mode == Mode::Active) {
                            // a session started: tick 0 is now
                            sched = Scheduler::new(now, self.cfg.rate_hz, 0);
                            k = 1;
                            expected_cmd = None;
                            phases = PhaseTracker::default();
                        } else if sum.applied > applied && k > 0 {
                            let last_tick = sched.deadline(k - 1);
                            phases.note(now.saturating_sub(last_tick) % period_ns);
                            phases.note_command(now, period_ns);
                            // the next command: one controller period after this one's plant
                            // period (a 1 kHz controller against the 10 kHz plant: 10 periods),
                            // at the earliest phase seen
                            expected_cmd = Some(sched.deadline(k - 1 + phases.cadence()) + phases.earliest());
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(_) => break, // ICMP errors from a vanished client
                }
            }
            if self.cfg.once && st.ended {
                continue;
            }
            let now = sys::monotonic_ns();
            let next_delayed = st.delayed.front().map(|d| d.0);
            if self.cfg.lockstep {
                if self.check_timeout(&mut st, &mut sum, now, log) {
                    continue;
                }
                if now.saturating_sub(last_datagram) < LOCKSTEP_SPIN_NS {
                    std::hint::spin_loop();
                } else {
                    let mut wake = now + 50_000_000;
                    if let Some(d) = next_delayed {
                        wake = wake.min(d);
                    }
                    let _ = sys::wait_readable(self.sock.as_raw_fd(), wake.saturating_sub(now));
                }
                continue;
            }
            let ticking = self.ticking(&st);
            if ticking && now >= sched.deadline(k) {
                // the socket is empty: a silence of the controller is real now
                self.timed_tick(&mut st, &mut sum, &mut lateness, &sched, &mut k, now, true, log);
                if now > sched.deadline(k) + 100_000_000 {
                    sum.resyncs += 1;
                    log(&format!(
                        "the plant fell {:.1} ms behind real time: resynchronised (the simulated time now lags the wall clock)",
                        (now - sched.deadline(k)) as f64 * 1e-6
                    ));
                    k = sched.index_at(now) + 1;
                }
                // a plant catching up on late ticks keeps answering in between
                continue;
            }
            let mut target = if ticking { sched.deadline(k) } else { now + 50_000_000 };
            if let Some(d) = next_delayed {
                target = target.min(d);
            }
            let expected = if st.mode == Mode::Active { expected_cmd } else { None };
            let margin = budget.map(|b| b.margin_ns()).unwrap_or(self.cfg.wait.margin_ns());
            let (busy, until) = wait_plan(ticking, self.cfg.wait, expected, now, margin, target);
            if busy {
                std::hint::spin_loop();
            } else {
                let _ = sys::wait_readable(self.sock.as_raw_fd(), until.saturating_sub(now));
                if let Some(b) = budget.as_mut() {
                    if ticking {
                        let after = sys::monotonic_ns();
                        b.note(after.saturating_sub(now), after.saturating_sub(last_note));
                        last_note = after;
                    } else {
                        last_note = sys::monotonic_ns();
                    }
                }
            }
        }
        if let (Some(b), WaitMode::Spin { margin_ns }) = (budget, self.cfg.wait) {
            sum.spin_budget = Some(pkm_rt::report::SpinBudgetReport {
                margin_us: margin_ns as f64 / 1e3,
                min_margin_us: b.min_margin_ns() as f64 / 1e3,
                max_running_share: b.max_running_share(),
            });
        }
        // flush the delayed replies
        while let Some((_, to, len, b)) = st.delayed.pop_front() {
            if self.sock.send_to(&b[..len], to).is_ok() {
                sum.replies += 1;
            }
        }
        if !st.reported {
            self.end_session(&mut st, &mut sum, "the server stopped");
        }
        sum.tick_lateness = lateness.summary();
        self.observer = st.observer.take();
        sum
    }

    /// Whether the plant integrates: a live session, or braking with a torque.
    fn ticking(&self, st: &State<N>) -> bool {
        st.mode == Mode::Active || (st.mode == Mode::Braking && self.cfg.brake != BrakeMode::Hold)
    }

    /// Tick `k` of the real-time schedule, processed at `now`; `timeouts`: whether a silence
    /// of the controller may end the session here (not while a datagram is in hand).
    fn timed_tick(
        &self,
        st: &mut State<N>,
        sum: &mut ServerSummary,
        lateness: &mut LogHistogram,
        sched: &Scheduler,
        k: &mut u64,
        now: u64,
        timeouts: bool,
        log: Log<'_>,
    ) {
        let late = now - sched.deadline(*k);
        lateness.record(late);
        if late > sched.period_ns() {
            sum.late_ticks += 1;
        }
        if timeouts {
            self.check_timeout(st, sum, now, log);
        }
        st.tick_late_ns = late;
        self.tick(st, sum, log);
        *k += 1;
    }

    /// No valid command for the command timeout ends the session: with the brake in real
    /// time; in lockstep the plant stays where it is (no command, no time). True if it ended.
    fn check_timeout(&self, st: &mut State<N>, sum: &mut ServerSummary, now: u64, log: Log<'_>) -> bool {
        if !(st.mode == Mode::Active && now.saturating_sub(st.last_cmd_ns) > self.cfg.command_timeout_ns) {
            return false;
        }
        st.mode = Mode::Braking;
        sum.brake_events += 1;
        let what = if self.cfg.lockstep {
            "lockstep: the plant stays where it is".to_string()
        } else {
            format!("applying the brake ({})", self.cfg.brake.describe())
        };
        log(&format!(
            "no valid command for {:.1} ms at plant t = {:.4} s: {what}; session {:08x} is over",
            (now - st.last_cmd_ns) as f64 * 1e-6,
            st.tick as f64 * self.period_s(),
            st.session.unwrap_or(0)
        ));
        self.end_session(st, sum, "command timeout");
        true
    }

    fn brake_torque(&self, st: &State<N>) -> Vector<N> {
        match self.cfg.brake {
            BrakeMode::Zero | BrakeMode::Hold => Vector::<N>::zeros(),
            BrakeMode::Damping { gain } => {
                let lim = self.prepared.scenario.actuators.torque_limit;
                st.meas.qd.map(|v| (-gain * v).clamp(-lim, lim))
            }
        }
    }

    /// Closes the session's report (once).
    fn end_session(&self, st: &mut State<N>, sum: &mut ServerSummary, how: &str) {
        st.ended = true;
        if st.reported {
            return;
        }
        st.reported = true;
        let recorded = st.rec.finish(st.rec_until);
        let (metrics, steady_metrics) = (recorded.metrics, recorded.steady);
        sum.session_reports.push(SessionReport {
            session: format!("{:08x}", st.session.unwrap_or(0)),
            client: st.client.map(|a| a.to_string()).unwrap_or_default(),
            ticks: st.session_ticks,
            applied: st.session_applied,
            end: how.to_string(),
            diverged_at_s: st.diverged_at,
            metrics,
            steady_metrics,
        });
    }

    /// One plant period: the held torque (or the brake's) over `[t_k, t_{k+1}]`, then the
    /// measurement of `t_{k+1}`.
    pub(crate) fn tick(&self, st: &mut State<N>, sum: &mut ServerSummary, log: Log<'_>) {
        let t = st.tick as f64 * self.period_s();
        if st.mode == Mode::Braking && self.cfg.brake == BrakeMode::Hold {
            // joints locked: nothing moves any more (and the plant stops ticking)
            st.sim.qd = Vector::<N>::zeros();
            st.meas = JointState {
                q: st.meas.q,
                qd: Vector::<N>::zeros(),
            };
            return;
        }
        let torque = match st.mode {
            Mode::Active => st.held,
            Mode::Braking => self.brake_torque(st),
            _ => return,
        };
        let rs = self.prepared.table.sample(st.tick as usize);
        let period_s = self.period_s();
        let div = self.prepared.scenario.metrics.divergence_joint_error;
        let recording = st.mode == Mode::Active && st.recording;
        let watch = st.observer.is_some();
        let mut seen = None;
        let (rec, rec_until, diverged_at, meas) = (&mut st.rec, &mut st.rec_until, &mut st.diverged_at, &st.meas);
        let mut diverged_now = false;
        let observe = |sim: &SimRobot<N>, applied: &Vector<N>| {
            if watch {
                seen = Some((sim.q, sim.qd, sim.true_pose(), *applied));
            }
            if recording {
                // the metrics of the session, exactly as the simulator records them
                rec.control_step(t, applied);
                *rec_until = t + period_s;
                if rec.is_record_step(st.tick) {
                    let x_true = sim.true_pose();
                    let _ = rec.record(
                        &self.prepared.robot,
                        t,
                        &meas.q,
                        &rs.q,
                        &rs.x,
                        Some(&x_true),
                        applied,
                        None,
                    );
                }
                if diverged_at.is_none() && sim.joint_error_beyond(&rs.q, div).is_some() {
                    *diverged_at = Some(t);
                    diverged_now = true;
                }
            }
            ControlFlow::<Infallible>::Continue(())
        };
        let t0 = if watch { sys::monotonic_ns() } else { 0 };
        let end = st.sim.period(t, rs.carrying, &torque, observe);
        if watch && end.is_ok() {
            self.notify(st, sum.ticks, t, t0, seen);
        }
        if diverged_now {
            log(&format!(
                "session {:08x}: the true joint error exceeds the divergence threshold ({div} rad) at plant t = {t:.4} s",
                st.session.unwrap_or(0)
            ));
        }
        match end {
            Ok(PeriodEnd::Measured(m)) => st.meas = m,
            Ok(PeriodEnd::Stopped(never)) => match never {},
            Err(e) => {
                let braking = st.mode == Mode::Braking;
                st.mode = Mode::Faulted;
                if braking {
                    // the session was over: this is the brake behaviour, not a failure of the run
                    sum.falls_after_brake += 1;
                    log(&format!(
                        "after session {:08x} ended, the brake ({}) let the arms fall under gravity, as configured: at plant t = {t:.4} s the simulated robot reached a pose it cannot evaluate ({e}) and stops there until a new session; the session's results are not affected (`--brake hold`, the default, locks the joints instead)",
                        st.session.unwrap_or(0),
                        self.cfg.brake.describe()
                    ));
                } else {
                    sum.faults += 1;
                    log(&format!(
                        "plant failure at plant t = {t:.4} s: {e}; state frozen until a new session"
                    ));
                }
                self.end_session(st, sum, "plant failure");
                return;
            }
        }
        st.tick += 1;
        st.session_ticks += 1;
        sum.ticks += 1;
    }

    fn reject(&self, st: &mut State<N>, sum: &mut ServerSummary, r: Reject, from: SocketAddr, log: Log<'_>) -> bool {
        sum.rejected.add(r);
        st.logged_rejects += 1;
        if st.logged_rejects <= 5 {
            log(&format!(
                "rejected a datagram from {from}: {} (rejections so far: {})",
                r.name(),
                sum.rejected.describe()
            ));
        } else if st.logged_rejects == 6 {
            log("further rejections are only counted");
        }
        false
    }

    /// Handles one datagram; returns whether it started a session.
    fn handle(
        &self,
        st: &mut State<N>,
        sum: &mut ServerSummary,
        b: &[u8],
        from: SocketAddr,
        now: u64,
        log: Log<'_>,
    ) -> bool {
        sum.received += 1;
        let c = match decode_command::<N>(b) {
            Ok(c) => c,
            Err(r) => return self.reject(st, sum, r, from, log),
        };
        if c.session == 0 {
            // 0 is not a session id
            return self.reject(st, sum, Reject::WrongSession, from, log);
        }
        if c.flags & CMD_START != 0 {
            let live = st.mode == Mode::Active && now.saturating_sub(st.last_cmd_ns) <= self.cfg.command_timeout_ns;
            if live {
                if st.client != Some(from) {
                    // busy with another controller
                    return self.reject(st, sum, Reject::WrongSession, from, log);
                }
                if st.session == Some(c.session) {
                    if let Err(r) = st.rx.check(c.seq) {
                        return self.reject(st, sum, r, from, log);
                    }
                }
            }
            if !st.reported {
                self.end_session(st, sum, "replaced by a new session");
            }
            self.start_session(st, sum, c.session, c.seq, from, now);
            self.reply(st, sum, MEAS_RESET, c.seq, from, now);
            // logged once answered: the answer is not delayed by the log, and whoever reads
            // the log knows the controller has been answered
            log(&format!(
                "session {:08x} started by {from}: plant reset to its initial state",
                c.session
            ));
            return true;
        }
        if st.session != Some(c.session) || st.client != Some(from) {
            return self.reject(st, sum, Reject::WrongSession, from, log);
        }
        if let Err(r) = st.rx.check(c.seq) {
            return self.reject(st, sum, r, from, log);
        }
        st.rx.accept(c.seq);
        match st.mode {
            Mode::Braking => {
                self.reply(st, sum, MEAS_BRAKE, c.seq, from, now);
                return false;
            }
            Mode::Faulted => {
                self.reply(st, sum, MEAS_FAULT | MEAS_BRAKE, c.seq, from, now);
                return false;
            }
            Mode::Parked => return self.reject(st, sum, Reject::WrongSession, from, log),
            Mode::Active => {}
        }
        if c.flags & CMD_STOP != 0 {
            st.mode = Mode::Braking;
            sum.stops += 1;
            log(&format!(
                "session {:08x} ended by the controller at plant t = {:.4} s: applying the brake ({})",
                c.session,
                st.tick as f64 * self.period_s(),
                self.cfg.brake.describe()
            ));
            self.end_session(st, sum, "stopped by the controller");
            self.reply(st, sum, MEAS_BRAKE, c.seq, from, now);
            return false;
        }
        let stale_ticks = (self.cfg.stale_ns as u128 * self.cfg.rate_hz as u128 / 1_000_000_000) as u64;
        if c.ack_tick > st.tick || st.tick - c.ack_tick > stale_ticks {
            // not applied, but answered: the controller needs a fresh measurement, and sees
            // in-band that its command was dropped
            sum.rejected.add(Reject::Stale);
            self.reply(st, sum, MEAS_STALE, c.seq, from, now);
            return false;
        }
        if c.flags & CMD_SAFE != 0 {
            // the controller's safe stop: its run is over, the metrics are too
            st.recording = false;
        }
        st.held = c.torque;
        st.last_cmd_ns = now;
        sum.applied += 1;
        st.session_applied += 1;
        if self.cfg.lockstep {
            self.tick(st, sum, log);
            if st.mode == Mode::Faulted {
                self.reply(st, sum, MEAS_FAULT | MEAS_BRAKE, c.seq, from, now);
                return false;
            }
        }
        self.reply(st, sum, 0, c.seq, from, now);
        false
    }

    /// A new session: the plant back at its start, the session's counters and recorder reset.
    pub(crate) fn start_session(
        &self,
        st: &mut State<N>,
        sum: &mut ServerSummary,
        session: u32,
        seq: u32,
        from: SocketAddr,
        now: u64,
    ) {
        st.sim = self.fresh_robot();
        st.tick = 0;
        st.meas = st.sim.measure();
        st.rx.reset();
        st.rx.accept(seq);
        sum.sessions += 1;
        st.session = Some(session);
        st.client = Some(from);
        st.held = Vector::<N>::zeros(); // START's torque is not applied
        st.last_cmd_ns = now;
        st.mode = Mode::Active;
        st.ended = false;
        st.reported = false;
        st.rec = self.recorder();
        st.rec_until = 0.0;
        st.session_ticks = 0;
        st.session_applied = 0;
        st.diverged_at = None;
        st.recording = true;
        st.reply_seq = 0;
    }

    fn reply(&self, st: &mut State<N>, sum: &mut ServerSummary, flags: u8, ack: u32, to: SocketAddr, now: u64) {
        let msg = MeasurementMsg {
            flags,
            session: st.session.unwrap_or(0),
            seq: st.reply_seq,
            timestamp_ns: now,
            ack,
            tick: st.tick,
            q: st.meas.q,
            qd: st.meas.qd,
        };
        st.reply_seq = st.reply_seq.wrapping_add(1);
        st.reply_count += 1;
        let mut b = [0u8; MAX_DATAGRAM];
        let len = encode_measurement(&msg, &mut b);
        let n = st.reply_count;
        if self.cfg.drop_every > 0 && n.is_multiple_of(self.cfg.drop_every) {
            sum.dropped += 1;
            return;
        }
        if self.cfg.delay_every > 0
            && n.is_multiple_of(self.cfg.delay_every)
            && st.delayed.len() < st.delayed.capacity()
        {
            sum.delayed += 1;
            st.delayed.push_back((now + self.cfg.delay_ns, to, len, b));
            return;
        }
        if self.sock.send_to(&b[..len], to).is_ok() {
            sum.replies += 1;
        }
    }
}

#[cfg(test)]
#[path = "server_tests.rs"]
mod tests;
