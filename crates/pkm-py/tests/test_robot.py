"""pkm.Robot against `pkm model ... --json`, batches, errors, pickling."""

import pickle

import numpy as np
import pytest

import pkm

POSE = [0.05, -0.08, -0.55, 0.7]
QD = [0.3, -0.2, 0.5, 0.1]
QDD = [10.0, -5.0, 3.0, 2.0]


@pytest.fixture(scope="module")
def veloce():
    return pkm.Robot.builtin("veloce")


def csv(v):
    return ",".join(repr(float(x)) for x in v)


def test_ik_is_the_command_lines_to_the_last_bit(veloce, pkm_json):
    cli = pkm_json("model", "ik", "--pose", csv(POSE))
    q = veloce.ik(POSE)
    assert q.shape == (4,)
    assert q.tolist() == cli["q"]
    # the independent test vector of docs/paper.md
    np.testing.assert_allclose(q, [0.415480205, 0.549727071, 0.674354962, 0.094479633], atol=1e-9)


def test_fk_jacobian_and_dynamics_dicts_have_the_command_lines_keys_and_values(veloce, pkm_json):
    q = veloce.ik(POSE)
    cli_fk = pkm_json("model", "fk", "--joints", csv(q))
    fk = veloce.fk(q)
    assert fk.tolist() == cli_fk["X"]

    cli_j = pkm_json("model", "jacobian", "--pose", csv(POSE))
    j = veloce.jacobian(pose=POSE)
    assert set(j) == set(cli_j)
    for k, v in cli_j.items():
        if isinstance(v, list):
            assert np.asarray(j[k]).tolist() == v, k
        else:
            assert j[k] == v, k

    args = ["--pose", csv(POSE), "--velocities", csv(QD), "--accelerations", csv(QDD)]
    cli_d = pkm_json("model", "dynamics", *args, "--torques", "1,2,3,4", "--friction", "--payload", "0.5")
    d = veloce.dynamics(pose=POSE, velocities=QD, accelerations=QDD, torques=[1, 2, 3, 4], friction=True, payload=0.5)
    assert set(d) == set(cli_d)
    for k, v in cli_d.items():
        if isinstance(v, list):
            assert np.asarray(d[k]).tolist() == v, k
        else:
            assert d[k] == v, k
    # the check values of docs/paper.md: Y Θ_nominal at the check state
    np.testing.assert_allclose(
        d["tau_nominal"], [-0.823466413, -1.286531021, -0.971810255, -1.315605766], atol=1e-8
    )


def test_regressor_times_theta_is_the_nominal_torque(veloce):
    y = veloce.regressor(pose=POSE, velocities=QD, accelerations=QDD)
    assert y.shape == (4, 4)
    d = veloce.dynamics(pose=POSE, velocities=QD, accelerations=QDD)
    np.testing.assert_array_equal(y, d["Y"])
    np.testing.assert_allclose(y @ veloce.theta_nominal, d["tau_nominal"], rtol=1e-14, atol=1e-14)


def test_batches_equal_the_single_calls(veloce):
    rng = np.random.default_rng(7)
    lo, hi = veloce.workspace
    poses = lo + (hi - lo) * rng.random((50, 4))
    q = veloce.ik(poses)
    assert q.shape == (50, 4)
    for i in (0, 17, 49):
        np.testing.assert_array_equal(q[i], veloce.ik(poses[i]))
    x = veloce.fk(q)
    np.testing.assert_allclose(x, poses, atol=1e-10)

    j = veloce.jacobian(joints=q[:5])
    assert j["J"].shape == (5, 4, 4) and j["cond_Jx"].shape == (5,)
    np.testing.assert_array_equal(j["J"][3], veloce.jacobian(joints=q[3])["J"])

    # one velocity vector for every configuration, or one per configuration
    d = veloce.dynamics(joints=q[:5], velocities=QD)
    assert d["M"].shape == (5, 4, 4)
    np.testing.assert_array_equal(d["C_qd"][2], veloce.dynamics(joints=q[2], velocities=QD)["C_qd"])
    y = veloce.regressor(joints=q[:5], velocities=np.tile(QD, (5, 1)), accelerations=QDD)
    assert y.shape == (5, 4, 4)


def test_delta_has_three_joints_and_the_spec_values():
    delta = pkm.Robot.builtin("delta")
    assert delta.dof == 3
    q = delta.ik([0.0, 0.0, -0.2])
    np.testing.assert_allclose(np.degrees(q), [36.0678] * 3, atol=1e-3)
    with pytest.raises(pkm.InputError, match=r"expected \(3,\)"):
        delta.ik(POSE)


def test_errors_carry_the_command_lines_message(veloce, pkm_cli):
    code, _, err = pkm_cli("model", "ik", "--pose", "0,0,-2,0")
    assert code == 2
    with pytest.raises(pkm.InputError) as e:
        veloce.ik([0, 0, -2, 0])
    assert err.strip() == f"error: {e.value}"
    assert isinstance(e.value, ValueError) and isinstance(e.value, pkm.Error)

    # a batch names the row
    with pytest.raises(pkm.InputError, match=r"^poses\[1\]: leg 1 cannot reach"):
        veloce.ik([POSE, [0, 0, -2, 0]])
    with pytest.raises(pkm.InputError, match=r"poses\[2\] is not finite"):
        veloce.ik([0, 0, float("nan"), 0])
    with pytest.raises(pkm.InputError, match="give pose or joints, not both"):
        veloce.jacobian(pose=POSE, joints=POSE)
    with pytest.raises(pkm.InputError, match="payload.mass"):
        veloce.dynamics(pose=POSE, payload=-1.0)
    with pytest.raises(pkm.InputError, match="allowed: veloce, delta"):
        pkm.Robot.builtin("nonesuch")


def test_robot_toml_round_trip_and_pickle(veloce, tmp_path):
    text = veloce.to_toml()
    again = pkm.Robot.from_toml(text)
    assert again.ik(POSE).tolist() == veloce.ik(POSE).tolist()
    f = tmp_path / "mine.toml"
    f.write_text(text.replace('name = "veloce"', 'name = "mine"'))
    mine = pkm.Robot.from_toml(str(f))
    assert mine.name == "mine"
    p = pickle.loads(pickle.dumps(mine))
    assert p.name == "mine" and p.ik(POSE).tolist() == veloce.ik(POSE).tolist()
    with pytest.raises(pkm.InputError, match="forearm"):
        pkm.Robot.from_toml(text.replace("forearm = 0.53", "forearm = -0.53"))
