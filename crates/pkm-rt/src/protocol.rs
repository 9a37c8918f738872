//! The wire protocol between a controller and a plant: small binary UDP datagrams, one
//! command per control cycle (controller → plant) and one measurement per command
//! (plant → controller). Byte-by-byte description in `docs/protocol.md`.
//!
//! Every datagram is a 24-byte header, a payload, and a CRC-32 of everything before it; all
//! integers little-endian, all reals IEEE-754 binary64 little-endian:
//!
//! ```text
//! offset size field
//!  0     4    magic "PKMR" (50 4B 4D 52)
//!  4     1    version (1)
//!  5     1    kind: 1 command, 2 measurement
//!  6     1    joints N (1..=8)
//!  7     1    flags (per kind)
//!  8     4    session id (u32, chosen by the controller)
//! 12     4    sequence number (u32, +1 per datagram of the sender, wraps)
//! 16     8    timestamp: sender's CLOCK_MONOTONIC (ns)
//! 24     …    payload
//! end-4  4    CRC-32 (IEEE 802.3, as zlib's crc32) of bytes [0, end-4)
//! ```
//!
//! Command payload (`36 + 8N` bytes in all): `ack_tick` u64 (the plant sample the command was
//! computed from), then N torques (N·m). Measurement payload (`44 + 16N` bytes): `ack` u32
//! (sequence number of the command answered), 4 reserved bytes (zero), `tick` u64 (plant
//! sample index, +1 per plant period since the session started), N positions (rad), N
//! velocities (rad/s).
//!
//! Decoding checks, in this order, and rejects with a [`Reject`]: length at least the
//! smallest datagram ([`MIN_DATAGRAM`], 44 bytes), magic, version, kind, joint count, then the
//! exact length of that kind for that joint count, checksum, finite reals.
//! Session, sequence and staleness are checked by the receiver (they need its state):
//! [`SeqTracker`] for duplicates and out-of-order datagrams.

use pkm_model::Vector;
use serde::{Deserialize, Serialize};

/// The magic bytes "PKMR".
pub const MAGIC: [u8; 4] = *b"PKMR";
/// Protocol version.
pub const VERSION: u8 = 1;
/// Header length (bytes).
pub const HEADER_LEN: usize = 24;
/// Checksum length (bytes).
pub const CRC_LEN: usize = 4;
/// Largest joint count.
pub const MAX_JOINTS: usize = 8;
/// The smallest datagram of this protocol (a command for one joint, 44 bytes): anything
/// shorter is rejected as `bad_length` before any other check.
pub const MIN_DATAGRAM: usize = command_len(1);
/// A buffer large enough for any datagram of this protocol.
pub const MAX_DATAGRAM: usize = HEADER_LEN + 16 + 16 * MAX_JOINTS + CRC_LEN;

/// Datagram kind (byte 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Controller → plant: a torque command.
    Command = 1,
    /// Plant → controller: a measurement.
    Measurement = 2,
}

/// Command flag: first datagram of a session (the simulated plant resets to its initial state).
pub const CMD_START: u8 = 0x01;
/// Command flag: last datagram of a session (the plant applies its brake behaviour).
pub const CMD_STOP: u8 = 0x02;
/// Command flag: this torque is a safe-stop torque (informational).
pub const CMD_SAFE: u8 = 0x04;
/// Measurement flag: the plant is braking (no session, command timeout, or after STOP); it
/// applies no commands until a new session starts.
pub const MEAS_BRAKE: u8 = 0x01;
/// Measurement flag: the plant failed (simulation error, drive fault); the state is frozen.
pub const MEAS_FAULT: u8 = 0x02;
/// Measurement flag: first measurement of a session (answer to START).
pub const MEAS_RESET: u8 = 0x04;
/// Measurement flag: the command this answers was *not applied*: it was computed from a
/// measurement older than the plant's staleness bound (its sequence number is used up).
pub const MEAS_STALE: u8 = 0x08;

