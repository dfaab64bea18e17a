"""The run config's ``site`` section applied to what a reader found: a model as an architect gives it becomes a task.

Two steps, so a reader can leave out what it need not tessellate:

1. ``assign`` (names only): every selector of ``site.targets`` and of a
   ``site.materials`` list must match exactly one element; those become targets
   and materials. What ``site.exclude`` matches is left out, and where
   ``site.include`` is given only what it matches stands as-built. Elements the
   model itself puts on viewsel's layers (Rhino layers, the IFC property set
   ``Viewsel``) keep them unless the section names them: the section wins where
   both speak. Without a site section, objects on no viewsel layer are left out
   (the model's own layers say everything).
2. ``complete`` (meshes): a target named by the section gets its frame from its
   geometry (x along its length, y its thickness axis, z up for an upright
   element), its normal on the side the construction robot's base is, its
   order and type; ``site.materials.from_targets`` stands a copy of each target
   on a rack; ``site.floor`` picks the floor slabs.

Selectors match case-insensitively with glob patterns (``fnmatch``): ``name``,
``global_id``, ``ifc_class`` (its superclasses too: ``IfcWall`` matches an
IfcWallStandardCase), ``storey``, ``layer`` (a Rhino layer path or the name of
any layer on it, so a layer selects its sub-layers), ``object_id``, ``tag``
(``key=value`` over the element's properties and user strings).
"""

from __future__ import annotations

import fnmatch
import math
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from viewsel.bim.source import SourceObject
from viewsel.geometry.transforms import matrix_to_quat, oriented_bounds, rot_z
from viewsel.io.errors import ViewselError

IDENT_KEYS = ("name", "global_id", "ifc_class", "storey", "layer", "object_id", "tag")
"""The selector keys, in the order messages and ``viewsel inspect`` list them."""

FLOOR_HEIGHT_TOLERANCE = 0.01
"""Floor slabs whose tops differ by less than this stand at one height, metres."""
STAND_TOLERANCE = 0.05
"""A target stands on a floor whose top is at most this above the target's bottom, metres."""
SURFACE_THICKNESS = 1e-4
"""An element thinner than this in its thickness axis is a bare surface, metres."""
SITE_FLOOR_NAME = "site_floor"
SITE_FLOOR_DEPTH = 0.05
"""Depth of the slab made for ``site.floor: {height, polygon}``, metres."""


# --------------------------------------------------------------------------- matching

def _like(value: Any, pattern: str) -> bool:
    return value is not None and fnmatch.fnmatchcase(str(value).lower(), str(pattern).lower())


def _layer_names(path: str) -> list[str]:
    """A Rhino layer path's own paths and names: 'A::B' -> ['A', 'A::B', 'B'] (a layer selects its sub-layers)."""
    parts = [p for p in str(path).split("::") if p]
    return ["::".join(parts[:k + 1]) for k in range(len(parts))] + parts


def matches(selector, ident: dict) -> bool:
    """Whether an element's identity (``SourceObject.ident``) matches a ``config.site.Selector``: every key given."""
    for key in IDENT_KEYS:
        pattern = getattr(selector, key)
        if pattern is None:
            continue
        if key == "ifc_class":
            ok = any(_like(c, pattern) for c in ident.get("classes", ()))
        elif key == "layer":
            ok = bool(ident.get("layer")) and any(_like(n, pattern) for n in _layer_names(ident["layer"]))
        elif key == "tag":
            k, _, v = pattern.partition("=")
            ok = any(_like(name, k.strip()) and _like(value, v.strip()) for name, value in ident.get("tags", {}).items())
        else:
            ok = _like(ident.get(key), pattern)
        if not ok:
            return False
    return True


def matching(selector, objects: Iterable[SourceObject]) -> list[int]:
    """Indices of the objects a selector matches."""
    return [i for i, o in enumerate(objects) if matches(selector, o.ident)]


def _listing(objects: list[SourceObject], idx: list[int], most: int = 5) -> str:
    names = [objects[i].where for i in idx[:most]]
    more = f" and {len(idx) - most} more" if len(idx) > most else ""
    return ", ".join(names) + more


KEYS_BY_FORMAT = {".ifc": "global_id, storey, ifc_class, tag", ".3dm": "layer, object_id, name, tag",
                  ".yaml": "name, layer", ".yml": "name, layer"}
"""The selector keys that tell elements apart in each format, for the hint of a selector that matches many."""


