"""Bad input and refusals of the file system end in one line and exit code 2, and change nothing (issue cases:
an --out that is a file or lies below one, a binary or folder config, damaged artifacts, a grid in the wrong
unit)."""

import os
import shutil

import numpy as np
import pytest

from synthetic import make_small_config
from viewsel.pipeline.artifacts import read_npz, read_ply, write_ply
from viewsel.pipeline.errors import ViewselError


def _one_line(res) -> str:
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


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
    from viewsel.pipeline.ogm import empty_grid

    # a 12 x 10 x 4 m site read from millimetres as metres, at 5 cm
    with pytest.raises(ViewselError, match=r"the grid would be 3\.4 PiB \(240,000 x 200,000 x 80,000 voxels of "
                                           r"0\.05 m .*check the model's units"):
        empty_grid(np.zeros(3), np.array([12000.0, 10000.0, 4000.0]), 0.05)
    with pytest.raises(ViewselError, match=r"extract_bim.voxel_size"):
        empty_grid(np.zeros(3), np.ones(3), 0.0)
    assert empty_grid(np.zeros(3), np.array([12.0, 10.0, 4.0]), 0.05).occupied.shape == (240, 200, 80)
