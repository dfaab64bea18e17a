"""The run config's site section on models as architects give them (tests/site_models.py): no viewsel layers or
property set, millimetres, two storeys, walls meeting at corners, furniture, an elemented stud wall as the target."""

import json
import math

import numpy as np
import pytest
import yaml

from site_models import STUD_WALL, stud_wall_parts, write_house_3dm, write_house_ifc
from viewsel.bim.build import build_objects
from viewsel.bim.select import element_frame, matches, thicken
from viewsel.config.site import Selector
from viewsel.config.load import load_config
from viewsel.io.errors import ViewselError
from viewsel.stages.extract_bim import read_site
from viewsel.geometry.transforms import make_transform, rot_z
from synthetic import run_stage

SITE = {
    "exclude": [{"ifc_class": "IfcFurnishingElement"}, {"storey": "OG"}],
    "targets": [{"select": {"ifc_class": "IfcWallElementedCase"}, "order": 1}],
    "materials": {"from_targets": {"position": [1.1, 1.3, 0.0], "yaw_deg": -90}},
}
ROBOTS = {"construction": {"base_position": [3.0, 1.5, 0.0], "base_yaw_deg": 90},
          "supervising": {"fleet": [{"id": "sr1", "start": [1.0, 4.0]}, {"id": "sr2", "start": [5.0, 4.0]}]}}


def _config(tmp_path, bim, site=SITE, **extra):
    path = tmp_path / "house.yaml"
    path.write_text(yaml.safe_dump({"bim": bim.name, "robots": ROBOTS, "site": site, **extra}))
    return path


@pytest.fixture(scope="module")
def house_ifc(tmp_path_factory):
    return write_house_ifc(tmp_path_factory.mktemp("ifc") / "house.ifc")


# --------------------------------------------------------------------------- geometry of the frames

def test_element_frame_of_an_upright_wall_turned_in_plan_and_of_a_flat_panel():
    from viewsel.bim.shapes import box_mesh

    R0 = rot_z(math.radians(30))
    v, _ = box_mesh((2.0, 0.2, 2.5), make_transform(R0, (1.0, 2.0, 1.25)))
    R, c, ext = element_frame(v)
    assert np.allclose(ext, (2.0, 0.2, 2.5), atol=1e-6)
    assert np.allclose(c, (1.0, 2.0, 1.25), atol=1e-6)
    assert np.allclose(R[:, 2], (0, 0, 1)) and abs(abs(R[:, 1] @ R0[:, 1]) - 1) < 1e-9
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) > 0
    v, _ = box_mesh((2.0, 1.0, 0.1), make_transform(R0, (0, 0, 0.05)))
    R, c, ext = element_frame(v)
    assert np.allclose(R[:, 1], (0, 0, 1)) and np.allclose(ext, (2.0, 0.1, 1.0), atol=1e-6)


def test_exactly_planar_linear_and_single_point_geometry_gets_a_frame():
    """A flat plate (a bare surface, exactly planar) used to crash in trimesh's hull: its box is the smallest
    rectangle in its plane, 0 thick; a line and a point get theirs; NaN is one clear error."""
    import trimesh

    from viewsel.geometry.transforms import oriented_bounds, transform_points
    from viewsel.io.errors import ViewselError

    R0 = rot_z(math.radians(30))
    plate = np.array([[x, 0.0, z] for x in (-0.6, 0.6) for z in (0.0, 2.4)]) @ R0.T + (1.0, 2.0, 0.0)
    R, c, ext = element_frame(plate)
    assert np.allclose(ext, (1.2, 0.0, 2.4), atol=1e-9) and np.allclose(c, (1.0, 2.0, 1.2), atol=1e-9)
    assert np.allclose(R[:, 2], (0, 0, 1)) and abs(abs(R[:, 1] @ R0[:, 1]) - 1) < 1e-9
    flat = np.array([[x, y, 0.3] for x in (0.0, 2.0) for y in (0.0, 1.0)])
    R, c, ext = element_frame(flat)
    assert np.allclose(R[:, 1], (0, 0, 1)) and np.allclose(ext, (2.0, 0.0, 1.0), atol=1e-9)
    rng = np.random.default_rng(4)
    tilted = (rng.uniform(-1, 1, (50, 3)) * (1.5, 0.7, 0.0)) @ trimesh.transformations.rotation_matrix(
        0.6, (1, 2, 0.5))[:3, :3].T
    T, e = oriented_bounds(tilted)
    local = transform_points(T, tilted)
    assert np.allclose(local.min(axis=0), -e / 2, atol=1e-9) and np.allclose(local.max(axis=0), e / 2, atol=1e-9)
    assert e.min() < 1e-9 and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    T, e = oriented_bounds(np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2]]))
    assert np.allclose(sorted(e), (0, 0, np.sqrt(12)), atol=1e-9)
    T, e = oriented_bounds(np.array([[1.0, 2.0, 3.0]]))
    assert np.allclose(e, 0) and np.allclose(transform_points(T, np.array([[1.0, 2.0, 3.0]])), 0)
    box = rng.uniform(-1, 1, (300, 3)) * (2.0, 0.1, 1.0)
    assert np.allclose(oriented_bounds(box)[1], trimesh.bounds.oriented_bounds(box)[1])
    for bad in (np.array([[0.0, 0, np.nan]]), np.zeros((0, 3))):
        with pytest.raises(ViewselError, match="non-finite|no points"):
            oriented_bounds(bad)


