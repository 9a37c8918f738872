"""Co-simulates pkm's controller FMU and plant FMU with FMPy (docs/fmi.md).

    target/release/pkm export fmu --scenario paper-s1 --controller "Adaptive TSM" -o atsm.fmu
    target/release/pkm export fmu --scenario paper-s1 --plant -o veloce.fmu
    python examples/python/fmu_cosim.py atsm.fmu veloce.fmu --duration 2 --k1 900

Per control period: the plant's measurement into the controller, one controller step, its
torque into the plant, one plant step (the order of `pkm simulate`'s loop, which this
reproduces to the last bit). Prints the final estimates and the true pose.
"""

import argparse

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave


def load(path, name):
    md = read_model_description(path)
    fmu = FMU3Slave(
        guid=md.guid,
        unzipDirectory=extract(path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, md


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controller")
    ap.add_argument("plant")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds (at most the FMUs' stopTime)")
    ap.add_argument("--k1", type=float, help="the controller's k1 gain, set before initialization")
    a = ap.parse_args()
    ctrl, cv, md = load(a.controller, "controller")
    plant, pv, _ = load(a.plant, "robot")
    if a.k1 is not None:
        ctrl.setFloat64([cv["k1"]], [a.k1])
    for f in (ctrl, plant):
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
    ts = float(md.defaultExperiment.stepSize)
    n = sum(1 for name in cv if name.startswith("q_meas_"))
    q_meas = [pv[f"q_meas_{i}"] for i in range(1, n + 1)]
    ctrl_in = [cv[f"q_meas_{i}"] for i in range(1, n + 1)]
    tau = [cv[f"tau_{i}"] for i in range(1, n + 1)]
    plant_in = [pv[f"tau_{i}"] for i in range(1, n + 1)]
    for k in range(round(a.duration / ts)):
        t = k * ts
        ctrl.setFloat64(ctrl_in, plant.getFloat64(q_meas))
        ctrl.doStep(t, ts)
        plant.setFloat64(plant_in, ctrl.getFloat64(tau))
        plant.doStep(t, ts)
    est = [name for name in cv if name.startswith("theta_hat_")]
    if est:
        print("estimates:", dict(zip(est, ctrl.getFloat64([cv[e] for e in est]))))
    pose = [name for name in pv if name.startswith("x_")]
    print("true pose:", dict(zip(pose, plant.getFloat64([pv[p] for p in pose]))))
    for f in (ctrl, plant):
        f.terminate()
        f.freeInstance()


if __name__ == "__main__":
    main()
