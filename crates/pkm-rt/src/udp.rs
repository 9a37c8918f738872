//! The UDP client: a remote plant (`pkm plant serve`, a robot bridge, a Simulink UDP block)
//! behind [`RobotInterface`].
//!
//! Per cycle the loop calls [`UdpClient::read`] (drains the socket without blocking and keeps
//! the newest valid measurement) and [`UdpClient::write`] (sends the command, then waits for
//! its answer at most `reply_wait`, so that the round trip is measured when the answer
//! arrives; a later answer is picked up by the next `read`, its round trip then being an upper
//! bound).
//!
//! Receiving rules (each rejection counted in [`LinkStats::rejected`], never used): the
//! codec's checks (length, magic, version, kind, joints, checksum, finite values), then the
//! session id, the sequence number (duplicates and out-of-order datagrams), and staleness: a
//! measurement is stale when it answers a command more than `stale_after` commands older
//! than the last one sent. An answer flagged STALE by the plant (its command was not
//! applied) is used, and counted in [`LinkStats::stale_commands`].
//!
//! Waiting for an answer busy-polls the socket for up to `spin_ns`, then sleeps in `ppoll`
//! for the rest of the bound: on a machine whose wake-ups are slow, a sleeping receiver adds
//! its wake-up latency to every round trip. In lockstep, `write` fails
//! ([`RobotError::NoReply`]) when its command is not answered within `reply_wait_ns`.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

use pkm_control::JointState;
use pkm_model::Vector;

use crate::config::ConfigError;
use crate::interface::{Command, LinkOp, LinkStats, Measurement, RobotError, RobotInterface};
use crate::protocol::{
    decode_measurement, encode_command, CommandMsg, Reject, SeqTracker, CMD_SAFE, CMD_START, CMD_STOP, MAX_DATAGRAM,
    MEAS_BRAKE, MEAS_FAULT, MEAS_STALE,
};
use crate::sys;

const RING: usize = 1024;

/// Settings of the client.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UdpClientConfig {
    /// How long [`UdpClient::write`] waits for the answer (ns); 0 = no wait.
    pub reply_wait_ns: u64,
    /// A measurement answering a command more than this many commands older than the last
    /// one sent is stale.
    pub stale_after: u32,
    /// Busy-poll the socket this long (ns) before sleeping while waiting for an answer.
    pub spin_ns: u64,
    /// Lockstep: a write fails unless its answer arrives within `reply_wait_ns`.
    pub lockstep: bool,
}

impl UdpClientConfig {
    /// Defaults for a real-time loop of period `period_ns`: wait up to half a period,
    /// sleeping, stale after 10 commands.
    pub fn for_period(period_ns: u64) -> Self {
        Self {
            reply_wait_ns: period_ns / 2,
            stale_after: 10,
            spin_ns: 0,
            lockstep: false,
        }
    }

    /// Defaults for lockstep: every answer within `timeout_ns`, busy-polling the first 50 µs
    /// of each wait.
    pub fn lockstep(timeout_ns: u64) -> Self {
        Self {
            reply_wait_ns: timeout_ns,
            stale_after: 10,
            spin_ns: 50_000,
            lockstep: true,
        }
    }

    /// Checks the settings: lockstep needs an answer timeout > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.lockstep && self.reply_wait_ns == 0 {
            return Err(ConfigError::new("reply_wait_ns", 0, "a timeout > 0 in lockstep"));
        }
        Ok(())
    }
}

/// The client side of the protocol.
pub struct UdpClient<const N: usize> {
    sock: UdpSocket,
    target: SocketAddr,
    cfg: UdpClientConfig,
    session: u32,
    next_seq: u32,
    last_sent: Option<u32>,
    rx: SeqTracker,
    pending: Option<Measurement<N>>,
    last_tick: Option<u64>,
    send_seq: Box<[u32; RING]>,
    send_ns: Box<[u64; RING]>,
    stats: LinkStats,
    buf: [u8; 512],
}

fn session_id() -> u32 {
    // splitmix64 of the clock and the pid: distinct per run, never 0
    let mut z = sys::monotonic_ns() ^ ((std::process::id() as u64) << 32) ^ 0x9E37_79B9_7F4A_7C15;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z as u32).max(1)
}