def test_a_surface_thickened_is_a_closed_panel():
    import trimesh

    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    V, F = thicken(v, f, np.array([0.0, 1.0, 0.0]), 0.1)
    mesh = trimesh.Trimesh(V, F, process=True)
    assert mesh.is_watertight and abs(abs(mesh.volume) - 0.1) < 1e-9


# --------------------------------------------------------------------------- selectors

def test_selectors_match_globs_superclasses_sub_layers_and_tags():
    ident = {"name": "Wand-Int-ERDG-1", "global_id": "2ptk1k", "classes": ["IfcWallStandardCase", "IfcWall",
             "IfcBuildingElement", "IfcElement"], "storey": "Erdgeschoss", "layer": "Model::Walls::Interior",
             "tags": {"Pset_WallCommon.IsExternal": "False", "IsExternal": "False"}}
    yes = [{"name": "wand-int-*"}, {"ifc_class": "IfcWall"}, {"ifc_class": "IfcBuilding*"}, {"storey": "Erd*"},
           {"layer": "Walls"}, {"layer": "Model::Walls"}, {"tag": "IsExternal=false"},
           {"tag": "Pset_WallCommon.*=False"}, {"name": "Wand*", "storey": "Erdgeschoss"}]
    no = [{"name": "Wand-Ext-*"}, {"ifc_class": "IfcSlab"}, {"storey": "Dach*"}, {"layer": "Slabs"},
          {"tag": "IsExternal=True"}, {"name": "Wand*", "storey": "Dachgeschoss"}, {"object_id": "*"}]
    assert all(matches(Selector(**s), ident) for s in yes)
    assert not any(matches(Selector(**s), ident) for s in no)


def test_an_ifc_in_millimetres_becomes_a_task_by_the_site_section_alone(tmp_path, house_ifc):
    cfg = load_config(_config(house_ifc.parent, house_ifc))
    src = read_site(house_ifc, cfg)
    objs = {o.name: o for o in build_objects(src)}
    assert src.units == "millimetre"
    # furniture and the upper storey are left out, the stud wall is one target made of its six parts
    assert not {"Table", "Wardrobe", "Floor OG", "Wall-OG-South"} & set(objs)
    target = objs["Stud wall W1"]
    assert target.layer == "target" and target.order == 1
    v, f = target.mesh_world()
    assert len(f) == 12 * len(stud_wall_parts())
    lo, hi = v.min(axis=0), v.max(axis=0)
    cx, cy = STUD_WALL["centre"]
    assert np.allclose(lo, (cx - 0.6, cy - 0.05, 0.0), atol=1e-6) and np.allclose(hi, (cx + 0.6, cy + 0.05, 2.4), atol=1e-6)
    # its normal is its thickness axis on the side of the robot's base (y = 1.5, south of the wall)
    assert np.allclose(target.normal, (0, -1, 0), atol=1e-9)
    # the rack copy stands at the rack, facing the rack's left (+x for a heading of -90 deg), same measures
    mat = objs["Stud wall W1_material"]
    assert mat.layer == "material" and mat.type == target.type
    mv, _ = mat.mesh_world()
    assert np.isclose(mv[:, 2].min(), 0.0, atol=1e-9) and np.allclose(mat.pick_direction, (-1, 0, 0), atol=1e-9)
    assert np.isclose(mat.offset, 0.05, atol=1e-9)
    assert np.allclose(mat.object2world[:3, 3], (1.1, 1.3, 1.2), atol=1e-9)
    # the floor is the ground floor's slab (the upper one is excluded), the walls stand
    assert [o.name for o in objs.values() if o.is_floor] == ["Floor EG"]
    assert {"Wall-South", "Wall-North", "Wall-West", "Wall-East"} <= set(objs)


