"""pkm.sweep: locally and on a 2-worker Dask LocalCluster, against `pkm sweep` (the same
results.csv apart from the wall-time column), resume, bad specs."""

import csv

import pytest

import pkm

SPEC = """name = "py sweep"
base = "paper-s2"
controllers = ["TSM", "Adaptive TSM"]
duration = 0.1

[monte_carlo]
draws = 5
seed = 11

[[monte_carlo.vary]]
key = "plant.payload.mass"
distribution = "uniform"
low = 0.0
high = 1.0
"""


def without_wall(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    w = rows[0].index("wall_s")
    return [[c for i, c in enumerate(r) if i != w] for r in rows]


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "study.toml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def local(spec_file, tmp_path_factory):
    return pkm.sweep(spec_file, out=tmp_path_factory.mktemp("local") / "out", jobs=2)


def test_local_sweep_is_the_command_lines(local, spec_file, pkm_cli, tmp_path):
    cli_dir = tmp_path / "cli"
    code, _, err = pkm_cli("sweep", str(spec_file), "--out", str(cli_dir), "--quiet")
    assert code == 0, err
    assert without_wall(local.results_csv) == without_wall(cli_dir / "results.csv")
    # 5 draws × 2 controllers, every run completed; the values parsed
    assert len(local) == 10 and local.runs == 10 and local.ran == 10
    assert local.statuses == {"completed": 10}
    assert local.report.is_file()
    masses = local.column("plant.payload.mass")
    assert all(0.0 <= m <= 1.0 for m in masses)
    assert all(isinstance(v, float) and v > 0 for v in local.column("rmse_c_mm"))
    with pytest.raises(KeyError, match="no such column"):
        local.column("nonesuch")


def test_a_second_sweep_into_the_same_directory_resumes(local, spec_file):
    again = pkm.sweep(spec_file, out=local.dir)
    assert again.resumed == 10 and again.ran == 0
    assert without_wall(again.results_csv) == without_wall(local.results_csv)


def test_the_spec_as_text_gives_the_same_study(local, tmp_path):
    r = pkm.sweep(SPEC, out=tmp_path / "text")
    assert without_wall(r.results_csv) == without_wall(local.results_csv)


def test_a_two_worker_dask_cluster_gives_the_local_results(local, spec_file, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            r = pkm.sweep(spec_file, client=client, out=tmp_path / "dask", tasks=3)
    assert r.tasks == 3
    assert without_wall(r.results_csv) == without_wall(local.results_csv)
    assert r.statuses == {"completed": 10}
    # the report and its charts too, byte for byte
    for f in ("report.md", "study.json", "draws-rmse-c-mm.svg"):
        assert (r.dir / f).read_bytes() == (local.dir / f).read_bytes(), f
    with pytest.raises(ValueError, match="tasks"):
        pkm.sweep(spec_file, client=object(), out=tmp_path / "bad", tasks=0)


def test_bad_specs_raise_input_errors_with_the_command_lines_message(tmp_path, pkm_cli):
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace('key = "plant.payload.mass"', 'key = "plant.payload.mas"'))
    with pytest.raises(pkm.InputError) as e:
        pkm.sweep(bad, out=tmp_path / "never")
    code, _, err = pkm_cli("sweep", str(bad), "--out", str(tmp_path / "never2"))
    assert code == 2
    assert str(e.value) in err
    assert "mas" in str(e.value)
    assert not (tmp_path / "never").exists(), "nothing is written for a bad spec"
    with pytest.raises(pkm.InputError, match="not a readable file"):
        pkm.sweep(tmp_path / "missing.toml")
