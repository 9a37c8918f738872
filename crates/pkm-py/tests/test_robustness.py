"""No input and no signal timing makes a Rust panic reach Python: empty batches give empty
results, bad input raises InputError, Ctrl-C raises KeyboardInterrupt; and every controller of
the built-in scenarios runs in a loop of one's own."""

import os
import pathlib
import random
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import pkm

POSE = [0.05, -0.08, -0.55, 0.7]


def test_empty_batches_give_empty_results():
    robot = pkm.Robot.builtin("veloce")
    none = np.zeros((0, 4))
    assert robot.ik(none).shape == (0, 4)
    assert robot.fk(none).shape == (0, 4)
    assert robot.regressor(joints=none).shape == (0, 4, 4)
    assert robot.regressor(pose=none, velocities=[0.1, 0.2, 0.3, 0.4]).shape == (0, 4, 4)
    one = robot.dynamics(pose=POSE)
    d = robot.dynamics(joints=none)
    assert set(d) == set(one)
    for key, value in one.items():
        if key != "robot":
            assert d[key].shape == (0,) + np.shape(value), key
    j = robot.jacobian(pose=none)
    assert j["J"].shape == (0, 4, 4)
    with_torques = robot.dynamics(pose=none, torques=[1.0, 0.0, 0.0, 0.0])
    assert with_torques["qdd_plant"].shape == (0, 4)


def test_huge_inputs_are_refused_not_answered_with_nan():
    robot = pkm.Robot.builtin("veloce")
    with pytest.raises(pkm.InputError, match="the regressor is not finite"):
        robot.regressor(pose=POSE, velocities=[1e300, 0, 0, 0])
    with pytest.raises(pkm.InputError):
        robot.dynamics(pose=POSE, velocities=[1e300, 0, 0, 0])
    with pytest.raises(pkm.InputError, match=r"joints\[1\]\[2\] is not finite \(inf\)"):
        robot.regressor(joints=[[0.1, 0.2, 0.3, 0.4], [0.1, 0.2, np.inf, 0.4]])


def _python(code):
    """Runs `code` in a fresh interpreter (numpy's C API is loaded once per process)."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )


def test_numpy_is_bound_at_import_not_inside_a_later_call():
    # numpy's C API used to be loaded on a call's first use of an array: an import that fails
    # there (a Ctrl-C arriving during it) ended the call in a PanicException. Here the import
    # fails for sure once pkm is imported, and the calls must not notice.
    p = _python(
        """
        import sys
        import numpy
        import pkm
        sys.modules["numpy._core.multiarray"] = None
        sys.modules["numpy.core.multiarray"] = None
        robot = pkm.Robot.builtin("veloce")
        print(robot.ik([0.05, -0.08, -0.55, 0.7]).shape, robot.regressor(joints=[0.1, 0.2, 0.3, 0.4]).shape)
        """
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "(4,) (4, 4)"


# numpy is imported before the clock starts: numpy's own import turns a Ctrl-C that lands in
# it into an ImportError ("PyCapsule_Import could not import module ...") and is not pkm's
# code; from there on (`import pkm`, its loading of numpy's C API, the runs) every Ctrl-C must
# be a KeyboardInterrupt. The thread that sends it starts inside the `try`: a Ctrl-C landing in
# `Thread.start()` itself (a delay of 0) is one too. The script installs Python's own SIGINT
# handler first: a suite started as a background job of a non-interactive shell (`cmd &`)
# inherits SIGINT ignored, and Python then installs none, so every run would end "not
# interrupted" whatever pkm does.
SIGINT_SCRIPT = """
import os, signal, sys, threading, time
signal.signal(signal.SIGINT, signal.default_int_handler)
import numpy
delay = float(sys.argv[1])
def fire():
    time.sleep(delay)
    os.kill(os.getpid(), signal.SIGINT)
try:
    threading.Thread(target=fire, daemon=True).start()
    import pkm
    for _ in range(200):
        sim = pkm.simulate("paper-s1", controllers="PD", duration=0.01)
        assert sim["PD"].tau.shape[0] > 0
    time.sleep(30)
    print("not interrupted")
except KeyboardInterrupt:
    print("interrupted")
"""


def test_ctrl_c_during_simulate_is_a_keyboard_interrupt_whenever_it_arrives():
    rng = random.Random(18)
    # during `import pkm` (a few hundredths of a second), then anywhere in the runs
    delays = [0.0, 0.005, 0.015, 0.03] + [rng.uniform(0.0, 1.5) for _ in range(8)]
    for delay in delays:
        p = subprocess.run(
            [sys.executable, "-c", SIGINT_SCRIPT, str(delay)], capture_output=True, text=True, timeout=120
        )
        assert "PanicException" not in p.stderr, (delay, p.stderr)
        assert p.returncode == 0 and p.stdout.strip() == "interrupted", (delay, p.returncode, p.stdout, p.stderr)


BUILTIN_SCENARIOS = ["paper-s1", "paper-s2", "pick-and-place", "excitation"]


def _labels():
    for name in BUILTIN_SCENARIOS:
        for label in pkm.Scenario.builtin(name).controllers:
            yield name, label


@pytest.mark.parametrize("name,label", list(_labels()))
def test_every_controller_of_the_builtin_scenarios_runs_in_an_own_loop(name, label):
    sc = pkm.Scenario.builtin(name)
    config = sc.controller(label)
    assert None not in config.values()
    ts = sc.sample_time
    every = round(sc.get("control_rate") / sc.get("metrics.record_rate"))
    steps = 20 * every
    sc.set("duration", steps * ts)
    sim = pkm.simulate(sc, controllers=label)[label]
    plant = pkm.Plant(sc)
    ctrl = pkm.Controller(sc.robot(), config, ts)
    applied = []
    for k in range(plant.steps):
        r = plant.reference(k)
        plant.set_carrying(r["carrying"])
        q, qd = plant.measure()
        tau = ctrl.step(k * ts, q, qd, r["q"], r["qd"], r["qdd"], r["x"], r["yd"])
        applied.append(plant.command(tau))
        plant.advance(k * ts)
    np.testing.assert_array_equal(np.array(applied)[::every], sim.tau)
    assert ctrl.law == sim.controller


def test_a_config_dict_with_none_takes_the_default():
    robot = pkm.Robot.builtin("veloce")
    a = pkm.Controller(robot, {"controller": "computed-torque", "theta": None}, 1e-4)
    b = pkm.Controller(robot, {"controller": "computed-torque"}, 1e-4)
    q = robot.ik(POSE)
    z = np.zeros(4)
    np.testing.assert_array_equal(a.step(0.0, q + 1e-3, z, q, z, z, POSE), b.step(0.0, q + 1e-3, z, q, z, z, POSE))


def test_a_negative_reference_index_is_an_input_error():
    plant = pkm.Plant("paper-s1")
    with pytest.raises(pkm.InputError, match="k = -1"):
        plant.reference(-1)