/// Length of a command datagram for `n` joints.
pub const fn command_len(n: usize) -> usize {
    HEADER_LEN + 8 + 8 * n + CRC_LEN
}

/// Length of a measurement datagram for `n` joints.
pub const fn measurement_len(n: usize) -> usize {
    HEADER_LEN + 16 + 16 * n + CRC_LEN
}

/// Why a datagram was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reject {
    /// Shorter than the smallest datagram or not the exact length of its kind.
    BadLength,
    /// Not "PKMR".
    BadMagic,
    /// Another protocol version.
    BadVersion,
    /// Unknown kind, or not the kind this receiver takes.
    BadKind,
    /// Joint count differs from the receiver's robot.
    BadJoints,
    /// CRC-32 mismatch.
    BadChecksum,
    /// A NaN or infinite real in the payload.
    NonFinite,
    /// Another session's datagram.
    WrongSession,
    /// Same sequence number as the last accepted one.
    Duplicate,
    /// Older sequence number than the last accepted one.
    OutOfOrder,
    /// Accepted order, but too old to be used (see the receiver's staleness rule).
    Stale,
}

impl Reject {
    /// Short name, as in the reports' counters.
    pub fn name(self) -> &'static str {
        match self {
            Reject::BadLength => "bad_length",
            Reject::BadMagic => "bad_magic",
            Reject::BadVersion => "bad_version",
            Reject::BadKind => "bad_kind",
            Reject::BadJoints => "bad_joints",
            Reject::BadChecksum => "bad_checksum",
            Reject::NonFinite => "non_finite",
            Reject::WrongSession => "wrong_session",
            Reject::Duplicate => "duplicate",
            Reject::OutOfOrder => "out_of_order",
            Reject::Stale => "stale",
        }
    }
}

/// Counters of rejected datagrams, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectCounts {
    /// [`Reject::BadLength`].
    pub bad_length: u64,
    /// [`Reject::BadMagic`].
    pub bad_magic: u64,
    /// [`Reject::BadVersion`].
    pub bad_version: u64,
    /// [`Reject::BadKind`].
    pub bad_kind: u64,
    /// [`Reject::BadJoints`].
    pub bad_joints: u64,
    /// [`Reject::BadChecksum`].
    pub bad_checksum: u64,
    /// [`Reject::NonFinite`].
    pub non_finite: u64,
    /// [`Reject::WrongSession`].
    pub wrong_session: u64,
    /// [`Reject::Duplicate`].
    pub duplicate: u64,
    /// [`Reject::OutOfOrder`].
    pub out_of_order: u64,
    /// [`Reject::Stale`].
    pub stale: u64,
}

impl RejectCounts {
    /// Counts one rejection.
    #[inline]
    pub fn add(&mut self, r: Reject) {
        let c = match r {
            Reject::BadLength => &mut self.bad_length,
            Reject::BadMagic => &mut self.bad_magic,
            Reject::BadVersion => &mut self.bad_version,
            Reject::BadKind => &mut self.bad_kind,
            Reject::BadJoints => &mut self.bad_joints,
            Reject::BadChecksum => &mut self.bad_checksum,
            Reject::NonFinite => &mut self.non_finite,
            Reject::WrongSession => &mut self.wrong_session,
            Reject::Duplicate => &mut self.duplicate,
            Reject::OutOfOrder => &mut self.out_of_order,
            Reject::Stale => &mut self.stale,
        };
        *c += 1;
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.bad_length
            + self.bad_magic
            + self.bad_version
            + self.bad_kind
            + self.bad_joints
            + self.bad_checksum
            + self.non_finite
            + self.wrong_session
            + self.duplicate
            + self.out_of_order
            + self.stale
    }

