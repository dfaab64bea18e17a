"""Tests of the extract-bim stage through the CLI: outputs, manifest, determinism, and every bad input of the error policy (docs/method.md)."""

from pathlib import Path

import numpy as np
import pytest

from viewsel.io.files import sha256_file, read_json
from viewsel.run.provenance import manifest_is_fresh
from viewsel.bim.scene import load_scene
from viewsel.config.load import load_config
from viewsel.geometry.ogm import load_grid

FRAME_BOX = "{size: [1.2, 0.089, 2.4]}"
FLOOR = "  - {name: floor, layer: as-built, role: floor, box: {size: [8, 8, 0.2], position: [0, 0, -0.1]}}\n"
MATERIAL = ("  - {name: M1, layer: materials, type: frame, box: " + FRAME_BOX +
            ", position: [0, -1.65, 1.32], pick_direction: [0, -1, 0], offset: 0.0445}\n")
TARGET = ("  - {name: T1, layer: targets, type: frame, box: " + FRAME_BOX +
          ", position: [0, 1.55, 1.2], normal: [0, -1, 0], order: 1}\n")
WALL = "  - {name: wall, layer: as-built, box: {size: [8, 0.15, 3]}, position: [0, 3.9, 1.5]}\n"


def scene_yaml(tmp_path, body=FLOOR + WALL + MATERIAL + TARGET, name="scene.yaml") -> Path:
    p = tmp_path / name
    p.write_text("units: m\nobjects:\n" + body)
    return p


def config_for(tmp_path, bim: Path) -> Path:
    c = tmp_path / "config.yaml"
    c.write_text(f"bim: {bim.name}\nrobots:\n  construction:\n    base_position: [0.2, 0.0, 0.0]\n"
                 "extract_bim:\n  voxel_size: 0.1\n")
    return c


def listing(folder: Path) -> list[str]:
    """Every file and folder under folder's parent (so staging folders left behind would show too)."""
    root = folder.parent
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_extract_yaml_scene_writes_scene_meshes_grid_config_and_manifest(tmp_path, cli_runner, cli_app):
    bim = scene_yaml(tmp_path)
    cfg_path = config_for(tmp_path, bim)
    run = tmp_path / "runs" / "r"
    res = cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(run), "--config", str(cfg_path)])
    assert res.exit_code == 0, res.output
    assert "1 materials, 1 targets" in res.output
    scene = load_scene(run)
    assert [o.name for o in scene.objects] == ["floor", "wall", "M1", "T1"]
    assert scene.source["format"] == "yaml" and scene.source["file"] == "../../scene.yaml"
    t1 = scene.targets[0]
    assert t1.order == 1 and np.allclose(t1.position, [0, 1.55, 1.2]) and np.allclose(t1.normal, [0, -1, 0])
    assert (run / "bim" / t1.mesh).exists()
    assert scene.floor_polygons[0].area == pytest.approx(64.0)

    grid = load_grid(run / "bim" / "env_ogm.npz")
    assert grid.voxel_size == pytest.approx(0.1)
    # the grid covers the site with the margin and a 3 m sphere around the base, floor to >= 3 m
    assert np.all(grid.origin[:2] <= -5.0) and np.all(grid.upper[:2] >= 5.0)
    assert grid.origin[2] == pytest.approx(-0.2) and grid.upper[2] >= 4.0
    occupied = grid.occupied_centers()
    # the material is in M(E), the target is not (it is not built yet)
    near_material = np.linalg.norm(occupied - [0, -1.65, 1.32], axis=1) < 0.2
    near_target = np.linalg.norm(occupied - [0, 1.55, 1.2], axis=1) < 0.2
    assert near_material.any() and not near_target.any()

    cfg = load_config(run / "run_config.yaml")
    assert cfg.bim_path.resolve() == bim.resolve()
    assert cfg.robots.construction.base_position == (0.2, 0.0, 0.0)
    manifest = read_json(run / "bim" / "extract-bim.manifest.json", "manifest")
    assert manifest["stage"] == "extract-bim" and manifest["wall_s"] > 0
    assert manifest["inputs"][0]["path"] == bim.resolve().as_posix()  # outside the run folder: absolute
    assert {"scene.json", "env_ogm.npz", "meshes/T1.ply"} <= {o["path"] for o in manifest["outputs"]}
    # what decides whether it is fresh: the keys it read, the BIM by its bytes
    assert manifest["reads"]["bim"] == sha256_file(bim) and "extract_bim.voxel_size" in manifest["reads"]
    assert manifest_is_fresh(run / "bim" / "extract-bim.manifest.json", cfg.section("extract-bim"))


def test_same_input_gives_byte_identical_artifacts(tmp_path, cli_runner, cli_app):
    bim = scene_yaml(tmp_path)
    cfg_path = config_for(tmp_path, bim)
    for name in ("a", "b"):
        res = cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(tmp_path / name), "--config", str(cfg_path)])
        assert res.exit_code == 0, res.output
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) == 8
    for rel in files:
        if rel.name != "extract-bim.manifest.json":  # the manifest records the stage's wall time
            assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel


def test_without_a_config_defaults_apply_and_a_re_run_drops_stale_meshes(tmp_path, cli_runner, cli_app):
    bim = scene_yaml(tmp_path, FLOOR + WALL + MATERIAL + TARGET)
    run = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(run)]).exit_code == 0
    assert load_grid(run / "bim" / "env_ogm.npz").voxel_size == pytest.approx(0.05)
    assert (run / "bim" / "meshes" / "wall.ply").exists()
    scene_yaml(tmp_path, FLOOR + MATERIAL + TARGET)
    assert cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(run)]).exit_code == 0
    assert not (run / "bim" / "meshes" / "wall.ply").exists()
    assert [o.name for o in load_scene(run).objects] == ["floor", "M1", "T1"]


