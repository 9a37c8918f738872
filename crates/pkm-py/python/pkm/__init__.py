"""pkm: model-based robust and adaptive control of parallel robots, from Python.

The same Rust code as the ``pkm`` command, with the same names and the same errors:

* :class:`Robot` — a robot (``Robot.builtin("veloce")``, ``Robot.from_toml(...)``): ``ik``,
  ``fk``, ``jacobian``, ``dynamics``, ``regressor`` on one pose or a batch (numpy arrays).
* :class:`Scenario` — a whole experiment (``Scenario.builtin("paper-s1")``); ``set`` a key by
  its dotted path, ``to_toml``.
* :func:`simulate` — run a scenario's controllers on the simulated robot; per controller a
  :class:`Run` with ``status``, ``metrics`` (the values of ``summary.json``), ``estimates`` and
  the time series ``t``, ``q_des``, ``q``, ``x_des``, ``x``, ``tau``, ``theta``.
* :class:`Controller`, :class:`Plant` — a control law and the simulated robot, for your own
  loop.
* :func:`sweep` — a study specification (sweeps, Monte Carlo) run here on all cores, or as
  Dask tasks given a ``dask.distributed.Client``; a :class:`SweepResult` with ``results.csv``.

Errors are :class:`InputError` (bad input, a ``ValueError``) and :class:`RunError` (a
failure while running); every object pickles, so it travels to Dask workers.
"""

from ._errors import Error, InputError, RunError
from ._pkm import Controller, Plant, Robot, Run, Scenario, Simulation, __version__, simulate
from ._sweep import SweepResult, sweep

__all__ = [
    "Controller",
    "Error",
    "InputError",
    "Plant",
    "Robot",
    "Run",
    "RunError",
    "Scenario",
    "Simulation",
    "SweepResult",
    "__version__",
    "simulate",
    "sweep",
]