    /// Malformed datagrams (length, magic, version, kind, joints, checksum, non-finite).
    pub fn malformed(&self) -> u64 {
        self.bad_length
            + self.bad_magic
            + self.bad_version
            + self.bad_kind
            + self.bad_joints
            + self.bad_checksum
            + self.non_finite
    }

    /// `name=count` for the non-zero counters.
    pub fn describe(&self) -> String {
        let all = [
            ("bad_length", self.bad_length),
            ("bad_magic", self.bad_magic),
            ("bad_version", self.bad_version),
            ("bad_kind", self.bad_kind),
            ("bad_joints", self.bad_joints),
            ("bad_checksum", self.bad_checksum),
            ("non_finite", self.non_finite),
            ("wrong_session", self.wrong_session),
            ("duplicate", self.duplicate),
            ("out_of_order", self.out_of_order),
            ("stale", self.stale),
        ];
        let v: Vec<String> = all
            .iter()
            .filter(|(_, c)| *c > 0)
            .map(|(n, c)| format!("{n}={c}"))
            .collect();
        if v.is_empty() {
            "none".into()
        } else {
            v.join(", ")
        }
    }
}

/// The common header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Kind.
    pub kind: Kind,
    /// Joint count.
    pub joints: u8,
    /// Flags.
    pub flags: u8,
    /// Session id.
    pub session: u32,
    /// Sequence number.
    pub seq: u32,
    /// Sender's monotonic clock (ns).
    pub timestamp_ns: u64,
}

/// A torque command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandMsg<const N: usize> {
    /// Flags ([`CMD_START`], [`CMD_STOP`], [`CMD_SAFE`]).
    pub flags: u8,
    /// Session id.
    pub session: u32,
    /// Sequence number.
    pub seq: u32,
    /// Sender's monotonic clock (ns).
    pub timestamp_ns: u64,
    /// Plant sample (`tick`) of the measurement this command was computed from.
    pub ack_tick: u64,
    /// Joint torques (N·m).
    pub torque: Vector<N>,
}

/// A measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasurementMsg<const N: usize> {
    /// Flags ([`MEAS_BRAKE`], [`MEAS_FAULT`], [`MEAS_RESET`]).
    pub flags: u8,
    /// Session id (the controller's).
    pub session: u32,
    /// Sequence number (the plant's, per session).
    pub seq: u32,
    /// Sender's monotonic clock (ns).
    pub timestamp_ns: u64,
    /// Sequence number of the command this answers.
    pub ack: u32,
    /// Plant sample index since the session started.
    pub tick: u64,
    /// Joint positions (rad).
    pub q: Vector<N>,
    /// Joint velocities (rad/s).
    pub qd: Vector<N>,
}

#[inline(always)]
fn put_header(buf: &mut [u8], kind: Kind, n: usize, flags: u8, session: u32, seq: u32, ts: u64) {
    buf[0..4].copy_from_slice(&MAGIC);
    buf[4] = VERSION;
    buf[5] = kind as u8;
    buf[6] = n as u8;
    buf[7] = flags;
    buf[8..12].copy_from_slice(&session.to_le_bytes());
    buf[12..16].copy_from_slice(&seq.to_le_bytes());
    buf[16..24].copy_from_slice(&ts.to_le_bytes());
}

