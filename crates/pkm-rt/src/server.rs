//! The plant server behind `pkm plant serve`: the simulated robot of a scenario, advancing in
//! real time on its own absolute-deadline clock, answering every command datagram with a
//! measurement.
//!
//! Per plant period (tick) the held torque is applied (zero-order hold) and the plant is
//! integrated over the period; a command received during a period is applied from the next
//! tick. Each accepted command is answered at once with the measurement of the last tick.
//!
//! Sessions: a command with the START flag (a new session id) resets the plant to its initial
//! state (at rest at the reference's first sample) and starts a session; STOP ends it. If no
//! valid command arrives for `command_timeout`, the plant applies its brake behaviour
//! ([`BrakeMode`]), says so, and stays braked (answering with the BRAKE flag, applying
//! nothing) until a new session starts. Rejected commands are counted by reason and never
//! applied; a stale command (computed from a measurement more than `stale` old) is not
//! applied but still answered, so that the controller gets a fresh measurement.

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_sim::robot::SimRobot;
use pkm_sim::run::Prepared;
use serde::{Deserialize, Serialize};

use crate::clock::Scheduler;
use crate::histogram::{HistogramSummary, LogHistogram};
use crate::protocol::{
    decode_command, encode_measurement, MeasurementMsg, Reject, RejectCounts, SeqTracker, CMD_START, CMD_STOP,
    MAX_DATAGRAM, MEAS_BRAKE, MEAS_FAULT, MEAS_RESET,
};
use crate::sim_plant::new_sim_robot;
use crate::sys;

/// What the plant does when commands stop arriving (or the session ends).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum BrakeMode {
    /// Zero torque: the robot falls under gravity (motors without holding brakes).
    Zero,
    /// `τ = −D q̇`: the robot sinks slowly.
    Damping {
        /// D (N·m·s/rad).
        gain: f64,
    },
    /// Holding brakes: the joints are locked where they are.
    Hold,
}

impl BrakeMode {
    /// Human-readable form.
    pub fn describe(&self) -> String {
        match self {
            BrakeMode::Zero => "zero torque".into(),
            BrakeMode::Damping { gain } => format!("damping torque (D = {gain} N·m·s/rad)"),
            BrakeMode::Hold => "holding brakes (joints locked)".into(),
        }
    }
}

/// Settings of the server.
#[derive(Clone, Debug, PartialEq)]
pub struct ServerConfig {
    /// Address to bind (`127.0.0.1:0` picks a free port).
    pub bind: String,
    /// Plant rate (Hz).
    pub rate_hz: u32,
    /// Brake behaviour.
    pub brake: BrakeMode,
    /// No valid command for this long → brake (ns).
    pub command_timeout_ns: u64,
    /// A command computed from a measurement older than this is stale (ns).
    pub stale_ns: u64,
    /// Test hook: drop every n-th reply (0 = never).
    pub drop_every: u64,
    /// Test hook: delay every n-th reply (0 = never) by `delay_ns`.
    pub delay_every: u64,
    /// Delay of the delayed replies (ns).
    pub delay_ns: u64,
    /// Exit after the first session ends.
    pub once: bool,
    /// Exit after this long (s) in any case.
    pub max_run_s: Option<f64>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:5500".into(),
            rate_hz: 10_000,
            brake: BrakeMode::Zero,
            command_timeout_ns: 10_000_000,
            stale_ns: 10_000_000,
            drop_every: 0,
            delay_every: 0,
            delay_ns: 0,
            once: false,
            max_run_s: None,
        }
    }
}

/// Counters of a server run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServerSummary {
    /// Bound address.
    pub addr: String,
    /// Plant rate (Hz).
    pub rate_hz: u32,
    /// Sessions started.
    pub sessions: u64,
    /// Plant periods simulated.
    pub ticks: u64,
    /// Ticks processed more than one period late.
    pub late_ticks: u64,
    /// Times the schedule was resynchronised after falling more than 100 ms behind.
    pub resyncs: u64,
    /// Datagrams received.
    pub received: u64,
    /// Commands applied.
    pub applied: u64,
    /// Rejected datagrams by reason.
    pub rejected: RejectCounts,
    /// Replies sent.
    pub replies: u64,
    /// Replies dropped by the `drop_every` test hook.
    pub dropped: u64,
    /// Replies delayed by the `delay_every` test hook.
    pub delayed: u64,
    /// Times the command timeout engaged the brake.
    pub brake_events: u64,
    /// Sessions ended by the controller (STOP).
    pub stops: u64,
    /// Plant failures.
    pub faults: u64,
    /// Tick lateness.
    pub tick_lateness: HistogramSummary,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// No session yet, or frozen: nothing to integrate.
    Parked,
    /// Applying commands.
    Active,
    /// Brake behaviour (command timeout or STOP).
    Braking,
    /// The simulation failed; state frozen.
    Faulted,
}

