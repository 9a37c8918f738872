#!/usr/bin/env python3
"""Speed of the Python package against its targets, measured on this machine:

* one `pkm.simulate` of 100 s paper-s1 (adaptive TSM) within 5 % of the command line's loop
  time (`wall_time_s` of `pkm simulate`'s timing.json), both from the same source tree;
* `Robot.ik` of 100 000 poses in one call in at most 50 ms.

Needs the package built in release (`pip install ./crates/pkm-py`) and the command line
(`cargo build --release -p pkm-cli`). Prints the load average beside the figures: on a busy
machine they are slower, and the runs alternate so that both sides see the same load.

    python scripts/bench-python.py [--repeat 3] [--pkm target/release/pkm]
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np

import pkm

REPO = pathlib.Path(__file__).resolve().parents[1]


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cli_loop_time(exe: str) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "run"
        subprocess.run(
            [exe, "simulate", "paper-s1", "--controller", "adaptive-tsm", "--quiet", "--replay", "none", "--out", str(out)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        timing = json.loads((out / "timing.json").read_text())
        return timing["runs"][0]["wall_time_s"]


def python_times() -> tuple[float, float]:
    t0 = time.perf_counter()
    sim = pkm.simulate("paper-s1", controllers="adaptive-tsm")
    call = time.perf_counter() - t0
    run = sim["Adaptive TSM"]
    assert run.completed, run.status_text
    return run.wall_time_s, call


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pkm", default=str(REPO / "target" / "release" / "pkm"))
    args = ap.parse_args()

    print(f"load average before: {load()}  (2-core machine: 1.0 = one core busy)")
    robot = pkm.Robot.builtin("veloce")
    lo, hi = robot.workspace
    poses = lo + (hi - lo) * np.random.default_rng(1).random((100_000, 4))
    ik = []
    for _ in range(7):
        t0 = time.perf_counter()
        q = robot.ik(poses)
        ik.append(time.perf_counter() - t0)
    assert q.shape == (100_000, 4)
    print(f"ik of 100 000 poses, one call: median {1e3 * statistics.median(ik):.1f} ms, best {1e3 * min(ik):.1f} ms "
          f"(target ≤ 50 ms)  [load {load()}]")

    cli, py_loop, py_call = [], [], []
    for _ in range(args.repeat):
        cli.append(cli_loop_time(args.pkm))
        loop, call = python_times()
        py_loop.append(loop)
        py_call.append(call)
    c, p, w = statistics.median(cli), statistics.median(py_loop), statistics.median(py_call)
    print(f"100 s paper-s1, adaptive TSM ({args.repeat} alternating runs, medians):")
    print(f"  command line, loop time          {c:.3f} s   (runs: {', '.join(f'{x:.3f}' for x in cli)})")
    print(f"  pkm.simulate, loop time          {p:.3f} s   (runs: {', '.join(f'{x:.3f}' for x in py_loop)})"
          f"   {100 * (p - c) / c:+.1f} % (target within 5 %)")
    print(f"  pkm.simulate, whole call         {w:.3f} s   (preparation and arrays included)")
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
