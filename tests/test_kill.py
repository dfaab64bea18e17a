"""SIGKILL at a file rename: whatever moment a run is killed, every file left is whole, and `run-all` run again
finishes the run with the same files as a run never killed (the golden test's canonical hashes: measured times
and where the run lies left out). The kill comes from a wrapper around ``os.replace`` in the child process (every
file viewsel writes lands by one), at renames drawn with a fixed seed. Each run is a process of its own, forked
from one that imported viewsel once (``Runs``), so the seven runs do not import its libraries seven times."""

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from synthetic import make_small_config
from test_golden import artifact_hashes

pytestmark = pytest.mark.slow  # run-all processes of the small scene, killed and resumed

FORKER = """
import json, os, signal, sys
# viewsel and the libraries of its stages, imported once here; each run is a child forked from this process, so
# it starts with them loaded (no threads but OpenBLAS's, which survives a fork, are running yet: numba's start
# in the child, at its first compiled kernel)
from viewsel.cli.main import main
from viewsel.stages import allocate, extract_bim, filter, optimize, plan, sample_poses, summarize, visibility
from viewsel.report import pictures
from viewsel.io.open3d_lib import import_open3d
import_open3d()
real = os.replace
for line in sys.stdin:
    job = json.loads(line)
    pid = os.fork()
    if pid == 0:
        log = os.open(job["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(log, 1)
        os.dup2(log, 2)
        count = [0]
        def replace(*a, **k):
            real(*a, **k)
            count[0] += 1
            if count[0] == job["kill_at"]:
                os.kill(os.getpid(), signal.SIGKILL)
        os.replace = replace
        sys.argv = ["viewsel", *job["argv"]]
        code = 0
        try:
            main()
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        sys.stdout.flush()
        sys.stderr.flush()
        with open(job["renames"], "w") as f:
            f.write(str(count[0]))
        os._exit(code)
    status = os.waitpid(pid, 0)[1]
    rc = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
    print(json.dumps({"returncode": rc}), flush=True)
"""
"""Runs `viewsel run-all` again and again, each run a child forked from one process that imported viewsel once.
A child counts the file renames it makes (every file viewsel writes lands by one, ``os.replace``) and SIGKILLs
itself at the ``kill_at``-th; its output goes to a log file."""


class Runs:
    def __init__(self, tmp_path: Path):
        self.tmp = tmp_path
        self.proc = subprocess.Popen([sys.executable, "-c", FORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)

    def run_all(self, config: Path, run_dir: Path, kill_at: int) -> SimpleNamespace:
        """run-all on ``run_dir``, killed at rename ``kill_at`` (0: never): its exit status (-9 when killed),
        its output and how many renames it made."""
        log, renames = self.tmp / f"{run_dir.name}.log", self.tmp / f"{run_dir.name}.renames"
        job = {"argv": ["run-all", str(config), "--out", str(run_dir)], "kill_at": kill_at, "log": str(log),
               "renames": str(renames)}
        self.proc.stdin.write(json.dumps(job) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], 600)
        assert ready, f"run-all did not finish in 600 s: {log.read_text()[-2000:] if log.exists() else ''}"
        line = self.proc.stdout.readline()
        assert line, f"the forking process ended: {self.proc.stderr.read()[-3000:]}"
        rc = json.loads(line)["returncode"]
        out = log.read_text() if log.exists() else ""
        return SimpleNamespace(returncode=rc, output=out,
                               renames=int(renames.read_text()) if renames.exists() else None)

    def close(self) -> None:
        """End the forking process; after a failure, with whatever child it still waits for (its process group)."""
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=60)


def _whole(run_dir: Path) -> None:
    """Every JSON and npz file of the run reads."""
    for p in run_dir.rglob("*"):
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                [z[k] for k in z.files]


def test_a_run_killed_at_any_rename_resumes_to_the_same_files(tmp_path):
    # the report's pictures too: a kill while summarize lands them is one of the moments drawn
    config = make_small_config(tmp_path, {"simulate": {"enabled": False}, "summarize": {"pictures": True}})
    runs = Runs(tmp_path)
    try:
        res = runs.run_all(config, tmp_path / "reference", 0)
        assert res.returncode == 0, res.output[-3000:]
        total = res.renames
        want = artifact_hashes(tmp_path / "reference")
        rng = np.random.default_rng(14)
        for k in sorted(rng.choice(np.arange(1, total), size=3, replace=False)):
            run_dir = tmp_path / f"killed_{k}"
            res = runs.run_all(config, run_dir, int(k))
            assert res.returncode == -9, (k, res.returncode, res.output[-2000:])
            assert res.renames is None  # killed at the rename, before it could say how many it made
            _whole(run_dir)
            assert artifact_hashes(run_dir) != want, k  # the kill left the run unfinished
            res = runs.run_all(config, run_dir, 0)  # resumed, not killed
            assert res.returncode == 0, (k, res.output[-2000:])
            assert not [p for p in run_dir.rglob("*") if ".staging." in p.name or p.name.endswith(".tmp")]
            assert artifact_hashes(run_dir) == want, k
    finally:
        runs.close()
