"""One row of the paper's Table III from Python: RMSE_c of TSM and adaptive TSM on scenario 1
(paper-s1, 100 s at 10 kHz), with the improvement, beside the paper's figures; then the
Cartesian error of both controllers over [85, 90] s (the paper's Fig. 3), plotted with
matplotlib.

    pip install ./crates/pkm-py matplotlib
    python examples/python/table3_rmse_c.py                  # 100 s, about 3 s of CPU per controller
    python examples/python/table3_rmse_c.py --duration 10    # quicker, not the paper's window

The figure goes to runs/table3-cartesian-error.png (runs/ is made if missing; `--out PATH`
writes it elsewhere).

The numbers are those of `pkm reproduce` (the same simulator, the same summary.json values).
"""

import argparse
import pathlib

import numpy as np

import pkm

PAPER = {"TSM": 0.2096, "Adaptive TSM": 0.0652, "improvement": 68.89}  # Table III, RMSE_c [mm]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=None, help="override the 100 s (s)")
    ap.add_argument(
        "--out",
        default="runs/table3-cartesian-error.png",
        help="the figure (PNG; default: runs/table3-cartesian-error.png)",
    )
    args = ap.parse_args()

    sc = pkm.Scenario.builtin("paper-s1")
    sim = pkm.simulate(sc, controllers=["TSM", "Adaptive TSM"], duration=args.duration)
    tsm, ada = sim["TSM"], sim["Adaptive TSM"]
    for run in (tsm, ada):
        if not run.completed:
            raise SystemExit(f"{run.label}: {run.status_text}")
    a, b = tsm.metrics["rmse_c_mm"], ada.metrics["rmse_c_mm"]
    span = tsm.metrics["span"]
    print(f"Table III, RMSE_c [mm] over [{span[0]:g}, {span[1]:g}] s")
    print(f"{'':14}{'TSM':>10}{'Adaptive':>10}{'Impr.':>10}")
    print(f"{'pkm':14}{a:10.4f}{b:10.4f}{100 * (a - b) / a:9.2f} %")
    print(f"{'paper':14}{PAPER['TSM']:10.4f}{PAPER['Adaptive TSM']:10.4f}{PAPER['improvement']:9.2f} %")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = tsm.t[-1]
    lo, hi = (85.0, 90.0) if end >= 90.0 else (max(0.0, end - 5.0), end)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for run in (tsm, ada):
        w = (run.t >= lo) & (run.t <= hi)
        err_mm = 1e3 * (run.x[w, :3] - run.x_des[w, :3])
        for i, ax in enumerate(axes):
            ax.plot(run.t[w], err_mm[:, i], lw=0.8, label=run.label)
    for ax, name in zip(axes, ("x", "y", "z")):
        ax.set_ylabel(f"e_{name} [mm]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"paper-s1: Cartesian error (from the measured joints), [{lo:g}, {hi:g}] s")
    fig.tight_layout()
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"figure: {args.out}")
    # the same errors as summary.json's RMSE_c, from the arrays (a check of what is plotted)
    w = (tsm.t >= span[0]) & (tsm.t <= span[1])
    rmse = 1e3 * np.sqrt(np.mean(np.sum((tsm.x[w, :3] - tsm.x_des[w, :3]) ** 2, axis=1)))
    print(f"RMSE_c of TSM from the arrays: {rmse:.4f} mm")


if __name__ == "__main__":
    main()
