"""The MuJoCo export (`pkm robot export ROBOT --format mjcf`) against pkm's own models.

Needs PyPI `mujoco` and `numpy`, and the command line (PKM_BIN, default target/debug/pkm):

    python -m pytest -q crates/pkm-model/tests/mujoco

pkm's side of every comparison is `pkm model dynamics ... --json` (the ideal plant: no friction,
no payload), MuJoCo's side the exported model with pkm's state written into it.
"""

import json
import os
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[4]
PKM = os.environ.get("PKM_BIN", str(ROOT / "target" / "debug" / "pkm"))

# poses in the working boxes (m, rad), joint velocities (rad/s), torques (N·m)
STATES = {
    "veloce": [
        ([0.0, 0.0, -0.55, 0.0], [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]),
        ([0.05, -0.08, -0.55, 0.7], [0.3, -0.2, 0.5, 0.1], [2.0, -1.0, 0.5, 3.0]),
        ([-0.12, 0.1, -0.59, -1.2], [-1.5, 2.0, 0.8, -0.6], [-4.0, 2.5, 1.0, -2.0]),
        ([0.1525, 0.1525, -0.5, 1.5], [3.0, -2.5, -3.0, 2.0], [10.0, -8.0, 5.0, 0.0]),
    ],
    "delta": [
        ([0.0, 0.0, -0.25], [0.0, 0.0, 0.0], [0.05, 0.05, 0.05]),
        ([0.02, -0.01, -0.25], [0.5, -0.3, 0.2], [0.1, 0.2, -0.1]),
        ([-0.04, 0.04, -0.21], [-2.0, 1.5, 3.0], [-0.3, 0.4, 0.2]),
    ],
}


def csv(v):
    return ",".join(repr(float(x)) for x in v)


def export(robot, tmp_path, *extra):
    path = tmp_path / f"{robot}.xml"
    subprocess.run([PKM, "robot", "export", robot, "--format", "mjcf", "-o", str(path), *extra], check=True)
    return mujoco.MjModel.from_xml_path(str(path))


def pkm_dynamics(robot, pose, qd, tau):
    out = subprocess.run(
        [PKM, "model", "dynamics", "--robot", robot, "--pose", csv(pose), "--velocities", csv(qd),
         "--torques", csv(tau), "--json"],
        check=True, capture_output=True, text=True).stdout
    return json.loads(out)


class Names:
    """Addresses of the exported model's joints and constraints."""

    def __init__(self, m):
        self.n = sum(1 for a in range(m.nu))
        self.arm = [m.joint(f"q{i + 1}").qposadr[0] for i in range(self.n)]
        self.arm_dof = [m.joint(f"q{i + 1}").dofadr[0] for i in range(self.n)]
        self.pose = [m.joint(c).qposadr[0] for c in ("x", "y", "z")]
        self.screw = self.n == 4
        self.closure = [m.equality(f"closure{i + 1}").id for i in range(self.n)]


