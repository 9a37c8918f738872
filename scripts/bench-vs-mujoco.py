#!/usr/bin/env python3
"""pkm's simulator against MuJoCo on the same mechanism, side by side.

MuJoCo steps the exported Veloce (`pkm robot export veloce --format mjcf`: the plant only, no
controller, dt = 1e-4 s, implicitfast, the motors holding the home pose against gravity);
pkm runs the 100 s paper-s1 adaptive-TSM closed loop (10^6 steps of 1e-4 s with every effect
on: sensors, controller, RK4 plant, metrics, recorder; the loop's `wall_time_s`). The two are
timed in turns (the machine's speed drifts within minutes), best of each, and the ratio is
MuJoCo's time for as many steps over pkm's.

    python3 scripts/bench-vs-mujoco.py [--rounds 3] [--steps 1000000] [--pkm target/release/pkm]

Needs PyPI `mujoco` and `numpy` and a release build (`cargo build -p pkm-cli --release`).
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="turns of each (best of them is kept)")
    ap.add_argument("--steps", type=int, default=1_000_000,
                    help="MuJoCo steps per turn (fewer on a slow machine: the time is scaled to 10^6)")
    ap.add_argument("--pkm", default=str(ROOT / "target" / "release" / "pkm"), help="the pkm binary")
    ap.add_argument("--export-with", default=None,
                    help="the pkm binary that writes the MuJoCo model (default: --pkm)")
    a = ap.parse_args()
    if not 1 <= a.rounds <= 100 or not 1000 <= a.steps <= 10_000_000:
        sys.exit("error: --rounds is 1 to 100 and --steps 1000 to 10^7")
    if not os.access(a.pkm, os.X_OK):
        sys.exit(f"error: {a.pkm}: no pkm binary (build it: cargo build -p pkm-cli --release)")
    import mujoco
    import numpy as np

    tmp = pathlib.Path(tempfile.mkdtemp())
    xml = tmp / "veloce.xml"
    subprocess.run([a.export_with or a.pkm, "robot", "export", "veloce", "--format", "mjcf", "-o", str(xml)],
                   check=True)
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    home = json.loads(subprocess.run(
        [a.pkm, "model", "dynamics", "--robot", "veloce", "--pose", "0,0,-0.55,0", "--json"],
        check=True, capture_output=True, text=True).stdout)
    hold = np.array(home["tau_plant"])  # the torques that hold home against gravity

    def mujoco_run():
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = hold
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=a.steps)
        return (time.perf_counter() - t0) * 1e6 / a.steps

    def pkm_run(i):
        out = tmp / f"run{i}"
        subprocess.run([a.pkm, "simulate", "paper-s1", "--controller", "Adaptive TSM", "--quiet", "--out", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
        return json.loads((out / "timing.json").read_text())["runs"][0]["wall_time_s"]

    print(f"MuJoCo {mujoco.__version__}, {m.nv} degrees of freedom, {m.neq} equality constraints, "
          f"timestep {m.opt.timestep} s; {os.cpu_count()} CPUs; load before {load()}")
    best_mj, best_pkm = float("inf"), float("inf")
    for i in range(a.rounds):
        t_mj = mujoco_run()
        t_pkm = pkm_run(i)
        best_mj, best_pkm = min(best_mj, t_mj), min(best_pkm, t_pkm)
        drift = np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max()
        print(f"round {i + 1}: MuJoCo {t_mj:.3f} s per 10^6 steps (closure error at the end {drift:.1e} m), "
              f"pkm {t_pkm:.3f} s for 10^6 closed-loop steps")
    print(f"best: MuJoCo {best_mj:.3f} s, pkm {best_pkm:.3f} s per 10^6 steps; "
          f"pkm is {best_mj / best_pkm:.1f}x faster; load after {load()}")


if __name__ == "__main__":
    main()
