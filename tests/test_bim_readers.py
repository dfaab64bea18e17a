"""Tests of the three BIM readers: units to metres, layers, attribute keys, element frames."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from viewsel.bim.build import build_objects
from viewsel.bim.floor import floor_polygons
from viewsel.bim.shapes import box_mesh
from viewsel.bim.source import canonical_attributes, canonical_layer, parse_numbers
from viewsel.io.errors import ViewselError
from viewsel.stages.extract_bim import read_bim
from viewsel.geometry.transforms import frame_from_normal, make_transform, matrix_to_quat, transform_points

REPO = Path(__file__).resolve().parents[1]
FRAME = (1.2, 0.089, 2.4)


def _builder():
    spec = importlib.util.spec_from_file_location("build_samples", REPO / "src" / "viewsel" / "examples" / "bim" / "build_samples.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def write_3dm(path, objects, units="Meters"):
    """A .3dm from (layer path, name, vertices (n, 3) in file units, faces, user strings) tuples."""
    import rhino3dm

    model = rhino3dm.File3dm()
    model.Settings.ModelUnitSystem = getattr(rhino3dm.UnitSystem, units)
    index = {}
    for layer_path, *_ in objects:
        parent = None
        parts = layer_path.split("::")
        for depth in range(len(parts)):
            key = "::".join(parts[:depth + 1])
            if key not in index:
                lay = rhino3dm.Layer()
                lay.Name = parts[depth]
                if parent is not None:
                    lay.ParentLayerId = model.Layers[index[parent]].Id
                index[key] = model.Layers.Add(lay)
            parent = key
    for layer_path, name, v, f, strings in objects:
        mesh = rhino3dm.Mesh()
        for p in v:
            mesh.Vertices.Add(*map(float, p))
        for a, b, c in f:
            mesh.Faces.AddFace(int(a), int(b), int(c))
        attrs = rhino3dm.ObjectAttributes()
        attrs.Name = name
        attrs.LayerIndex = index[layer_path]
        for k, t in strings.items():
            attrs.SetUserString(k, t)
        model.Objects.AddMesh(mesh, attrs)
    assert model.Write(str(path), 8)
    return path


def _frame_world(pose, scale=1.0):
    v, f = box_mesh(FRAME)
    return transform_points(pose, v) / scale, f


def test_rhino_in_millimetres_gives_metres_and_reads_sub_layers(tmp_path):
    target_pose = make_transform(frame_from_normal((0, -1, 0)), (1.0, 2.0, 1.2))
    mat_pose = make_transform(frame_from_normal((1, 0, 0)), (-1.5, 0.5, 1.3))
    floor = box_mesh((4, 5, 0.2), make_transform(translation=(0, 0, -0.1)))
    path = write_3dm(tmp_path / "mm.3dm", [
        ("As-built::Slabs", "slab", floor[0] * 1000, floor[1], {"Role": "floor"}),
        ("materials::Rack A", "M1", *_frame_world(mat_pose, 1e-3),
         {"Type": "frame", "Position": "-1500, 500, 1300", "Rotation": ", ".join(map(str, matrix_to_quat(mat_pose[:3, :3]))),
          "Picking direction": "-1 0 0", "Offset": "44.5"}),
        ("TARGETS", "T1", *_frame_world(target_pose, 1e-3),
         {"type": "frame", "normal": "[0, -1, 0]", "order": "1"}),
        ("Notes", "ignored", floor[0], floor[1], {}),
    ], units="Millimeters")
    src = read_bim(path)
    assert src.format == "rhino" and src.scale == pytest.approx(1e-3)
    assert [o.layer for o in src.objects] == ["as_built", "material", "target"]
    objs = {o.name: o for o in build_objects(src)}
    assert set(objs) == {"slab", "M1", "T1"}
    m1, t1 = objs["M1"], objs["T1"]
    assert np.allclose(m1.object2world, mat_pose, atol=1e-6)
    assert m1.offset == pytest.approx(0.0445) and np.allclose(m1.pick_direction, [-1, 0, 0])
    # no position attribute: the target's centre comes from its mesh, in metres
    assert np.allclose(t1.position, [1.0, 2.0, 1.2], atol=1e-6) and np.allclose(t1.normal, [0, -1, 0])
    assert np.allclose(t1.object2world, target_pose, atol=1e-6)
    lv, _ = t1.mesh_local()
    assert np.allclose(lv.max(axis=0) - lv.min(axis=0), FRAME, atol=1e-6)
    polys = floor_polygons([objs["slab"].mesh_world()], 0.01)
    assert polys[0].area == pytest.approx(20.0)


def test_ifc_in_millimetres_gives_metres_and_maps_slabs_to_the_floor(tmp_path):
    b = _builder()
    objs = b.expand("case_study", b.SCENES["case_study"])
    path = tmp_path / "mm.ifc"
    b.write_ifc(path, "t", objs, "mm")
    assert "MILLI" in path.read_text()
    src = read_bim(path)
    assert src.format == "ifc" and src.scale == pytest.approx(1e-3) and "milli" in src.units
    built = {o.name: o for o in build_objects(src)}
    slab = built["floor_slab"]
    assert slab.role == "floor"  # from IfcSlab.PredefinedType FLOOR, the file sets no Role
    v, _ = slab.mesh_world()
    assert np.allclose(v.min(axis=0), [-4.5, -4.0, -0.2], atol=1e-6)
    for o in objs:
        if o.layer != "as_built":
            assert np.allclose(built[o.name].object2world, o.object2world, atol=1e-6), o.name
    assert built["M1"].offset == pytest.approx(0.0445)


def test_yaml_units_boxes_and_mesh_files(tmp_path):
    frame = trimesh.creation.box(extents=np.array(FRAME) * 100.0)  # in centimetres
    frame.export(tmp_path / "frame.stl")
    frame.export(tmp_path / "frame.ply")
    (tmp_path / "s.yaml").write_text("""
