"""Read viewsel's own ``.yaml`` scene: boxes and mesh files, for hand-made scenes and tests.

::

    units: m                 # m, mm, cm, dm, in, ft: every length below and in the mesh files
    description: optional text
    objects:
      - name: floor
        layer: as-built      # as-built | materials | targets (same spellings as the Rhino layers)
        role: floor
        boxes:               # boxes in the object's own frame
          - {size: [9, 8, 0.2], position: [0, 0, -0.1]}
      - name: wall
        layer: as-built
        box: {size: [9, 0.15, 3], position: [0, 3.9, 1.5], rotation_rpy_deg: [0, 0, 0]}
      - name: M1
        layer: materials
        type: stud_frame
        mesh: meshes/stud_frame.obj    # PLY, OBJ or STL (trimesh), relative to this file
        position: [-0.2, -1.65, 1.32]
        rotation: [0.7071, 0, 0, 0.7071]   # quaternion w, x, y, z (or rotation_rpy_deg)
        pick_direction: [0, -1, 0]
        offset: 0.0445
      - name: T1
        layer: targets
        type: stud_frame
        mesh: meshes/stud_frame.obj
        position: [-0.2, 1.55, 1.2]
        normal: [0, -1, 0]
        order: 1

Each object has exactly one of ``box``, ``boxes`` or ``mesh``, given in the
object's own frame. ``position`` and the rotation place that frame: for a
material its stored pose, for a target the installed pose (rotation from the
normal unless given), for an as-built object wherever it stands (default: the
world origin). Attribute keys are those of ``viewsel.bim``'s docstring.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewsel.bim.build import element_rotation, rotation_from_attributes
from viewsel.bim.shapes import box_mesh, merge_meshes
from viewsel.bim.source import BimSource, SourceObject, canonical_key, canonical_layer, parse_numbers, unit_scale
from viewsel.geometry.transforms import make_transform, transform_points
from viewsel.io.bounded import load_yaml, read_text
from viewsel.io.errors import ViewselError

_TOP_KEYS = {"units", "objects", "description", "name"}
_GEOMETRY_KEYS = ("box", "boxes", "mesh")
_OBJECT_KEYS = {"name", "layer"} | set(_GEOMETRY_KEYS)
_BOX_KEYS = {"size", "position", "rotation", "rotation_rpy_deg"}


def _load_yaml(path: Path):
    text = read_text(path, "scene", "scene file", "a viewsel scene is UTF-8 YAML", text="YAML text")
    return load_yaml(text, str(path))


def _box(spec, what: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(spec, dict):
        raise ViewselError(f"{what}: a box is a mapping with size (and optionally position, rotation)")
    unknown = sorted(set(spec) - _BOX_KEYS)
    if unknown:
        raise ViewselError(f"{what}: unknown box key '{unknown[0]}'; a box has {', '.join(sorted(_BOX_KEYS))}")
    if "size" not in spec:
        raise ViewselError(f"{what}: a box needs size: [x, y, z]")
    size = parse_numbers(spec["size"], 3, f"{what}: size") * scale
    if np.any(size <= 0):
        raise ViewselError(f"{what}: box sizes must be positive, got {spec['size']}")
    pos = parse_numbers(spec.get("position", [0, 0, 0]), 3, f"{what}: position") * scale
    R = rotation_from_attributes(spec, what)
    return box_mesh(size, make_transform(R, pos))


def _mesh_file(value, base: Path, what: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    if not isinstance(value, str) or not value.strip():
        raise ViewselError(f"{what}: mesh must be a file path relative to the scene file")
    p = base / value
    if not p.is_file():
        raise ViewselError(f"{what}: mesh file {p} not found; the path is relative to the scene file")
    if p.suffix.lower() not in (".ply", ".obj", ".stl"):
        raise ViewselError(f"{what}: mesh file {p} has format '{p.suffix}'; use .ply, .obj or .stl")
    try:
        m = trimesh.load(p, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds of errors for broken files
        raise ViewselError(f"{what}: cannot read mesh file {p} ({type(e).__name__}: {e}); re-export it") from e
    v = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3) * scale
    f = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return v, f


def read_yaml_scene(path: Path) -> BimSource:
    """Read a viewsel .yaml scene into a BimSource (world meshes in metres)."""
    data = _load_yaml(path)
    if not isinstance(data, dict) or "objects" not in data:
        raise ViewselError(f"{path}: a viewsel scene is a mapping with an 'objects' list (and 'units');"
                           " a run config goes after --config, not as the BIM file")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ViewselError(f"{path}: unknown key '{unknown[0]}'; a scene has {', '.join(sorted(_TOP_KEYS))}")
    units = str(data.get("units", "m"))
    scale = unit_scale(units, f"{path}: units")
    if not isinstance(data["objects"], list):
        raise ViewselError(f"{path}: 'objects' must be a list of objects")
    objects: list[SourceObject] = []
    for i, spec in enumerate(data["objects"]):
        if not isinstance(spec, dict):
            raise ViewselError(f"{path}: objects[{i}] must be a mapping (name:, layer:, box: / boxes: / mesh:, ...)")
        name = str(spec.get("name", "") or "")
        label = f"object '{name}'" if name else f"objects[{i}]"
        what = f"{path}: {label}"
        attrs = {}
        for k, v in spec.items():
            ck = canonical_key(k) if k not in _OBJECT_KEYS else None
            if k not in _OBJECT_KEYS and (ck is None or ck == "layer"):
                raise ViewselError(f"{what}: unknown key '{k}'; see `src/viewsel/bim/yaml_scene.py` for the scene format")
            if ck is not None:
                attrs[ck] = v
        layer = canonical_layer(str(spec.get("layer", "")))
        if layer is None:
            raise ViewselError(f"{what}: layer must be as-built, materials or targets, got {spec.get('layer')!r}")
        given = [k for k in _GEOMETRY_KEYS if k in spec]
        if len(given) != 1:
            raise ViewselError(f"{what}: give exactly one of box, boxes or mesh (found {', '.join(given) or 'none'})")
        if given[0] == "box":
            v, f = _box(spec["box"], what, scale)
        elif given[0] == "boxes":
            if not isinstance(spec["boxes"], list):
                raise ViewselError(f"{what}: boxes must be a list of boxes")
            v, f = merge_meshes(_box(b, f"{what} box {j}", scale) for j, b in enumerate(spec["boxes"]))
        else:
            v, f = _mesh_file(spec["mesh"], path.parent, what, scale)
        if layer != "as_built" and "position" not in attrs:
            raise ViewselError(f"{what}: no position; give the position of the element's frame (its centre)")
        R = element_rotation(layer, attrs, None, what)
        p = parse_numbers(attrs.get("position", [0, 0, 0]), 3, f"{what}: position") * scale
        v = transform_points(make_transform(R, p), v)
        objects.append(SourceObject(name=name, layer=layer, attributes=attrs, vertices=v, faces=f,
                                    where=f"{label} (layer {spec.get('layer')})"))
    if not any(o.layer == "target" for o in objects):
        raise ViewselError(f"{path}: no object has layer 'targets'; add the elements to install")
    return BimSource(path=path, format="yaml", units=units, scale=scale, objects=objects)
