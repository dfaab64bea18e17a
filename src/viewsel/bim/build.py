"""From what a reader found to the scene: element frames, local meshes, names and every check of Table 1.

Element frames (shared by all formats, see the module docstring of
``viewsel.bim``): a material's rotation is its ``rotation`` attribute, else
the rotation the format gives (IFC placement), else identity; a target's is
its ``rotation`` attribute (whose +y must agree with the normal), else
``transforms.frame_from_normal(normal)``. The position is the ``position``
attribute, else the centre of the mesh's bounding box in that frame. As-built
objects keep their world mesh and an identity pose.
"""

from __future__ import annotations

import math
import re
from typing import Optional

import numpy as np

from viewsel.bim.scene import MESH_DIR, SceneObject
from viewsel.bim.source import BimSource, SourceObject, parse_float, parse_int, parse_numbers
from viewsel.geometry.transforms import (frame_from_normal, invert_transform, make_transform, quat_to_matrix,
                                         rpy_to_matrix, transform_points)
from viewsel.io.errors import ViewselError

ROLES = ("", "floor")
NORMAL_AGREEMENT_DEG = 1.0
"""A target's rotation attribute must put its +y within this of its normal, degrees."""
EXTENT_TOLERANCE = 0.02
"""A material and a target of one type must measure the same in their own frames within this, metres."""


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise ViewselError(f"{what}: must not be the zero vector")
    return v / n


def rotation_from_attributes(attrs: dict, what: str) -> Optional[np.ndarray]:
    """The (3, 3) rotation given by ``rotation`` (quaternion w, x, y, z) or ``rotation_rpy_deg`` (roll, pitch, yaw), or None."""
    if "rotation" in attrs and "rotation_rpy_deg" in attrs:
        raise ViewselError(f"{what}: give either rotation (w, x, y, z) or rotation_rpy_deg, not both")
    if "rotation" in attrs:
        q = parse_numbers(attrs["rotation"], 4, f"{what}: rotation (quaternion w, x, y, z)")
        return quat_to_matrix(_unit(q, f"{what}: rotation"))
    if "rotation_rpy_deg" in attrs:
        rpy = parse_numbers(attrs["rotation_rpy_deg"], 3, f"{what}: rotation_rpy_deg (roll, pitch, yaw in degrees)")
        return rpy_to_matrix(np.radians(rpy))
    return None


def element_rotation(layer: str, attrs: dict, native_rotation: Optional[np.ndarray], what: str) -> np.ndarray:
    """The (3, 3) rotation of an object's own frame (see the module docstring)."""
    R = rotation_from_attributes(attrs, what)
    if layer == "target":
        normal = _unit(parse_numbers(_required(attrs, "normal", what, "x, y, z"), 3, f"{what}: normal"), f"{what}: normal")
        if R is None:
            return frame_from_normal(normal)
        angle = math.degrees(math.acos(float(np.clip(R[:, 1] @ normal, -1.0, 1.0))))
        if angle > NORMAL_AGREEMENT_DEG:
            raise ViewselError(f"{what}: its rotation puts the element's +y {angle:.1f} deg from its normal;"
                               " make them agree or drop the rotation")
        return R
    if R is not None:
        return R
    if native_rotation is not None:
        return np.asarray(native_rotation, dtype=np.float64)
    return np.eye(3)


def _required(attrs: dict, key: str, what: str, example: str):
    if key not in attrs or attrs[key] is None or (isinstance(attrs[key], str) and not attrs[key].strip()):
        raise ViewselError(f"{what}: no '{key}' attribute; add it (e.g. {key} = {example})")
    return attrs[key]


