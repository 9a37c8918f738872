"""``pkm.sweep``: a study specification run locally (the Rust runner, all cores) or as Dask
tasks, with the same ``results.csv`` and report as ``pkm sweep``.

With a Dask client the study is cut into shards (``pkm sweep --shard I/N``): each task runs one
shard of several runs in a temporary directory on its worker and sends back the few files a
merge reads (the manifest, ``results.csv``, the per-run summaries); the client merges them
into ``out`` exactly as ``pkm sweep merge`` does. Workers need the ``pkm`` package, nothing
else: the study travels as its text and its resolved base scenario, not as file names.
"""

from __future__ import annotations

import csv
import os
import pathlib
import shutil
import tempfile
from typing import Any, Dict, List, Optional

from . import _pkm


class SweepResult:
    """What a study wrote: the directory, its ``results.csv`` read back, and the counts.

    ``columns`` are the header of ``results.csv``; ``rows`` one dict per run × controller,
    numbers as floats, empty cells as ``None`` ("n/a": a window without samples, a run that did
    not complete) and the rest as strings. ``column(name)`` gives one column as a list.
    """

    def __init__(self, outcome: Dict[str, Any]):
        self.dir = pathlib.Path(outcome["dir"])
        self.runs: int = outcome["runs"]
        self.ran: int = outcome.get("ran", 0)
        self.resumed: int = outcome.get("resumed", 0)
        self.statuses: Dict[str, int] = dict(outcome.get("statuses", {}))
        self.tasks: int = outcome.get("tasks", 0)
        self.results_csv = self.dir / "results.csv"
        self.report = self.dir / "report.md"
        self.columns: List[str] = []
        self.rows: List[Dict[str, Any]] = []
        with open(self.results_csv, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            self.columns = next(reader, [])
            for cells in reader:
                self.rows.append({k: _cell(v) for k, v in zip(self.columns, cells)})

    def column(self, name: str) -> List[Any]:
        """The values of one column of ``results.csv``, row by row."""
        if name not in self.columns:
            raise KeyError(f"`{name}`: no such column in {self.results_csv} (it has: {', '.join(self.columns)})")
        return [r[name] for r in self.rows]

    def __len__(self) -> int:
        return len(self.rows)

    def __repr__(self) -> str:
        st = ", ".join(f"{n} {s}" for s, n in self.statuses.items())
        return f"SweepResult({self.dir}, {len(self.rows)} rows, {self.runs} runs: {st})"


def _cell(v: str) -> Any:
    if v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return v


def _default_tasks(client, runs: int) -> int:
    try:
        workers = client.scheduler_info().get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1
    except Exception:  # a client without the usual scheduler information
        threads = 1
    # a few tasks per worker thread, for balance; each with several runs
    return max(1, min(runs, 4 * threads))


def _run_shard(spec_text: str, origin: str, base_text: str, i: int, n: int) -> Dict[str, bytes]:
    """One Dask task: shard ``i`` of ``n`` in a temporary directory; the files a merge reads."""
    with tempfile.TemporaryDirectory(prefix="pkm-shard-") as tmp:
        d = pathlib.Path(tmp) / "shard"
        _pkm._sweep_run(spec_text, origin, base_text, str(d), jobs=1, shard=(i, n), quiet=True)
        files: Dict[str, bytes] = {}
        for name in _pkm._shard_files():
            p = d / name
            if p.is_file():
                files[name] = p.read_bytes()
        runs = d / "runs"
        if runs.is_dir():
            for p in sorted(runs.iterdir()):
                if p.is_file():
                    files[f"runs/{p.name}"] = p.read_bytes()
        return files


def sweep(
    spec: str | os.PathLike,
    client=None,
    out: Optional[str | os.PathLike] = None,
    jobs: Optional[int] = None,
    tasks: Optional[int] = None,
    quiet: bool = True,
) -> SweepResult:
    """Runs a study specification (see docs/studies.md) and returns its results.

    ``spec``: the path of a study file, or its TOML text (a relative ``base`` is then resolved
    from the working directory). ``out``: the study directory (default ``runs/sweep-NAME``, as
    ``pkm sweep``); an earlier run of the same study there is resumed.

    Without ``client`` the study runs here, ``jobs`` runs at a time (default: all cores), with
    the GIL released; Ctrl-C stops the runs in flight, keeps what finished and raises
    ``KeyboardInterrupt`` (run again to do the rest).

    With a ``dask.distributed.Client`` (a ``LocalCluster``, a ``SLURMCluster``, a
    ``KubeCluster``...) the study is cut into ``tasks`` shards (default: four per worker
    thread, at most one per run), each a Dask task of several runs; the client merges what
    they send back into ``out``. The results are those of ``pkm sweep`` for the same spec:
    ``results.csv`` is byte-identical apart from the wall-time column.

    Bad specs raise :class:`pkm.InputError` before anything runs, with the message of
    ``pkm sweep`` (file, line, key, what is allowed); a file that cannot be written raises
    :class:`pkm.RunError`.
    """
    study = _pkm._study_load(os.fspath(spec))
    target = pathlib.Path(out) if out is not None else pathlib.Path(study["default_dir"])
    if client is None:
        outcome = _pkm._sweep_run(
            study["spec_text"], study["origin"], study["base_text"], str(target), jobs=jobs, quiet=quiet
        )
        return SweepResult(outcome)
    if jobs is not None:
        raise ValueError("jobs: with a Dask client the workers' threads decide; give tasks instead")
    n = tasks if tasks is not None else _default_tasks(client, study["runs"])
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"tasks = {n!r}: a whole number ≥ 1")
    n = min(n, study["runs"])
    futures = [
        client.submit(
            _run_shard, study["spec_text"], study["origin"], study["base_text"], i, n,
            key=f"pkm-sweep-{study['hash'][:12]}-{i}-of-{n}", pure=False,
        )
        for i in range(1, n + 1)
    ]
    shards = client.gather(futures)
    with tempfile.TemporaryDirectory(prefix="pkm-sweep-") as tmp:
        dirs: List[str] = []
        for i, files in enumerate(shards, start=1):
            d = pathlib.Path(tmp) / f"shard-{i}-of-{n}"
            (d / "runs").mkdir(parents=True)
            for name, data in files.items():
                (d / name).write_bytes(data)
            dirs.append(str(d))
        merged = _pkm._sweep_merge(dirs, str(target))
        # the per-run summaries (outputs.summary), which `pkm sweep merge` leaves in the shards
        for d in dirs:
            for p in sorted((pathlib.Path(d) / "runs").iterdir()):
                (target / "runs").mkdir(parents=True, exist_ok=True)
                shutil.copyfile(p, target / "runs" / p.name)
    outcome = {"dir": str(target), "runs": merged["runs"], "ran": merged["found"], "tasks": n}
    result = SweepResult(outcome)
    counts: Dict[str, int] = {}
    if "status" in result.columns and "id" in result.columns:
        seen = set()
        for r in result.rows:
            if r["id"] in seen:
                continue
            seen.add(r["id"])
            counts[str(r["status"])] = counts.get(str(r["status"]), 0) + 1
    result.statuses = counts
    if merged["found"] < merged["runs"]:
        from ._errors import RunError

        raise RunError(
            f"{merged['runs'] - merged['found']} of {merged['runs']} runs are missing from the Dask "
            f"tasks' results; what finished is in {target}"
        )
    return result


__all__ = ["SweepResult", "sweep"]