def _exactly_one(selector, objects: list[SourceObject], key: str, path) -> int:
    idx = matching(selector, objects)
    if not idx:
        raise ViewselError(f"{key}.select {selector.describe()} matches no element of {path}; `viewsel inspect "
                           f"{path}` lists the names, classes, storeys and layers to select by")
    if len(idx) > 1:
        raise ViewselError(f"{key}.select {selector.describe()} matches {len(idx)} elements of {path} "
                           f"({_listing(objects, idx)}); add keys "
                           f"({KEYS_BY_FORMAT.get(Path(str(path)).suffix.lower(), 'name, layer, tag')}) until it "
                           "matches one")
    return idx[0]


# --------------------------------------------------------------------------- step 1: layers

def assign(objects: list[SourceObject], site, path) -> list[SourceObject]:
    """Layers from the site section (see the module docstring), on names alone; returns the objects kept.

    ``objects`` : every element the reader found, ``layer`` None where the model puts it on no viewsel layer.
    A kept object's ``site_role`` is ``("target", k)`` or ``("material", k)`` for the k-th entry naming it.
    """
    if not site.given:
        return [o for o in objects if o.layer is not None]
    named: dict[int, tuple[str, int]] = {}
    entries = [("target", k, t.select) for k, t in enumerate(site.targets)]
    if isinstance(site.materials, list):
        entries += [("material", k, m.select) for k, m in enumerate(site.materials)]
    for role, k, select in entries:
        key = f"site.{role}s[{k}]"
        i = _exactly_one(select, objects, key, path)
        if i in named:
            other = f"site.{named[i][0]}s[{named[i][1]}]"
            raise ViewselError(f"{key}.select {select.describe()} names {objects[i].where}, which {other} names too;"
                               " give each target and material its own element")
        named[i] = (role, k)
    kept = []
    for i, o in enumerate(objects):
        if i in named:
            o.layer, o.site_role = named[i][0], named[i]
            if not o.name.strip():
                entry = site.targets[named[i][1]] if named[i][0] == "target" else None
                o.name = f"T{entry.order}" if entry is not None else f"M{named[i][1] + 1}"
            kept.append(o)
            continue
        if any(matches(s, o.ident) for s in site.exclude):
            continue
        floor_select = getattr(site.floor, "select", None)
        is_floor = floor_select is not None and any(matches(s, o.ident) for s in floor_select)
        if o.layer in (None, "as_built"):
            if site.include and not is_floor and not any(matches(s, o.ident) for s in site.include):
                continue
            o.layer = "as_built"
        if floor_select is not None:
            o.attributes = {**o.attributes, "role": "floor" if is_floor and o.layer == "as_built" else ""}
        kept.append(o)
    if floor_select is not None and not any(o.attributes.get("role") == "floor" for o in kept):
        raise ViewselError(f"site.floor.select {', '.join(s.describe() for s in floor_select)} matches no element "
                           f"standing as-built in {path}; `viewsel inspect {path}` lists what there is")
    return kept


# --------------------------------------------------------------------------- step 2: frames, materials, floor

