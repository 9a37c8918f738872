"""Shared fixtures: the `pkm` command line, to compare the package with it."""

import json
import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]


def _pkm_binary() -> pathlib.Path:
    env = os.environ.get("PKM_BIN")
    if env:
        return pathlib.Path(env)
    for profile in ("debug", "release"):
        p = REPO / "target" / profile / "pkm"
        if p.exists():
            return p
    subprocess.run(["cargo", "build", "-p", "pkm-cli"], cwd=REPO, check=True)
    return REPO / "target" / "debug" / "pkm"


@pytest.fixture(scope="session")
def pkm_cli():
    """Runs the `pkm` command; returns (exit code, stdout, stderr)."""
    exe = _pkm_binary()

    def run(*args):
        p = subprocess.run([str(exe), *args], capture_output=True, text=True)
        return p.returncode, p.stdout, p.stderr

    return run


@pytest.fixture(scope="session")
def pkm_json(pkm_cli):
    """Runs `pkm ... --json` and parses its output."""

    def run(*args):
        code, out, err = pkm_cli(*args, "--json")
        assert code == 0, err
        return json.loads(out)

    return run
