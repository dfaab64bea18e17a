"""Tests for the Makefile chain (Makefile `chain`, mk/run.mk, mk/config_stamps.py).

The mechanics (what runs, in which order, what a change makes stale, -j2) are
checked with a stand-in `viewsel` that only writes the files each stage would;
the real stages are checked by comparing the chain's artifacts with run-all's.
"""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable

FAKE_VIEWSEL = r'''
import json, sys, time
from pathlib import Path

LOG = Path(__file__).with_name("calls.log")
stage, target = sys.argv[1], Path(sys.argv[2])
t0 = time.time()
if stage == "summarize":
    with open(LOG, "a") as f:
        f.write(f"summarize - {t0:.3f} {t0:.3f} {' '.join(sys.argv[3:])}\n")
    raise SystemExit(0)
time.sleep(SLEEP)
out = {"extract-bim": None, "plan": None, "sample-poses": "poses.npz", "filter": "candidates.npz",
       "optimize": "pareto.json", "visibility": "selection.json", "allocate": "assignment.json",
       "simulate": "sim/simulation.json"}[stage]
if stage == "extract-bim":
    run = Path(sys.argv[sys.argv.index("--out") + 1])
    (run / "bim").mkdir(parents=True, exist_ok=True)
    (run / "bim" / "scene.json").write_text("{}")
    name = "-"
elif stage == "plan":
    for op in ("01_pick_T1", "02_place_T1", "03_pick_T2", "04_place_T2"):
        (target / "ops" / op).mkdir(parents=True, exist_ok=True)
        (target / "ops" / op / "op.json").write_text("{}")
        (target / "ops" / op / "trajectory.npz").write_text("x")
        (target / "ops" / op / "env_ogm.npz").write_text("x")
    (target / "ops" / "plan.manifest.json").write_text("{}")
    name = "-"
else:
    (target / out).parent.mkdir(parents=True, exist_ok=True)
    (target / out).write_text("x")
    name = target.name
with open(LOG, "a") as f:
    f.write(f"{stage} {name} {t0:.3f} {time.time():.3f} {' '.join(sys.argv[3:])}\n")
'''

OP_NAMES = ("01_pick_T1", "02_place_T1", "03_pick_T2", "04_place_T2")


@pytest.fixture
def fake_env(tmp_path):
    """A config, its BIM file, a stand-in viewsel and a run folder."""
    bim = tmp_path / "scene.yaml"
    bim.write_text("objects: []\n")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"bim": "scene.yaml", "optimize": {"generations": 5}}))
    tool = tmp_path / "bin" / "viewsel"
    tool.parent.mkdir()
    tool.write_text(f"#!{PY}\nSLEEP = 0.0\n" + FAKE_VIEWSEL)
    tool.chmod(tool.stat().st_mode | stat.S_IEXEC)
    return {"cfg": cfg, "bim": bim, "tool": tool, "run": tmp_path / "run", "log": tool.with_name("calls.log")}


def _chain(env, *targets, jobs=1):
    """The Makefile's `chain` steps for the stand-in: stamps, then mk/run.mk's plan and ops passes."""
    subprocess.run([PY, "mk/config_stamps.py", str(env["cfg"]), str(env["run"] / ".make")], cwd=REPO, check=True)
    for t in targets or ("plan", "ops"):
        subprocess.run(["make", "--no-print-directory", f"-j{jobs}", "-f", "mk/run.mk", t, f"CONFIG={env['cfg']}",
                        f"RUN_DIR={env['run']}", f"VIEWSEL={env['tool']}"], cwd=REPO, check=True,
                       capture_output=True, text=True)


def _calls(env) -> list[tuple[str, str]]:
    if not env["log"].exists():
        return []
    rows = [line.split() for line in env["log"].read_text().splitlines()]
    env["log"].unlink()
    return [(r[0], r[1]) for r in rows]