def test_a_failure_while_writing_keeps_the_previous_outputs(tmp_path, cli_runner, cli_app, monkeypatch):
    bim = scene_yaml(tmp_path)
    run = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(run)]).exit_code == 0
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    scene_yaml(tmp_path, FLOOR + MATERIAL + TARGET)
    from viewsel.stages import extract_bim

    def broken(path, *a, **k):
        import errno

        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(extract_bim, "save_grid", broken)
    res = cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(run)])
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output  # the disk, not viewsel: one line, exit 2
    assert "env_ogm.npz: No space left on device; no space left on the device" in lines[0]
    assert lines[0].endswith("nothing was changed")
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    assert [p for p in run.parent.rglob("*") if "staging" in p.name] == []


def _rhino_without_targets(tmp_path) -> Path:
    import rhino3dm

    model = rhino3dm.File3dm()
    for name in ("As-built", "Materials"):
        lay = rhino3dm.Layer()
        lay.Name = name
        model.Layers.Add(lay)
    mesh = rhino3dm.Mesh()
    for p in [(0, 0, 0), (1, 0, 0), (0, 1, 0)]:
        mesh.Vertices.Add(*map(float, p))
    mesh.Faces.AddFace(0, 1, 2)
    attrs = rhino3dm.ObjectAttributes()
    attrs.Name = "slab"
    attrs.LayerIndex = 0
    attrs.SetUserString("role", "floor")
    model.Objects.AddMesh(mesh, attrs)
    path = tmp_path / "no_targets.3dm"
    model.Write(str(path), 8)
    return path


def _rhino_empty_mesh(tmp_path) -> Path:
    import rhino3dm

    model = rhino3dm.File3dm()
    for name in ("As-built", "Materials", "Targets"):
        lay = rhino3dm.Layer()
        lay.Name = name
        model.Layers.Add(lay)
    mesh = rhino3dm.Mesh()
    for p in [(0, 0, 0), (1, 0, 0), (0, 1, 0)]:
        mesh.Vertices.Add(*map(float, p))
    attrs = rhino3dm.ObjectAttributes()
    attrs.Name = "bare_wall"
    attrs.LayerIndex = 0
    model.Objects.AddMesh(mesh, attrs)
    path = tmp_path / "empty_mesh.3dm"
    model.Write(str(path), 8)
    return path


def _write(tmp_path, name, text) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


ERROR_CASES = {
    "missing file": (lambda t: t / "nowhere.3dm", ["nowhere.3dm", "not found"]),
    "unknown extension": (lambda t: _write(t, "scene.txt", "objects: []\n"), ["scene.txt", "unknown BIM format", ".3dm"]),
    "broken yaml": (lambda t: _write(t, "broken.yaml", "objects:\n  - {name: floor, layer: [as-built\n"),
                    ["broken.yaml", "broken YAML", "line"]),
    "no targets layer": (_rhino_without_targets, ["no_targets.3dm", "no 'Targets' layer", "add a layer named Targets"]),
    "type without material": (lambda t: scene_yaml(t, FLOOR + MATERIAL + TARGET.replace("type: frame", "type: door")),
                              ["T1", "type 'door'", "no material has that type", "frame"]),
    "mesh without triangles": (_rhino_empty_mesh, ["bare_wall", "no triangles"]),
    "target without order": (lambda t: scene_yaml(t, FLOOR + MATERIAL + TARGET.replace(", order: 1", "")),
                             ["T1", "no 'order'", "order = 1"]),
    "no floor": (lambda t: scene_yaml(t, FLOOR.replace(", role: floor", "") + MATERIAL + TARGET),
                 ["no object has role 'floor'", "role = floor"]),
    "a config instead of a scene": (lambda t: _write(t, "config.yaml", "bim: x.3dm\nseed: 1\n"),
                                    ["config.yaml", "'objects' list", "--config"]),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case, tmp_path, cli_runner, cli_app):
    make, words = ERROR_CASES[case]
    src = tmp_path / "src"
    src.mkdir()
    bim = make(src)
    out = tmp_path / "out" / "run"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("earlier work")
    before = listing(out)
    res = cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in res.output
    assert listing(out) == before
    assert (out / "keep.txt").read_text() == "earlier work"


def test_a_model_in_the_wrong_unit_or_a_voxel_past_half_a_metre_says_so(tmp_path, cli_runner, cli_app):
    # the same site written as if its numbers were millimetres: 8 mm across, where the robot alone is a metre
    bim = tmp_path / "scene_mm.yaml"
    bim.write_text(scene_yaml(tmp_path).read_text().replace("units: m", "units: mm", 1))
    res = cli_runner.invoke(cli_app, ["extract-bim", str(bim), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "the model spans only 8 x 8 x" in res.output and "check the model's units" in \
        res.output, res.output
    assert not (tmp_path / "run" / "bim").exists()
    res = cli_runner.invoke(cli_app, ["extract-bim", str(scene_yaml(tmp_path)), "--out", str(tmp_path / "run"),
                                      "--set", "extract_bim.voxel_size=10"])
    assert res.exit_code == 2 and "extract_bim.voxel_size" in res.output and "0.5" in res.output, res.output