def _plan_sides(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(shorter, longer) side (2,) of the smallest rectangle around the points' plan (the first side on a tie)."""
    from shapely.geometry import MultiPoint

    rect = MultiPoint(v[:, :2]).minimum_rotated_rectangle
    if rect.geom_type != "Polygon":  # the plan is a line (an upright plate, 0 thick) or a point
        ends = np.asarray(rect.coords, dtype=np.float64)
        long = ends[-1] - ends[0] if len(ends) > 1 else np.array([1.0, 0.0])
        if np.linalg.norm(long) <= 1e-300:
            long = np.array([1.0, 0.0])
        return np.array([-long[1], long[0]]), long  # the short side's direction: its length is 0
    c = np.asarray(rect.exterior.coords)[:4]
    e1, e2 = c[1] - c[0], c[2] - c[1]
    n1, n2 = np.linalg.norm(e1), np.linalg.norm(e2)
    return (e1 if n1 <= n2 else e2), (e1 if n1 >= n2 else e2)


def element_frame(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An element's frame from its geometry: (R (3, 3) columns x length, y thickness, z height; centre (3,) world;
    extents (3,) along x, y, z), metres.

    The thickness axis is the shortest side of the element's oriented box. An element whose thickness axis
    lies within 5 degrees of horizontal is upright: its box is the smallest rectangle around its plan with z
    straight up. One within 5 degrees of vertical lies flat (y up, x its longer side). Others keep the 3D box's
    axes, z the one nearer up. y's sign is left to the caller (here: +y has a positive z, else a positive
    x, y component order).
    """
    v = np.asarray(vertices, dtype=np.float64)
    T, ext = oriented_bounds(v)
    axes = np.asarray(T[:3, :3])  # T maps world to the box: its rows are the box axes in world
    order = np.argsort(ext)
    thin = axes[order[0]]
    up = np.array([0.0, 0.0, 1.0])
    tilt = math.degrees(math.asin(min(1.0, abs(float(thin @ up)))))
    if tilt < 5.0:  # upright
        short, _ = _plan_sides(v)
        y = np.array([short[0], short[1], 0.0]) / max(np.linalg.norm(short), 1e-12)
        z = up
    elif tilt > 85.0:  # flat
        _, long = _plan_sides(v)
        x = np.array([long[0], long[1], 0.0]) / max(np.linalg.norm(long), 1e-12)
        y = up
        z = np.cross(x, y)
    else:
        y = thin
        rest = [axes[j] for j in order[1:]]
        z = max(rest, key=lambda a: abs(float(a @ up)))
        z = z if z @ up >= 0 else -z
    if y @ up < -1e-9 or (abs(y @ up) <= 1e-9 and (y[0] < -1e-9 or (abs(y[0]) <= 1e-9 and y[1] < 0))):
        y = -y
        z = z if tilt <= 85.0 else -z
    x = np.cross(y, z)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    R = np.column_stack([x, y, z])
    local = v @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    return R, R @ ((lo + hi) / 2.0), hi - lo


def thicken(vertices: np.ndarray, faces: np.ndarray, direction: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """A surface mesh made a closed panel: the surface, a copy moved by ``thickness`` along ``direction`` (3,)
    and side walls along its open edges, every face wound outwards. returns : vertices (2n, 3), faces."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    n = len(v)
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    bottom = np.where((normals @ d)[:, None] > 0, f[:, ::-1], f)  # the surface's faces look away from the copy
    top = bottom[:, ::-1] + n
    directed = np.concatenate([bottom[:, [0, 1]], bottom[:, [1, 2]], bottom[:, [2, 0]]])
    have = {tuple(e) for e in directed.tolist()}
    rim = np.array([e for e in directed.tolist() if (e[1], e[0]) not in have], dtype=np.int64).reshape(-1, 2)
    a, b = rim[:, 0], rim[:, 1]
    sides = np.concatenate([np.column_stack([b, a, a + n]), np.column_stack([b, a + n, b + n])])
    return np.concatenate([v, v + d * float(thickness)]), np.concatenate([bottom, top, sides])


def _quat_text(R: np.ndarray) -> list[float]:
    return [float(x) for x in matrix_to_quat(R)]


def slab_from_polygon(poly, z_bottom: float, z_top: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed prism over a shapely polygon (holes kept) from z_bottom to z_top: its top and bottom from
    shapely's constrained Delaunay triangulation, sides along every ring. returns : vertices, faces (outwards)."""
    import shapely
    from shapely.geometry.polygon import orient

    poly = orient(poly, 1.0)
    tris = [np.asarray(t.exterior.coords)[:3] for t in shapely.constrained_delaunay_triangles(poly).geoms]
    top = np.array(tris, dtype=np.float64).reshape(-1, 3, 2)
    e1, e2 = top[:, 1] - top[:, 0], top[:, 2] - top[:, 0]
    ccw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0
    top[~ccw] = top[~ccw][:, ::-1]
    k = len(top)
    flat = top.reshape(-1, 2)
    verts = [np.column_stack([flat, np.full(len(flat), z_top)]), np.column_stack([flat, np.full(len(flat), z_bottom)])]
    faces = [np.arange(3 * k).reshape(-1, 3), (np.arange(3 * k) + 3 * k).reshape(-1, 3)[:, ::-1]]
    n = 6 * k
    for ring in [poly.exterior, *poly.interiors]:
        c = np.asarray(ring.coords)[:-1]
        m = len(c)
        verts += [np.column_stack([c, np.full(m, z_bottom)]), np.column_stack([c, np.full(m, z_top)])]
        i = np.arange(m)
        j = (i + 1) % m
        faces += [np.column_stack([n + i, n + j, n + m + j]), np.column_stack([n + i, n + m + j, n + m + i])]
        n += 2 * m
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64)


def _floor_tops(objects: list[SourceObject]) -> list[float]:
    return [float(o.vertices[:, 2].max()) for o in objects]