def test_floor_auto_picks_the_targets_storey_and_warns(tmp_path, house_ifc):
    site = {**SITE, "exclude": [{"ifc_class": "IfcFurnishingElement"}]}
    src = read_site(house_ifc, load_config(_config(house_ifc.parent, house_ifc, site)))
    objs = build_objects(src)
    assert [o.name for o in objs if o.is_floor] == ["Floor EG"]
    warning = [n for n in src.notes if n.startswith("warning: floor slabs at")]
    assert warning and "0.00" in warning[0] and "2.85" in warning[0] and "Floor EG" in warning[0]
    src = read_site(house_ifc, load_config(_config(house_ifc.parent, house_ifc, {**site, "floor": "all"})))
    assert sorted(o.name for o in build_objects(src) if o.is_floor) == ["Floor EG", "Floor OG"]


def test_a_rhino_model_with_an_architects_layers(tmp_path):
    ids = write_house_3dm(tmp_path / "house.3dm")
    site = {"exclude": [{"layer": "Furniture"}],
            "targets": [{"select": {"object_id": ids["panel"].upper() if hasattr(ids["panel"], "upper") else str(ids["panel"])}, "order": 1}],
            "materials": {"from_targets": {"position": [1.1, 1.3, 0.0], "yaw_deg": -90}},
            "floor": {"height": 0.0, "polygon": [[0, 0], [6, 0], [6, 5], [0, 5]]}}
    cfg = load_config(_config(tmp_path, tmp_path / "house.3dm", site))
    objs = {o.name: o for o in build_objects(read_site(tmp_path / "house.3dm", cfg))}
    assert "T1" in objs and objs["T1"].layer == "target"  # unnamed in the model: named by its order
    assert not {"Table", "Wardrobe"} & set(objs)
    assert [o.name for o in objs.values() if o.is_floor] == ["site_floor"]
    assert "Floor" in objs and not objs["Floor"].is_floor  # the given floor wins over the model's slab
    # a layer selects its sub-layers: Walls matches the panel on Walls::Interior too
    site2 = {**site, "exclude": [{"layer": "Furniture"}, {"layer": "Walls"}]}
    objs2 = {o.name for o in build_objects(read_site(tmp_path / "house.3dm",
                                                     load_config(_config(tmp_path, tmp_path / "house.3dm", site2))))}
    assert "T1" in objs2 and not {"Wall-South", "Wall-North"} & objs2
    # a selector that matches many suggests the keys a Rhino file has, not IFC's
    many = {**site, "targets": [{"select": {"layer": "Walls"}, "order": 1}]}
    with pytest.raises(ViewselError, match=r"matches \d+ elements .*add keys \(layer, object_id, name, tag\)") as e:
        read_site(tmp_path / "house.3dm", load_config(_config(tmp_path, tmp_path / "house.3dm", many)))
    assert "global_id" not in str(e.value)


# --------------------------------------------------------------------------- bad input: one line, exit 2

def _one_line(res) -> str:
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