units: cm
objects:
  - {name: floor, layer: As-built, role: floor, box: {size: [400, 400, 20], position: [0, 0, -10]}}
  - name: M1
    layer: Materials
    type: frame
    mesh: frame.stl
    position: [100, 0, 130]
    rotation_rpy_deg: [0, 0, 90]
    PickDirection: [1, 0, 0]
    offset: 4.45
  - {name: T1, layer: targets, type: frame, mesh: frame.ply, position: [0, 150, 120], normal: [0, -1, 0], order: 1}
""")
    objs = {o.name: o for o in build_objects(read_bim(tmp_path / "s.yaml"))}
    m1 = objs["M1"]
    assert np.allclose(m1.object2world[:3, 3], [1.0, 0.0, 1.3])
    assert np.allclose(m1.object2world[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-9)  # yaw 90 deg
    assert m1.offset == pytest.approx(0.0445)
    lv, _ = objs["T1"].mesh_local()
    assert np.allclose(lv.max(axis=0), np.array(FRAME) / 2)
    assert np.allclose(objs["T1"].position, [0.0, 1.5, 1.2])
    v, _ = objs["floor"].mesh_world()
    assert np.allclose(v.max(axis=0), [2.0, 2.0, 0.0])


def test_a_target_rotation_must_agree_with_its_normal(tmp_path):
    q = ", ".join(map(str, matrix_to_quat(frame_from_normal((1, 0, 0)))))
    (tmp_path / "s.yaml").write_text(f"""
objects:
  - {{name: floor, layer: as-built, role: floor, box: {{size: [4, 4, 0.2]}}}}
  - {{name: M1, layer: materials, type: f, box: {{size: [1.2, 0.089, 2.4]}}, position: [1, 1, 1.3], pick_direction: [0, 1, 0], offset: 0.04}}
  - {{name: T1, layer: targets, type: f, box: {{size: [1.2, 0.089, 2.4]}}, position: [0, 0, 1.2], normal: [0, -1, 0], rotation: [{q}], order: 1}}
""")
    with pytest.raises(ViewselError, match="T1.*normal"):
        build_objects(read_bim(tmp_path / "s.yaml"))


def test_material_and_target_of_one_type_must_measure_the_same(tmp_path):
    (tmp_path / "s.yaml").write_text("""
objects:
  - {name: floor, layer: as-built, role: floor, box: {size: [4, 4, 0.2]}}
  - {name: M1, layer: materials, type: f, box: {size: [2.4, 0.089, 1.2]}, position: [1, 1, 1.3], pick_direction: [0, 1, 0], offset: 0.04}
  - {name: T1, layer: targets, type: f, box: {size: [1.2, 0.089, 2.4]}, position: [0, 0, 1.2], normal: [0, -1, 0], order: 1}
""")
    with pytest.raises(ViewselError, match="T1.*own frame.*M1"):
        build_objects(read_bim(tmp_path / "s.yaml"))


def test_names_layers_and_values_are_parsed_leniently():
    assert canonical_layer("As-built") == canonical_layer("as built") == canonical_layer("AS_BUILT") == "as_built"
    assert canonical_layer("Materials") == canonical_layer("material") == "material"
    assert canonical_layer("targets") == "target" and canonical_layer("Furniture") is None
    attrs = canonical_attributes({"Picking Direction": "0,1,0", "pick-direction": "x", "Colour": "red", "ORDER": "2"})
    assert set(attrs) == {"pick_direction", "order"}
    assert np.allclose(parse_numbers("(1, -2.5e-1 3)", 3, "v"), [1, -0.25, 3])
    assert np.allclose(parse_numbers([1, 2, 3, 4], 4, "q"), [1, 2, 3, 4])
    with pytest.raises(ViewselError, match="expected 3 numbers"):
        parse_numbers("1, 2", 3, "normal")
    with pytest.raises(ViewselError, match="expected 3 numbers"):
        parse_numbers("up", 3, "normal")


def test_unnamed_and_duplicate_as_built_objects_get_unique_names(tmp_path):
    (tmp_path / "s.yaml").write_text("""
objects:
  - {layer: as-built, role: floor, box: {size: [4, 4, 0.2]}}
  - {name: wall, layer: as-built, box: {size: [1, 1, 1]}}
  - {name: wall, layer: as-built, box: {size: [1, 1, 1]}, position: [2, 0, 0]}
  - {name: M1, layer: materials, type: f, box: {size: [1.2, 0.089, 2.4]}, position: [1, 1, 1.3], pick_direction: [0, 1, 0], offset: 0.04}
  - {name: T1, layer: targets, type: f, box: {size: [1.2, 0.089, 2.4]}, position: [0, 0, 1.2], normal: [0, -1, 0], order: 1}
""")
    names = [o.name for o in build_objects(read_bim(tmp_path / "s.yaml"))]
    assert names == ["as_built_001", "wall", "wall_2", "M1", "T1"]