def complete(objects: list[SourceObject], site, scale: float, path,
             side_of: Callable[[str, np.ndarray, np.ndarray], float]) -> tuple[list[SourceObject], list[str]]:
    """Frames, normals, orders and types of the targets the section names, the materials it makes and the floor
    it picks (see the module docstring). Meshes are world metres.

    side_of(target name, centre (3,), axis (3,)) : > 0 when the construction robot installs that target from
        the +axis side of its centre.
    returns : (the objects, notes for the stage's summary line: warnings and choices)
    """
    notes: list[str] = []
    if not site.given:
        return objects, notes
    targets: dict[int, SourceObject] = {}
    for o in objects:
        role = getattr(o, "site_role", None)
        if role is None:
            continue
        if role[0] == "target":
            targets[role[1]] = o
    frames: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for k, t in sorted(targets.items()):
        entry = site.targets[k]
        what = f"site.targets[{k}] ({t.where})"
        R, c, ext = element_frame(t.vertices)
        if entry.normal is not None:
            n = np.asarray(entry.normal, dtype=np.float64)
            if np.linalg.norm(n) < 1e-9:
                raise ViewselError(f"{what}: normal must not be the zero vector; give the face normal or leave it out")
            n = n / np.linalg.norm(n)
            if abs(n @ R[:, 1]) < math.cos(math.radians(5.0)):
                raise ViewselError(f"{what}: normal {list(entry.normal)} is {math.degrees(math.acos(min(1, abs(n @ R[:, 1])))):.0f} deg"
                                   f" from the element's thickness axis {np.round(R[:, 1], 3).tolist()}; leave normal"
                                   " out or give that axis (either sign)")
            flip = n @ R[:, 1] < 0
        else:
            flip = side_of(t.name, c, R[:, 1]) < 0
        if flip:  # half a turn about z keeps z and the right hand
            R = R @ np.diag([-1.0, -1.0, 1.0])
        if ext[1] < SURFACE_THICKNESS:
            if site.surface_thickness is None:
                raise ViewselError(f"{what}: is a bare surface (no thickness); set site.surface_thickness (e.g. "
                                   "0.1) to install it as a panel that thick")
            t.vertices, t.faces = thicken(t.vertices, t.faces, -R[:, 1], site.surface_thickness)
            R, c, ext = R, c - R[:, 1] * site.surface_thickness / 2.0, ext + np.array([0.0, site.surface_thickness, 0.0])
        t.attributes = {**t.attributes, "order": entry.order, "type": entry.type or t.name,
                        "normal": R[:, 1].tolist(), "rotation": _quat_text(R),
                        "position": (c / scale).tolist()}
        frames[k] = (R, c, ext)

    if site.materials is not None and not isinstance(site.materials, list):
        rack = site.materials.from_targets
        Rm = rot_z(math.radians(rack.yaw_deg))
        at = 0.0
        for n_done, (k, t) in enumerate(sorted(targets.items(), key=lambda kv: site.targets[kv[0]].order)):
            R, c, ext = frames[k]
            if n_done:
                at += ext[0] / 2.0
            p = np.asarray(rack.position, dtype=np.float64) + Rm[:, 0] * at + np.array([0.0, 0.0, ext[2] / 2.0])
            at += ext[0] / 2.0 + rack.spacing
            local = (t.vertices - c) @ R
            m = SourceObject(name=f"{t.name}_material", layer="material", vertices=local @ Rm.T + p,
                             faces=np.array(t.faces, copy=True), where=f"the rack copy of {t.where}",
                             attributes={"type": t.attributes["type"], "position": (p / scale).tolist(),
                                         "rotation": _quat_text(Rm), "pick_direction": (-Rm[:, 1]).tolist(),
                                         "offset": float(ext[1] / 2.0 / scale)})
            m.ident = {"name": m.name}
            objects.append(m)
    elif isinstance(site.materials, list):
        by_order = [site.targets[k] for k in sorted(targets)]
        for o in objects:
            role = getattr(o, "site_role", None)
            if role is None or role[0] != "material":
                continue
            k = role[1]
            entry = site.materials[k]
            what = f"site.materials[{k}] ({o.where})"
            if entry.type is None and k >= len(by_order):
                raise ViewselError(f"{what}: has no type and there is no site.targets[{k}] to take it from; give "
                                   "it a type")
            tk = k if entry.type is None else next((j for j in sorted(targets) if targets[j].attributes["type"] == entry.type), None)
            if tk is None:
                raise ViewselError(f"{what}: type '{entry.type}' is no target's type ("
                                   f"{', '.join(sorted({t.attributes['type'] for t in targets.values()}))}); fix its type")
            kind = targets[tk].attributes["type"]
            d = np.asarray(entry.pick_direction, dtype=np.float64)
            d = d / max(np.linalg.norm(d), 1e-12)
            Rm, c, ext = _material_frame(o.vertices, d, frames[tk][2], what)
            o.attributes = {**o.attributes, "type": kind, "rotation": _quat_text(Rm), "position": (c / scale).tolist(),
                            "pick_direction": d.tolist(), "offset": float(ext[1] / 2.0 / scale)}
    objects, fnotes = _pick_floor(objects, site, [targets[k] for k in sorted(targets)], path)
    return objects, notes + fnotes