impl<const N: usize> UdpClient<N> {
    /// A client for the plant at `target` (`HOST:PORT`). The configuration must be valid
    /// ([`UdpClientConfig::validate`]); an invalid one is reported as a [`ConfigError`] by
    /// [`UdpClient::connect_checked`].
    pub fn connect(target: &str, cfg: UdpClientConfig) -> Result<Self, RobotError> {
        let unresolved = |e: Option<std::io::Error>| RobotError::Link {
            op: LinkOp::Resolve,
            kind: e.as_ref().map(|e| e.kind()).unwrap_or(std::io::ErrorKind::NotFound),
            os_code: e.and_then(|e| e.raw_os_error()),
        };
        let addr = target
            .to_socket_addrs()
            .map_err(|e| unresolved(Some(e)))?
            .next()
            .ok_or_else(|| unresolved(None))?;
        let local: SocketAddr = if addr.is_ipv4() {
            SocketAddr::from(([0, 0, 0, 0], 0))
        } else {
            SocketAddr::from(([0u16; 8], 0))
        };
        let sock = UdpSocket::bind(local).map_err(|e| RobotError::link(LinkOp::Bind, &e))?;
        sock.connect(addr).map_err(|e| RobotError::link(LinkOp::Connect, &e))?;
        sock.set_nonblocking(true)
            .map_err(|e| RobotError::link(LinkOp::Configure, &e))?;
        Ok(Self {
            sock,
            target: addr,
            cfg,
            session: session_id(),
            next_seq: 0,
            last_sent: None,
            rx: SeqTracker::new(),
            pending: None,
            last_tick: None,
            send_seq: Box::new([0; RING]),
            send_ns: Box::new([0; RING]),
            stats: LinkStats::default(),
            buf: [0; 512],
        })
    }

    /// [`UdpClient::connect`] after checking the configuration.
    pub fn connect_checked(target: &str, cfg: UdpClientConfig) -> Result<Result<Self, RobotError>, ConfigError> {
        cfg.validate()?;
        Ok(Self::connect(target, cfg))
    }

    /// The local address (for tests that play the plant).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// The session id sent in every command.
    pub fn session(&self) -> u32 {
        self.session
    }

    fn send(&mut self, torque: &Vector<N>, flags: u8, ack_tick: u64) -> u32 {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let now = sys::monotonic_ns();
        let msg = CommandMsg {
            flags,
            session: self.session,
            seq,
            timestamp_ns: now,
            ack_tick,
            torque: *torque,
        };
        let mut out = [0u8; MAX_DATAGRAM];
        let len = encode_command(&msg, &mut out);
        let slot = seq as usize % RING;
        self.send_seq[slot] = seq;
        self.send_ns[slot] = now;
        self.last_sent = Some(seq);
        match self.sock.send(&out[..len]) {
            Ok(_) => self.stats.sent += 1,
            Err(_) => self.stats.link_errors += 1,
        }
        seq
    }

    /// Handles one received datagram of `len` bytes; returns it if accepted.
    fn process(&mut self, len: usize, now: u64) -> Option<Measurement<N>> {
        self.stats.received += 1;
        let reject = |s: &mut Self, r: Reject| {
            s.stats.rejected.add(r);
            None
        };
        let m = match decode_measurement::<N>(&self.buf[..len]) {
            Ok(m) => m,
            Err(r) => return reject(self, r),
        };
        if m.session != self.session {
            return reject(self, Reject::WrongSession);
        }
        if let Err(r) = self.rx.check(m.seq) {
            return reject(self, r);
        }
        if let Some(last) = self.last_sent {
            let lag = last.wrapping_sub(m.ack) as i32;
            if lag < 0 {
                // answers a command never sent
                return reject(self, Reject::OutOfOrder);
            }
            if lag as u32 > self.cfg.stale_after {
                self.rx.accept(m.seq);
                return reject(self, Reject::Stale);
            }
        }
        self.rx.accept(m.seq);
        self.stats.accepted += 1;
        let slot = m.ack as usize % RING;
        let rtt = if self.send_seq[slot] == m.ack && self.send_ns[slot] != 0 {
            let sent = self.send_ns[slot];
            self.send_ns[slot] = 0;
            Some(now.saturating_sub(sent))
        } else {
            None
        };
        if m.flags & MEAS_STALE != 0 {
            self.stats.stale_commands += 1;
        }
        Some(Measurement {
            state: JointState { q: m.q, qd: m.qd },
            tick: m.tick,
            brake: m.flags & MEAS_BRAKE != 0,
            fault: m.flags & MEAS_FAULT != 0,
            round_trip_ns: rtt,
        })
    }

