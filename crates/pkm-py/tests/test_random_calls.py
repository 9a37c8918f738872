"""Random calls of the package with seeded random inputs — shapes right and wrong, empty
batches, NaN, ±inf, ±1e300, wrong types — within a bounded budget. Every call returns, or
raises pkm.InputError / pkm.RunError (or TypeError when an argument has a wrong Python type,
as any Python function does); none raises a PanicException, and none returns a NaN or an
infinity it was not documented to (a batch's JSON null, a condition number at a singularity)."""

import math
import random
import warnings

import numpy as np
import pytest

import pkm

SEED = 1813
CALLS = 1500


class WrongType(Exception):
    pass


def numbers(rng, n):
    """A vector of n values a careless caller might pass."""
    kind = rng.randrange(10)
    if kind == 0:
        return [rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300]) for _ in range(n)]
    if kind == 1:
        v = [rng.uniform(-1, 1) for _ in range(n)]
        v[rng.randrange(n)] = rng.choice([math.nan, math.inf, 1e300, -1e300])
        return v
    if kind == 2:
        return [rng.uniform(-1e6, 1e6) for _ in range(n)]
    return [rng.uniform(-1, 1) for _ in range(n)]


def array_arg(rng, n, pose=False):
    """(value, wrong_type): an array argument, mostly of the right shape."""
    kind = rng.randrange(16)
    if kind == 0:
        return np.zeros((0, n)), False
    if kind == 1:
        return numbers(rng, n + 1), False
    if kind == 2:
        return [], False
    if kind == 3:
        return np.zeros((2, 3, n)), False
    if kind == 4:
        return rng.uniform(-1, 1), False
    if kind == 5:
        return rng.choice(["abc", None, {"a": 1}, [1, "x", 2, 3], object()]), True
    if kind == 6:
        return np.array([numbers(rng, n) for _ in range(rng.randrange(1, 5))]), False
    if kind == 7:
        return [numbers(rng, n + 1), numbers(rng, n)], False
    if pose and rng.random() < 0.7:
        return [0.1 * rng.uniform(-1, 1), 0.1 * rng.uniform(-1, 1), -0.55 + 0.05 * rng.uniform(-1, 1), 0.7 * rng.uniform(-1, 1)][:n], False
    return numbers(rng, n), False


def scalar_arg(rng):
    kind = rng.randrange(8)
    if kind == 0:
        return rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, -1.0, 0.0]), False
    if kind == 1:
        return rng.choice(["abc", None, [1.0]]), True
    return rng.uniform(0, 2), False


def check_finite(what, value, nullable=()):
    if isinstance(value, np.ndarray):
        assert np.all(np.isfinite(value)), f"{what}: non-finite values returned: {value}"
    elif isinstance(value, dict):
        for k, v in value.items():
            if any(s in k for s in nullable):
                continue
            if isinstance(v, (np.ndarray, float)):
                check_finite(f"{what}[{k!r}]", np.asarray(v))
    elif isinstance(value, float):
        assert math.isfinite(value), f"{what}: {value}"


ROBOT = pkm.Robot.builtin("veloce")
DELTA = pkm.Robot.builtin("delta")
CONFIGS = [
    {"controller": "adaptive-tsm"},
    {"controller": "tsm", "k1": 900.0},
    {"controller": "pd"},
    {"controller": "computed-torque", "theta": None},
    {"controller": "augmented-pd"},
    {"controller": "slotine-li"},
    {"controller": "tsm", "k1": -1.0},
    {"controller": "nonesuch"},
    'controller = "pid"',
    "controller = [",
]
KEYS = ["duration", "plant.payload.mass", 'controllers."Adaptive TSM".k1', "control_rate", "nonesuch.key", "seed"]


