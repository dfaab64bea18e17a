"""SIGKILL at a file rename: whatever moment a run is killed, every file left is whole, and `run-all` run again
finishes the run with the same files as a run never killed (the golden test's canonical hashes: measured times
and where the run lies left out). The kill comes from a wrapper around ``os.replace`` in the child process (every
file viewsel writes lands by one), at renames drawn with a fixed seed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from synthetic import make_small_config
from test_golden import artifact_hashes

pytestmark = pytest.mark.slow  # run-all processes of the small scene, killed and resumed

KILLER = """
import os, signal, sys
n_kill = int(os.environ["VIEWSEL_KILL_AT"])
real = os.replace
count = [0]
def replace(*a, **k):
    real(*a, **k)
    count[0] += 1
    if count[0] == n_kill:
        os.kill(os.getpid(), signal.SIGKILL)
    if n_kill < 0:
        with open(os.environ["VIEWSEL_RENAMES"], "w") as f:
            f.write(str(count[0]))
os.replace = replace
from viewsel.cli.main import main
sys.argv = ["viewsel"] + sys.argv[1:]
main()
"""


def _run_all(config: Path, run_dir: Path, kill_at: int, renames: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "VIEWSEL_KILL_AT": str(kill_at), "VIEWSEL_RENAMES": str(renames)}
    return subprocess.run([sys.executable, "-c", KILLER, "run-all", str(config), "--out", str(run_dir)], env=env,
                          capture_output=True, text=True, timeout=600)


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
    renames = tmp_path / "renames.txt"
    reference = tmp_path / "reference"
    res = _run_all(config, reference, -1, renames)
    assert res.returncode == 0, res.stderr
    total = int(renames.read_text())
    want = artifact_hashes(reference)
    rng = np.random.default_rng(14)
    for k in sorted(rng.choice(np.arange(1, total), size=3, replace=False)):
        run_dir = tmp_path / f"killed_{k}"
        res = _run_all(config, run_dir, int(k), renames)
        assert res.returncode == -9, (k, res.returncode, res.stderr[-2000:])
        _whole(run_dir)
        assert artifact_hashes(run_dir) != want, k  # the kill left the run unfinished
        res = _run_all(config, run_dir, 0, renames)  # resumed, not killed
        assert res.returncode == 0, (k, res.stderr[-2000:])
        assert not [p for p in run_dir.rglob("*") if ".staging." in p.name or p.name.endswith(".tmp")]
        assert artifact_hashes(run_dir) == want, k
