"""Fuzzing: every artifact a stage reads, the run config and the YAML scene, mutated by hypothesis (values of
another type, NaN and infinities, shapes and dtypes changed, keys dropped, files truncated or replaced by noise),
and the stage that reads it run through the CLI. Each run either succeeds (exit 0) or ends in one line
``error: ...`` with exit code 2 and no traceback, leaving every other file of the run as it was; exit code 1 (an
internal error) or a traceback fails the test. Derandomised, so CI draws the same cases every time."""

import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from synthetic import make_small_config

FUZZ = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                phases=[Phase.explicit, Phase.generate],  # no shrinking: a failing case's draws are few already
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

ODD_VALUES = [None, "x", "", -1, 0, 10**12, -1e-9, 1e308, math.nan, math.inf, -math.inf, True, [], {}, [1, 2, 3],
              [[math.nan, 0.0, 1.0]], {"a": 1}]
"""What a JSON or YAML value is replaced by."""


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _check(res, before: dict, after: dict, mutated: str) -> None:
    """Success, or one clean line with exit 2 and nothing but the mutated file as it was."""
    assert "Traceback" not in res.output, res.output
    if res.exit_code == 0:
        return
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2, (res.exit_code, res.output[-3000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    before = {k: v for k, v in before.items() if k != mutated}
    after = {k: v for k, v in after.items() if k != mutated}
    assert after == before, sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


# --------------------------------------------------------------------------- mutations


def _json_paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:4]):
            yield from _json_paths(v, prefix + (i,))


def _set_at(obj, path, value, delete=False):
    if not path:
        return value
    node = obj
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return obj


def _mutate_tree(data, obj):
    """A JSON/YAML document with one value replaced, or one key or item dropped."""
    paths = list(_json_paths(obj))
    path = data.draw(st.sampled_from(paths), label="path")
    if path and data.draw(st.booleans(), label="drop"):
        return _set_at(obj, path, None, delete=True)
    return _set_at(obj, path, data.draw(st.sampled_from(ODD_VALUES), label="value"))


def _mutate_bytes(data, raw: bytes) -> bytes:
    how = data.draw(st.sampled_from(["truncate", "noise", "empty", "flip"]), label="bytes")
    if how == "truncate":
        return raw[: data.draw(st.integers(0, max(0, len(raw) - 1)), label="cut")]
    if how == "noise":
        return bytes(np.random.default_rng(data.draw(st.integers(0, 99), label="seed")).integers(0, 256, 600,
                                                                                                 dtype=np.uint8))
    if how == "empty":
        return b""
    i = data.draw(st.integers(0, max(0, len(raw) - 1)), label="at")
    return raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:] if raw else raw


def _mutate_array(data, a: np.ndarray) -> np.ndarray:
    ops = ["flat", "empty", "extra_axis", "str", "bool", "scalar", "object"] if a.ndim else ["flat", "str", "object"]
    if a.dtype.kind == "f":
        ops += ["nan", "inf"]
    if a.ndim >= 2:
        ops += ["transpose", "drop_column"]
    op = data.draw(st.sampled_from(ops), label="array")
    if op == "nan" or op == "inf":
        b = a.copy()
        if b.size:
            b.flat[data.draw(st.integers(0, b.size - 1), label="index")] = np.nan if op == "nan" else np.inf
        return b
    if op == "flat":
        return a.reshape(-1)
    if op == "empty":
        return a[:0]
    if op == "extra_axis":
        return a[..., None]
    if op == "transpose":
        return np.ascontiguousarray(np.swapaxes(a, 0, -1))
    if op == "drop_column":
        return np.ascontiguousarray(a[..., :-1])
    if op == "str":
        return a.astype(str)
    if op == "bool":
        return a.astype(bool)
    if op == "scalar":
        return np.asarray(7)
    return np.array([{"pickled": 1}], dtype=object)


def _mutated(data, path: Path) -> bytes:
    raw = path.read_bytes()
    if data.draw(st.integers(0, 3), label="whole file") == 0:
        return _mutate_bytes(data, raw)
    if path.suffix == ".json":
        return json.dumps(_mutate_tree(data, json.loads(raw))).encode()
    if path.suffix in (".yaml", ".yml"):
        return yaml.safe_dump(_mutate_tree(data, yaml.safe_load(raw)), sort_keys=False).encode()
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = data.draw(st.sampled_from(sorted(arrays)), label="key")
    if data.draw(st.integers(0, 4), label="drop key") == 0:
        del arrays[key]
    else:
        arrays[key] = _mutate_array(data, arrays[key])
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