/// The plant server.
pub struct PlantServer<'p, const N: usize> {
    prepared: &'p Prepared<N>,
    cfg: ServerConfig,
    sock: UdpSocket,
    addr: SocketAddr,
}

/// One log line of the server (events, not per-datagram traffic).
pub type Log<'a> = &'a mut dyn FnMut(&str);

struct State<const N: usize> {
    sim: SimRobot<N>,
    mode: Mode,
    session: Option<u32>,
    client: Option<SocketAddr>,
    rx: SeqTracker,
    tick: u64,
    meas: JointState<N>,
    held: Vector<N>,
    last_cmd_ns: u64,
    reply_seq: u32,
    reply_count: u64,
    delayed: VecDeque<(u64, SocketAddr, usize, [u8; MAX_DATAGRAM])>,
    logged_rejects: u64,
    ended: bool,
}

impl<'p, const N: usize> PlantServer<'p, N> {
    /// Binds the socket.
    pub fn bind(prepared: &'p Prepared<N>, cfg: ServerConfig) -> std::io::Result<Self> {
        let sock = UdpSocket::bind(&cfg.bind)?;
        sock.set_nonblocking(true)?;
        let addr = sock.local_addr()?;
        Ok(Self {
            prepared,
            cfg,
            sock,
            addr,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    fn period_s(&self) -> f64 {
        1.0 / self.cfg.rate_hz as f64
    }

    /// Serves until SIGINT/SIGTERM (with [`crate::install_stop_signals`]), the end of the
    /// first session with `once`, or `max_run_s`.
    pub fn run(&mut self, log: Log<'_>) -> ServerSummary {
        let mut sum = ServerSummary {
            addr: self.addr.to_string(),
            rate_hz: self.cfg.rate_hz,
            ..Default::default()
        };
        let mut lateness = LogHistogram::new();
        let sim = new_sim_robot(self.prepared, Some(0));
        let mut st = State {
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
        };
        let t_start = sys::monotonic_ns();
        let mut sched = Scheduler::new(t_start, self.cfg.rate_hz, 0);
        let mut k: u64 = 1;
        let period_ns = sched.period_ns();
        let mut buf = [0u8; 512];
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
                let (_, to, len, b) = st.delayed.pop_front().expect("front exists");
                let _ = self.sock.send_to(&b[..len], to);
                sum.replies += 1;
            }
            let ticking = st.mode == Mode::Active || (st.mode == Mode::Braking && self.cfg.brake != BrakeMode::Hold);
            let mut ticked = false;
            if ticking {
                let d = sched.deadline(k);
                if now >= d {
                    ticked = true;
                    let late = now - d;
                    lateness.record(late);
                    if late > period_ns {
                        sum.late_ticks += 1;
                    }
                    self.tick(&mut st, &mut sum, now, log);
                    k += 1;
                    if now > sched.deadline(k) + 100_000_000 {
                        sum.resyncs += 1;
                        log(&format!(
                            "the plant fell {:.1} ms behind real time: resynchronised (the simulated time now lags the wall clock)",
                            (now - sched.deadline(k)) as f64 * 1e-6
                        ));
                        k = sched.index_at(now) + 1;
                    }
                }
            }
            if !ticked {
                let mut wake = if ticking { sched.deadline(k) } else { now + 50_000_000 };
                if let Some((rel, _, _, _)) = st.delayed.front() {
                    wake = wake.min(*rel);
                }
                let readable = sys::wait_readable(self.sock.as_raw_fd(), wake.saturating_sub(now)).unwrap_or(false);
                if !readable {
                    continue;
                }
            }
            // after a tick too: a plant catching up on late ticks keeps answering
            loop {
                match self.sock.recv_from(&mut buf) {
                    Ok((len, from)) => {
                        let now = sys::monotonic_ns();
                        let was_ticking =
                            st.mode == Mode::Active || (st.mode == Mode::Braking && self.cfg.brake != BrakeMode::Hold);
                        self.handle(&mut st, &mut sum, &buf[..len], from, now, log);
                        if !was_ticking && st.mode == Mode::Active {
                            // a session started: tick 0 is now
                            sched = Scheduler::new(now, self.cfg.rate_hz, 0);
                            k = 1;
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(_) => break, // ICMP errors from a vanished client
                }
            }
        }
        // flush the delayed replies
        while let Some((_, to, len, b)) = st.delayed.pop_front() {
            let _ = self.sock.send_to(&b[..len], to);
            sum.replies += 1;
        }
        sum.tick_lateness = lateness.summary();
        sum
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

    fn tick(&self, st: &mut State<N>, sum: &mut ServerSummary, now: u64, log: Log<'_>) {
        let t = st.tick as f64 * self.period_s();
        if st.mode == Mode::Active && now.saturating_sub(st.last_cmd_ns) > self.cfg.command_timeout_ns {
            st.mode = Mode::Braking;
            sum.brake_events += 1;
            log(&format!(
                "no valid command for {:.1} ms at plant t = {t:.4} s: applying the brake ({}); session {:08x} is over",
                (now - st.last_cmd_ns) as f64 * 1e-6,
                self.cfg.brake.describe(),
                st.session.unwrap_or(0)
            ));
            st.ended = true;
        }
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
        st.sim
            .set_carrying(self.prepared.table.sample(st.tick as usize).carrying);
        st.sim.command(&torque);
        if let Err(e) = st.sim.advance(t) {
            st.mode = Mode::Faulted;
            sum.faults += 1;
            st.ended = true;
            log(&format!(
                "plant failure at plant t = {t:.4} s: {e}; state frozen until a new session"
            ));
            return;
        }
        st.tick += 1;
        sum.ticks += 1;
        st.meas = st.sim.measure();
    }

    fn reject(&self, st: &mut State<N>, sum: &mut ServerSummary, r: Reject, from: SocketAddr, log: Log<'_>) {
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
    }

    fn handle(&self, st: &mut State<N>, sum: &mut ServerSummary, b: &[u8], from: SocketAddr, now: u64, log: Log<'_>) {
        sum.received += 1;
        let c = match decode_command::<N>(b) {
            Ok(c) => c,
            Err(r) => return self.reject(st, sum, r, from, log),
        };
        if c.flags & CMD_START != 0 {
            let live = st.mode == Mode::Active && now.saturating_sub(st.last_cmd_ns) <= self.cfg.command_timeout_ns;
            if live && st.session != Some(c.session) {
                return self.reject(st, sum, Reject::WrongSession, from, log);
            }
            if st.session == Some(c.session) {
                if let Err(r) = st.rx.check(c.seq) {
                    return self.reject(st, sum, r, from, log);
                }
            }
            st.sim = new_sim_robot(self.prepared, Some(0));
            st.tick = 0;
            st.meas = st.sim.measure();
            st.rx.reset();
            st.rx.accept(c.seq);
            if st.session != Some(c.session) {
                sum.sessions += 1;
                log(&format!(
                    "session {:08x} started by {from}: plant reset to its initial state",
                    c.session
                ));
            }
            st.session = Some(c.session);
            st.client = Some(from);
            st.held = c.torque;
            st.last_cmd_ns = now;
            st.mode = Mode::Active;
            st.ended = false;
            st.reply_seq = 0;
            return self.reply(st, sum, MEAS_RESET, c.seq, from, now);
        }
        if st.session != Some(c.session) {
            return self.reject(st, sum, Reject::WrongSession, from, log);
        }
        if let Err(r) = st.rx.check(c.seq) {
            return self.reject(st, sum, r, from, log);
        }
        st.rx.accept(c.seq);
        match st.mode {
            Mode::Braking => return self.reply(st, sum, MEAS_BRAKE, c.seq, from, now),
            Mode::Faulted => return self.reply(st, sum, MEAS_FAULT | MEAS_BRAKE, c.seq, from, now),
            Mode::Parked => return self.reject(st, sum, Reject::WrongSession, from, log),
            Mode::Active => {}
        }
        if c.flags & CMD_STOP != 0 {
            st.mode = Mode::Braking;
            st.ended = true;
            sum.stops += 1;
            log(&format!(
                "session {:08x} ended by the controller at plant t = {:.4} s: applying the brake ({})",
                c.session,
                st.tick as f64 * self.period_s(),
                self.cfg.brake.describe()
            ));
            return self.reply(st, sum, MEAS_BRAKE, c.seq, from, now);
        }
        let stale_ticks = (self.cfg.stale_ns as u128 * self.cfg.rate_hz as u128 / 1_000_000_000) as u64;
        if c.ack_tick > st.tick || st.tick - c.ack_tick > stale_ticks {
            // not applied, but answered: the controller needs a fresh measurement
            sum.rejected.add(Reject::Stale);
            return self.reply(st, sum, 0, c.seq, from, now);
        }
        st.held = c.torque;
        st.last_cmd_ns = now;
        sum.applied += 1;
        self.reply(st, sum, 0, c.seq, from, now)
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
