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


# --------------------------------------------------------------------------- bounded reads (src/viewsel/io/bounded.py)


def _capped(*args, timeout: float = 30.0):
    """`viewsel ARGS` in a child process held to 2 GB of address space and ``timeout`` seconds: an unbounded read
    fails the test, not the machine."""
    import resource
    import subprocess
    import sys

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    return subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, preexec_fn=cap)


def _special_files(tmp_path):
    """A FIFO, a character device and a symlink loop, each named as a config would be."""
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(loop)
    return {"a FIFO (named pipe)": fifo, "a character device": "/dev/zero", "a symlink loop": loop}


def test_a_config_that_is_no_regular_file_is_one_line_at_once(tmp_path):
    import time

    for what, path in _special_files(tmp_path).items():
        t0 = time.perf_counter()
        res = _capped("plan", tmp_path / "run", "--config", path, timeout=20)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and what in lines[0] and str(path) in lines[0], res.stderr
        assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "run").exists()


def test_a_bim_that_is_no_regular_file_says_what_it_is(tmp_path, cli_runner, cli_app):
    for what, path in _special_files(tmp_path).items():
        line = _one_line(cli_runner.invoke(cli_app, ["extract-bim", str(path), "--out", str(tmp_path / "run")]))
        assert what in line and "BIM file not found" not in line, line
    assert not (tmp_path / "run").exists()


def test_an_artifact_that_is_a_fifo_is_refused_not_waited_for(tmp_path):
    from viewsel.io.files import read_json

    fifo = tmp_path / "selection.json"
    os.mkfifo(fifo)
    with pytest.raises(ViewselError, match="is a FIFO"):
        read_json(fifo, "selection")


def test_a_config_too_large_or_with_too_many_values_aliases_or_levels(tmp_path, cli_runner, cli_app, monkeypatch):
    from viewsel.io import bounded

    big = tmp_path / "big.yaml"
    big.write_text("bim: x.3dm\nname: " + "x" * 3000 + "\n")
    monkeypatch.setenv("VIEWSEL_MAX_CONFIG_MB", "0.001")
    line = _one_line(cli_runner.invoke(cli_app, ["plan", str(tmp_path / "run"), "--config", str(big)]))
    assert "more than the 0.001 MB a config file may hold" in line and "VIEWSEL_MAX_CONFIG_MB" in line
    monkeypatch.delenv("VIEWSEL_MAX_CONFIG_MB")
    monkeypatch.setitem(bounded.YAML_LIMITS, "nodes", 1000)
    many = tmp_path / "many.yaml"
    many.write_text("bim: x.3dm\nsite: {floor: {height: 0, polygon: [" + ", ".join(["[0, 0]"] * 2000) + "]}}\n")
    assert "more than 1,000 YAML values" in _one_line(
        cli_runner.invoke(cli_app, ["plan", str(tmp_path / "run"), "--config", str(many)]))
    bomb = tmp_path / "bomb.yaml"
    rows = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"] + [
        f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 12)]
    bomb.write_text("bim: x.3dm\n" + "\n".join(rows) + "\n")
    monkeypatch.setitem(bounded.YAML_LIMITS, "nodes", 1_000_000)
    monkeypatch.setitem(bounded.YAML_LIMITS, "aliases", 50)
    assert "more than 50 YAML aliases" in _one_line(
        cli_runner.invoke(cli_app, ["plan", str(tmp_path / "run"), "--config", str(bomb)]))
    deep = tmp_path / "deep.yaml"
    deep.write_text("bim: x.3dm\nname: " + "[" * 100 + "]" * 100 + "\n")
    assert "nested more than 64 levels" in _one_line(
        cli_runner.invoke(cli_app, ["plan", str(tmp_path / "run"), "--config", str(deep)]))


