#!/usr/bin/env python3
"""The live page in a real browser, headless (not part of `cargo test`; .ci/run runs it).

Starts a lockstep `pkm rt` of paper-s1 with adaptive TSM, `--live` on a free port (at 10 Hz: a
lockstep loop runs hundreds of times faster than real time, and a headless browser drawing in
software on a busy 2-core machine cannot read 500 frames per simulated second at that pace,
nor 50 once the simulator's plant period got faster: the server dropped it as not reading),
`--tune` and `--live-wait` (the loop starts when a client subscribes), opens the page the server
serves at its address in headless chromium driven over the DevTools protocol, and checks:

* the page connects (its `data-live-state` is `connected`), receives messages and shows
  cycles advancing (`data-live-cycle` grows between two looks);
* it offers a slider per joint for the tunable gains, within the scenario's bounds;
* moving the k1 slider of joint 1 (the `input` and `change` events a user's drag makes)
  sends a `setParameters` that the server accepts (the page shows the status) and that
  reaches the loop: the run's report lists the change, from the page's address, with the
  slider's value, applied at a cycle;
* a screenshot shows the scene (not a blank page): target/live-artifacts/live-page.png.

Then it stops the run with Ctrl-C (SIGINT: the loop stops safely and writes its report).

Needs: chromium (Debian's `chromium`), the command line (PKM, default target/debug/pkm),
and the Python package `websockets` (the CI venv has it). Exit 0 when every check passed.
"""

import asyncio
import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import websockets

ROOT = Path(__file__).resolve().parent.parent
# `simulate` (the first argument): the same checks against `pkm simulate --live --tune`, paced
# at real time, instead of a lockstep `pkm rt`
SIMULATE = sys.argv[1:] == ["simulate"]
ART = ROOT / "target" / ("live-artifacts-simulate" if SIMULATE else "live-artifacts")
PKM = os.environ.get("PKM", str(ROOT / "target" / "debug" / "pkm"))
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


RT = None
BROWSER = None


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    # os._exit skips main's `finally`: the browser's process group goes here (a headless
    # chromium left behind keeps a core busy for the rest of the CI run)
    if BROWSER is not None:
        try:
            os.killpg(BROWSER.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if RT is not None:
        if RT.poll() is None:
            RT.send_signal(signal.SIGINT)
            try:
                RT.wait(timeout=60)
            except subprocess.TimeoutExpired:
                RT.kill()
        err = (ART / "rt.stderr").read_text(errors="replace")
        print(f"pkm's stderr ({ART / 'rt.stderr'}):\n{err[-3000:]}", file=sys.stderr)
        report = ART / "live-run.json"
        if report.exists():
            live = json.loads(report.read_text()).get("settings", {}).get("live", {})
            print(f"the live server's counters: {json.dumps(live.get('server'))}", file=sys.stderr)
    os._exit(1)


class Cdp:
    """A minimal DevTools protocol client over one page target."""

    def __init__(self, ws):
        self.ws = ws
        self.next = 0

    async def call(self, method, **params):
        self.next += 1
        mid = self.next
        await self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            m = json.loads(await asyncio.wait_for(self.ws.recv(), 60))
            if m.get("id") == mid:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})

    async def eval(self, expr):
        r = await self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr[:60]}…: {r['exceptionDetails']}")
        return r["result"].get("value")

    async def dataset(self):
        return json.loads(await self.eval("JSON.stringify(document.documentElement ? document.documentElement.dataset : {})"))

    async def wait_for(self, what, pred, timeout=90):
        t0 = time.time()
        d = {}
        while time.time() - t0 < timeout:
            d = await self.dataset()
            if pred(d):
                return d
            await asyncio.sleep(0.25)
        fail(f"{what}: not within {timeout} s (page state {d})")


