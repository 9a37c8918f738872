#!/usr/bin/env python3
"""Tuning a live run from another host: a client in a network namespace of its own, over a
veth pair (not part of `cargo test`; .ci/run runs it, as root).

The namespace `pkm-client` has its own network stack, its own address (10.77.0.2) and no
loopback route to the run: what it reaches, it reaches over the veth link, as a second machine
on the same network would. The run, a lockstep `pkm rt` of paper-s1 with adaptive TSM, serves
on the host side's address (10.77.0.1, a non-loopback address: `--token` is required) with
`--tune` and `--live-wait` (the loop starts when a client subscribes). The client, run inside
the namespace (`ip netns exec`):

* without the token, is refused at the handshake (HTTP 401);
* with it, sets `/gains/k1` out of range (refused, with the range in the answer) and in range
  (accepted), then subscribes and reads frames until the run ends.

Then the report must list the one change, applied at a cycle, from 10.77.0.2 (the
namespace's address, not loopback), and the refusal from there too.

Needs: root (namespaces and links), `ip` (iproute2), the command line (PKM, default
target/release/pkm) and the Python package `websockets`. Everything it creates is removed at
the end. Exit 0 when every check passed, 1 when one failed, 77 when it cannot run here (not
root, no `ip`).
"""

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKM = os.environ.get("PKM", str(ROOT / "target" / "release" / "pkm"))
NS, HOST_IF, NS_IF = "pkm-client", "pkm-h0", "pkm-c0"
HOST_IP, NS_IP = "10.77.0.1", "10.77.0.2"
TOKEN = "two-hosts-token"


def sh(*args, check=True):
    return subprocess.run(args, check=check, capture_output=True, text=True)


def teardown():
    sh("ip", "netns", "del", NS, check=False)
    sh("ip", "link", "del", HOST_IF, check=False)


def setup():
    teardown()
    sh("ip", "netns", "add", NS)
    sh("ip", "link", "add", HOST_IF, "type", "veth", "peer", "name", NS_IF)
    sh("ip", "link", "set", NS_IF, "netns", NS)
    sh("ip", "addr", "add", f"{HOST_IP}/24", "dev", HOST_IF)
    sh("ip", "link", "set", HOST_IF, "up")
    sh("ip", "netns", "exec", NS, "ip", "addr", "add", f"{NS_IP}/24", "dev", NS_IF)
    sh("ip", "netns", "exec", NS, "ip", "link", "set", NS_IF, "up")
    sh("ip", "netns", "exec", NS, "ip", "link", "set", "lo", "up")


def client(url):
    """Inside the namespace: the checks of a client; prints one JSON line of what it saw."""
    from websockets.sync.client import connect

    def next_op(ws, op):
        while True:
            m = ws.recv(timeout=60)
            if isinstance(m, str):
                v = json.loads(m)
                if v["op"] == op:
                    return v

    seen = {}
    try:
        connect(url, subprotocols=["foxglove.websocket.v1"], open_timeout=30).close()
        seen["without_token"] = "connected"
    except Exception as e:  # the handshake is refused
        seen["without_token"] = str(e)
    with connect(f"{url}?token={TOKEN}", subprotocols=["foxglove.websocket.v1"], max_size=None, open_timeout=30) as ws:
        next_op(ws, "serverInfo")
        adv = next_op(ws, "advertise")
        for value in (5000.0, 1200.0):
            ws.send(json.dumps({"op": "setParameters", "id": str(value),
                                "parameters": [{"name": "/gains/k1", "value": value}]}))
            st = next_op(ws, "status")
            seen[str(value)] = [st["level"], st["message"]]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 10 + ch["id"], "channelId": ch["id"]} for ch in adv["channels"]]}))
        frames = 0
        try:
            while True:
                if isinstance(ws.recv(timeout=60), bytes):
                    frames += 1
        except Exception:  # the run ended: the server closed
            pass
        seen["frames"] = frames
    print(json.dumps(seen))


def main():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        print("skipped: needs root and iproute2's `ip` (network namespaces)", file=sys.stderr)
        return 77
    failures = []

    def check(ok, what):
        if not ok:
            failures.append(what)
            print(f"FAIL: {what}", file=sys.stderr)

    setup()
    out = Path(tempfile.mkdtemp()) / "two-hosts.json"
    rt = None
    try:
        rt = subprocess.Popen(
            [PKM, "rt", "--scenario", "paper-s1", "--controller", "Adaptive TSM", "--lockstep", "--no-rt",
             "--duration", "0.2", "--live", f"{HOST_IP}:0", "--token", TOKEN, "--tune", "--live-wait", "60",
             "--live-rate", "100", "--quiet", "--out", str(out)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        err = []
        url = None
        for line in rt.stderr:
            err.append(line)
            m = re.search(r"live: (ws://\S+/)", line)
            if m:
                url = m.group(1)
                break
        drain = threading.Thread(target=lambda: err.extend(rt.stderr), daemon=True)
        drain.start()
        check(url is not None and url.startswith(f"ws://{HOST_IP}:"), f"the run serves on {HOST_IP}: {''.join(err)}")
        if url is None:
            return 1
        c = subprocess.run(["ip", "netns", "exec", NS, sys.executable, __file__, "--client", url],
                           capture_output=True, text=True, timeout=300)
        check(c.returncode == 0, f"the client ran: {c.stderr[-2000:]}")
        seen = json.loads(c.stdout.strip().splitlines()[-1]) if c.returncode == 0 else {}
        code = rt.wait(timeout=300)
        drain.join(timeout=30)
        check(code == 0, f"pkm rt exit {code}: {''.join(err)[-2000:]}")
        print(f"the client saw: {json.dumps(seen)}")
        check("401" in seen.get("without_token", ""), f"without the token: refused with 401 ({seen.get('without_token')})")
        refused = seen.get("5000.0", [None, ""])
        check(refused[0] == 2 and "500 to 2000" in refused[1], f"out of range: refused with the range ({refused})")
        check(seen.get("1200.0", [None])[0] == 0, f"in range: accepted ({seen.get('1200.0')})")
        check(seen.get("frames", 0) > 0, "frames received over the link")
        tuning = json.loads(out.read_text())["settings"]["tuning"] if out.exists() else {}
        changes = tuning.get("changes", [])
        print(f"the report's changes: {json.dumps(changes)}")
        check(len(changes) == 1 and changes[0]["gain"] == "k1" and changes[0]["new"] == 1200.0,
              "the report lists the change")
        check(all(ch["client"].startswith(f"{NS_IP}:") for ch in changes), f"the change came from {NS_IP}")
        check([r["client"].split(":")[0] for r in tuning.get("refused", [])] == [NS_IP],
              f"the refusal came from {NS_IP}")
    finally:
        if rt is not None and rt.poll() is None:
            rt.kill()
        teardown()
    if failures:
        return 1
    print(f"ok: tuned from another network stack ({NS_IP} over a veth link to {HOST_IP}), token required")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--client":
        client(sys.argv[2])
        sys.exit(0)
    sys.exit(main())
