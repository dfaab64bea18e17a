"""Ops side by side: run-all on a local process pool and on a Dask cluster gives the serial run's files; Ctrl-C
stops the workers and leaves only whole files; a killed command leaves no worker; bad flags are one line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import interruptible
from synthetic import make_small_config
from test_golden import artifact_hashes

REPO = Path(__file__).resolve().parents[1]


def _viewsel(*args, env=None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, timeout=900, env=env, **kw)


def _same_files(a: Path, b: Path) -> None:
    ha, hb = artifact_hashes(a), artifact_hashes(b)
    assert sorted(ha) == sorted(hb), set(ha) ^ set(hb)
    changed = [k for k in ha if ha[k] != hb[k]]
    assert changed == [], changed[:10]


def test_run_all_with_two_jobs_writes_the_serial_runs_files(small_run, tmp_path):
    res = _viewsel("run-all", small_run.config, "--out", tmp_path / "run", "--jobs", "2")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "ops on a local pool of 2 processes" in res.stderr
    assert "01_pick_T1: sample-poses" in res.stderr and "02_place_T1: simulate" in res.stderr
    _same_files(small_run.run_dir, tmp_path / "run")  # simulate rendered inside a pool worker too


def test_run_all_on_a_dask_cluster_writes_the_serial_runs_files(small_run, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        res = _viewsel("run-all", small_run.config, "--out", tmp_path / "run", "--executor", "dask",
                       "--scheduler", cluster.scheduler_address, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"ops on a Dask cluster at {cluster.scheduler_address}" in res.stderr
    _same_files(small_run.run_dir, tmp_path / "run")


@pytest.mark.slow
def test_ctrl_c_stops_the_pool_and_leaves_only_whole_files(tmp_path):
    config = make_small_config(tmp_path, {"simulate": {"enabled": False}})
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", "from viewsel.cli.main import main; main()", "run-all",
                             str(config), "--out", str(run_dir), "--jobs", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=interruptible)
    deadline = time.time() + 300
    while not (run_dir / "ops" / "01_pick_T1" / "poses.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group gets it
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err[-3000:])
    assert err.strip().splitlines()[-1].startswith("interrupted: finished files are kept"), err[-2000:]
    assert _group_gone(proc.pid), _group(proc.pid)  # no worker outlived the command
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp") or ".staging." in p.name]
    for p in run_dir.rglob("*.json"):
        json.loads(p.read_text())
    assert not (run_dir / "summary.json").exists()
    res = _viewsel("run-all", config, "--out", run_dir, "--jobs", "2")  # resumed
    assert res.returncode == 0, res.stderr[-3000:]
    assert "extract-bim: up to date, skipped" in res.stderr and "plan: up to date, skipped" in res.stderr


def _group(pgid: int) -> list[str]:
    """The live processes of a process group: "pid state command"."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                out.append(f"{stat.parent.name} {fields[0]} {(stat.parent / 'cmdline').read_bytes()[:120]!r}")
        except (OSError, IndexError, ValueError):
            pass
    return out


def _group_gone(pgid: int, seconds: float = 15) -> bool:
    deadline = time.time() + seconds
    while _group(pgid) and time.time() < deadline:
        time.sleep(0.1)
    return not _group(pgid)


KILLED_PARENT = """
import sys, time
from viewsel.run.executor import LocalExecutor
if __name__ == "__main__":
    ex = LocalExecutor(2)
    futs = [ex.submit(time.sleep, 120) for _ in range(2)]
    time.sleep(3)
    print(" ".join(str(p) for p in ex._pool._processes), flush=True)
    time.sleep(120)
"""


@pytest.mark.slow
def test_pool_workers_die_with_a_killed_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(KILLED_PARENT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(pids) == 2
    proc.kill()  # SIGKILL: no clean-up runs in the parent
    proc.wait()
    deadline = time.time() + 10
    alive = pids
    while alive and time.time() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists() and
                 "Z" not in Path(f"/proc/{p}/stat").read_text().split(")")[-1].split()[0]]
        time.sleep(0.1)
    assert alive == []


def test_inline_executor_runs_in_submission_order_and_keeps_errors():
    from viewsel.run.executor import InlineExecutor, for_each, make_executor

    seen = []
    ex = make_executor("local", jobs=1)
    assert isinstance(ex, InlineExecutor) and ex.slots == 1
    for_each(ex, [(i, pow, (2, i)) for i in range(5)], lambda i, r: seen.append((i, r)))
    assert seen == [(i, 2 ** i) for i in range(5)]
    fut = ex.submit(int, "x")
    with pytest.raises(ValueError):
        fut.result()


def test_run_ops_keeps_an_ops_order_and_allocate_after_the_previous_ops():
    """The schedule on a pool of two: an op's groups in order, allocate after the previous op's allocate."""
    from viewsel.run import runner as run_all
    from viewsel.run.registry import OP_STAGES

    groups = run_all._groups(list(OP_STAGES))
    assert [[s.name for s in g] for g, _ in groups] == [["sample-poses", "filter", "optimize", "visibility"],
                                                        ["allocate"], ["adapt", "simulate"]]
    assert [chained for _, chained in groups] == [False, True, False]


@pytest.mark.parametrize("args, line", [
    (["--executor", "spark"], "--executor spark: unknown; choose one of local, dask"),
    (["--executor", "dask"], "--executor dask needs --scheduler ADDRESS"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler is for --executor dask"),
    (["--jobs", "0"], "--jobs 0: must be 1 or more"),
    (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:9"], "--scheduler tcp://127.0.0.1:9: no Dask scheduler "
                                                                 "answered"),
])
def test_bad_executor_flags_are_one_line(tmp_path, args, line):
    config = make_small_config(tmp_path)
    res = _viewsel("run-all", config, "--out", tmp_path / "run", *args)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [res.stderr.strip()] and res.stderr.startswith(f"error: {line}"), \
        res.stderr
    assert not (tmp_path / "run" / "bim").exists()  # nothing ran


def test_viewsel_jobs_must_be_a_number(tmp_path):
    config = make_small_config(tmp_path)
    res = _viewsel("run-all", config, "--out", tmp_path / "run", env={**os.environ, "VIEWSEL_JOBS": "two"})
    assert res.returncode == 2 and "VIEWSEL_JOBS='two': not a whole number" in res.stderr, res.stderr
