"""pkm's FMUs in FMPy: both model descriptions are valid FMI 3.0, a co-simulation of the
controller FMU and the plant FMU gives `pkm simulate`'s torques, estimates and metrics, a gain
set as an FMU parameter is the same edit of the scenario, and bad use is an FMI error."""

import math
import pathlib

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

import pkm

DURATION = 2.0
LABEL = "Adaptive TSM"


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, pkm_cli):
    d = tmp_path_factory.mktemp("fmu")
    ctrl, plant = d / "atsm.fmu", d / "veloce.fmu"
    for args, out in (
        (["--controller", LABEL], ctrl),
        (["--plant"], plant),
    ):
        code, stdout, stderr = pkm_cli(
            "export", "fmu", "--scenario", "paper-s1", "--duration", str(DURATION), *args, "-o", str(out)
        )
        assert code == 0, stderr
        assert f"wrote {out}" in stdout
    return ctrl, plant


class Fmu:
    """One instance of an FMU, with its variables by name."""

    def __init__(self, path, name):
        self.md = read_model_description(str(path), validate=True)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.logs = []
        self.fmu = FMU3Slave(
            guid=self.md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.logs.append(msg.decode()))
        self.ts = float(self.md.defaultExperiment.stepSize)

    def vrs(self, prefix, n=4):
        return [self.vr[f"{prefix}{i}"] for i in range(1, n + 1)]

    def init(self):
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def cosimulate(ctrl, plant, steps):
    """Per step: the plant's measurement into the controller, its torque into the plant."""
    q_meas, ctrl_in = plant.vrs("q_meas_"), ctrl.vrs("q_meas_")
    tau, plant_in = ctrl.vrs("tau_"), plant.vrs("tau_")
    applied, q_true = plant.vrs("tau_applied_"), plant.vrs("q_")
    est = [ctrl.vr[f"theta_hat_{n}"] for n in ("m_p", "I_p", "I_a", "m_a_r_Ga")]
    ts = ctrl.ts
    out = {"tau": [], "theta": [], "q": [], "q_d": []}
    for k in range(steps):
        t = k * ts
        q = plant.fmu.getFloat64(q_meas)
        ctrl.fmu.setFloat64(ctrl_in, q)
        ctrl.fmu.doStep(t, ts)
        plant.fmu.setFloat64(plant_in, ctrl.fmu.getFloat64(tau))
        out["q"].append(q)
        out["q_d"].append(ctrl.fmu.getFloat64(ctrl.vrs("q_d_")))
        plant.fmu.doStep(t, ts)
        out["tau"].append(plant.fmu.getFloat64(applied))
        out["theta"].append(ctrl.fmu.getFloat64(est))
    assert all(math.isfinite(x) for x in plant.fmu.getFloat64(q_true))
    return {k: np.array(v) for k, v in out.items()}


def test_both_model_descriptions_are_valid_fmi3(fmus):
    for path in fmus:
        assert validate_fmu(str(path)) == [], path
        md = read_model_description(str(path), validate=True)
        assert md.fmiVersion == "3.0"
        assert md.coSimulation is not None and md.modelExchange is None
        assert float(md.defaultExperiment.stepSize) == 1e-4
        assert float(md.defaultExperiment.stopTime) == DURATION
    ctrl = read_model_description(str(fmus[0]))
    names = {v.name: v for v in ctrl.modelVariables}
    assert names["q_meas_1"].causality == "input" and names["q_meas_1"].unit == "rad"
    assert names["tau_1"].causality == "output" and names["tau_1"].unit == "N.m"
    assert names["k1"].causality == "parameter" and float(names["k1"].start) == 1000.0
    assert "N·m/rad" in names["k1"].description
    assert names["xi.m_p"].variability == "fixed"
    plant = read_model_description(str(fmus[1]))
    names = {v.name: v for v in plant.modelVariables}
    assert names["payload_mass"].unit == "kg"
    assert {"q_meas_1", "qd_meas_1", "q_1", "x_x", "x_alpha", "tau_applied_1"} <= set(names)


def test_cosimulation_of_the_two_fmus_is_pkm_simulate(fmus):
    ctrl, plant = Fmu(fmus[0], "ctrl"), Fmu(fmus[1], "plant")
    ctrl.init()
    plant.init()
    steps = round(DURATION / ctrl.ts)
    co = cosimulate(ctrl, plant, steps)
    ctrl.free()
    plant.free()
    sim = pkm.simulate("paper-s1", controllers=LABEL, duration=DURATION)[LABEL]
    every = 10  # 10 kHz control, 1 kHz records
    np.testing.assert_array_equal(co["tau"][::every], sim.tau)
    np.testing.assert_array_equal(co["theta"][::every], sim.theta)
    np.testing.assert_array_equal(co["q"][::every], sim.q)
    # RMSE_q over the recorded samples, as summary.json defines it (docs/simulation.md)
    e = np.degrees(co["q"][::every] - co["q_d"][::every])
    rmse_q = math.sqrt(np.mean(np.sum(e**2, axis=1)))
    assert rmse_q == pytest.approx(sim.metrics["rmse_q_deg"], rel=1e-9)