def one_call(rng, state):
    """Makes one random call; returns (description, result, nullable keys)."""
    robot = ROBOT if rng.random() < 0.85 else DELTA
    n = robot.dof
    which = rng.randrange(12)
    wrong = False

    def arr(pose=False):
        nonlocal wrong
        v, w = array_arg(rng, n, pose)
        wrong |= w
        return v

    def scal():
        nonlocal wrong
        v, w = scalar_arg(rng)
        wrong |= w
        return v

    try:
        if which == 0:
            x = arr(pose=True)
            return "ik", robot.ik(x), (), wrong
        if which == 1:
            q = arr()
            guess = arr(pose=True) if rng.random() < 0.3 else None
            return "fk", robot.fk(q, guess=guess), (), wrong
        if which == 2:
            kw = {rng.choice(["pose", "joints"]): arr(pose=True)}
            return "jacobian", robot.jacobian(**kw), ("cond", "measure"), wrong
        if which == 3:
            kw = {rng.choice(["pose", "joints"]): arr(pose=True)}
            if rng.random() < 0.5:
                kw["velocities"] = arr()
            if rng.random() < 0.5:
                kw["accelerations"] = arr()
            if rng.random() < 0.3:
                kw["torques"] = arr()
            if rng.random() < 0.3:
                kw["payload"] = scal()
            kw["friction"] = rng.random() < 0.5
            return "dynamics", robot.dynamics(**kw), ("cond", "measure"), wrong
        if which == 4:
            kw = {rng.choice(["pose", "joints"]): arr(pose=True)}
            if rng.random() < 0.5:
                kw["velocities"] = arr()
            if rng.random() < 0.5:
                kw["accelerations"] = arr()
            return "regressor", robot.regressor(**kw), (), wrong
        if which == 5:
            ts = rng.choice([1e-4, 1e-3, 0.0, -1.0, math.nan, 1e300])
            c = pkm.Controller(robot, rng.choice(CONFIGS), ts)
            state["controllers"].append(c)
            return "Controller", None, (), wrong
        if which == 6 and state["controllers"]:
            c = rng.choice(state["controllers"])
            m = c.robot.dof
            x = [0.05, -0.08, -0.55, 0.7][:m] if m == 4 else [0.0, 0.0, -0.2]
            q = c.robot.ik(x)
            args = []
            for _ in range(6):
                if rng.random() < 0.8:
                    args.append(q + 1e-3 * rng.uniform(-1, 1) if rng.random() < 0.5 else np.zeros(m))
                else:
                    v, w = array_arg(rng, m)
                    wrong |= w
                    args.append(v)
            args[5] = x if rng.random() < 0.8 else args[5]
            t = rng.uniform(0, 1) if rng.random() < 0.9 else scal()
            yd = None if rng.random() < 0.7 else arr()
            return "step", c.step(t, *args, y_d=yd), (), wrong
        if which == 7:
            plant = state["plant"]
            k = rng.choice([0, 1, 5, -1, 10**12, plant.steps - 1, plant.steps])
            return "reference", plant.reference(k), (), wrong
        if which == 8:
            plant = state["plant"]
            if rng.random() < 0.5:
                return "command", plant.command(arr() if rng.random() < 0.5 else np.zeros(4)), (), wrong
            t = rng.choice([0.0, 1e-4, math.nan, -1.0, 1e300])
            plant.advance(t)
            return "advance+measure", plant.measure()[0], (), wrong
        if which == 9:
            sc = pkm.Scenario.builtin("paper-s1")
            key = rng.choice(KEYS)
            value = rng.choice([0.5, -1.0, math.nan, math.inf, 1e300, "abc", None, [1, 2], {"a": 1}, 10**30, True])
            wrong |= value is None
            sc.set(key, value)
            return "set", sc.get(key), (), wrong
        if which == 10:
            dur = rng.choice([0.01, 0.0, -1.0, math.nan, math.inf, 1e300, 1e-9])
            ctl = rng.choice(["PD", "nonesuch", "tsm", ["PD", "TSM"]])
            sim = pkm.simulate("paper-s1", controllers=ctl, duration=dur)
            for run in sim.values():
                check_finite("simulate tau", run.tau)
            return "simulate", None, (), wrong
        text = rng.choice(["", "=", "name = 1", "[robot]\nforearm = -1", "controllers = 3", "\x00", "a" * 10000])
        if rng.random() < 0.5:
            return "Robot.from_toml", pkm.Robot.from_toml(text), (), wrong
        return "Scenario.from_toml", pkm.Scenario.from_toml(text), (), wrong
    except WrongType:
        raise
    except (pkm.InputError, pkm.RunError) as e:
        assert str(e), "an error without a message"
        return "refused", None, (), wrong
    except TypeError:
        if not wrong:
            raise
        return "wrong type", None, (), wrong
    except KeyError:
        # Scenario.get of a key that does not exist (documented: KeyError, as a dict)
        if which != 9:
            raise
        return "no such key", None, (), wrong


def test_random_calls_never_panic_nor_return_nan():
    rng = random.Random(SEED)
    state = {"controllers": [], "plant": pkm.Plant("paper-s1")}
    outcomes = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy's ComplexWarning and the like
        for i in range(CALLS):
            what, result, nullable, _ = one_call(rng, state)
            check_finite(f"call {i} ({what})", result, nullable)
            outcomes[what] = outcomes.get(what, 0) + 1
    # the budget reached both the answers and the refusals
    assert outcomes.get("refused", 0) > CALLS // 10, outcomes
    assert sum(v for k, v in outcomes.items() if k not in ("refused", "wrong type")) > CALLS // 4, outcomes