@pytest.mark.parametrize("site, words", [
    ({**SITE, "targets": [{"select": {"name": "No such wall"}, "order": 1}]}, ["site.targets[0]", "matches no element", "viewsel inspect"]),
    ({**SITE, "targets": [{"select": {"ifc_class": "IfcWall"}, "order": 1}]}, ["site.targets[0]", "matches 6 elements", "Wall-South"]),
    ({**SITE, "exclude": [{"ifc_class": "IfcSlab"}]}, ["no floor slab", "site.floor"]),
    ({**SITE, "targets": [{"select": {"colour": "red"}, "order": 1}]}, ["site.targets[0].select.colour", "unknown key"]),
    ({**SITE, "targets": [{"select": {"tag": "IsExternal"}, "order": 1}]}, ["key=value"]),
    ({**SITE, "targets": [{"select": {}, "order": 1}]}, ["at least one of"]),
])
def test_bad_site_sections(tmp_path, house_ifc, cli_runner, cli_app, site, words):
    import shutil

    bim = tmp_path / "house.ifc"
    shutil.copy(house_ifc, bim)
    config = _config(tmp_path, bim, site)
    line = _one_line(cli_runner.invoke(cli_app, ["extract-bim", str(bim), "-o", str(tmp_path / "run"), "--config",
                                                 str(config)]))
    for w in words:
        assert w in line, line
    assert not (tmp_path / "run" / "bim").exists()


# --------------------------------------------------------------------------- installing against neighbours

@pytest.mark.slow
def test_a_wall_installed_against_a_corner_wall_and_one_overlapping_it(tmp_path, cli_runner, cli_app):
    from viewsel.records.docs import OpInfo

    flush = write_house_ifc(tmp_path / "flush.ifc", corner=0.0)
    cfg = load_config(_config(tmp_path, flush))
    run_stage("extract-bim", tmp_path / "flush", cfg)
    run_stage("plan", tmp_path / "flush", cfg)
    op = OpInfo.load(tmp_path / "flush" / "ops" / "02_place_Stud-wall-W1" / "op.json")
    # the final approach may touch the corner wall; it is the only segment that may
    allowed = [(s["kind"], sorted(tuple(p) for p in s.get("allowed_contacts", []))) for s in op["segments"]]
    assert any(k == "approach" and ["Stud wall W1_material", "Wall-Corner"] in [list(p) for p in a] for k, a in allowed), allowed
    assert not any(k != "approach" and any("Wall-Corner" in p for p in a) for k, a in allowed), allowed
    deep = write_house_ifc(tmp_path / "deep.ifc", corner=0.05)
    cfg = load_config(_config(tmp_path, deep))
    run_stage("extract-bim", tmp_path / "deep", cfg)
    with pytest.raises(ViewselError, match=r"op 01_pick_Stud-wall-W1: target 'Stud wall W1' at its installed pose "
                                           r"overlaps 'Wall-Corner' by 5[0-3] mm, more than plan.install_clearance = 10 mm"):
        run_stage("plan", tmp_path / "deep", cfg)


# --------------------------------------------------------------------------- inspect and the whole chain

def test_inspect_reports_units_storeys_classes_floors_and_selectors(tmp_path, house_ifc, cli_runner, cli_app):
    config = _config(house_ifc.parent, house_ifc)
    res = cli_runner.invoke(cli_app, ["--json", "inspect", str(house_ifc), "--config", str(config), "--out",
                                      str(tmp_path / "plans")])
    assert res.exit_code == 0, res.output
    r = json.loads(res.output)
    assert r["units"] == "millimetre" and r["scale_to_metres"] == 0.001
    assert [(s["name"], s["elevation_m"]) for s in r["storeys"]] == [("EG", 0.0), ("OG", 2.6)]
    assert r["classes"] == {"IfcFurniture": 2, "IfcSlab": 2, "IfcWall": 5, "IfcWallElementedCase": 1}
    assert sorted(f["top_m"] for f in r["floor_slabs"]) == [0.0, 2.85]
    assert np.allclose(r["bounding_box_m"]["size"], (6.4, 5.4, 5.45))
    sel = {s["key"]: s for s in r["selectors"]}
    assert sel["site.targets[0]"]["ok"] and len(sel["site.exclude[0]"]["matches"]) == 2
    assert sorted(p.rsplit("/", 1)[-1] for p in r["pictures"]) == ["plan_EG.png", "plan_OG.png"]
    assert all((tmp_path / "plans" / n).stat().st_size > 10_000 for n in ("plan_EG.png", "plan_OG.png"))
    text = cli_runner.invoke(cli_app, ["inspect", str(house_ifc), "--config", str(config), "--no-pictures"]).output
    assert "storeys: EG at 0.00 m, OG at 2.60 m" in text and "ok site.targets[0]" in text


AUTO = {**ROBOTS, "construction": {"base_position": "auto"}}