    /// Receives everything queued; keeps the newest accepted measurement in `pending`.
    /// Returns whether the answer to `want` (a command sequence number) was among them.
    fn drain(&mut self, want: Option<u32>) -> bool {
        let mut got = false;
        loop {
            match self.sock.recv(&mut self.buf) {
                Ok(len) => {
                    let now = sys::monotonic_ns();
                    let ack = if len >= 28 {
                        Some(u32::from_le_bytes([
                            self.buf[24],
                            self.buf[25],
                            self.buf[26],
                            self.buf[27],
                        ]))
                    } else {
                        None
                    };
                    if let Some(m) = self.process(len, now) {
                        if want.is_some() && ack == want {
                            got = true;
                        }
                        self.note(m);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => {
                    // ECONNREFUSED after an ICMP "port unreachable": the plant is gone; the
                    // loop's watchdog decides
                    self.stats.link_errors += 1;
                    break;
                }
            }
        }
        got
    }

    fn note(&mut self, m: Measurement<N>) {
        match &mut self.pending {
            Some(p) if p.tick > m.tick => {}
            Some(p) => {
                let rtt = m.round_trip_ns.or(p.round_trip_ns);
                *p = m;
                p.round_trip_ns = rtt;
            }
            None => self.pending = Some(m),
        }
    }

    /// Waits for the answer to `seq`, at most `wait_ns`: busy-polls the first `spin_ns`,
    /// then sleeps in `ppoll`.
    fn wait_for(&mut self, seq: u32, wait_ns: u64) -> bool {
        let t0 = sys::monotonic_ns();
        let end = t0 + wait_ns;
        let spin_end = t0 + self.cfg.spin_ns.min(wait_ns);
        loop {
            let now = sys::monotonic_ns();
            if now >= end {
                return false;
            }
            if now < spin_end {
                if self.drain(Some(seq)) {
                    return true;
                }
                std::hint::spin_loop();
                continue;
            }
            match sys::wait_readable(self.sock.as_raw_fd(), end - now) {
                Ok(true) => {
                    if self.drain(Some(seq)) {
                        return true;
                    }
                }
                Ok(false) => {
                    if sys::signal_pending() {
                        return false;
                    }
                }
                Err(_) => {
                    self.stats.link_errors += 1;
                    return false;
                }
            }
        }
    }
}

impl<const N: usize> RobotInterface<N> for UdpClient<N> {
    fn describe(&self) -> String {
        format!("udp://{}", self.target)
    }

    fn start(&mut self, timeout: Duration) -> Result<Measurement<N>, RobotError> {
        let t0 = sys::monotonic_ns();
        let limit = timeout.as_nanos() as u64;
        loop {
            let seq = self.send(&Vector::<N>::zeros(), CMD_START, 0);
            let retry = 50_000_000u64.min(limit.max(1));
            if self.wait_for(seq, retry) {
                if let Some(m) = self.pending.take() {
                    if m.tick == 0 && !m.fault {
                        self.stats.fresh += 1;
                        self.last_tick = Some(0);
                        return Ok(m);
                    }
                }
            }
            let waited = sys::monotonic_ns() - t0;
            if waited >= limit || sys::signal_pending() {
                return Err(RobotError::NoAnswer {
                    waited_ms: waited / 1_000_000,
                    rejected: self.stats.rejected.total(),
                    joints: N,
                });
            }
        }
    }

    #[inline]
    fn read(&mut self, _cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        self.drain(None);
        let m = self.pending.take();
        if let Some(m) = &m {
            if !matches!(self.last_tick, Some(t) if m.tick <= t) {
                self.stats.fresh += 1;
                self.last_tick = Some(m.tick);
            } else {
                self.stats.repeated += 1;
            }
        }
        Ok(m)
    }

    #[inline]
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        let flags = if cmd.safe { CMD_SAFE } else { 0 };
        let seq = self.send(&cmd.torque, flags, cmd.ack_tick);
        if self.cfg.reply_wait_ns > 0 && !self.wait_for(seq, self.cfg.reply_wait_ns) {
            self.stats.late_replies += 1;
            if self.cfg.lockstep {
                return Err(RobotError::NoReply {
                    seq,
                    waited_ms: self.cfg.reply_wait_ns / 1_000_000,
                });
            }
        }
        Ok(())
    }

    fn stop(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        let seq = self.send(&cmd.torque, CMD_STOP | CMD_SAFE, cmd.ack_tick);
        self.wait_for(seq, 20_000_000);
        self.drain(None);
        Ok(())
    }

    fn link_stats(&self) -> Option<LinkStats> {
        Some(self.stats)
    }
}
