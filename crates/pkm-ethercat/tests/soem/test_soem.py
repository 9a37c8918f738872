"""SOEM (through PyPI's pysoem) against pkm's virtual drives: an EtherCAT master that pkm did
not write brings them to OP, reads their identity, configures cyclic synchronous torque over
CoE, sets and reads back their sync-manager watchdog, configures their distributed clocks
(SOEM's own DC configuration, SYNC0 at the drives' period), enables them through CiA 402 and
exchanges process data that moves the simulated robot; a SYNC0 cycle that is not the drives'
period is refused at SAFE-OP with AL status code 0x0036.

Needs root (a network namespace and a veth pair), `ip`, pysoem, and the `pkm-vdrives` binary
(`cargo build -p pkm-ethercat`; its path in PKM_VDRIVES, default target/debug/pkm-vdrives).
Skipped with the reason otherwise, unless PKM_SOEM_REQUIRED=1 (CI), which makes a missing
requirement a failure. Run from anywhere:

    python -m pytest crates/pkm-ethercat/tests/soem -q
"""

import os
import shutil
import struct
import subprocess
import time
from pathlib import Path

import pytest

REQUIRED = os.environ.get("PKM_SOEM_REQUIRED") == "1"
if REQUIRED:
    import pysoem
else:
    pysoem = pytest.importorskip("pysoem")

ROOT = Path(__file__).resolve().parents[4]
HW = ROOT / "examples" / "hw" / "veloce-example.toml"
VENDOR, PRODUCT = 0x504B4D00, 0x00000402
OP_ENABLED = 0x0027  # statusword: operation enabled (mask 0x006F)


def vdrives_binary():
    default = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "debug" / "pkm-vdrives"
    return Path(os.environ.get("PKM_VDRIVES", default))


def skip_reason():
    if os.geteuid() != 0:
        return "not root (network namespaces and raw sockets need root)"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if not vdrives_binary().exists():
        return f"no {vdrives_binary()} (cargo build -p pkm-ethercat)"
    probe = f"pkmsoem-probe-{os.getpid()}"
    ok = subprocess.run(["ip", "netns", "add", probe], capture_output=True).returncode == 0
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None if ok else "`ip netns add` refused here"


def ip(*args):
    subprocess.run(["ip", *args], check=True)


@pytest.fixture
def rig():
    """The virtual drives in their own namespace; the master's end of the veth pair here."""
    reason = skip_reason()
    if reason and REQUIRED:
        pytest.fail(f"PKM_SOEM_REQUIRED=1: {reason}")
    if reason:
        pytest.skip(reason)
    ns, iface, peer = f"pkmsoem-{os.getpid()}", "pkmsoemm", "pkmsoemd"
    subprocess.run(["ip", "link", "del", iface], capture_output=True)
    ip("netns", "add", ns)
    drives = None
    try:
        ip("link", "add", iface, "type", "veth", "peer", "name", peer, "netns", ns)
        ip("link", "set", iface, "up")
        ip("-n", ns, "link", "set", peer, "up")
        drives = subprocess.Popen(
            ["ip", "netns", "exec", ns, str(vdrives_binary()), "--iface", peer, "--hw", str(HW),
             "--scenario", "paper-s1", "--rate", "1000", "--duration", "5", "--idle-s", "30"],
            cwd=ROOT, stderr=subprocess.PIPE, text=True)
        for line in drives.stderr:
            if "listening on" in line:
                break
        else:
            pytest.fail(f"pkm-vdrives did not start (exit {drives.wait()})")
        yield iface
    finally:
        if drives is not None:
            drives.kill()
            drives.wait()
        subprocess.run(["ip", "link", "del", iface], capture_output=True)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def exchange(master, n=1):
    wkc = 0
    for _ in range(n):
        master.send_processdata()
        wkc = master.receive_processdata(100_000)
    return wkc


def inputs(slave):
    """statusword, position (counts), velocity (counts/s), torque (per mille)."""
    return struct.unpack("<Hiih", bytes(slave.input))