# --------------------------------------------------------------------------- artifacts through the stage that reads them


ARTIFACTS = [
    # (file relative to the run, the command, its target relative to the run)
    ("ops/02_place_T1/op.json", "optimize", "ops/02_place_T1"),
    ("ops/02_place_T1/trajectory.npz", "sample-poses", "ops/02_place_T1"),
    ("ops/02_place_T1/env_ogm.npz", "filter", "ops/02_place_T1"),
    ("ops/02_place_T1/poses.npz", "filter", "ops/02_place_T1"),
    ("ops/02_place_T1/candidates.npz", "optimize", "ops/02_place_T1"),
    ("ops/02_place_T1/pareto.json", "visibility", "ops/02_place_T1"),
    ("ops/02_place_T1/selection.json", "allocate", "ops/02_place_T1"),
    ("ops/01_pick_T1/assignment.json", "allocate", "ops/02_place_T1"),
    ("bim/scene.json", "allocate", "ops/02_place_T1"),
    ("ops/02_place_T1/sim/simulation.json", "summarize", "."),
]


@pytest.fixture(scope="module")
def fuzz_run(small_run, tmp_path_factory):
    """One copy of the small run that every example mutates and puts back."""
    run = tmp_path_factory.mktemp("fuzz") / "run"
    shutil.copytree(small_run.run_dir, run)
    return run


def _restore(run: Path, snapshot: dict[str, bytes]) -> None:
    for p in run.rglob("*"):
        if p.is_file() and p.relative_to(run).as_posix() not in snapshot:
            p.unlink()
    for rel, raw in snapshot.items():
        p = run / rel
        if not p.is_file() or p.read_bytes() != raw:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(raw)


@pytest.mark.parametrize("artifact, command, target", ARTIFACTS, ids=[a[0].split("/")[-1] + "-" + a[1]
                                                                       for a in ARTIFACTS])
@FUZZ
@given(data=st.data())
def test_a_mutated_artifact_through_its_stage(fuzz_run, cli_runner, cli_app, artifact, command, target, data):
    run = fuzz_run
    pristine = _snapshot(run)
    try:
        (run / artifact).write_bytes(_mutated(data, run / artifact))
        before = _snapshot(run)
        res = cli_runner.invoke(cli_app, [command, str(run / target)])
        _check(res, before, _snapshot(run), artifact)
    finally:
        _restore(run, pristine)


# --------------------------------------------------------------------------- the config and the scene through extract-bim


@pytest.fixture(scope="module")
def fuzz_scene(tmp_path_factory):
    """The small scene and config, and a run folder extracted from them (what a failing extract-bim must keep)."""
    from typer.testing import CliRunner

    from viewsel.cli.main import app

    tmp = tmp_path_factory.mktemp("fuzz_scene")
    config = make_small_config(tmp)
    run = tmp / "run"
    res = CliRunner().invoke(app, ["extract-bim", str(tmp / "scene" / "small.yaml"), "--out", str(run), "--config",
                                   str(config)])
    assert res.exit_code == 0, res.output
    return tmp, config, run


@FUZZ
@given(data=st.data())
def test_a_mutated_config_through_extract_bim(fuzz_scene, cli_runner, cli_app, data):
    tmp, config, run = fuzz_scene
    good = config.read_bytes()
    pristine = _snapshot(run)
    bad = tmp / "mutated.yaml"
    try:
        bad.write_bytes(_mutated(data, config))
        res = cli_runner.invoke(cli_app, ["extract-bim", str(tmp / "scene" / "small.yaml"), "--out", str(run),
                                          "--config", str(bad)])
        _check(res, pristine, _snapshot(run), "")
    finally:
        _restore(run, pristine)
        assert config.read_bytes() == good


@FUZZ
@given(data=st.data())
def test_a_mutated_scene_through_extract_bim(fuzz_scene, cli_runner, cli_app, data):
    tmp, config, run = fuzz_scene
    scene = tmp / "scene" / "small.yaml"
    good = scene.read_bytes()
    pristine = _snapshot(run)
    try:
        scene.write_bytes(_mutated(data, scene))
        res = cli_runner.invoke(cli_app, ["extract-bim", str(scene), "--out", str(run), "--config", str(config)])
        _check(res, pristine, _snapshot(run), "")
    finally:
        scene.write_bytes(good)
        _restore(run, pristine)