def _safe_file_name(name: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "object"
    stem, k = base, 2
    while stem.lower() in taken:
        stem = f"{base}_{k}"
        k += 1
    taken.add(stem.lower())
    return stem


def _unique_name(name: str, taken: set[str]) -> str:
    """As-built objects need no name in Table 1, but scene.json needs a unique one: 'as_built_001', 'wall_2', ..."""
    if name and name not in taken:
        taken.add(name)
        return name
    k = 1
    while True:
        k += 1
        cand = f"{name}_{k}" if name else f"as_built_{k - 1:03d}"
        if cand not in taken:
            taken.add(cand)
            return cand


def _type_of(attrs: dict) -> str:
    t = attrs.get("type")
    return "" if t is None else str(t).strip()


def _make_object(src: BimSource, obj: SourceObject, name: str, mesh_file: str) -> SceneObject:
    what = f"{src.path}: {obj.where}"
    v = np.asarray(obj.vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(obj.faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        raise ViewselError(f"{what}: its mesh has no triangles; give it a mesh with faces or delete it")
    if f.min() < 0 or f.max() >= len(v) or not np.all(np.isfinite(v)):
        raise ViewselError(f"{what}: its mesh is broken (face indices out of range or non-finite vertices); re-export it")
    attrs = obj.attributes
    role = str(attrs.get("role", "") or "").strip().lower()
    if role not in ROLES:
        raise ViewselError(f"{what}: unknown role '{role}'; use role = floor or leave it empty")
    if role == "floor" and obj.layer != "as_built":
        raise ViewselError(f"{what}: role 'floor' is only for as-built objects; move it to the As-built layer")
    kind = _type_of(attrs)
    if obj.layer == "as_built":
        return SceneObject(name=name, layer="as_built", type=kind, role=role, mesh=mesh_file,
                           object2world=np.eye(4), _mesh_cache=(v, f))
    if not kind:
        raise ViewselError(f"{what}: no 'type' attribute; add it (e.g. type = stud_frame) so targets find their material")
    R = element_rotation(obj.layer, attrs, obj.native_rotation, what)
    if "position" in attrs:
        p = parse_numbers(attrs["position"], 3, f"{what}: position") * src.scale
    else:
        local = v @ R
        p = R @ ((local.min(axis=0) + local.max(axis=0)) / 2.0)
    o2w = make_transform(R, p)
    local_v = transform_points(invert_transform(o2w), v)
    o = SceneObject(name=name, layer=obj.layer, type=kind, role="", mesh=mesh_file, object2world=o2w,
                    _mesh_cache=(local_v, f))
    if obj.layer == "material":
        o.pick_direction = _unit(parse_numbers(_required(attrs, "pick_direction", what, "0, 1, 0"), 3,
                                               f"{what}: pick_direction"), f"{what}: pick_direction")
        o.offset = parse_float(_required(attrs, "offset", what, "half the element's thickness"), f"{what}: offset") * src.scale
    else:
        o.position = p
        o.normal = R[:, 1].copy()
        if "order" not in attrs or attrs["order"] is None or str(attrs["order"]).strip() == "":
            raise ViewselError(f"{what}: target has no 'order' attribute; add order = 1, 2, ... (its place in the"
                               " installation sequence)")
        o.order = parse_int(attrs["order"], f"{what}: order")
    return o


def _extent(o: SceneObject) -> np.ndarray:
    v, _ = o.mesh_local()
    return v.max(axis=0) - v.min(axis=0)


def build_objects(src: BimSource) -> list[SceneObject]:
    """Scene objects from a reader's output, in layer order (as-built, materials, targets by order), all checked.

    Meshes are held in memory (``mesh_local()`` works without files). Raises
    ViewselError for anything Table 1 needs and the file lacks.
    """
    named = [o for o in src.objects if o.layer != "as_built"]
    seen: dict[str, str] = {}
    for o in named:
        if not o.name.strip():
            raise ViewselError(f"{src.path}: {o.where} has no name; name every material and target")
        key = o.name.strip()
        if key in seen:
            raise ViewselError(f"{src.path}: two objects are named '{key}' ({seen[key]} and {o.where});"
                               " material and target names must be unique")
        seen[key] = o.where
    taken_names = set(seen)
    taken_files: set[str] = set()
    built: list[SceneObject] = []
    for layer in ("as_built", "material", "target"):
        for o in (x for x in src.objects if x.layer == layer):
            name = o.name.strip()
            if layer == "as_built":
                name = _unique_name(name, taken_names)
            mesh_file = f"{MESH_DIR}/{_safe_file_name(name, taken_files)}.ply"
            built.append(_make_object(src, o, name, mesh_file))
    targets = sorted((o for o in built if o.layer == "target"), key=lambda o: o.order)
    if not targets:
        raise ViewselError(f"{src.path}: no targets found; put the elements to install on the Targets layer or name them"
                              " in the config's site.targets")
    orders = [t.order for t in targets]
    dup = sorted({x for x in orders if orders.count(x) > 1})
    if dup:
        names = [t.name for t in targets if t.order == dup[0]]
        raise ViewselError(f"{src.path}: targets {', '.join(names)} share order {dup[0]}; give each target its own order")
    materials = [o for o in built if o.layer == "material"]
    for kind in sorted({t.type for t in targets}):
        need = [t for t in targets if t.type == kind]
        have = [m for m in materials if m.type == kind]
        if not have:
            known = ", ".join(sorted({m.type for m in materials})) or "none"
            raise ViewselError(f"{src.path}: target '{need[0].name}' has type '{kind}' but no material has that type"
                               f" (material types: {known}); add a material of type '{kind}' or fix the target's type")
        if len(have) < len(need):
            raise ViewselError(f"{src.path}: {len(need)} targets of type '{kind}' but only {len(have)} material(s);"
                               " add materials or remove targets")
        ref = _extent(have[0])
        for o in have[1:] + need:
            ext = _extent(o)
            if np.any(np.abs(ext - ref) > EXTENT_TOLERANCE):
                fix = (f"check material '{have[0].name}''s rotation (its x must be the length, y the thickness, z "
                       f"the height, as the target's) or, if the material is right, target '{o.name}''s normal"
                       if o.layer == "target" else f"check the rotation of '{o.name}' or of '{have[0].name}'")
                raise ViewselError(
                    f"{src.path}: '{o.name}' measures {ext[0]:.3f} x {ext[1]:.3f} x {ext[2]:.3f} m in its own frame but"
                    f" material '{have[0].name}' of the same type {ref[0]:.3f} x {ref[1]:.3f} x {ref[2]:.3f} m;"
                    f" {fix} (x length, y thickness, z height)")
    if not any(o.is_floor for o in built):
        raise ViewselError(f"{src.path}: no object has role 'floor'; give the floor slab (an as-built object) the"
                           " attribute role = floor, so the supervising robots know where they may stand")
    as_built = [o for o in built if o.layer == "as_built"]
    return as_built + materials + targets