def test_a_config_of_millions_of_numbers_ends_in_bounded_time_and_memory(tmp_path):
    import time

    huge = tmp_path / "huge.yaml"
    huge.write_text("bim: x.3dm\nsite: {floor: {height: 0, polygon: [" + ", ".join(["0"] * 1_500_000) + "]}}\n")
    t0 = time.perf_counter()
    res = _capped("plan", tmp_path / "run", "--config", huge)
    assert res.returncode == 2 and "YAML values" in res.stderr, res.stderr
    assert time.perf_counter() - t0 < 10
    huge.write_text("bim: x.3dm\nsite: {floor: {height: 0, polygon: [" + ", ".join(["0"] * 10_000_000) + "]}}\n")
    t0 = time.perf_counter()
    res = _capped("plan", tmp_path / "run", "--config", huge)
    assert res.returncode == 2 and "more than the 16 MB a config file may hold" in res.stderr, res.stderr
    assert time.perf_counter() - t0 < 5


# --------------------------------------------------------------------------- numbers and names, at load


@pytest.mark.parametrize("text, key", [
    ("site: {materials: {from_targets: {position: [.nan, 0, 0]}}}", "position"),
    ("site: {materials: {from_targets: {position: [0, 0, 0], yaw_deg: .inf}}}", "yaw_deg"),
    ("site: {floor: {height: 0, polygon: [[0, 0], [1, .inf], [1, 1]]}}", "floor"),
    ("robots: {supervising: {fleet: [{id: a, start: [.nan, 0]}]}}", "start"),
    ("camera: {far: .inf}", "camera.far"),
])
def test_nan_and_infinity_are_refused_where_the_config_is_read(tmp_path, cli_runner, cli_app, text, key):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("bim: x.3dm\n" + text + "\n")
    line = _one_line(cli_runner.invoke(cli_app, ["plan", str(tmp_path / "run"), "--config", str(cfg)]))
    assert key in line and ("finite" in line or "more problem" in line), line


def test_run_all_refuses_an_unknown_robot_before_extract_bim(tmp_path, cli_runner, cli_app, repo_root):
    bim = repo_root / "src" / "viewsel" / "examples" / "bim" / "case_study.3dm"
    for text, key in [("robots: {supervising: {fleet: [{id: a, start: [0, 0]}, {id: b, start: [1, 1], model: nosuch}]}}",
                       "robots.supervising.fleet[1].model"),
                      ("robots: {supervising: {urdf: missing/robot.urdf}}", "robots.supervising.urdf"),
                      ("robots: {construction: {urdf: nosuch}}", "robots.construction.urdf")]:
        cfg = tmp_path / "c.yaml"
        cfg.write_text(f"bim: {bim}\n{text}\n")
        line = _one_line(cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(tmp_path / "run")]))
        assert line.startswith(f"error: {key}:"), line
        assert not (tmp_path / "run").exists()
    res = _capped("run-all", cfg, "--out", tmp_path / "run")  # stderr to a pipe, as to a log file: not wrapped
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and len(lines[0]) > 100, res.stderr


# --------------------------------------------------------------------------- one line for every usage and OS error


def test_usage_errors_are_one_line_naming_the_option(tmp_path):
    for args, needle in [(["sweep", "x.yaml", "--seeds", "three"], "'--seeds'"),
                         (["run-all", "x.yaml", "--jobs", "many"], "'--jobs'"),
                         (["run-all", "x.yaml", "--bogus"], "--bogus"),
                         (["plan"], "Missing argument")]:
        res = _capped(*args, timeout=30)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], \
            res.stderr
        assert "--help" in lines[0] and "Traceback" not in res.stderr


def test_a_scheduler_address_is_checked_before_any_connection(tmp_path, cli_runner, cli_app):
    import time

    config = make_small_config(tmp_path)
    for address, needle in [("not a url", "not a scheduler address"), ("tcp://127.0.0.1:99999", "port 99999"),
                            ("http://127.0.0.1:8786", "unknown scheme 'http'")]:
        t0 = time.perf_counter()
        line = _one_line(cli_runner.invoke(cli_app, ["run-all", str(config), "--out", str(tmp_path / "run"),
                                                     "--executor", "dask", "--scheduler", address]))
        assert needle in line and time.perf_counter() - t0 < 5, line
    assert not (tmp_path / "run").exists()