@pytest.mark.slow
def test_chain_runs_every_stage_once_in_dependency_order(fake_env):
    _chain(fake_env)
    calls = _calls(fake_env)
    assert calls[:2] == [("extract-bim", "-"), ("plan", "-")]
    per_op = ["sample-poses", "filter", "optimize", "visibility", "allocate", "simulate"]
    assert sorted(calls[2:]) == sorted((s, op) for op in OP_NAMES for s in per_op)
    for op in OP_NAMES:
        mine = [s for s, o in calls if o == op]
        assert mine == per_op
    allocs = [o for s, o in calls if s == "allocate"]
    assert allocs == list(OP_NAMES)
    _chain(fake_env)
    assert _calls(fake_env) == []  # nothing is stale


@pytest.mark.slow
def test_changed_section_reruns_that_stage_and_what_follows(fake_env):
    _chain(fake_env)
    _calls(fake_env)
    fake_env["cfg"].write_text(yaml.safe_dump({"bim": "scene.yaml", "optimize": {"generations": 9}}))
    _chain(fake_env)
    calls = _calls(fake_env)
    assert {s for s, _ in calls} == {"optimize", "visibility", "allocate", "simulate"}
    assert len(calls) == 4 * len(OP_NAMES)

    # a new selection for op 2 re-allocates (and re-simulates) op 2 and every op after it (their robots start elsewhere)
    sel = fake_env["run"] / "ops" / "02_place_T1" / "selection.json"
    os.utime(sel, None)
    _chain(fake_env)
    calls = _calls(fake_env)
    assert [c for c in calls if c[0] == "allocate"] == [("allocate", op) for op in OP_NAMES[1:]]
    assert sorted(c for c in calls if c[0] == "simulate") == [("simulate", op) for op in OP_NAMES[1:]]

    # a changed BIM re-runs everything
    fake_env["bim"].write_text("objects: [] # changed\n")
    _chain(fake_env)
    assert len(_calls(fake_env)) == 2 + 6 * len(OP_NAMES)

    # with simulate.enabled false the chain ends at allocate
    fake_env["cfg"].write_text(yaml.safe_dump({"bim": "scene.yaml", "optimize": {"generations": 9},
                                               "simulate": {"enabled": False}}))
    (fake_env["run"] / "ops" / "01_pick_T1" / "sim" / "simulation.json").unlink()
    _chain(fake_env)
    assert all(s != "simulate" for s, _ in _calls(fake_env))


@pytest.mark.slow
def test_j2_runs_independent_ops_side_by_side(fake_env):
    fake_env["tool"].write_text(f"#!{PY}\nSLEEP = 0.4\n" + FAKE_VIEWSEL)
    _chain(fake_env, jobs=2)
    rows = [line.split() for line in fake_env["log"].read_text().splitlines()]
    spans = [(r[0], r[1], float(r[2]), float(r[3])) for r in rows if r[1] != "-"]
    overlap = any(a[1] != b[1] and a[2] < b[3] and b[2] < a[3] for a in spans for b in spans)
    assert overlap
    # allocate still runs op after op
    allocs = sorted((s for s in spans if s[0] == "allocate"), key=lambda s: s[2])
    assert [s[1] for s in allocs] == list(OP_NAMES)
    assert all(a[3] <= b[2] + 1e-3 for a, b in zip(allocs, allocs[1:]))