@pytest.mark.slow
def test_run_all_on_the_ifc_by_its_site_section_with_the_base_placed_by_plan(tmp_path, house_ifc, cli_runner, cli_app):
    import shutil

    from viewsel.run.provenance import manifest_is_fresh
    from viewsel.records.docs import OpInfo
    from viewsel.run.registry import stage

    bim = tmp_path / "house.ifc"
    shutil.copy(house_ifc, bim)
    site = {**SITE, "targets": [{"select": {"ifc_class": "IfcWallElementedCase"}, "order": 1, "normal": [0, -1, 0]}]}
    config = _config(tmp_path, bim, site, robots=AUTO, simulate={"enabled": False}, summarize={"pictures": False})
    res = cli_runner.invoke(cli_app, ["run-all", str(config), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    ops = json.loads((tmp_path / "run" / "summary.json").read_text())["ops"]
    assert [(o["kind"], o["target"]) for o in ops] == [("pick", "Stud wall W1"), ("place", "Stud wall W1")]
    assert min(o["coverage"] for o in ops) >= 0.97, ops
    # the searched base: in op.json, the same for the pick and the place, south of the wall (its normal's side)
    bases = [OpInfo.load(tmp_path / "run" / "ops" / o["op"] / "op.json")["base"] for o in ops]
    assert bases[0] == bases[1] and bases[0]["from"] == "robots.construction.base_position: auto"
    assert bases[0]["position"][1] < STUD_WALL["centre"][1] - 0.7
    # robot keys are plan's: extract-bim stays fresh when they change (the target's normal is given: left to
    # its default it is on the base's side, and extract-bim reads the base keys)
    s = stage("extract-bim")
    for sets in ([], ["robots.construction.base_position=[3.0, 1.5, 0.0]"], ["robots.construction.base_yaw_deg=45"]):
        cfg = load_config(config, sets)
        assert manifest_is_fresh(s.manifest_path(tmp_path / "run"), cfg.section(s.name), cfg=cfg), sets
    # another model under the same config is another scene: extract-bim is stale
    write_house_ifc(bim, with_upper_storey=False)
    cfg = load_config(config)
    assert not manifest_is_fresh(s.manifest_path(tmp_path / "run"), cfg.section(s.name), cfg=cfg)


@pytest.mark.slow
def test_run_all_on_the_3dm_by_its_site_section(tmp_path, cli_runner, cli_app):
    ids = write_house_3dm(tmp_path / "house.3dm")
    site = {"exclude": [{"layer": "Furniture"}],
            "targets": [{"select": {"object_id": str(ids["panel"])}, "order": 1}],
            "materials": {"from_targets": {"position": [1.1, 1.3, 0.0], "yaw_deg": -90}},
            "floor": {"select": [{"layer": "Slabs"}]}}
    config = _config(tmp_path, tmp_path / "house.3dm", site, robots=AUTO, simulate={"enabled": False},
                     summarize={"pictures": False})
    res = cli_runner.invoke(cli_app, ["run-all", str(config), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    ops = json.loads((tmp_path / "run" / "summary.json").read_text())["ops"]
    assert len(ops) == 2 and min(o["coverage"] for o in ops) >= 0.97, ops
    scene = json.loads((tmp_path / "run" / "bim" / "scene.json").read_text())
    assert scene["source"]["units"] == "millimeters"
    assert [o["name"] for o in scene["objects"] if o["role"] == "floor"] == ["Floor"]  # the Slabs layer's mesh
    line = _one_line(cli_runner.invoke(cli_app, ["extract-bim", str(tmp_path / "house.3dm"), "-o", str(tmp_path / "x"),
                                                 "--config", str(_config(tmp_path, tmp_path / "house.3dm", {
                                                     **site, "floor": {"select": [{"layer": "Roof"}]}}))]))
    assert "site.floor.select {layer: Roof} matches no element" in line


def test_a_target_facing_away_from_the_base_is_named_before_any_ik(tmp_path, house_ifc):

    robots = {**ROBOTS, "construction": {"base_position": [3.0, 4.3, 0.0], "base_yaw_deg": 0}}
    site = {**SITE, "targets": [{"select": {"ifc_class": "IfcWallElementedCase"}, "order": 1, "normal": [0, -1, 0]}]}
    cfg = load_config(_config(house_ifc.parent, house_ifc, site, robots=robots))
    run_stage("extract-bim", tmp_path / "run", cfg)
    with pytest.raises(ViewselError, match=r"op 01_pick_Stud-wall-W1: the gripper would have to come from the far "
                                           r"side of target 'Stud wall W1' .*flip its normal"):
        run_stage("plan", tmp_path / "run", cfg)


def test_site_units_overrides_the_files_and_units_that_look_wrong_warn(tmp_path, house_ifc):
    from viewsel.stages.extract_bim import _unit_warnings
    from viewsel.bim.floor import floor_polygons

    def warnings(units):
        src = read_site(house_ifc, load_config(_config(house_ifc.parent, house_ifc, {**SITE, "units": units})))
        objs = build_objects(src)
        polys = floor_polygons([o.mesh_world() for o in objs if o.is_floor], 0.01)
        return src, _unit_warnings(src, objs, polys)

    src, w = warnings("cm")
    v = np.concatenate([o.vertices for o in src.objects])
    assert np.isclose(v[:, 0].max() - v[:, 0].min(), 64.0) and "by site.units, the file says millimetre" in src.units
    assert w == []
    _, w = warnings("m")  # millimetres read as metres: 6.4 km
    assert len(w) == 1 and "6.4 km" in w[0] and "unit" in w[0]
    with pytest.raises(ViewselError, match="site.units: unknown length unit 'furlong'"):
        warnings("furlong")


@pytest.mark.slow
def test_the_base_search_keeps_the_previous_base_and_stands_in_front_of_the_face(tmp_path, house_ifc):
    from viewsel.planning.base_search import first_bases
    from viewsel.bim.scene import load_scene
    from viewsel.planning.construction import AUTO as KEY, BasePose
    from viewsel.planning.planner import Planner, nearest_material
    from viewsel.planning.site import Site

    cfg = load_config(_config(house_ifc.parent, house_ifc, robots=AUTO))
    run_stage("extract-bim", tmp_path / "run", cfg)
    scene = load_scene(tmp_path / "run")
    planner = Planner(cfg, scene)
    site = Site.initial(scene)
    target = scene.targets[0]
    material = nearest_material(target, site.remaining)
    grid = site.grid(scene, scene.env_grid(), None)
    found = first_bases(planner, scene, site, target, material, None, 0.25, grid, 5)
    assert len(found) == 5
    for (x, y, z), yaw in found:
        a1 = np.array([x, y]) + rot_z(math.radians(yaw))[:2, :2] @ planner.reach_origin_local[:2]
        assert (a1 - target.position[:2]) @ target.normal[:2] > 0.7 and z == 0.0
    prev = BasePose(found[3][0], found[3][1], KEY)
    again = first_bases(planner, scene, site, target, material, prev, 0.25, grid, 2)
    assert again[0] == found[3]
    # a base standing in the wall qualifies never
    inside = BasePose((STUD_WALL["centre"][0], STUD_WALL["centre"][1], 0.0), 0.0, KEY)
    assert first_bases(planner, scene, site, target, material, inside, 0.25, grid, 1)[0] != inside.position


def test_inspect_a_3dm_lists_its_layers_and_draws_one_plan(tmp_path, cli_runner, cli_app):
    write_house_3dm(tmp_path / "house.3dm")
    res = cli_runner.invoke(cli_app, ["--json", "inspect", str(tmp_path / "house.3dm"), "--out", str(tmp_path / "p")])
    assert res.exit_code == 0, res.output
    r = json.loads(res.output)
    assert r["format"] == "rhino" and r["units"] == "millimeters" and r["storeys"] == []
    assert {x["path"]: x["objects"] for x in r["layers"]} == {"Walls": 4, "Walls::Interior": 1, "Slabs": 1,
                                                                 "Furniture": 2}
    assert np.allclose(r["bounding_box_m"]["size"], (6.4, 5.4, 2.85))
    assert [p.rsplit("/", 1)[-1] for p in r["pictures"]] == ["plan.png"]
    res = cli_runner.invoke(cli_app, ["inspect", str(tmp_path / "nothing.ifc")])
    assert res.exit_code == 2 and "BIM file not found" in res.output
