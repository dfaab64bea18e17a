"""Bad input and refusals of the file system end in one line and exit code 2, and change nothing (issue cases:
an --out that is a file or lies below one, a binary or folder config, damaged artifacts, a grid in the wrong
unit)."""

import os
import shutil

import numpy as np
import pytest

from synthetic import make_small_config
from viewsel.io.files import read_npz, read_ply, write_ply
from viewsel.io.errors import ViewselError


def _one_line(res, after_progress: bool = False) -> str:
    """The one error line of a command that failed with exit 2 (``after_progress``: the last line, under what
    run-all's progress showed before the error)."""
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and (after_progress or len(lines) == 1) and lines[-1].startswith("error: "), res.output
    assert "Traceback" not in res.output, res.output
    return lines[-1]


def test_an_out_that_is_a_file_or_lies_below_one(tmp_path, cli_runner, cli_app):
    config = make_small_config(tmp_path)
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    for out in (afile, afile / "run"):
        line = _one_line(cli_runner.invoke(cli_app, ["run-all", str(config), "--out", str(out)]))
        assert str(out) in line and "must be a folder" in line and "nothing was changed" in line
    assert afile.read_text() == "mine\n"


def test_a_config_of_binary_bytes_or_a_folder(tmp_path, cli_runner, cli_app):
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(bytes(range(128, 256)))
    assert "not a YAML text file" in _one_line(cli_runner.invoke(cli_app, ["run-all", str(binary)]))
    assert "is a folder" in _one_line(cli_runner.invoke(cli_app, ["run-all", str(tmp_path)]))
    run = tmp_path / "run"
    (run / "ops" / "01_pick_T1").mkdir(parents=True)
    (run / "ops" / "01_pick_T1" / "op.json").write_text("{}")
    line = _one_line(cli_runner.invoke(cli_app, ["filter", str(run / "ops" / "01_pick_T1"), "--config", str(tmp_path)]))
    assert "is a folder; pass the config file" in line


def test_damaged_npz_files_name_themselves(tmp_path):
    good = tmp_path / "good.npz"
    np.savez(good, a=np.arange(10), schema_version=np.int64(1))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:100])
    noise = tmp_path / "noise.npz"
    noise.write_bytes(os.urandom(500))
    with pytest.raises(ViewselError, match=r"truncated.npz: cannot read .*damaged or truncated"):
        read_npz(truncated, "trajectory")
    with pytest.raises(ViewselError, match=r"noise.npz: not an .npz archive"):  # not "contains pickled data"
        read_npz(noise, "trajectory")


def test_a_truncated_mesh_names_itself(tmp_path):
    mesh = write_ply(tmp_path / "M1.ply", np.random.default_rng(0).random((50, 3)), np.arange(48).reshape(16, 3))
    mesh.write_bytes(mesh.read_bytes()[:300])
    with pytest.raises(ViewselError, match=r"M1.ply: not a readable PLY mesh .*re-run extract-bim"):
        read_ply(mesh)


def test_a_damaged_trajectory_through_a_stage(small_run, tmp_path, cli_runner, cli_app):
    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    traj = op / "trajectory.npz"
    traj.write_bytes(traj.read_bytes()[:200])
    before = {p: p.read_bytes() for p in op.rglob("*") if p.is_file()}
    line = _one_line(cli_runner.invoke(cli_app, ["filter", str(op)]))
    assert str(traj) in line and "damaged or truncated" in line
    assert {p: p.read_bytes() for p in op.rglob("*") if p.is_file()} == before


def test_a_grid_in_the_wrong_unit_is_refused_before_it_is_made():
    from viewsel.geometry.ogm import empty_grid

    # a 12 x 10 x 4 m site read from millimetres as metres, at 5 cm
    with pytest.raises(ViewselError, match=r"the grid would be 3\.4 PiB \(240,000 x 200,000 x 80,000 voxels of "
                                           r"0\.05 m .*check the model's units"):
        empty_grid(np.zeros(3), np.array([12000.0, 10000.0, 4000.0]), 0.05)
    with pytest.raises(ViewselError, match=r"extract_bim.voxel_size"):
        empty_grid(np.zeros(3), np.ones(3), 0.0)
    assert empty_grid(np.zeros(3), np.array([12.0, 10.0, 4.0]), 0.05).occupied.shape == (240, 200, 80)


def test_accepted_though_wrong_no_longer(small_run, tmp_path, cli_runner, cli_app):
    # NaN box centres, a selection without cameras, and an n_poses no budget can reach are refused in one line
    import json

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    traj = op / "trajectory.npz"
    good = traj.read_bytes()
    d = dict(np.load(traj))
    d["box_center"] = d["box_center"] * np.nan
    np.savez(traj, **d)
    assert "box_center holds NaN" in _one_line(cli_runner.invoke(cli_app, ["sample-poses", str(op)]))
    traj.write_bytes(good)
    sel = op / "selection.json"
    data = json.loads(sel.read_text())
    data["cameras"] = []
    sel.write_text(json.dumps(data))
    assert "'cameras' is empty" in _one_line(cli_runner.invoke(cli_app, ["allocate", str(op)]))
    line = _one_line(cli_runner.invoke(cli_app, ["sample-poses", str(op), "--set", "sample_poses.n_poses=1000000000"]))
    assert "can never pass within max_draws = 400000" in line


def test_a_truncated_ifc_says_so_not_no_targets(tmp_path, repo_root):
    from pathlib import Path

    import ifcopenshell

    from viewsel.bim.ifc import read_ifc

    text = (repo_root / "src" / "viewsel" / "examples" / "bim" / "case_study.ifc").read_text()
    cut = tmp_path / "cut.ifc"
    cut.write_text(text[: len(text) // 2])  # a download that broke off
    with pytest.raises(ViewselError, match=r"cut.ifc: truncated: no END-ISO-10303-21"):
        read_ifc(Path(cut))
    empty = ifcopenshell.file(schema="IFC4")  # a whole file with a project and nothing built
    empty.createIfcProject(ifcopenshell.guid.new(), None, "empty")
    empty.write(str(tmp_path / "empty.ifc"))
    with pytest.raises(ViewselError, match=r"holds no building elements"):
        read_ifc(tmp_path / "empty.ifc")


@pytest.mark.parametrize("code", ["EACCES", "EROFS"])
def test_a_read_only_op_or_run_folder_says_so_and_changes_nothing(small_run, tmp_path, cli_runner, cli_app,
                                                                  monkeypatch, code):
    # (the suite may run as root, whom permissions do not stop: the file system's refusal is made here instead)
    import errno
    import tempfile

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    real_dtemp, real_stemp = tempfile.mkdtemp, tempfile.mkstemp
    n = getattr(errno, code)

    def refused(real):
        def make(*args, dir=None, **kwargs):
            if dir is not None and str(run) in str(dir):
                raise OSError(n, os.strerror(n), str(dir))
            return real(*args, dir=dir, **kwargs)
        return make

    monkeypatch.setattr(tempfile, "mkdtemp", refused(real_dtemp))
    monkeypatch.setattr(tempfile, "mkstemp", refused(real_stemp))
    line = _one_line(cli_runner.invoke(cli_app, ["filter", str(op)]))
    assert str(op) in line and "not writable" in line and "nothing was changed" in line, line
    line = _one_line(cli_runner.invoke(cli_app, ["run-all", str(small_run.config), "--out", str(run),
                                                 "--set", "filter.c_single=0.31"]), after_progress=True)
    assert str(run) in line and "not writable" in line and "nothing was changed" in line, line
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