def test_a_gain_set_as_a_parameter_changes_the_run_as_the_scenario_edit(fmus):
    ctrl, plant = Fmu(fmus[0], "ctrl"), Fmu(fmus[1], "plant")
    ctrl.fmu.setFloat64([ctrl.vr["k1"]], [600.0])
    ctrl.init()
    plant.init()
    steps = 2000
    co = cosimulate(ctrl, plant, steps)
    ctrl.free()
    plant.free()
    sc = pkm.Scenario.builtin("paper-s1")
    sc.set(f'controllers."{LABEL}".k1', 600.0)
    sim = pkm.simulate(sc, controllers=LABEL, duration=steps * 1e-4)[LABEL]
    np.testing.assert_array_equal(co["tau"][::10], sim.tau)
    plain = pkm.simulate("paper-s1", controllers=LABEL, duration=steps * 1e-4)[LABEL]
    assert not np.array_equal(plain.tau, sim.tau)


def test_bad_use_is_an_fmi_error_with_a_logged_message(fmus):
    ctrl = Fmu(fmus[0], "ctrl")
    with pytest.raises(Exception, match="3|Error"):
        ctrl.fmu.getFloat64([4242])
    assert any("value reference 4242" in m for m in ctrl.logs), ctrl.logs
    ctrl.fmu.reset()
    ctrl.init()
    with pytest.raises(Exception):
        ctrl.fmu.doStep(0.0, 1e-3)
    assert any("communicationStepSize = 0.001" in m for m in ctrl.logs), ctrl.logs
    ctrl.fmu.reset()
    with pytest.raises(Exception):
        ctrl.fmu.setFloat64([ctrl.vr["q_meas_1"]], [float("nan")])
    assert any("q_meas_1 = NaN" in m for m in ctrl.logs), ctrl.logs
    ctrl.fmu.reset()
    ctrl.init()
    ctrl.fmu.doStep(0.0, 1e-4)
    # a second instance of the same FMU, then freeing the first twice
    other = Fmu(fmus[0], "other")
    other.init()
    other.fmu.doStep(0.0, 1e-4)
    # freeing twice: the second call is ignored, no crash (FMPy's freeInstance() would also
    # unload the library, so the instance is freed through the C function itself)
    ctrl.fmu.fmi3FreeInstance(ctrl.fmu.component)
    ctrl.fmu.fmi3FreeInstance(ctrl.fmu.component)
    other.fmu.doStep(1e-4, 1e-4)
    other.free()


def test_the_fmu_binary_needs_no_pkm_installation(fmus):
    import zipfile

    with zipfile.ZipFile(fmus[0]) as z:
        names = z.namelist()
        assert "binaries/x86_64-linux/pkm_controller.so" in names
        assert {"modelDescription.xml", "resources/scenario.toml", "resources/fmu.toml"} <= set(names)
        so = z.read("binaries/x86_64-linux/pkm_controller.so")
    # only the C library and the loader, no libpkm_* or Python: read the ELF's DT_NEEDED
    needed = _elf_needed(so)
    assert needed and all(n.startswith(("libc.so", "libm.so", "libgcc_s.so", "ld-linux", "libpthread", "libdl")) for n in needed), needed


def _elf_needed(data):
    """The DT_NEEDED entries of a 64-bit little-endian ELF shared object."""
    import struct

    assert data[:4] == b"\x7fELF" and data[4] == 2
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    dynamic = next(s for s in sections if s[1] == 6)  # SHT_DYNAMIC
    strtab = sections[dynamic[6]]
    out = []
    for off in range(dynamic[4], dynamic[4] + dynamic[5], 16):
        tag, val = struct.unpack_from("<qQ", data, off)
        if tag == 0:
            break
        if tag == 1:  # DT_NEEDED
            start = strtab[4] + val
            out.append(data[start : data.index(b"\0", start)].decode())
    return out


def test_the_documented_example_runs(fmus):
    import subprocess
    import sys

    example = pathlib.Path(__file__).resolve().parents[3] / "examples" / "python" / "fmu_cosim.py"
    p = subprocess.run(
        [sys.executable, str(example), str(fmus[0]), str(fmus[1]), "--duration", "0.2", "--k1", "900"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "theta_hat_m_p" in p.stdout and "x_alpha" in p.stdout, p.stdout
