"""pkm.Scenario, pkm.simulate against `pkm simulate`'s summary.json, Controller and Plant in a
loop of one's own, pickling, the docstrings."""

import json
import pickle

import numpy as np
import pytest

import pkm

DURATION = 0.3


@pytest.fixture(scope="module")
def sim_s2():
    sc = pkm.Scenario.builtin("paper-s2")
    sc.set("outputs.replay", "none")  # as `--replay none` below
    return pkm.simulate(sc, controllers=["TSM", "Adaptive TSM", "PID"], duration=DURATION)


def test_metrics_are_summary_json_of_the_command_line(sim_s2, pkm_cli, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = pkm_cli(
        "simulate", "paper-s2", "--duration", str(DURATION), "--controller", "TSM",
        "--controller", "Adaptive TSM", "--controller", "PID", "--quiet", "--replay", "none",
        "--out", str(out), "--json",
    )
    assert code == 0, err
    cli = json.loads(stdout)
    assert json.loads((out / "summary.json").read_text()) == cli
    assert list(sim_s2) == [r["label"] for r in cli["runs"]]
    for entry in cli["runs"]:
        run = sim_s2[entry["label"]]
        assert run.status == entry["status"]["status"] == "completed"
        for key in ("metrics", "steady_metrics", "estimates", "saturation", "warnings", "steps", "t_end_s"):
            assert run.summary[key] == entry[key], key
        assert run.metrics == entry["metrics"]
        assert run.estimates == entry["estimates"]
    # the scenario-level summary too (nothing is written from Python, so no series file names)
    for key in ("scenario", "scenario_hash", "plant_theta", "all_completed", "resolved_scenario"):
        assert sim_s2.summary[key] == cli[key], key


def test_series_are_the_csv_of_the_command_line(sim_s2, pkm_cli, tmp_path):
    out = tmp_path / "run"
    code, _, err = pkm_cli(
        "simulate", "paper-s2", "--duration", "0.1", "--controller", "Adaptive TSM", "--quiet",
        "--replay", "none", "--out", str(out),
    )
    assert code == 0, err
    csv = np.genfromtxt(out / "series-adaptive-tsm.csv", delimiter=",", names=True)
    run = pkm.simulate("paper-s2", controllers="Adaptive TSM", duration=0.1)["Adaptive TSM"]
    m = len(csv)
    assert run.t.shape == (m,) and run.q.shape == (m, 4) and run.theta.shape == (m, 4)
    np.testing.assert_array_equal(run.t, csv["t"])
    for i in range(4):
        np.testing.assert_array_equal(run.q[:, i], csv[f"q{i + 1}"])
        np.testing.assert_array_equal(run.q_des[:, i], csv[f"qd{i + 1}"])
        np.testing.assert_array_equal(run.tau[:, i], csv[f"tau{i + 1}"])
    for i, c in enumerate(["x", "y", "z", "alpha"]):
        np.testing.assert_array_equal(run.x[:, i], csv[f"X_{c}"])
        np.testing.assert_array_equal(run.x_des[:, i], csv[f"Xd_{c}"])
    np.testing.assert_array_equal(run.theta[:, 0], csv["theta_m_p"])
    assert sim_s2["TSM"].theta is None


def test_set_validates_and_edits_are_what_simulate_runs(pkm_cli, tmp_path):
    sc = pkm.Scenario.builtin("paper-s1")
    sc.set("plant.payload.mass", 0.5)
    sc.set('controllers."Adaptive TSM".k1', 800.0)
    sc.set("outputs.replay", "none")
    assert sc.get("plant.payload.mass") == 0.5
    assert sc.controller("Adaptive TSM")["k1"] == 800.0
    before = sc.to_toml()
    with pytest.raises(pkm.InputError, match=r"invalid value for `plant.payload.mass`: -1"):
        sc.set("plant.payload.mass", -1.0)
    with pytest.raises(pkm.InputError, match="unknown field `nonesuch`"):
        sc.set("plant.nonesuch", 1)
    with pytest.raises(pkm.InputError, match="is a value, not a table"):
        sc.set("duration.x", 1)
    assert sc.to_toml() == before, "a rejected edit changes nothing"
    assert "# Scenario 1 of the paper" in before, "comments are kept"

    # the edited text is a scenario file the command line runs to the same results
    f = tmp_path / "edited.toml"
    f.write_text(sc.to_toml())
    code, stdout, err = pkm_cli(
        "simulate", str(f), "--duration", "0.2", "--controller", "Adaptive TSM", "--quiet",
        "--out", str(tmp_path / "run"), "--json",
    )
    assert code == 0, err
    cli = json.loads(stdout)
    py = pkm.simulate(sc, controllers="Adaptive TSM", duration=0.2)
    assert py["Adaptive TSM"].metrics == cli["runs"][0]["metrics"]


def test_simulate_errors_are_the_command_lines(pkm_cli):
    code, _, err = pkm_cli("simulate", "paper-s1", "--controller", "nonesuch", "--quiet")
    assert code == 2
    with pytest.raises(pkm.InputError) as e:
        pkm.simulate("paper-s1", controllers="nonesuch")
    assert err.strip() == f"error: {e.value}"
    with pytest.raises(pkm.InputError, match="no scenario `nonesuch`"):
        pkm.Scenario.from_toml("nonesuch")
    with pytest.raises(pkm.InputError, match=r"--duration -1"):
        pkm.simulate("paper-s1", duration=-1.0)


def test_a_diverging_run_is_an_outcome_not_an_exception():
    sc = pkm.Scenario.builtin("paper-s1")
    sc.set("controllers.PD.kp", 1e-3)
    sc.set("controllers.PD.kd", 1e-3)
    sc.set("metrics.divergence_joint_error", 0.01)
    run = pkm.simulate(sc, controllers="PD", duration=1.0)["PD"]
    assert run.status == "diverged" and not run.completed
    assert "diverged at t =" in run.status_text
    assert run.t_end_s < 1.0


def test_own_loop_with_controller_and_plant_is_simulate_to_the_last_bit():
    sc = pkm.Scenario.builtin("paper-s1")
    steps = 1500
    duration = steps * sc.sample_time
    sim = pkm.simulate(sc, controllers="Adaptive TSM", duration=duration)["Adaptive TSM"]
    sc.set("duration", duration)
    plant = pkm.Plant(sc)
    robot = sc.robot()
    ctrl = pkm.Controller(robot, sc.controller("Adaptive TSM"), sc.sample_time)
    ts = sc.sample_time
    applied, estimates = [], []
    for k in range(plant.steps):
        r = plant.reference(k)
        plant.set_carrying(r["carrying"])
        q, qd = plant.measure()
        tau = ctrl.step(k * ts, q, qd, r["q"], r["qd"], r["qdd"], r["x"], r["yd"])
        applied.append(plant.command(tau))
        estimates.append(ctrl.estimates)
        plant.advance(k * ts)
    applied = np.array(applied)
    every = 10  # 10 kHz control, 1 kHz records
    np.testing.assert_array_equal(applied[::every], sim.tau)
    np.testing.assert_array_equal(np.array(estimates)[::every], sim.theta)
    assert ctrl.estimates[0] != 0.0


def test_plant_step_is_the_simulators_period_and_its_parts_agree():
    sc = pkm.Scenario.builtin("paper-s1")
    steps = 1500
    duration = steps * sc.sample_time
    sim = pkm.simulate(sc, controllers="Adaptive TSM", duration=duration)["Adaptive TSM"]
    sc.set("duration", duration)
    robot = sc.robot()
    ts = sc.sample_time
    whole, parts = pkm.Plant(sc), pkm.Plant(sc)
    cw = pkm.Controller(robot, sc.controller("Adaptive TSM"), ts)
    cp = pkm.Controller(robot, sc.controller("Adaptive TSM"), ts)
    q, qd = whole.measure()
    applied = []
    for k in range(whole.steps):
        r = whole.reference(k)
        tau = cw.step(k * ts, q, qd, r["q"], r["qd"], r["qdd"], r["x"], r["yd"])
        a, q, qd = whole.step(k, tau)
        applied.append(a)
        # the same period from its parts
        parts.set_carrying(r["carrying"])
        qp, qdp = parts.measure()
        tp = cp.step(k * ts, qp, qdp, r["q"], r["qd"], r["qdd"], r["x"], r["yd"])
        np.testing.assert_array_equal(parts.command(tp), a)
        parts.advance(k * ts)
    np.testing.assert_array_equal(np.array(applied)[::10], sim.tau)
    np.testing.assert_array_equal(whole.q, parts.q)
    with pytest.raises(pkm.InputError, match="k = 1500"):
        whole.step(1500, np.zeros(4))


def test_controller_config_as_dict_or_text_and_pickled_with_its_estimates():
    robot = pkm.Robot.builtin("veloce")
    text = 'controller = "adaptive-tsm"\nk1 = 900.0'
    a = pkm.Controller(robot, text, 1e-4)
    b = pkm.Controller(robot, {"controller": "adaptive-tsm", "k1": 900.0}, 1e-4)
    assert a.law == b.law == "adaptive-tsm"
    x = np.array([0.05, -0.08, -0.55, 0.7])
    q = robot.ik(x)
    z = np.zeros(4)
    for k in range(50):
        meas = q + 1e-3 * np.sin(k + np.arange(4))
        ta = a.step(k * 1e-4, meas, z, q, z, z, x)
        tb = b.step(k * 1e-4, meas, z, q, z, z, x)
        np.testing.assert_array_equal(ta, tb)
    c = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(c.estimates, a.estimates)
    meas = q + 2e-3
    np.testing.assert_array_equal(c.step(0.0, meas, z, q, z, z, x), a.step(0.0, meas, z, q, z, z, x))
    a.reset()
    assert a.estimates[0] == 0.0

    with pytest.raises(pkm.InputError, match=r"invalid value for `k1`: -1"):
        pkm.Controller(robot, {"controller": "tsm", "k1": -1.0}, 1e-4)
    with pytest.raises(pkm.InputError, match="unknown variant `nonesuch`"):
        pkm.Controller(robot, {"controller": "nonesuch"}, 1e-4)
    with pytest.raises(pkm.InputError, match="non-finite input: measured q"):
        b.step(0.0, [np.nan, 0, 0, 0], z, q, z, z, x)
    assert pkm.Controller(robot, {"controller": "pd"}, 1e-4).estimates is None


def test_scenarios_and_plants_pickle():
    sc = pkm.Scenario.builtin("paper-s1")
    sc.set("plant.payload.mass", 0.25)
    again = pickle.loads(pickle.dumps(sc))
    assert again.to_toml() == sc.to_toml() and again.get("plant.payload.mass") == 0.25
    plant = pickle.loads(pickle.dumps(pkm.Plant(sc)))
    assert plant.steps == round(sc.duration / sc.sample_time)


def test_help_and_stubs_document_the_api():
    assert "Runs every controller of a scenario" in pkm.simulate.__doc__
    assert "dotted path" in pkm.Scenario.set.__doc__
    import pathlib

    stub = pathlib.Path(pkm.__file__).with_name("__init__.pyi").read_text()
    for name in pkm.__all__:
        if name != "__version__":
            assert name in stub, name