def _material_frame(vertices: np.ndarray, pick: np.ndarray, target_ext: np.ndarray, what: str):
    """A material's frame: y against the picking direction (the face the gripper touches), x and z the box axes
    whose sides measure as the target's length and height."""
    T, ext = oriented_bounds(np.asarray(vertices, dtype=np.float64))
    axes = np.asarray(T[:3, :3])
    j = int(np.argmax(np.abs(axes @ pick)))
    if abs(float(axes[j] @ pick)) < math.cos(math.radians(5.0)):
        raise ViewselError(f"{what}: its pick_direction {np.round(pick, 3).tolist()} is along none of its box's "
                           f"axes; give the direction of its face normal (its thickness axis)")
    y = -pick
    others = [i for i in range(3) if i != j]
    a, b = others
    if abs(ext[a] - target_ext[0]) + abs(ext[b] - target_ext[2]) > abs(ext[b] - target_ext[0]) + abs(ext[a] - target_ext[2]):
        a, b = b, a
    x = axes[a] - (axes[a] @ y) * y
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    R = np.column_stack([x, y, z])
    local = np.asarray(vertices) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    return R, R @ ((lo + hi) / 2.0), hi - lo


def _pick_floor(objects: list[SourceObject], site, targets: list[SourceObject], path) -> tuple[list[SourceObject], list[str]]:
    """Apply ``site.floor``: the slabs the supervising robots stand on get role floor, the others lose it."""
    floor = site.floor
    if getattr(floor, "select", None) is not None:
        return objects, []
    if not isinstance(floor, str):
        from shapely.geometry import Polygon

        poly = Polygon(floor.polygon)
        if not poly.is_valid or poly.area <= 0:
            raise ViewselError(f"site.floor.polygon {floor.polygon} is not a simple polygon with an area; give its "
                               "corners in order, without crossings")
        v, f = slab_from_polygon(poly, floor.height - SITE_FLOOR_DEPTH, floor.height)
        for o in objects:
            if str(o.attributes.get("role", "")).lower() == "floor":
                o.attributes = {**o.attributes, "role": ""}
        slab = SourceObject(name=SITE_FLOOR_NAME, layer="as_built", attributes={"role": "floor"}, vertices=v,
                            faces=np.asarray(f, dtype=np.int64), where="site.floor")
        slab.ident = {"name": SITE_FLOOR_NAME}
        return objects + [slab], []
    floors = [o for o in objects if o.layer == "as_built" and str(o.attributes.get("role", "")).lower() == "floor"]
    if not floors:
        raise ViewselError(f"{path}: no floor slab (an IfcSlab of type FLOOR or BASESLAB, or role = floor) "
                           "among the as-built elements; give site.floor: {height: 0.0, polygon: [[x, y], ...]}")
    tops = _floor_tops(floors)
    levels = sorted({round(h / FLOOR_HEIGHT_TOLERANCE) * FLOOR_HEIGHT_TOLERANCE for h in tops})
    if floor == "all" or max(tops) - min(tops) < FLOOR_HEIGHT_TOLERANCE:
        return objects, []
    if not targets:
        return objects, []
    wanted = []
    for t in targets:
        bottom = float(t.vertices[:, 2].min())
        under = [h for h in tops if h <= bottom + STAND_TOLERANCE]
        if not under:
            raise ViewselError(f"{t.where} stands at {bottom:.2f} m, below every floor slab ({', '.join(f'{h:.2f}' for h in levels)}"
                               " m); give site.floor")
        wanted.append((t, max(under)))
    heights = {round(h, 3) for _, h in wanted}
    if len(heights) > 1:
        per = "; ".join(f"{t.name} on {h:.2f} m" for t, h in wanted)
        raise ViewselError(f"site.targets stand on floors at different heights ({per}); the supervising robots "
                           "stand on one floor per run: make one run per storey")
    level = wanted[0][1]
    kept = []
    for o, h in zip(floors, tops):
        if abs(h - level) < FLOOR_HEIGHT_TOLERANCE:
            kept.append(o.name)
        else:
            o.attributes = {**o.attributes, "role": ""}
    note = (f"warning: floor slabs at {', '.join(f'{h:.2f}' for h in levels)} m; the targets stand on {level:.2f} m "
            f"({', '.join(kept)}); set site.floor to choose another")
    return objects, [note]
