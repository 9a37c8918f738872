#!/usr/bin/env python3
"""A controller client for the pkm plant protocol (docs/protocol.md), standard library only.

It plays the part of `pkm rt`: starts a session with `pkm plant serve`, sends one torque
command per measurement, checks every datagram it receives as the protocol says (length,
magic, version, kind, joints, exact length, CRC-32, finite values, session, sequence), and
ends the session with STOP. The controller is a joint-space PD that holds the pose the plant
starts in (replace `control()` with your own law).

    pkm plant serve --scenario paper-s1 --lockstep --bind 127.0.0.1:5500
    python3 examples/python/pkm_client.py --plant udp://127.0.0.1:5500 --commands 2000

Against a lockstep plant the client sends the next command as soon as the previous one is
answered (the plant advances one period per command); against a real-time plant give
`--rate HZ` and it paces itself. `--malformed` sends one datagram of each malformed kind the
protocol rejects right after START, and reports what it sent, so that the plant's counters can be checked
against it. `--json` prints a summary on stdout.

Use it as a module too: `encode_command`, `decode_measurement`, `PlantClient`.
"""

import argparse
import json
import math
import socket
import struct
import sys
import time
import zlib

MAGIC = b"PKMR"
VERSION = 1
KIND_COMMAND = 1
KIND_MEASUREMENT = 2
HEADER = struct.Struct("<4sBBBBIIQ")  # magic, version, kind, joints, flags, session, seq, timestamp
HEADER_LEN = HEADER.size  # 24
CRC_LEN = 4
MAX_JOINTS = 8
MIN_DATAGRAM = HEADER_LEN + 8 + 8 * 1 + CRC_LEN  # 44: a command for one joint

CMD_START, CMD_STOP, CMD_SAFE = 0x01, 0x02, 0x04
MEAS_BRAKE, MEAS_FAULT, MEAS_RESET, MEAS_STALE = 0x01, 0x02, 0x04, 0x08


def command_len(n):
    return HEADER_LEN + 8 + 8 * n + CRC_LEN


def measurement_len(n):
    return HEADER_LEN + 16 + 16 * n + CRC_LEN


def seal(body):
    """Appends the CRC-32 (IEEE 802.3, as zlib's) of everything before it, little-endian."""
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def encode_command(joints, flags, session, seq, ack_tick, torques, timestamp_ns=None):
    if timestamp_ns is None:
        timestamp_ns = time.monotonic_ns()
    body = HEADER.pack(MAGIC, VERSION, KIND_COMMAND, joints, flags, session, seq, timestamp_ns)
    body += struct.pack("<Q", ack_tick) + struct.pack("<%dd" % len(torques), *torques)
    return seal(body)


def encode_measurement(joints, flags, session, seq, ack, tick, q, qd, timestamp_ns=0):
    body = HEADER.pack(MAGIC, VERSION, KIND_MEASUREMENT, joints, flags, session, seq, timestamp_ns)
    body += struct.pack("<I4xQ", ack, tick) + struct.pack("<%dd" % (2 * joints), *q, *qd)
    return seal(body)


