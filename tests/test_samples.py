"""Tests of the sample BIMs: each extracts, the case study's three formats agree, the builder makes the committed files."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from viewsel.stages import extract_bim
from viewsel.bim.build import build_objects
from viewsel.bim.scene import load_scene
from viewsel.config.load import load_config
from viewsel.geometry.transforms import rotation_angle
from viewsel.geometry.ogm import load_grid
from synthetic import run_stage

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "src" / "viewsel" / "examples" / "bim"
SCENARIOS = ["Sp-1", "Sp-2", "Sp-3", "Se-1", "Se-2", "P-1", "P-2", "P-3", "L-1", "L-2"]


def _builder():
    spec = importlib.util.spec_from_file_location("build_samples", SAMPLES / "build_samples.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def example_config(name):
    return REPO / "src" / "viewsel" / "examples" / ("case_study.yaml" if name == "case_study" else f"scenarios/{name}.yaml")


@pytest.fixture(scope="module")
def case_study_runs(tmp_path_factory):
    cfg = load_config(example_config("case_study"))
    runs = {}
    for fmt in ("3dm", "ifc", "yaml"):
        run = tmp_path_factory.mktemp(f"cs_{fmt}")
        run_stage("extract-bim", run, cfg.model_copy(update={"bim": SAMPLES / f"case_study.{fmt}"}))
        runs[fmt] = load_scene(run)
    return runs


def test_case_study_has_three_frames_on_a_rack_and_a_floor(case_study_runs):
    scene = case_study_runs["3dm"]
    assert [t.name for t in scene.targets] == ["T1", "T2", "T3"] and [t.order for t in scene.targets] == [1, 2, 3]
    assert len(scene.materials) == 3 and {m.type for m in scene.materials} == {"stud_frame"}
    assert len(scene.floor_polygons) == 1 and len(scene.floor_polygons[0].interiors) == 1
    grid = scene.env_grid()
    assert grid.occupied.any()
    # a real frame: six boxes (plates and studs), 2.4 m high, 1.2 m long, 89 mm thick, standing upright
    for o in scene.materials + scene.targets:
        v, f = o.mesh_local()
        assert len(f) == 6 * 12
        assert np.allclose(v.max(axis=0) - v.min(axis=0), [1.2, 0.089, 2.4], atol=1e-5)
        assert abs(o.object2world[2, 2]) == pytest.approx(1.0)
    # the three targets stand side by side, a faceted wall on an arc about A1 facing it, each on the floor
    a1 = np.array([-0.2, 0.0])
    for t in scene.targets:
        to_a1 = (a1 - t.position[:2]) / np.linalg.norm(a1 - t.position[:2])
        assert np.linalg.norm(t.position[:2] - a1) == pytest.approx(1.9, abs=1e-5)
        assert np.allclose(t.normal, [*to_a1, 0.0], atol=1e-6)
        assert t.mesh_world()[0][:, 2].min() == pytest.approx(0.0, abs=1e-6)
    offsets = [t.position[:2] - a1 for t in scene.targets]
    angles = [math.degrees(math.atan2(d[1], d[0])) for d in offsets]
    assert angles[0] > angles[1] > angles[2] and angles[1] == pytest.approx(90.0)
    from shapely.geometry import MultiPoint

    feet = [MultiPoint(t.mesh_world()[0][:, :2]).convex_hull for t in scene.targets]
    # neighbours leave a real 15 mm gap at their closest corners, and none overlaps another
    assert feet[0].distance(feet[1]) == pytest.approx(0.015, abs=1e-4)
    assert feet[1].distance(feet[2]) == pytest.approx(0.015, abs=1e-4)
    assert feet[0].distance(feet[2]) > 1.0


def test_case_study_formats_agree(case_study_runs):
    ref = case_study_runs["3dm"]
    for fmt in ("ifc", "yaml"):
        other = case_study_runs[fmt]
        assert [o.name for o in other.objects] == [o.name for o in ref.objects], fmt
        for a in ref.objects:
            b = other.by_name(a.name)
            assert (b.layer, b.type, b.role, b.order) == (a.layer, a.type, a.role, a.order), (fmt, a.name)
            assert np.abs(b.object2world[:3, 3] - a.object2world[:3, 3]).max() < 1e-3, (fmt, a.name)
            assert rotation_angle(a.object2world[:3, :3], b.object2world[:3, :3]) < 1e-3, (fmt, a.name)
            if a.layer == "material":
                assert np.allclose(a.pick_direction, b.pick_direction, atol=1e-6) and b.offset == pytest.approx(a.offset)
            if a.layer == "target":
                assert np.allclose(a.position, b.position, atol=1e-3) and np.allclose(a.normal, b.normal, atol=1e-6)
            va, _ = a.mesh_world()
            vb, _ = b.mesh_world()
            assert np.allclose(va.min(axis=0), vb.min(axis=0), atol=1e-3) and np.allclose(va.max(axis=0), vb.max(axis=0), atol=1e-3)
        assert sum(p.area for p in other.floor_polygons) == pytest.approx(sum(p.area for p in ref.floor_polygons), abs=1e-6)
        assert len(other.floor_polygons[0].interiors) == len(ref.floor_polygons[0].interiors)


@pytest.mark.parametrize("name", SCENARIOS)
def test_each_scenario_extracts_with_its_config(name, tmp_path):
    cfg = load_config(example_config(name))
    assert cfg.bim_path.resolve() == (SAMPLES / f"{name}.3dm").resolve()
    summary = run_stage("extract-bim", tmp_path, cfg)
    assert "1 materials, 1 targets" in summary
    scene = load_scene(tmp_path)
    assert scene.floor_polygons and load_grid(tmp_path / "bim" / "env_ogm.npz").occupied.any()
    t = scene.targets[0]
    assert t.type == scene.materials[0].type
    for robot in cfg.robots.supervising.fleet:
        from shapely.geometry import Point

        assert any(p.contains(Point(robot.start)) for p in scene.floor_polygons), robot.id


def test_scenario_families_differ_the_way_the_paper_says(tmp_path):
    b = _builder()
    areas = {}
    for name in SCENARIOS:
        objs = b.expand(name, b.SCENES[name])
        floor = next(o for o in objs if o.attrs.get("role") == "floor")
        from viewsel.bim.floor import floor_polygons

        areas[name] = sum(p.area for p in floor_polygons([floor.world_mesh()], 0.01))
        mat = next(o for o in objs if o.layer == "material").object2world[:3, 3]
        tgt = next(o for o in objs if o.layer == "target").object2world[:3, 3]
        areas[name + ":d"] = float(np.linalg.norm(mat - tgt))
    assert areas["Sp-1"] > areas["Sp-2"] > areas["Sp-3"] and areas["Se-1"] > areas["Se-2"]
    assert areas["P-1:d"] < areas["P-2:d"] < areas["P-3:d"]
    # P-3's material is on the robot's other side: the A1 axis lies between it and the target
    objs = b.expand("P-3", b.SCENES["P-3"])
    mat = next(o for o in objs if o.layer == "material").object2world[:2, 3]
    tgt = next(o for o in objs if o.layer == "target").object2world[:2, 3]
    assert np.dot(mat - b.A1, tgt - b.A1) < 0
    n_as_built = {n: sum(o.layer == "as_built" for o in b.expand(n, b.SCENES[n])) for n in ("L-1", "L-2")}
    assert n_as_built["L-2"] == n_as_built["L-1"] + 3


def test_committed_samples_are_what_the_builder_builds(tmp_path):
    b = _builder()
    cfgs = tmp_path / "examples"; out = cfgs / "bim"
    written = b.build_all(out, cfgs)
    for p in written:
        rel_root = out if p.is_relative_to(out) else cfgs
        committed = (SAMPLES if rel_root == out else REPO / "src" / "viewsel" / "examples") / p.relative_to(rel_root)
        assert committed.exists(), f"{committed} is not committed; run `make samples`"
        if p.suffix == ".3dm":
            # rhino3dm stamps the time into a file, so compare what the reader finds in it
            a = build_objects(extract_bim.read_bim(committed))
            c = build_objects(extract_bim.read_bim(p))
            assert [o.to_json() | {"mesh": ""} for o in a] == [o.to_json() | {"mesh": ""} for o in c], p.name
            for x, y in zip(a, c):
                assert np.allclose(x.mesh_local()[0], y.mesh_local()[0]) and np.array_equal(x.mesh_local()[1], y.mesh_local()[1])
        else:
            assert p.read_bytes() == committed.read_bytes(), f"{committed} differs from the builder's; run `make samples`"
    for extra in (out / "meshes").iterdir():
        assert (SAMPLES / "meshes" / extra.name).read_bytes() == extra.read_bytes()
    # building again changes no file, so `make samples` leaves git clean
    before = {p: p.read_bytes() for p in written}
    b.build_all(out, cfgs)
    assert all(p.read_bytes() == data for p, data in before.items())
    assert sorted(p.name for p in SAMPLES.glob("*.3dm")) == sorted(f"{n}.3dm" for n in ["case_study"] + SCENARIOS)


def _ulp_noise(a, rng, ulps=4):
    """``a`` with every float moved by up to ``ulps`` units in the last place, as another numpy or processor might."""
    a = np.asarray(a, dtype=float)
    steps = rng.integers(-ulps, ulps + 1, size=a.shape)
    out = a.copy()
    for _ in range(ulps):
        out = np.where(steps > 0, np.nextafter(out, np.inf), np.where(steps < 0, np.nextafter(out, -np.inf), out))
        steps = steps - np.sign(steps)
    return out


def test_the_ifc_writer_absorbs_last_bit_noise(tmp_path, monkeypatch):
    """Every pose and vertex moved by a few ulps (what another numpy release or SIMD kernel may compute) writes
    the same bytes, for the case study in millimetres and a scenario in metres; without the rounding the same
    noise changes the files."""
    b = _builder()
    rounding = b.round_ifc_numbers

    def written(name, units, rounded: bool, noisy: bool) -> bytes:
        monkeypatch.setattr(b, "round_ifc_numbers", rounding if rounded else lambda *a, **k: None)
        objs = b.expand(name, b.SCENES[name])
        if noisy:
            rng = np.random.default_rng(7)
            for o in objs:
                o.object2world = _ulp_noise(o.object2world, rng)
                if o.boxes is not None:
                    o.boxes = [(tuple(_ulp_noise(size, rng)), _ulp_noise(T, rng)) for size, T in o.boxes]
                if o.mesh is not None:
                    o.mesh = (_ulp_noise(o.mesh[0], rng), o.mesh[1], o.mesh[2])
        folder = tmp_path / f"{rounded}_{noisy}"
        folder.mkdir(exist_ok=True)
        b.write_ifc(folder / f"{name}.ifc", name, objs, units)
        return (folder / f"{name}.ifc").read_bytes()

    for name, units in (("case_study", "mm"), ("Sp-1", "m")):
        assert written(name, units, True, False) == written(name, units, True, True), name
        assert written(name, units, False, False) != written(name, units, False, True), name


def test_the_ifc_rounding_keeps_numbers_to_1e_9_m():
    b = _builder()

    class Entity(list):
        def is_a(self, cls):
            return cls == "IfcDirection" and self.direction

    point, direction = Entity([(1234.5678901234567, -0.1 + 1e-17)]), Entity([(0.8061422981096666, -0.591721721080497)])
    point.direction, direction.direction = False, True
    b.round_ifc_numbers([point, direction], length_decimals=6)  # millimetres: 6 decimals are 1e-9 m
    assert point[0] == (1234.56789, -0.1) and direction[0] == (0.806142298, -0.591721721)


def test_committed_samples_are_small_and_name_no_machine_path():
    roots = [r for r in (str(REPO),) if len(r) > 4]  # the checkout's own path, where a builder might leak it
    for p in list(SAMPLES.glob("*.*")) + list((SAMPLES / "meshes").glob("*")) + list((REPO / "src" / "viewsel" / "examples").rglob("*.yaml")):
        assert p.stat().st_size < 300_000, p
        data = p.read_bytes()
        for root in roots:
            assert root.encode() not in data and root.encode("utf-16-le") not in data, p


def _breaks(b, name, **changes):
    """The AssertionError check_design raises for scene ``name`` with some description keys replaced, or None."""
    desc = {**b.SCENES[name], **changes}
    try:
        b.check_design(name, desc, b.expand(name, desc))
    except AssertionError as e:
        return str(e)
    return None


def test_check_design_accepts_every_sample_and_rejects_layouts_that_do_not_plan():
    b = _builder()
    for name, desc in b.SCENES.items():
        assert _breaks(b, name) is None, name
    # nearer than 1.8 m the KR60-3 folds its elbow into the frame (the old 1.55-1.65 m layouts)
    assert "outside 1.8-2.1 m" in _breaks(b, "Sp-1", materials=[{"name": "M1", "xy": b.polar(30, 1.65)}])
    assert "outside 1.8-2.1 m" in _breaks(b, "Sp-1", targets=[b.target_at("T1", 90.0, 1, 2.3)])
    tilted = {**b.target_at("T1"), "normal": (0.1, -1.0, 0.0)}
    assert "deg off A1" in _breaks(b, "Sp-1", targets=[tilted])
    # case-study neighbours: a step a little smaller leaves less than the gap, 35.5 deg makes the corners overlap
    def wall(step):
        return [b.target_at("T1", 90 + step, 1), b.target_at("T2", 90, 2), b.target_at("T3", 90 - b.ARC_STEP_DEG, 3)]

    assert "less than GAP" in _breaks(b, "case_study", targets=wall(b.ARC_STEP_DEG - 0.15))
    assert "T1 and T2 overlap" in _breaks(b, "case_study", targets=wall(35.5))
    # a column where the carried frame swings from the rack to the target
    assert "in the arm's swing" in _breaks(b, "case_study", columns=[("column_x", 1.6, 1.6)])
    # a partition frame needs floor behind it for the supervising robots; an exterior one must have none
    small = (-3.2, -3.0, 2.8, 3.4)
    walls = b.room(*small) + [b.partition_west()]
    assert "strip behind T1" in _breaks(b, "Sp-3", floor={"rects": [small]}, walls=walls)
    assert "floor goes on behind" in _breaks(b, "Se-2", floor={"rects": [(-3.4, -3.3, 3.0, 3.5)]})
    assert "starts" in _breaks(b, "Sp-1", fleet=[("sr1", (0.0, -0.8)), ("sr2", (1.8, -2.2))])