async def drive(port, live_url, report_path, rt):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
        targets = json.load(r)
    page = next(t for t in targets if t.get("type") == "page")
    async with websockets.connect(page["webSocketDebuggerUrl"], max_size=64 << 20) as ws:
        cdp = Cdp(ws)
        await cdp.call("Page.enable")
        await cdp.call("Emulation.setDeviceMetricsOverride", width=1400, height=1000, deviceScaleFactor=1, mobile=False)
        await cdp.call("Page.navigate", url=live_url)
        d = await cdp.wait_for("the page connects and receives messages", lambda d: d.get("liveState") == "connected" and int(d.get("liveMessages", 0)) > 0 and "liveCycle" in d)
        if "liveError" in d:
            fail(f"the page reports an error: {d['liveError']}")
        c1 = int(d["liveCycle"])
        d = await cdp.wait_for("cycles advance", lambda d: int(d.get("liveCycle", 0)) > c1)
        c2 = int(d["liveCycle"])
        print(f"ok: connected; cycles advance ({c1} → {c2}), {d['liveMessages']} messages")
        if d.get("liveTune") != "on":
            fail(f"the page does not see the tuning on: {d}")
        sliders = await cdp.eval("[...document.querySelectorAll('input[type=range][data-gain]')].map(i => [i.dataset.gain, i.dataset.joint, Number(i.min), Number(i.max), Number(i.value)])")
        gains = sorted({s[0] for s in sliders})
        if gains != ["k1", "k2", "k3", "k4"] or len(sliders) != 16:
            fail(f"expected one slider per joint for k1..k4, got {sliders}")
        k1 = next(s for s in sliders if s[0] == "k1" and s[1] == "0")
        if not (k1[2] < k1[4] < k1[3]):
            fail(f"k1's slider is not within its bounds: {k1}")
        print(f"ok: 16 gain sliders; k1 joint 1 at {k1[4]} in [{k1[2]}, {k1[3]}]")
        # a user's drag: a new value within the largest step (a fifth of the default g0/4)
        new = k1[4] * 1.05
        await cdp.eval(f"(() => {{ const i = document.querySelector('input[data-gain=\"k1\"][data-joint=\"0\"]'); i.value = '{new}'; i.dispatchEvent(new Event('input')); i.dispatchEvent(new Event('change')); return i.value; }})()")
        d = await cdp.wait_for("the change is accepted", lambda d: "applied" in d.get("liveStatus", "") or "refused" in d.get("liveStatus", "") or "invalid" in d.get("liveStatus", ""))
        if "applied" not in d["liveStatus"]:
            fail(f"the change was not accepted: {d['liveStatus']}")
        print(f"ok: the server accepted the change: {d['liveStatus']}")
        await asyncio.sleep(1.0)
        shot = await cdp.call("Page.captureScreenshot", format="png")
        png = base64.b64decode(shot["data"])
        (ART / "live-page.png").write_bytes(png)
        # the scene is drawn: the view's canvas holds more than the background
        drawn = await cdp.eval("""(() => {
            const c = document.querySelector('.pkm-view canvas');
            const g = document.createElement('canvas'); g.width = 64; g.height = 64;
            const x = g.getContext('2d'); x.drawImage(c, 0, 0, 64, 64);
            const d = x.getImageData(0, 0, 64, 64).data; const seen = new Set();
            for (let i = 0; i < d.length; i += 4) seen.add((d[i] >> 4) * 256 + (d[i+1] >> 4) * 16 + (d[i+2] >> 4));
            return seen.size; })()""")
        if drawn < 8:
            fail(f"the 3D view looks blank ({drawn} colours)")
        print(f"ok: screenshot {ART / 'live-page.png'} ({len(png)} bytes), the view has {drawn} colours")
    return new