def test_view_checks_the_run_and_the_op_before_it_serves(small_run, tmp_path, cli_runner, cli_app):
    line = _one_line(cli_runner.invoke(cli_app, ["view", str(tmp_path)]))
    assert "not a run folder" in line
    line = _one_line(cli_runner.invoke(cli_app, ["view", str(small_run.run_dir), "--op", "99_place_T9"]))
    assert "--op 99_place_T9" in line and "01_pick_T1" in line


def test_a_full_disk_names_the_file_and_the_stage_and_a_read_only_export_its_own_name(small_run, tmp_path,
                                                                                        cli_runner, cli_app,
                                                                                        monkeypatch):
    import errno

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    real = os.fsync

    def full(fd):
        real(fd)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    line = _one_line(cli_runner.invoke(cli_app, ["filter", str(op)]))
    assert line.startswith("error: filter: ") and str(op / "candidates.npz") in line, line
    assert "no space left" in line and ".staging." not in line and ".tmp" not in line
    line = _one_line(cli_runner.invoke(cli_app, ["export", str(run), "--format", "csv", "--out",
                                                 str(tmp_path / "vp.csv")]))
    assert str(tmp_path / "vp.csv") in line and ".tmp" not in line, line


def test_a_child_process_of_the_suite_that_hangs_fails_instead(monkeypatch):
    import subprocess
    import sys

    import conftest

    monkeypatch.setattr(conftest, "SUBPROCESS_TIMEOUT", 0.5)
    with pytest.raises(subprocess.TimeoutExpired):
        subprocess.run([sys.executable, "-c", "import time; time.sleep(30)"])
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    with pytest.raises(subprocess.TimeoutExpired):
        proc.wait()
    proc.kill()
    proc.wait(timeout=10)


# --------------------------------------------------------------------------- degenerate geometry


DEGENERATE = {
    "a flat plate": (np.array([[-0.6, 0, -1.2], [0.6, 0, -1.2], [0.6, 0, 1.2], [-0.6, 0, 1.2]]),
                     np.array([[0, 1, 2], [0, 2, 3]])),
    "zero area": (np.array([[0.1, 0.2, 0.3]] * 3), np.array([[0, 1, 2]])),
    "collinear": (np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.array([[0, 1, 2]])),
    "a NaN vertex": (np.array([[0.0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]])),
    "a single point": (np.array([[0.0, 0, 0]]), np.zeros((0, 3), dtype=np.int64)),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(DEGENERATE))
def test_degenerate_geometry_through_extract_bim_is_a_result_or_one_line(kind, tmp_path, cli_runner, cli_app):
    """A target or material whose mesh spans no volume (a bare plate, zero area, a line, a point) or holds a NaN
    is extracted or refused in one line (exit 2), never an internal error."""
    import yaml

    config = make_small_config(tmp_path)
    scene = tmp_path / "scene" / "small.yaml"
    data = yaml.safe_load(scene.read_text())
    V, F = DEGENERATE[kind]
    write_ply(tmp_path / "scene" / "meshes" / "odd.ply", np.asarray(V, dtype=np.float64), F)
    for obj in data["objects"]:
        if obj["name"] in ("T1", "M1"):
            obj["mesh"] = "meshes/odd.ply"
    scene.write_text(yaml.safe_dump(data, sort_keys=False))
    res = cli_runner.invoke(cli_app, ["extract-bim", str(scene), "--out", str(tmp_path / "run"), "--config",
                                      str(config)])
    if res.exit_code != 0:
        line = _one_line(res)
        assert "internal error" not in line and ("odd.ply" in line or "T1" in line or "M1" in line), line