#[inline(always)]
fn put_f64(buf: &mut [u8], at: usize, v: f64) {
    buf[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

#[inline(always)]
fn get_u32(buf: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([buf[at], buf[at + 1], buf[at + 2], buf[at + 3]])
}

#[inline(always)]
fn get_u64(buf: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&buf[at..at + 8]);
    u64::from_le_bytes(b)
}

#[inline(always)]
fn get_f64(buf: &[u8], at: usize) -> f64 {
    f64::from_bits(get_u64(buf, at))
}

#[inline(always)]
fn seal(buf: &mut [u8], len: usize) {
    let crc = crc32fast::hash(&buf[..len - CRC_LEN]);
    buf[len - CRC_LEN..len].copy_from_slice(&crc.to_le_bytes());
}

/// Encodes a command into `buf` (at least [`command_len`]`(N)` bytes); returns the length.
pub fn encode_command<const N: usize>(m: &CommandMsg<N>, buf: &mut [u8]) -> usize {
    const { assert!(N >= 1 && N <= MAX_JOINTS) };
    let len = command_len(N);
    put_header(buf, Kind::Command, N, m.flags, m.session, m.seq, m.timestamp_ns);
    buf[24..32].copy_from_slice(&m.ack_tick.to_le_bytes());
    for i in 0..N {
        put_f64(buf, 32 + 8 * i, m.torque[i]);
    }
    seal(buf, len);
    len
}

/// Encodes a measurement into `buf` (at least [`measurement_len`]`(N)` bytes); returns the
/// length.
pub fn encode_measurement<const N: usize>(m: &MeasurementMsg<N>, buf: &mut [u8]) -> usize {
    const { assert!(N >= 1 && N <= MAX_JOINTS) };
    let len = measurement_len(N);
    put_header(buf, Kind::Measurement, N, m.flags, m.session, m.seq, m.timestamp_ns);
    buf[24..28].copy_from_slice(&m.ack.to_le_bytes());
    buf[28..32].copy_from_slice(&[0; 4]);
    buf[32..40].copy_from_slice(&m.tick.to_le_bytes());
    for i in 0..N {
        put_f64(buf, 40 + 8 * i, m.q[i]);
        put_f64(buf, 40 + 8 * N + 8 * i, m.qd[i]);
    }
    seal(buf, len);
    len
}

/// Checks everything that does not depend on the receiver's state and returns the header.
pub fn decode_header(buf: &[u8], want: Kind, joints: usize) -> Result<Header, Reject> {
    if buf.len() < MIN_DATAGRAM {
        return Err(Reject::BadLength);
    }
    if buf[0..4] != MAGIC {
        return Err(Reject::BadMagic);
    }
    if buf[4] != VERSION {
        return Err(Reject::BadVersion);
    }
    let kind = match buf[5] {
        1 => Kind::Command,
        2 => Kind::Measurement,
        _ => return Err(Reject::BadKind),
    };
    if kind != want {
        return Err(Reject::BadKind);
    }
    let n = buf[6] as usize;
    if n != joints {
        return Err(Reject::BadJoints);
    }
    let expected = match kind {
        Kind::Command => command_len(n),
        Kind::Measurement => measurement_len(n),
    };
    if buf.len() != expected {
        return Err(Reject::BadLength);
    }
    let crc = get_u32(buf, expected - CRC_LEN);
    if crc32fast::hash(&buf[..expected - CRC_LEN]) != crc {
        return Err(Reject::BadChecksum);
    }
    Ok(Header {
        kind,
        joints: buf[6],
        flags: buf[7],
        session: get_u32(buf, 8),
        seq: get_u32(buf, 12),
        timestamp_ns: get_u64(buf, 16),
    })
}

/// Decodes and checks a command for an `N`-joint plant.
pub fn decode_command<const N: usize>(buf: &[u8]) -> Result<CommandMsg<N>, Reject> {
    let h = decode_header(buf, Kind::Command, N)?;
    let mut torque = Vector::<N>::zeros();
    for i in 0..N {
        torque[i] = get_f64(buf, 32 + 8 * i);
    }
    if !torque.iter().all(|v| v.is_finite()) {
        return Err(Reject::NonFinite);
    }
    Ok(CommandMsg {
        flags: h.flags,
        session: h.session,
        seq: h.seq,
        timestamp_ns: h.timestamp_ns,
        ack_tick: get_u64(buf, 24),
        torque,
    })
}

/// Decodes and checks a measurement for an `N`-joint controller.
pub fn decode_measurement<const N: usize>(buf: &[u8]) -> Result<MeasurementMsg<N>, Reject> {
    let h = decode_header(buf, Kind::Measurement, N)?;
    let mut q = Vector::<N>::zeros();
    let mut qd = Vector::<N>::zeros();
    for i in 0..N {
        q[i] = get_f64(buf, 40 + 8 * i);
        qd[i] = get_f64(buf, 40 + 8 * N + 8 * i);
    }
    if !q.iter().chain(qd.iter()).all(|v| v.is_finite()) {
        return Err(Reject::NonFinite);
    }
    Ok(MeasurementMsg {
        flags: h.flags,
        session: h.session,
        seq: h.seq,
        timestamp_ns: h.timestamp_ns,
        ack: get_u32(buf, 24),
        tick: get_u64(buf, 32),
        q,
        qd,
    })
}

/// Duplicate / out-of-order detection by sequence number with wrap-around (serial number
/// arithmetic: `seq` is newer than `last` when `(seq − last) mod 2³²` is in `[1, 2³¹)`).
#[derive(Clone, Copy, Debug, Default)]
pub struct SeqTracker {
    last: Option<u32>,
}

impl SeqTracker {
    /// No datagram accepted yet.
    pub fn new() -> Self {
        Self { last: None }
    }

    /// Checks `seq` against the last accepted one, without accepting it.
    #[inline]
    pub fn check(&self, seq: u32) -> Result<(), Reject> {
        match self.last {
            None => Ok(()),
            Some(l) => {
                let d = seq.wrapping_sub(l) as i32;
                if d > 0 {
                    Ok(())
                } else if d == 0 {
                    Err(Reject::Duplicate)
                } else {
                    Err(Reject::OutOfOrder)
                }
            }
        }
    }

    /// Records `seq` as the last accepted.
    #[inline]
    pub fn accept(&mut self, seq: u32) {
        self.last = Some(seq);
    }

    /// Last accepted sequence number.
    pub fn last(&self) -> Option<u32> {
        self.last
    }

    /// Forgets the history (new session).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    fn cmd() -> CommandMsg<4> {
        CommandMsg {
            flags: CMD_START,
            session: 0x1234_5678,
            seq: 7,
            timestamp_ns: 1_000_000_123,
            ack_tick: 41,
            torque: Vector4::new(1.5, -2.25, 0.0, 127.0),
        }
    }

    fn meas() -> MeasurementMsg<4> {
        MeasurementMsg {
            flags: MEAS_RESET,
            session: 0x1234_5678,
            seq: 9,
            timestamp_ns: 55,
            ack: 7,
            tick: 42,
            q: Vector4::new(0.1, 0.2, 0.3, 0.4),
            qd: Vector4::new(-1.0, 0.0, 1.0, 2.0),
        }
    }

    #[test]
    fn crc_is_the_ieee_crc32() {
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn round_trips() {
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = encode_command(&cmd(), &mut buf);
        assert_eq!(n, 68);
        assert_eq!(decode_command::<4>(&buf[..n]).unwrap(), cmd());
        let n = encode_measurement(&meas(), &mut buf);
        assert_eq!(n, 108);
        assert_eq!(decode_measurement::<4>(&buf[..n]).unwrap(), meas());
        assert_eq!(command_len(3), 60);
        assert_eq!(MIN_DATAGRAM, 44);
        assert!(MIN_DATAGRAM <= measurement_len(1));
        assert_eq!(measurement_len(3), 92);
    }

    /// The example datagram of docs/protocol.md, byte for byte.
    #[test]
    fn golden_command_bytes() {
        let m = CommandMsg::<4> {
            flags: 0,
            session: 0x0000_00AB,
            seq: 2,
            timestamp_ns: 1_000_000,
            ack_tick: 1,
            torque: Vector4::new(1.0, -1.0, 0.5, 0.0),
        };
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = encode_command(&m, &mut buf);
        let hex: Vec<String> = buf[..n].iter().map(|b| format!("{b:02x}")).collect();
        let hex = hex.join(" ");
        assert_eq!(
            hex,
            "50 4b 4d 52 01 01 04 00 ab 00 00 00 02 00 00 00 40 42 0f 00 00 00 00 00 \
             01 00 00 00 00 00 00 00 \
             00 00 00 00 00 00 f0 3f 00 00 00 00 00 00 f0 bf 00 00 00 00 00 00 e0 3f 00 00 00 00 00 00 00 00 \
             a4 d5 e4 64"
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        );
    }

    #[test]
    fn malformed_datagrams_are_rejected_by_reason() {
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = encode_command(&cmd(), &mut buf);
        let good = buf[..n].to_vec();
        let reject = |b: &[u8]| decode_command::<4>(b).unwrap_err();

        assert_eq!(reject(&good[..10]), Reject::BadLength);
        assert_eq!(reject(&good[..n - 1]), Reject::BadLength);
        let mut long = good.clone();
        long.push(0);
        assert_eq!(reject(&long), Reject::BadLength);

        let mut b = good.clone();
        b[0] = b'X';
        assert_eq!(reject(&b), Reject::BadMagic);
        // the first five checks need only the header: a wrong magic on a datagram of the wrong
        // length is bad_magic; anything shorter than the smallest datagram is bad_length
        assert_eq!(reject(&b[..50]), Reject::BadMagic);
        assert_eq!(reject(&b[..MIN_DATAGRAM - 1]), Reject::BadLength);
        let mut b = good.clone();
        b[6] = 3;
        assert_eq!(reject(&b[..50]), Reject::BadJoints, "joints before the exact length");
        let mut b = good.clone();
        b[4] = 2;
        assert_eq!(reject(&b), Reject::BadVersion);
        let mut b = good.clone();
        b[5] = 9;
        assert_eq!(reject(&b), Reject::BadKind);
        let mut b = good.clone();
        b[6] = 3;
        assert_eq!(reject(&b), Reject::BadJoints);
        for i in [8, 20, 33, n - 1] {
            let mut b = good.clone();
            b[i] ^= 0x40;
            assert_eq!(reject(&b), Reject::BadChecksum, "byte {i}");
        }
        // a measurement is not a command
        let m = encode_measurement(&meas(), &mut buf);
        assert_eq!(reject(&buf[..m]), Reject::BadKind);
        // NaN torque with a valid checksum
        let mut c = cmd();
        c.torque[2] = f64::NAN;
        let n2 = encode_command(&c, &mut buf);
        assert_eq!(reject(&buf[..n2]), Reject::NonFinite);
        let mut mm = meas();
        mm.qd[0] = f64::INFINITY;
        let n3 = encode_measurement(&mm, &mut buf);
        assert_eq!(decode_measurement::<4>(&buf[..n3]).unwrap_err(), Reject::NonFinite);

        let mut counts = RejectCounts::default();
        for r in [Reject::BadMagic, Reject::BadMagic, Reject::Stale, Reject::Duplicate] {
            counts.add(r);
        }
        assert_eq!(counts.total(), 4);
        assert_eq!(counts.malformed(), 2);
        assert_eq!(counts.describe(), "bad_magic=2, duplicate=1, stale=1");
    }

    #[test]
    fn sequence_tracking_with_wraparound() {
        let mut t = SeqTracker::new();
        assert!(t.check(5).is_ok());
        t.accept(5);
        assert_eq!(t.check(5), Err(Reject::Duplicate));
        assert_eq!(t.check(4), Err(Reject::OutOfOrder));
        assert!(t.check(6).is_ok());
        t.accept(u32::MAX);
        assert!(t.check(0).is_ok(), "wraps");
        assert!(t.check(3).is_ok());
        assert_eq!(t.check(u32::MAX - 1), Err(Reject::OutOfOrder));
        t.reset();
        assert!(t.check(0).is_ok());
    }
}
