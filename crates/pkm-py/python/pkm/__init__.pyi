"""Type stubs of the `pkm` package (the native classes live in `pkm._pkm`)."""

import os
import pathlib
from os import PathLike
from typing import Any, Iterator, Literal, Mapping, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]
Status = Literal["completed", "diverged", "plant-failure", "controller-error", "interrupted", "not-started"]

class Error(Exception):
    """Base class of pkm's errors; the message is the command line's."""

class InputError(Error, ValueError):
    """Bad input: nothing ran (the command line's exit code 2)."""

class RunError(Error, RuntimeError):
    """A failure while running or writing (the command line's exit code 1)."""

class Robot:
    """A robot: description, kinematics, nominal dynamics with its regressor, plant."""

    @staticmethod
    def builtin(name: Literal["veloce", "delta"] | str) -> Robot: ...
    @staticmethod
    def from_toml(path_or_text: str) -> Robot: ...
    def to_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def dof(self) -> int: ...
    @property
    def theta_nominal(self) -> Array: ...
    @property
    def home(self) -> Array: ...
    @property
    def workspace(self) -> tuple[Array, Array]: ...
    def ik(self, poses: ArrayLike) -> Array:
        """Joint positions of one pose (n,) or a batch (m, n)."""
    def fk(self, joints: ArrayLike, guess: ArrayLike | None = None) -> Array:
        """Poses of one joint vector (n,) or a batch (m, n)."""
    def jacobian(self, pose: ArrayLike | None = None, joints: ArrayLike | None = None) -> dict[str, Any]:
        """Keys of `pkm model jacobian --json`: q, X, Jx, Jq, J, cond_Jx, cond_J, det_Jx,
        serial_measure, parallel_measure (and robot)."""
    def dynamics(
        self,
        pose: ArrayLike | None = None,
        joints: ArrayLike | None = None,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
        torques: ArrayLike | None = None,
        friction: bool = False,
        payload: float = 0.0,
    ) -> dict[str, Any]:
        """Keys of `pkm model dynamics --json`: q, X, qd, qdd, Jdot_qd, M, C_qd, G, Y, theta,
        tau_nominal, M_plant, h_plant, tau_plant (torques, qdd_plant with torques)."""
    def regressor(
        self,
        pose: ArrayLike | None = None,
        joints: ArrayLike | None = None,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
    ) -> Array:
        """Y(q, q̇, q̈), shape (n, 4) or (m, n, 4)."""

class Scenario:
    """A whole experiment as TOML, edited key by key and validated like `pkm simulate`."""

    @staticmethod
    def builtin(name: Literal["paper-s1", "paper-s2", "pick-and-place", "excitation"] | str) -> Scenario: ...
    @staticmethod
    def from_toml(path_or_text: str) -> Scenario: ...
    def set(self, key: str, value: bool | int | float | str | Sequence[Any] | Mapping[str, Any]) -> None:
        """Sets a key by its dotted path (`plant.payload.mass`, `controllers."Adaptive TSM".k1`)."""
    def get(self, key: str) -> Any: ...
    def to_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def duration(self) -> float: ...
    @property
    def sample_time(self) -> float: ...
    @property
    def controllers(self) -> list[str]: ...
    def controller(self, label: str) -> dict[str, Any]: ...
    def robot(self) -> Robot: ...

class Run:
    """One controller's run."""

    @property
    def label(self) -> str: ...
    @property
    def controller(self) -> str: ...
    @property
    def status(self) -> Status: ...
    @property
    def status_text(self) -> str: ...
    @property
    def completed(self) -> bool: ...
    @property
    def metrics(self) -> dict[str, Any] | None: ...
    @property
    def steady_metrics(self) -> dict[str, Any] | None: ...
    @property
    def estimates(self) -> dict[str, Any] | None: ...
    @property
    def saturation(self) -> dict[str, Any]: ...
    @property
    def warnings(self) -> list[str]: ...
    @property
    def steps(self) -> int: ...
    @property
    def t_end_s(self) -> float: ...
    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def wall_time_s(self) -> float: ...
    @property
    def t(self) -> Array: ...
    @property
    def q_des(self) -> Array: ...
    @property
    def q(self) -> Array: ...
    @property
    def x_des(self) -> Array: ...
    @property
    def x(self) -> Array: ...
    @property
    def tau(self) -> Array: ...
    @property
    def theta(self) -> Array | None: ...

class Simulation(Mapping[str, Run]):
    """The runs of one scenario, by controller label."""

    def __getitem__(self, key: str | int) -> Run: ...
    def __len__(self) -> int: ...
    def __iter__(self) -> Iterator[str]: ...
    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def timing(self) -> dict[str, Any]: ...
    @property
    def tables(self) -> str: ...
    @property
    def out(self) -> str | None: ...

def simulate(
    scenario: Scenario | str,
    controllers: str | Sequence[str] | None = None,
    duration: float | None = None,
    out: str | PathLike[str] | None = None,
) -> Simulation:
    """Runs every controller of a scenario on the Rust simulator (GIL released)."""

class Controller:
    """A control law for one robot and one sample time."""

    def __init__(self, robot: Robot, config: Mapping[str, Any] | str, sample_time: float) -> None: ...
    def step(
        self,
        t: float,
        q: ArrayLike,
        qd: ArrayLike,
        q_d: ArrayLike,
        qd_d: ArrayLike,
        qdd_d: ArrayLike,
        x_d: ArrayLike,
        y_d: ArrayLike | None = None,
    ) -> Array: ...
    def reset(self) -> None: ...
    @property
    def estimates(self) -> Array | None: ...
    @property
    def sliding_variable(self) -> Array | None: ...
    @property
    def law(self) -> str: ...
    @property
    def config(self) -> str: ...
    @property
    def sample_time(self) -> float: ...
    @property
    def robot(self) -> Robot: ...

class Plant:
    """The simulated robot of a scenario, with its checked reference."""

    def __init__(self, scenario: Scenario | str) -> None: ...
    def reference(self, k: int) -> dict[str, Any]: ...
    @property
    def steps(self) -> int: ...
    @property
    def sample_time(self) -> float: ...
    def measure(self) -> tuple[Array, Array]: ...
    def set_carrying(self, carrying: bool) -> None: ...
    def command(self, torque: ArrayLike) -> Array: ...
    def advance(self, t: float) -> None: ...
    def step(self, k: int, torque: ArrayLike) -> tuple[Array, Array, Array]: ...
    @property
    def q(self) -> Array: ...
    @property
    def true_pose(self) -> Array: ...

class SweepResult:
    """What a study wrote: ``dir``, ``results_csv``, ``report``, the header ``columns`` and
    one dict per run × controller in ``rows`` (numbers as floats, "n/a" cells as ``None``)."""

    dir: pathlib.Path
    results_csv: pathlib.Path
    report: pathlib.Path
    runs: int
    ran: int
    resumed: int
    tasks: int
    statuses: dict[str, int]
    columns: list[str]
    rows: list[dict[str, Any]]
    def column(self, name: str) -> list[Any]: ...
    def __len__(self) -> int: ...

def sweep(
    spec: str | os.PathLike[str],
    client: Any = None,
    out: str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    tasks: int | None = None,
    quiet: bool = True,
) -> SweepResult:
    """Runs a study specification here (``jobs`` at a time) or, given a
    ``dask.distributed.Client``, as ``tasks`` Dask tasks of several runs each; the results of
    ``pkm sweep`` for the same spec."""
