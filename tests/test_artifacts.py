"""Artifact I/O: schema versions, required keys, atomic and staged writes, manifests, seeding."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from viewsel.config import seeds
from viewsel.io import files
from viewsel.io import staged
from viewsel.run import provenance
from viewsel.io.errors import ViewselError


def test_json_round_trip_adds_schema_version(tmp_path):
    p = files.write_json(tmp_path / "scene.json", "scene", {"objects": [], "x": np.float64(1.5)})
    data = json.loads(p.read_text())
    assert data["schema_version"] == files.SCHEMA_VERSIONS["scene"]
    assert list(data)[0] == "schema_version"
    assert files.read_json(p, "scene", required=("objects",))["x"] == 1.5


def test_json_wrong_version_and_missing_key_are_clear(tmp_path):
    p = tmp_path / "scene.json"
    p.write_text(json.dumps({"schema_version": 999, "objects": []}))
    with pytest.raises(ViewselError, match="schema_version 999"):
        files.read_json(p, "scene")
    p.write_text(json.dumps({"schema_version": files.SCHEMA_VERSIONS["scene"]}))
    with pytest.raises(ViewselError, match="missing key"):
        files.read_json(p, "scene", required=("objects",))
    with pytest.raises(ViewselError, match="not found"):
        files.read_json(tmp_path / "nope.json", "scene")


def test_npz_has_no_pickles_and_checks_keys(tmp_path):
    p = files.write_npz(tmp_path / "poses.npz", "poses", cam2world=np.eye(4)[None], names=np.array(["a", "b"]))
    d = files.read_npz(p, "poses", required=("cam2world",))
    assert d["cam2world"].shape == (1, 4, 4)
    assert d["names"].dtype.kind == "U"
    assert "schema_version" not in d
    with pytest.raises(ViewselError, match="missing array"):
        files.read_npz(p, "poses", required=("base",))
    with pytest.raises(TypeError):
        files.write_npz(tmp_path / "bad.npz", "poses", x=np.array([{}], dtype=object))


def test_npz_same_content_same_bytes(tmp_path):
    a = files.write_npz(tmp_path / "a.npz", "poses", x=np.arange(10.0))
    b = files.write_npz(tmp_path / "b.npz", "poses", x=np.arange(10.0))
    assert a.read_bytes() == b.read_bytes()


def test_staged_outputs_all_or_nothing(tmp_path):
    out = tmp_path / "op"
    out.mkdir()
    (out / "keep.json").write_text("old")
    with pytest.raises(RuntimeError):
        with staged.StagedOutputs(out) as st:
            files.write_json(st / "keep.json", "op", {"new": 1})
            files.write_json(st / "sub" / "other.json", "op", {})
            raise RuntimeError("stage failed half-way")
    assert (out / "keep.json").read_text() == "old"
    assert not (out / "sub").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["op"], "the staging folder must be removed"
    with staged.StagedOutputs(out) as st:
        files.write_json(st / "keep.json", "op", {"new": 1})
        files.write_json(st / "sub" / "other.json", "op", {})
    assert json.loads((out / "keep.json").read_text())["new"] == 1
    assert (out / "sub" / "other.json").exists()


def test_staged_outputs_interrupted_between_two_renames_are_finished_not_mixed(tmp_path, monkeypatch):
    # a kill after the first of three renames (a KeyboardInterrupt here, so the test sees the folder it leaves):
    # the next command's cleanup lands the other two, so the files are all new, never two old and one new
    from viewsel.run.lock import remove_leftovers

    out = tmp_path / "run"
    out.mkdir()
    for name in ("a.json", "b.json", "c.json"):
        (out / name).write_text("old")
    real, calls = os.replace, []

    def replace(src, dst):
        if Path(dst).parent == out:  # a landing, not a write into the staging folder
            if len(calls) == 1:
                raise KeyboardInterrupt
            calls.append(dst)
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        with staged.StagedOutputs(out) as st:
            for name in ("a.json", "b.json", "c.json"):
                files.write_json(st / name, "op", {"new": name})
    monkeypatch.setattr(os, "replace", real)
    assert sorted(p.read_text() == "old" for p in out.glob("*.json")) == [False, True, True]  # mixed, for now
    assert remove_leftovers(out) == (1, 0)
    assert {p.name: json.loads(p.read_text())["new"] for p in out.glob("*.json")} == \
        {"a.json": "a.json", "b.json": "b.json", "c.json": "c.json"}
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []
    # killed before the mark was written: the staged files are dropped and the old ones stay
    unmarked = out / ".staging.killed"
    unmarked.mkdir()
    files.write_json(unmarked / "a.json", "op", {"new": "dropped"})
    assert remove_leftovers(out) == (0, 1) and not unmarked.exists()
    assert json.loads((out / "a.json").read_text())["new"] == "a.json"


def test_manifest_freshness_follows_inputs_and_config(tmp_path):
    inp = tmp_path / "in.txt"
    inp.write_text("a")
    out = tmp_path / "out.txt"
    out.write_text("b")
    section = {"seed": 1, "filter": {"c_single": 0.5}}
    m = provenance.write_manifest(tmp_path / "filter.manifest.json", "filter", section, [inp], [out], wall_s=0.25)
    data = json.loads(m.read_text())
    assert data["inputs"][0]["path"] == "in.txt" and data["wall_s"] == 0.25
    assert provenance.manifest_is_fresh(m, section)
    assert not provenance.manifest_is_fresh(m, {"seed": 2, "filter": {"c_single": 0.5}})
    inp.write_text("changed")
    assert not provenance.manifest_is_fresh(m, section)


def test_rng_depends_on_seed_stage_and_op():
    a = seeds.rng_for(0, "plan", "01_pick_T1").random(3)
    assert np.array_equal(a, seeds.rng_for(0, "plan", "01_pick_T1").random(3))
    assert not np.array_equal(a, seeds.rng_for(1, "plan", "01_pick_T1").random(3))
    assert not np.array_equal(a, seeds.rng_for(0, "filter", "01_pick_T1").random(3))
    assert not np.array_equal(a, seeds.rng_for(0, "plan", "02_place_T1").random(3))


def test_ply_round_trip(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    p = files.write_ply(tmp_path / "t.ply", v, f)
    v2, f2 = files.read_ply(p)
    assert np.allclose(v, v2) and np.array_equal(f, f2)


def test_written_files_get_the_mode_of_any_new_file(tmp_path, small_run):
    # a run's files are readable by whoever the umask lets read a new file (not the temporary file's 0600)
    import stat

    old = os.umask(0o022)
    try:
        assert stat.S_IMODE(files.write_json(tmp_path / "a.json", "op", {}).stat().st_mode) == 0o644
        os.umask(0o077)
        assert stat.S_IMODE(files.write_json(tmp_path / "b.json", "op", {}).stat().st_mode) == 0o600
    finally:
        os.umask(old)
    # (the small run was written under the suite's umask)
    want = 0o666 & ~old
    modes = {p.relative_to(small_run.run_dir).as_posix(): stat.S_IMODE(p.stat().st_mode)
             for p in small_run.run_dir.rglob("*") if p.is_file()}
    assert {k: oct(m) for k, m in modes.items() if m != want} == {}