class Rejected(Exception):
    """A datagram the protocol rejects; `reason` is the name of its counter."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


class Measurement:
    def __init__(self, flags, session, seq, timestamp_ns, ack, tick, q, qd):
        self.flags, self.session, self.seq, self.timestamp_ns = flags, session, seq, timestamp_ns
        self.ack, self.tick, self.q, self.qd = ack, tick, q, qd

    brake = property(lambda self: bool(self.flags & MEAS_BRAKE))
    fault = property(lambda self: bool(self.flags & MEAS_FAULT))
    stale = property(lambda self: bool(self.flags & MEAS_STALE))


def decode_measurement(data, joints):
    """The checks of docs/protocol.md, in its order; raises `Rejected`."""
    if len(data) < MIN_DATAGRAM:
        raise Rejected("bad_length")
    magic, version, kind, n, flags, session, seq, ts = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise Rejected("bad_magic")
    if version != VERSION:
        raise Rejected("bad_version")
    if kind != KIND_MEASUREMENT:
        raise Rejected("bad_kind")
    if n != joints:
        raise Rejected("bad_joints")
    if len(data) != measurement_len(n):
        raise Rejected("bad_length")
    (crc,) = struct.unpack_from("<I", data, len(data) - CRC_LEN)
    if zlib.crc32(data[:-CRC_LEN]) & 0xFFFFFFFF != crc:
        raise Rejected("bad_checksum")
    ack, tick = struct.unpack_from("<I4xQ", data, HEADER_LEN)
    values = struct.unpack_from("<%dd" % (2 * n), data, HEADER_LEN + 16)
    if not all(math.isfinite(v) for v in values):
        raise Rejected("non_finite")
    return Measurement(flags, session, seq, ts, ack, tick, list(values[:n]), list(values[n:]))


def newer(seq, last):
    """Serial-number arithmetic: `seq` is newer than `last` when (seq - last) mod 2^32 is in [1, 2^31)."""
    d = (seq - last) % (1 << 32)
    return 0 < d < (1 << 31)


class PlantClient:
    """One session with a plant; every answer is checked before it is used."""

    def __init__(self, host, port, joints, timeout_s=1.0, session=None):
        self.joints = joints
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((host, port))
        self.timeout_s = timeout_s
        # any id but 0; derived from the clock so that two runs differ
        self.session = session or ((time.monotonic_ns() ^ (id(self) << 7)) & 0xFFFFFFFF) or 1
        self.next_seq = 0
        self.last_rx = None
        self.rejected = {}
        self.stale = 0
        self.tick = 0

    def _send(self, flags, torques, ack_tick):
        seq = self.next_seq
        self.next_seq = (self.next_seq + 1) & 0xFFFFFFFF
        self.sock.send(encode_command(self.joints, flags, self.session, seq, ack_tick, torques))
        return seq

    def _count(self, reason):
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _answer(self, seq):
        """Waits for the answer to command `seq`; rejects and counts everything else."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer to command %d within %.3f s" % (seq, self.timeout_s))
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(512)
            except socket.timeout:
                continue
            try:
                m = decode_measurement(data, self.joints)
            except Rejected as r:
                self._count(r.reason)
                continue
            if m.session != self.session:
                self._count("wrong_session")
                continue
            if self.last_rx is not None and not newer(m.seq, self.last_rx):
                self._count("duplicate" if m.seq == self.last_rx else "out_of_order")
                continue
            self.last_rx = m.seq
            if m.ack != seq:
                continue  # an answer to an older command, overtaken
            if m.stale:
                self.stale += 1
            self.tick = m.tick
            return m

    def start(self):
        """START (its torque is not applied): the plant resets and answers with RESET, tick 0."""
        m = self._answer(self._send(CMD_START, [0.0] * self.joints, 0))
        if not m.flags & MEAS_RESET or m.tick != 0:
            raise RuntimeError("the plant did not start a session (flags %#x, tick %d)" % (m.flags, m.tick))
        return m

    def command(self, torques):
        return self._answer(self._send(0, torques, self.tick))

    def stop(self):
        return self._answer(self._send(CMD_STOP | CMD_SAFE, [0.0] * self.joints, self.tick))


