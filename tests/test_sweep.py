"""`viewsel sweep`: a 2 x 2 grid with 2 seeds on the small scene, locally and on a Dask cluster; a point that
cannot run is a row with its error; bad grids are one line."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from synthetic import make_small_config

GRID = ["--grid", "visibility.epsilon=0.05,0.15", "--grid", "filter.c_single=0.5,0.6", "--seeds", "2"]
pytestmark = [pytest.mark.xdist_group("sweep"), pytest.mark.slow]  # sweeps of the small scene


def _viewsel(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, timeout=1200, cwd=cwd)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    config = make_small_config(tmp, {"simulate": {"enabled": False}})
    out = tmp / "out"
    res = _viewsel("sweep", config, *GRID, "--out", out, "--jobs", "2", "--json")
    assert res.returncode == 0, res.stderr[-3000:]
    return config, out, json.loads(res.stdout)


def test_a_sweep_runs_every_point_and_plans_once(local_sweep):
    config, out, doc = local_sweep
    points = json.loads((out / "sweep.json").read_text())["points"]
    assert len(points) == 8 and len({p["name"] for p in points}) == 8
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 16 and {r["op"] for r in rows} == {"01_pick_T1", "02_place_T1"}  # 8 points x 2 ops
    assert all(r["error"] == "" and float(r["coverage"]) > 0.9 for r in rows)
    ran = doc["ran"]
    assert sum("extract-bim" in v for v in ran.values()) == 1 and sum("plan" in v for v in ran.values()) == 1
    # the other points took the planned files (hard links), fresh under their own configs
    first = sorted(ran)[0]
    for name in ran:
        a = out / "points" / first / "ops" / "02_place_T1" / "trajectory.npz"
        b = out / "points" / name / "ops" / "02_place_T1" / "trajectory.npz"
        assert os.stat(a).st_ino == os.stat(b).st_ino
    key = lambda r: (r["visibility.epsilon"], r["filter.c_single"], r["op"])
    by_seed = {s: {key(r): r for r in rows if r["seed"] == s} for s in ("0", "1")}
    # the seed reaches the selection: some metric differs between the two seeds
    assert any(by_seed["0"][k]["d_envelope_v1"] != by_seed["1"][k]["d_envelope_v1"] for k in by_seed["0"])
    # epsilon is read by visibility alone: a pick op's cameras are the same for both values
    for r in rows:
        if r["kind"] == "pick" and r["visibility.epsilon"] == "0.05":
            twin = next(q for q in rows if q["kind"] == "pick" and q["visibility.epsilon"] == "0.15"
                        and q["seed"] == r["seed"] and q["filter.c_single"] == r["filter.c_single"])
            assert twin["d_envelope_v1"] == r["d_envelope_v1"] and twin["coverage"] == r["coverage"]


def test_the_sweeps_table_parquet_markdown_and_pictures(local_sweep):
    import pyarrow.parquet as pq

    _, out, _ = local_sweep
    rows = _rows(out / "sweep.csv")
    table = pq.read_table(out / "sweep.parquet").to_pylist()
    assert len(table) == len(rows)
    for r, t in zip(rows, table):
        assert t["point"] == r["point"] and t["seed"] == int(r["seed"])
        assert t["visibility.epsilon"] == float(r["visibility.epsilon"])
        assert t["coverage"] == pytest.approx(float(r["coverage"]), abs=0)
    md = (out / "sweep.md").read_text()
    assert "mean ± standard deviation over 2 seed(s)" in md and md.count("| 02_place_T1 | 2 |") == 4
    for metric in ("coverage", "d_envelope", "d_object", "avg_visibility"):
        for key in ("visibility.epsilon", "filter.c_single"):
            for ext in (".png", ".svg"):
                assert (out / "plots" / f"{metric}_vs_{key}{ext}").stat().st_size > 1000


def test_running_a_sweep_again_runs_nothing(local_sweep):
    config, out, _ = local_sweep
    before = (out / "sweep.csv").read_bytes()
    res = _viewsel("sweep", config, *GRID, "--out", out, "--jobs", "2", "--json")
    assert res.returncode == 0, res.stderr[-3000:]
    assert all(v == [] for v in json.loads(res.stdout)["ran"].values())
    assert (out / "sweep.csv").read_bytes() == before


def test_the_same_sweep_on_a_dask_cluster_gives_the_same_metrics(local_sweep, tmp_path):
    from distributed import LocalCluster

    config, out, _ = local_sweep
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        res = _viewsel("sweep", config, *GRID, "--out", tmp_path / "dask", "--executor", "dask",
                       "--scheduler", cluster.scheduler_address)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "points on a Dask cluster" in res.stderr
    assert _rows(tmp_path / "dask" / "sweep.csv") == _rows(out / "sweep.csv")


def test_a_point_that_cannot_run_is_a_row_with_its_error(tmp_path):
    config = make_small_config(tmp_path, {"simulate": {"enabled": False}})
    # no TurtleBot camera reaches 1.5 m (sample-poses fails after plan); epsilon -1 is no config at all
    res = _viewsel("sweep", config, "--grid", "sample_poses.min_camera_height=1.5", "--grid",
                   "visibility.epsilon=-1,0.1", "--out", tmp_path / "out", "--jobs", "1")
    assert res.returncode == 0, res.stderr[-3000:]
    rows = {r["visibility.epsilon"]: r for r in _rows(tmp_path / "out" / "sweep.csv")}
    assert set(rows) == {"-1", "0.1"}
    assert "visibility.epsilon" in rows["-1"]["error"] and rows["-1"]["coverage"] == ""
    assert "01_pick_T1: sample-poses" in rows["0.1"]["error"] and "min_camera_height" in rows["0.1"]["error"]
    assert "## Failed points" in (tmp_path / "out" / "sweep.md").read_text()
    assert "2 failed" in res.stdout


@pytest.mark.parametrize("args, line", [
    (["--grid", "nope.key=1,2"], "--grid nope.key: no such config key"),
    (["--grid", "visibility.epsilon"], "expected KEY=V1,V2,..."),
    (["--grid", "visibility.epsilon=0.1,,0.2"], "an empty value"),
    (["--grid", "visibility.epsilon=0.1,0.1"], "a value is repeated"),
    ([], "nothing to sweep"),
    (["--seeds", "0"], "--seeds 0: must be 1 or more"),
])
def test_a_bad_grid_is_one_line(tmp_path, cli_runner, cli_app, args, line):
    config = make_small_config(tmp_path)
    res = cli_runner.invoke(cli_app, ["sweep", str(config), *args, "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert line in res.output and "Traceback" not in res.output
    assert not (tmp_path / "out" / "points").exists()