def test_soem_brings_the_virtual_drives_to_op_and_exchanges_process_data(rig):
    master = pysoem.Master()
    master.open(rig)
    try:
        assert master.config_init() == 4
        for k, s in enumerate(master.slaves):
            # the identity from the SII EEPROM, and again over CoE (0x1018)
            assert (s.man, s.id, s.rev) == (VENDOR, PRODUCT, 1), s.name
            assert s.name == "PKM-VDRIVE"
            assert struct.unpack("<I", s.sdo_read(0x1018, 1))[0] == VENDOR
            assert struct.unpack("<I", s.sdo_read(0x1018, 4))[0] == k + 1  # serial
            # cyclic synchronous torque, read back
            s.sdo_write(0x6060, 0, bytes([10]))
            assert s.sdo_read(0x6060, 0) == bytes([10])
            # an object that is not there is an SDO abort
            with pytest.raises(pysoem.SdoError):
                s.sdo_read(0x7777, 0)
        # SOEM's distributed clock configuration: the drives report a distributed clock (0x0008)
        # and take SYNC0 at their period (1 ms: --rate 1000), configured before the mapping
        # (which requests SAFE-OP)
        assert master.config_dc()
        for s in master.slaves:
            s.dc_sync(True, 1_000_000)
        # SOEM reads the PDO assignment and mapping over CoE: 4 bytes out, 12 in per drive
        assert master.config_map() == 4 * (4 + 12)
        for s in master.slaves:
            s.set_watchdog("processdata", 2000)
            assert abs(s.get_watchdog("processdata") - 2000) < 1
        assert master.state_check(pysoem.SAFEOP_STATE, 5_000_000) == pysoem.SAFEOP_STATE
        master.state = pysoem.OP_STATE
        master.write_state()
        exchange(master)
        assert master.state_check(pysoem.OP_STATE, 5_000_000) == pysoem.OP_STATE
        assert exchange(master) == master.expected_wkc == 3 * 4

        # CiA 402: shutdown, switch on, enable operation
        for cw in (0x06, 0x07, 0x0F):
            for s in master.slaves:
                s.output = struct.pack("<Hh", cw, 0)
            exchange(master, 3)
        for s in master.slaves:
            assert inputs(s)[0] & 0x006F == OP_ENABLED, hex(inputs(s)[0])

        # the plant advances one period per frame: the joints move (under gravity: 20 ms,
        # before the robot with little torque has gone far), and the drive reports the
        # torque it applies
        before = [inputs(s)[1] for s in master.slaves]
        master.slaves[0].output = struct.pack("<Hh", 0x0F, 50)  # 5 % of 127 N·m
        exchange(master, 20)
        now = [inputs(s) for s in master.slaves]
        assert [i[3] for i in now] == [50, 0, 0, 0], now
        assert all(i[0] & 0x006F == OP_ENABLED for i in now), now
        assert all(i[1] != b for i, b in zip(now, before)), (before, now)

        # disable voltage, then back to INIT
        for s in master.slaves:
            s.output = struct.pack("<Hh", 0x00, 0)
        exchange(master, 3)
        for s in master.slaves:
            assert inputs(s)[0] & 0x004F == 0x0040, hex(inputs(s)[0])  # switch on disabled
        master.state = pysoem.INIT_STATE
        master.write_state()
        assert master.state_check(pysoem.INIT_STATE, 5_000_000) == pysoem.INIT_STATE
    finally:
        master.close()


def test_soem_sync0_at_another_period_is_refused_at_safe_op(rig):
    master = pysoem.Master()
    master.open(rig)
    try:
        assert master.config_init() == 4
        for s in master.slaves:
            s.sdo_write(0x6060, 0, bytes([10]))
        assert master.config_dc()
        for k, s in enumerate(master.slaves):
            s.dc_sync(True, 2_000_000 if k == 1 else 1_000_000)
        master.config_map()
        assert master.state_check(pysoem.SAFEOP_STATE, 500_000) != pysoem.SAFEOP_STATE
        master.read_state()
        s = master.slaves[1]
        assert s.state & 0x0F == pysoem.PREOP_STATE and s.state & 0x10, hex(s.state)
        assert s.al_status == 0x0036, hex(s.al_status)
        assert master.slaves[0].state == pysoem.SAFEOP_STATE, hex(master.slaves[0].state)
    finally:
        master.close()