def set_state(m, d, q, x, qd=None):
    """Writes pkm's joints q and pose X into MuJoCo (the forearm hinges solved from them),
    then, with joint velocities qd, the velocities the closures allow."""
    nm = Names(m)
    d.qpos[:] = m.qpos0
    for i in range(nm.n):
        d.qpos[nm.arm[i]] = q[i]
    for c in range(3):
        d.qpos[nm.pose[c]] = x[c]
    if nm.screw:
        # the tool angle is seen through the screw: lift = h0 + k alpha
        k, h0 = m.numeric("screw_k").data[0], m.numeric("screw_h0").data[0]
        d.qpos[m.joint("lift").qposadr[0]] = h0 + k * x[3]
    mujoco.mj_kinematics(m, d)
    for i in range(nm.n):
        e = nm.closure[i]
        fa = m.body(f"forearm{i + 1}").id
        b2 = m.eq_obj2id[e]
        elbow = d.xpos[fa]
        plate = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e][3:6]
        w = d.xmat[m.body(f"arm{i + 1}").id].reshape(3, 3).T @ (plate - elbow)
        w /= np.linalg.norm(w)
        u0 = m.eq_data[e][0:3] / np.linalg.norm(m.eq_data[e][0:3])
        ju, jv = m.joint(f"fa{i + 1}_u"), m.joint(f"fa{i + 1}_v")
        a, n = m.jnt_axis[ju.id], m.jnt_axis[jv.id]
        # R(a, t1) R(n, t2) u0 = w: the a-component fixes t2, the rest t1
        nu0 = np.cross(n, u0)
        p, r = a @ u0, a @ nu0
        base, half = np.arctan2(r, p), np.arccos(np.clip((a @ w) / np.hypot(p, r), -1.0, 1.0))
        t2 = min((base + half, base - half), key=lambda t: abs(np.angle(np.exp(1j * t))))
        w2 = np.cos(t2) * u0 + np.sin(t2) * nu0
        w2p, wp = w2 - a * (a @ w2), w - a * (a @ w)
        t1 = np.arctan2(a @ np.cross(w2p, wp), w2p @ wp)
        d.qpos[ju.qposadr[0]] = t1
        d.qpos[jv.qposadr[0]] = t2
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    if qd is not None:
        jac = equality_jacobian(m, d)
        known = np.zeros(m.nv, bool)
        known[nm.arm_dof] = True
        v = np.zeros(m.nv)
        v[nm.arm_dof] = qd
        sol, *_ = np.linalg.lstsq(jac[:, ~known], -jac[:, known] @ v[known], rcond=None)
        v[~known] = sol
        d.qvel[:] = v
        mujoco.mj_forward(m, d)
    return nm


def equality_jacobian(m, d):
    rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return d.efc_J.reshape(d.nefc, m.nv)[rows]


def closure_error(m, d):
    rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return np.abs(d.efc_pos[rows]).max()


def exact_acceleration(m, d, h=1e-6):
    """The closed chain's joint accelerations with hard constraints, from MuJoCo's own mass
    matrix, bias forces and constraint Jacobian: M a + Jᵀλ = f, J a = −J̇ v (J̇ v by central
    differences along v)."""
    v = d.qvel.copy()
    jac = equality_jacobian(m, d)
    dd = mujoco.MjData(m)

    def jv(t):
        dd.qpos[:] = d.qpos
        mujoco.mj_integratePos(m, dd.qpos, v, t)
        dd.qvel[:] = v
        mujoco.mj_forward(m, dd)
        return equality_jacobian(m, dd) @ v

    jdot_v = (jv(h) - jv(-h)) / (2 * h)
    full = np.zeros((m.nv, m.nv))
    try:
        mujoco.mj_fullM(m, d, full)  # MuJoCo 4
    except TypeError:
        mujoco.mj_fullM(m, full, d.qM)
    f = d.qfrc_actuator + d.qfrc_passive - d.qfrc_bias
    k = jac.shape[0]
    kkt = np.block([[full, jac.T], [jac, np.zeros((k, k))]])
    return np.linalg.solve(kkt, np.concatenate([f, -jdot_v]))[: m.nv]


@pytest.fixture(params=["veloce", "delta"])
def robot(request):
    return request.param


def dense(m):
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    return m


def test_the_model_loads_with_its_parts(robot, tmp_path):
    m = export(robot, tmp_path)
    n = 4 if robot == "veloce" else 3
    assert m.nu == n
    assert m.neq == n
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.timestep == 1e-4
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    # the reference configuration is closed
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert closure_error(m, d) < 1e-12


def test_the_closure_holds_at_pkms_inverse_model_poses(robot, tmp_path):
    m = dense(export(robot, tmp_path))
    d = mujoco.MjData(m)
    worst = 0.0
    for pose, qd, tau in STATES[robot]:
        ref = pkm_dynamics(robot, pose, qd, tau)
        set_state(m, d, ref["q"], ref["X"])
        worst = max(worst, closure_error(m, d))
    print(f"{robot}: largest closure error at pkm's poses {worst:.1e} m")
    assert worst < 1e-9