def malformed_datagrams(joints, session):
    """One datagram of each kind the protocol rejects, with the counter it must land in.

    Sent during the session: none of them may be applied (in lockstep an applied datagram
    would advance the plant by one period)."""
    z = [0.0] * joints
    good = encode_command(joints, 0, session, 1, 0, z, 0)

    def patch(data, at, value):
        b = bytearray(data)
        b[at] = value
        return bytes(b)

    def resealed(data):
        return seal(data[:-CRC_LEN])

    out = [
        ("bad_length", b""),
        ("bad_length", bytes(MIN_DATAGRAM - 1)),
        ("bad_length", good[:-1]),
        ("bad_length", good + b"\x00"),
        ("bad_length", resealed(good + bytes(8))),
        ("bad_length", resealed(good + bytes(512 - len(good)))),
        ("bad_magic", bytes(MIN_DATAGRAM)),
        ("bad_magic", resealed(patch(good, 0, ord("X")))),
        ("bad_magic", b"pkmr" + good[4:]),
        ("bad_magic", resealed(patch(good, 0, 0))[:50]),  # wrong magic is found before the wrong length
        ("bad_version", resealed(patch(good, 4, 0))),
        ("bad_version", resealed(patch(good, 4, 2))),
        ("bad_kind", resealed(patch(good, 5, 0))),
        ("bad_kind", resealed(patch(good, 5, 7))),
        ("bad_kind", encode_measurement(joints, 0, session, 1, 0, 0, z, z)),
        ("bad_joints", encode_command(joints - 1 or 2, 0, session, 1, 0, [0.0] * (joints - 1 or 2), 0)),
        ("bad_joints", resealed(patch(good, 6, 0))),
        ("bad_joints", resealed(patch(good, 6, MAX_JOINTS + 1))),
        ("bad_checksum", patch(good, len(good) - 1, good[-1] ^ 0xFF)),
        ("bad_checksum", patch(good, HEADER_LEN + 9, good[HEADER_LEN + 9] ^ 0x01)),
        ("bad_checksum", patch(good, 8, good[8] ^ 0x10)),
        ("non_finite", encode_command(joints, 0, session, 1, 0, [float("nan")] + z[1:], 0)),
        ("non_finite", encode_command(joints, 0, session, 1, 0, z[:-1] + [float("inf")], 0)),
        ("non_finite", encode_command(joints, 0, session, 1, 0, [float("-inf")] + z[1:], 0)),
        ("wrong_session", encode_command(joints, CMD_START, 0, 0, 0, z, 0)),  # 0 is no session id
        ("wrong_session", encode_command(joints, 0, session ^ 0x5A5A, 1, 0, z, 0)),  # not a START, no session
    ]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", default="udp://127.0.0.1:5500", help="udp://HOST:PORT of `pkm plant serve`")
    ap.add_argument("--joints", type=int, default=4, help="the robot's joints (4 for Veloce, 3 for Delta)")
    ap.add_argument("--commands", type=int, default=2000, help="commands to send")
    ap.add_argument("--rate", type=float, default=0.0, help="pace the commands at this rate (Hz); 0: lockstep")
    ap.add_argument("--kp", type=float, default=400.0, help="PD stiffness (N·m/rad)")
    ap.add_argument("--kd", type=float, default=8.0, help="PD damping (N·m·s/rad)")
    ap.add_argument("--timeout", type=float, default=1.0, help="how long to wait for each answer (s)")
    ap.add_argument("--malformed", action="store_true", help="first send one datagram of each malformed kind")
    ap.add_argument("--json", action="store_true", help="print a summary as JSON")
    a = ap.parse_args()
    if not a.plant.startswith("udp://") or ":" not in a.plant[6:]:
        print("error: --plant %s: allowed udp://HOST:PORT" % a.plant, file=sys.stderr)
        return 2
    if not 1 <= a.joints <= MAX_JOINTS:
        print("error: --joints %d: allowed 1 to %d" % (a.joints, MAX_JOINTS), file=sys.stderr)
        return 2
    host, port = a.plant[6:].rsplit(":", 1)
    c = PlantClient(host, int(port), a.joints, timeout_s=a.timeout)

    m0 = c.start()
    sent = {}
    if a.malformed:
        for reason, data in malformed_datagrams(a.joints, c.session):
            c.sock.send(data)
            sent[reason] = sent.get(reason, 0) + 1

    hold = m0.q[:]
    applied_flags = {"brake": 0, "fault": 0}
    period = 1.0 / a.rate if a.rate > 0 else 0.0
    t_next = time.monotonic()
    m = m0
    for _ in range(a.commands):
        torques = [a.kp * (hold[j] - m.q[j]) - a.kd * m.qd[j] for j in range(a.joints)]
        if period:
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        m = c.command(torques)
        if m.brake or m.fault:
            applied_flags["fault" if m.fault else "brake"] += 1
            break
    final = c.stop()
    summary = {
        "session": "%08x" % c.session,
        "commands": a.commands,
        "final_tick": m.tick,
        "q_start": m0.q,
        "q_final": m.q,
        "stale_answers": c.stale,
        "rejected": c.rejected,
        "braked": applied_flags["brake"],
        "faulted": applied_flags["fault"],
        "stopped": bool(final.brake),
        "malformed_sent": sent,
    }
    if a.json:
        print(json.dumps(summary))
    else:
        print("session %s: %d commands, plant at tick %d, %d stale answers, rejected %s"
              % (summary["session"], a.commands, m.tick, c.stale, c.rejected or "none"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