def main():
    if not CHROMIUM:
        fail("no chromium found (Debian: apt-get install chromium; or set CHROMIUM)")
    if not Path(PKM).exists():
        fail(f"no pkm command at {PKM} (cargo build -p pkm-cli, or set PKM)")
    shutil.rmtree(ART, ignore_errors=True)
    ART.mkdir(parents=True)
    report = ART / "live-run.json"
    live = ["--live", "127.0.0.1:0", "--live-rate", "10", "--live-wait", "120", "--tune", "--replay", "none"]
    if SIMULATE:
        # a simulation paced at real time: the page follows it as it follows a real-time run
        cmd = [PKM, "simulate", "paper-s1", "--controller", "Adaptive TSM", "--duration", "600", "--quiet",
               "--no-series", "--pace", "1", "--out", str(ART / "sim-run"), *live]
    else:
        cmd = [PKM, "rt", "--scenario", "paper-s1", "--controller", "Adaptive TSM", "--lockstep", "--duration", "600",
               "--no-rt", "--out", str(report), *live]
    rt = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(ART / "rt.stderr", "w"))
    global RT
    RT = rt
    live_url = None
    t0 = time.time()
    while time.time() - t0 < 120 and rt.poll() is None:
        m = re.search(r"the live page: (http://[0-9.]+:[0-9]+/)", (ART / "rt.stderr").read_text(errors="replace"))
        if m:
            live_url = m.group(1)
            break
        time.sleep(0.1)
    if not live_url:
        fail(f"{cmd[1]} did not print the live page's address")
    print(f"ok: pkm {cmd[1]} serves the live page at {live_url}")
    profile = tempfile.mkdtemp(prefix="pkm-live-chromium-")
    browser = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--remote-debugging-port=0", f"--user-data-dir={profile}", "--window-size=1400,1000", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=open(ART / "chromium.log", "w"), start_new_session=True)
    global BROWSER
    BROWSER = browser
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        t0 = time.time()
        while not port_file.exists() or not port_file.read_text().strip():
            if time.time() - t0 > 60 or browser.poll() is not None:
                fail("chromium did not start its DevTools server (see target/live-artifacts/chromium.log)")
            time.sleep(0.2)
        port = int(port_file.read_text().split()[0])
        new = asyncio.run(drive(port, live_url, report, rt))
    finally:
        # the browser and its renderer processes (a renderer left behind would hold the page's
        # connection open without reading it)
        try:
            os.killpg(browser.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        browser.wait()
        shutil.rmtree(profile, ignore_errors=True)
        if rt.poll() is None:
            rt.send_signal(signal.SIGINT)
    try:
        rt.wait(timeout=120)
    except subprocess.TimeoutExpired:
        rt.kill()
        fail("pkm rt did not stop within 120 s of Ctrl-C")
    if SIMULATE:
        # the audit of a tuned simulation is beside its report (an interrupted run keeps it)
        report = ART / "sim-run" / "tuning.json"
    if not report.exists():
        fail(f"no report written (exit {rt.returncode}); see {ART / 'rt.stderr'}")
    r = json.loads(report.read_text())
    changes = (r if SIMULATE else r["settings"]["tuning"])["changes"]
    mine = [c for c in changes if c["gain"] == "k1"]
    if not mine:
        fail(f"the loop did not take the change: {r if SIMULATE else r['settings']['tuning']}")
    c = mine[0]
    value = c["new"][0] if isinstance(c["new"], list) else c["new"]
    if abs(value - new) > 1e-9 * abs(new) or not str(c["client"]).startswith("127.0.0.1:"):
        fail(f"the change in the report is not the page's: {c} (slider value {new})")
    print(f"ok: the loop applied k1 = {value:.6g} at cycle {c['cycle']} (t = {c['t_s']} s), from {c['client']}; "
          f"the run stopped on Ctrl-C with exit {rt.returncode}")
    if SIMULATE and "Gains tuned while the run went" not in (ART / "sim-run" / "report.md").read_text():
        fail("the simulation's report.md does not say its gains were tuned")
    print("live-browser-test: all checks passed")


if __name__ == "__main__":
    main()