def test_forward_dynamics_agree_with_pkms_plant(robot, tmp_path):
    m = dense(export(robot, tmp_path))
    m.opt.tolerance = 0.0  # Newton to convergence
    d = mujoco.MjData(m)
    exact_err, soft_err = 0.0, 0.0
    for pose, qd, tau in STATES[robot]:
        ref = pkm_dynamics(robot, pose, qd, tau)
        nm = set_state(m, d, ref["q"], ref["X"], ref["qd"])
        d.ctrl[:] = tau
        mujoco.mj_forward(m, d)
        pkm = np.array(ref["qdd_plant"])
        scale = 1.0 + np.abs(pkm).max()
        exact = exact_acceleration(m, d)[nm.arm_dof]
        soft = d.qacc[nm.arm_dof]
        exact_err = max(exact_err, np.abs(exact - pkm).max() / scale)
        soft_err = max(soft_err, np.abs(soft - pkm).max() / scale)
    print(f"{robot}: joint accelerations vs pkm's plant, relative: hard constraints {exact_err:.1e}, "
          f"MuJoCo's soft constraints {soft_err:.1e}")
    # the same mechanism: MuJoCo's M, bias forces and constraint Jacobian give pkm's q̈
    assert exact_err < 1e-7
    # MuJoCo's soft constraints (impedance 0.9999) leave about 1e-4 of the unconstrained motion
    assert soft_err < 2e-3


def test_the_soft_constraint_error_scales_with_the_impedance(tmp_path):
    m = dense(export("veloce", tmp_path))
    m.opt.tolerance = 0.0
    d = mujoco.MjData(m)
    pose, qd, tau = STATES["veloce"][2]
    ref = pkm_dynamics("veloce", pose, qd, tau)
    pkm = np.array(ref["qdd_plant"])
    errs = []
    for imp in (0.9999, 0.999):
        m.eq_solimp[:, 0] = imp
        m.eq_solimp[:, 1] = imp
        nm = set_state(m, d, ref["q"], ref["X"], ref["qd"])
        d.ctrl[:] = tau
        mujoco.mj_forward(m, d)
        errs.append(np.abs(d.qacc[nm.arm_dof] - pkm).max())
    ratio = errs[1] / errs[0]
    print(f"error at impedance 0.9999: {errs[0]:.2e}, at 0.999: {errs[1]:.2e} (ratio {ratio:.1f})")
    # (1 − d)/d grows tenfold
    assert 7.0 < ratio < 13.0


def test_the_command_writes_stdout_and_refuses_bad_input(tmp_path):
    out = subprocess.run([PKM, "robot", "export", "delta", "--format", "mjcf", "--torque-limit", "5"],
                         check=True, capture_output=True, text=True).stdout
    m = mujoco.MjModel.from_xml_string(out)
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-5.0, 5.0]] * 3)
    for args, words in [
        (["nosuchrobot"], "no such file"),
        (["veloce", "--torque-limit", "0"], "torque_limit"),
        (["veloce", "--timestep=-1"], "timestep"),
    ]:
        target = tmp_path / "never.xml"
        r = subprocess.run([PKM, "robot", "export", *args, "--format", "mjcf", "-o", str(target)],
                           capture_output=True, text=True)
        assert r.returncode == 2, r
        assert words in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert not target.exists() and not list(tmp_path.iterdir())


def test_the_python_block_of_docs_mujoco_runs():
    text = (ROOT / "docs" / "mujoco.md").read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    block = block.replace('"target/debug/pkm"', repr(PKM))
    r = subprocess.run([sys.executable, "-c", block], cwd=ROOT, check=True, capture_output=True, text=True)
    z, alpha = map(float, r.stdout.split())
    # held near home: part A near z = -0.55, the tool near alpha = 0
    assert abs(z + 0.55) < 5e-3 and abs(alpha) < 0.05, r.stdout
