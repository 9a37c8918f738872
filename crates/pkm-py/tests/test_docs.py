"""The documentation's Python blocks, run as scripts; the type stubs' lists, against pkm.

Every ```python block of README.md and docs/*.md runs on its own, as a script
(``python block.py``: a block must import what it uses, and code that starts worker processes
must be under ``if __name__ == "__main__":``), in a fresh directory laid out as a clone's root:
``scenarios/`` and ``examples/`` of the repository and ``studies/`` as copies. What is changed,
so that the blocks run in seconds (the shell blocks' test, crates/pkm-cli/tests/docs.rs, does
the same):

- a scenario a block loads with ``pkm.Scenario.builtin`` or ``pkm.Scenario.from_toml`` runs for
  ``DURATION`` seconds, and ``pkm.simulate`` runs at most ``DURATION`` seconds (a few lines put
  before the block, ``PRELUDE``);
- the studies in ``studies/`` run with ``duration = DURATION`` and their windows cut to it.

A block that cannot run here is listed in ``SKIPPED`` (its first line, and why); an entry that
matches no block fails the test, so a new block runs by default.
"""

import pathlib
import re
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]
DURATION = 0.3

#: Blocks that are not run, by their first line, with the reason.
SKIPPED: dict[str, str] = {}

PRELUDE = f'''
import pkm as _pkm
_DURATION = {DURATION}
_Scenario = _pkm.Scenario
class _ShortScenario:
    """pkm.Scenario, its scenarios cut to {DURATION} s (the documentation test's shortening)."""
    @staticmethod
    def builtin(name):
        sc = _Scenario.builtin(name)
        sc.set("duration", _DURATION)
        return sc
    @staticmethod
    def from_toml(path_or_text):
        sc = _Scenario.from_toml(path_or_text)
        sc.set("duration", _DURATION)
        return sc
_pkm.Scenario = _ShortScenario
_simulate = _pkm.simulate
def _short_simulate(scenario, controllers=None, duration=None, out=None):
    d = _DURATION if duration is None else min(duration, _DURATION)
    return _simulate(scenario, controllers=controllers, duration=d, out=out)
_pkm.simulate = _short_simulate
del _pkm
'''


def markdown_files():
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def python_blocks():
    """(file, line, text) of every ```python block."""
    out = []
    for path in markdown_files():
        rel = path.relative_to(REPO).as_posix()
        lines = path.read_text(encoding="utf-8").splitlines()
        i = 0
        while i < len(lines):
            s = lines[i].strip()
            if s.startswith("```"):
                lang = s[3:].strip()
                start = i + 1
                j = i + 1
                while j < len(lines) and not lines[j].strip().startswith("```"):
                    j += 1
                if lang == "python":
                    out.append((rel, start, "\n".join(lines[i + 1 : j]) + "\n"))
                i = j + 1
            else:
                i += 1
    return out


BLOCKS = python_blocks()


def shortened_study(text):
    """A study's text with ``duration = DURATION`` and its windows within it."""
    out, top, done = [], True, False
    for line in text.splitlines():
        s = line.lstrip()
        if s.startswith("[") and top:
            if not done:
                out.append(f"duration = {DURATION}")
                done = True
            top = False
        if top:
            key = re.split(r"[\s=]", s, maxsplit=1)[0]
            if key == "duration":
                own = float(s.split("=", 1)[1].split("#")[0])
                out.append(f"duration = {min(own, DURATION)}")  # a shorter study keeps its own
                done = True
                continue
            if key in ("window", "steady_window"):
                start = 0.0 if key == "window" else DURATION / 2
                out.append(f"{key} = [{start}, {DURATION}]")
                continue
        out.append(line)
    if not done:
        out.insert(0, f"duration = {DURATION}")
    return "\n".join(out) + "\n"


@pytest.fixture()
def clone_root(tmp_path):
    for sub in ("scenarios", "examples"):
        (tmp_path / sub).symlink_to(REPO / sub)
    # the command line where a clone has it after a build (the tests' binary stands for both)
    import os

    pkm_bin = pathlib.Path(os.environ.get("PKM_BIN", REPO / "target" / "debug" / "pkm")).resolve()
    for profile in ("debug", "release"):
        (tmp_path / "target" / profile).mkdir(parents=True)
        (tmp_path / "target" / profile / "pkm").symlink_to(pkm_bin)
    studies = tmp_path / "studies"
    studies.mkdir()
    for p in sorted((REPO / "studies").glob("*.toml")):
        (studies / p.name).write_text(shortened_study(p.read_text(encoding="utf-8")), encoding="utf-8")
    return tmp_path


def test_blocks_were_found():
    files = {f for f, _, _ in BLOCKS}
    assert "README.md" in files and "docs/python.md" in files, files
    assert len(BLOCKS) >= 4, BLOCKS


def test_skipped_entries_name_blocks():
    firsts = {text.splitlines()[0] for _, _, text in BLOCKS}
    stale = [k for k in SKIPPED if k not in firsts]
    assert not stale, f"SKIPPED names blocks that are no longer in the docs: {stale}"


@pytest.mark.parametrize("file,line,text", BLOCKS, ids=[f"{f}:{n}" for f, n, _ in BLOCKS])
def test_documented_python_block_runs(file, line, text, clone_root):
    first = text.splitlines()[0]
    if first in SKIPPED:
        pytest.skip(SKIPPED[first])
    script = clone_root / "block.py"
    script.write_text(PRELUDE + "\n" + text, encoding="utf-8")
    p = subprocess.run(
        [sys.executable, str(script)],
        cwd=clone_root,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, (
        f"{file}:{line}: the block fails as a script (exit {p.returncode})\n"
        f"--- stdout ---\n{p.stdout[-3000:]}\n--- stderr ---\n{p.stderr[-5000:]}"
    )


def test_the_stubs_list_every_builtin_scenario(pkm_cli):
    """The ``Literal`` of ``Scenario.builtin`` in the type stubs names the built-in scenarios,
    all of them (``pkm scenario list``)."""
    code, out, err = pkm_cli("scenario", "list")
    assert code == 0, err
    names = {line.split()[0] for line in out.splitlines() if line.strip()}
    assert {"paper-s1", "paper-s2", "pick-and-place", "excitation"} <= names, out
    stubs = (REPO / "crates/pkm-py/python/pkm/__init__.pyi").read_text(encoding="utf-8")
    cls = stubs[stubs.index("class Scenario") :]
    m = re.search(r"def builtin\(name: Literal\[([^\]]*)\]", cls)
    assert m, "Scenario.builtin has no Literal of names in __init__.pyi"
    listed = set(re.findall(r'"([^"]+)"', m.group(1)))
    assert listed == names, f"__init__.pyi lists {sorted(listed)}; pkm scenario list: {sorted(names)}"
    for name in names:
        pkm_scenario = __import__("pkm").Scenario.builtin(name)
        assert pkm_scenario.name, name