@pytest.mark.slow
def test_make_j2_run_shares_the_jobserver_and_set_reaches_every_command(fake_env):
    # the top Makefile's chain (what `make -j2 run` runs after set-up), with BIN holding the stand-in
    fake_env["tool"].write_text(f"#!{PY}\nSLEEP = 0.4\n" + FAKE_VIEWSEL)
    python = fake_env["tool"].with_name("python")
    python.write_text(f"#!/bin/sh\nexec {PY} \"$@\"\n")
    python.chmod(0o755)
    res = subprocess.run(["make", "--no-print-directory", "-j2", "chain", f"CONFIG={fake_env['cfg']}",
                          f"RUN_DIR={fake_env['run']}", f"BIN={python.parent}",
                          "SET=optimize.generations=7 visibility.epsilon=0.2"], cwd=REPO, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    assert "jobserver unavailable" not in res.stdout + res.stderr
    rows = [line.split() for line in fake_env["log"].read_text().splitlines()]
    spans = [(r[0], r[1], float(r[2]), float(r[3])) for r in rows if r[1] != "-"]
    assert any(a[1] != b[1] and a[2] < b[3] and b[2] < a[3] for a in spans for b in spans)  # two ops at once
    assert len(rows) == 2 + 6 * len(OP_NAMES) + 1  # extract-bim, plan, every op's stages, summarize
    for r in rows:
        args = " ".join(r[4:])
        assert "--set optimize.generations=7 --set visibility.epsilon=0.2" in args, r
    stamp = json.loads((fake_env["run"] / ".make" / "optimize.json").read_text())
    assert stamp["optimize"]["generations"] == 7


def test_config_stamps_change_only_with_their_section(fake_env):
    stamps = fake_env["run"] / ".make"
    subprocess.run([PY, "mk/config_stamps.py", str(fake_env["cfg"]), str(stamps)], cwd=REPO, check=True)
    before = {p.name: p.stat().st_mtime_ns for p in stamps.iterdir()}
    assert {"extract-bim.json", "plan.json", "allocate.json", "vars.mk"} <= set(before)
    assert f"BIM_FILE := {fake_env['bim'].as_posix()}" in (stamps / "vars.mk").read_text()
    fake_env["cfg"].write_text(yaml.safe_dump({"bim": "scene.yaml", "optimize": {"generations": 5},
                                               "filter": {"c_single": 0.3}}))
    subprocess.run([PY, "mk/config_stamps.py", str(fake_env["cfg"]), str(stamps)], cwd=REPO, check=True)
    after = {p.name: p.stat().st_mtime_ns for p in stamps.iterdir()}
    changed = {n for n in before if before[n] != after[n]}
    assert changed == {"filter.json"}
    assert json.loads((stamps / "filter.json").read_text())["filter"]["c_single"] == 0.3


def test_config_stamps_reject_a_missing_bim(tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("bim: nowhere.yaml\n")
    res = subprocess.run([PY, "mk/config_stamps.py", str(cfg), str(tmp_path / "s")], cwd=REPO,
                         capture_output=True, text=True)
    assert res.returncode == 2 and "nowhere.yaml not found" in res.stderr


# --------------------------------------------------------------------------- the real stages


def test_chain_and_run_all_give_identical_artifacts(tmp_path, small_run):
    cfg, in_process = small_run.config, small_run.run_dir  # the small scene through run-all (conftest)
    chain = tmp_path / "chain"
    bin_dir = Path(PY).parent
    res = subprocess.run(["make", "--no-print-directory", "-j2", "chain", f"CONFIG={cfg}", f"RUN_DIR={chain}",
                          f"BIN={bin_dir}"], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "Table 3" in res.stdout
    # the two run folders lie in different places: compare what does not depend on that (test_golden)
    from test_golden import artifact_hashes

    a, b = artifact_hashes(chain), artifact_hashes(in_process)
    assert sorted(a) == sorted(b)
    assert "ops/02_place_T1/assignment.json" in a and "summary.md" in a
    different = [k for k in a if a[k] != b[k]]
    assert different == []

    # the chain again: nothing is stale, no stage runs
    res = subprocess.run(["make", "--no-print-directory", "chain", f"CONFIG={cfg}", f"RUN_DIR={chain}",
                          f"BIN={bin_dir}"], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0 and "viewsel sample-poses" not in res.stdout and "viewsel plan" not in res.stdout
    assert "viewsel allocate" not in res.stdout
