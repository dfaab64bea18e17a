"""Build viewsel's sample BIMs and their run configs: the case study and the ten scenarios of the paper's §6.

    python src/viewsel/examples/bim/build_samples.py [--out DIR] [--configs DIR]

Each scene is one Python description in SCENES below. ``expand`` turns it into
objects (as-built floor, walls, columns, racks, partition frames; materials;
targets), ``check_design`` proves the layout fits the KUKA KR60-3 on its
tracked base (docs/robots.md) and the supervising robots, and the writers put it in
a Rhino ``.3dm`` (every scene), an ``.ifc`` and a viewsel ``.yaml`` (the case
study), plus ``src/viewsel/examples/case_study.yaml`` and ``src/viewsel/examples/scenarios/<name>.yaml``.

Layout rules the descriptions follow (world metres, floor top at z = 0, the
tracked base at the origin heading +x, so its A1 axis stands at (-0.2, 0)):
- elements are 1.2 x 2.4 m timber stud frames (38 x 89 mm plates and studs),
  upright and facing A1 (face normal horizontal, pointing at the A1 axis);
  targets stand on the floor (centre 1.2 m up), materials on a rack 20 mm
  above its bearer (centre 1.32 m up), picked horizontally away from A1;
- every element centre is 1.8-2.1 m from A1 (elements stand on arcs of
  ELEMENT_RADIUS): the KR60-3 grips a frame at its centre, and nearer than
  that its elbow (link_3) folds into the frame's upper half; the case study's
  targets form a faceted wall on the arc, ARC_STEP_DEG apart, a GAP between
  the closest corners of neighbours;
- nothing lies in the base's footprint or within 0.6 m of A1; walls and
  columns stand outside SWING_RADIUS of A1 (only the racks and the as-built
  frames in a target's own wall line come nearer), so the arm's swing from a
  rack to a target is free;
- the supervising robots (0.45 m in radius with the arm) have free floor
  strips STRIP_WIDTH wide 1.5-4 m from A1 (STRIP_RING): in front of every target
  and, where the frame is a partition (``seen_from: both``), behind it too;
  they start on free floor, >= 0.5 m from anything.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

HERE = Path(__file__).resolve().parent
"""src/viewsel/examples/bim/: the sample BIMs; the configs are in its parent, src/viewsel/examples/."""

from viewsel.bim.shapes import boxes_mesh, slab_mesh  # noqa: E402
from viewsel.geometry.transforms import frame_from_normal, make_transform, matrix_to_quat, rot_z, transform_points  # noqa: E402

# --------------------------------------------------------------------------- element and robot figures

FRAME_LENGTH, FRAME_THICKNESS, FRAME_HEIGHT = 1.2, 0.089, 2.4
"""A prefabricated wall frame: x length, y thickness, z height, metres."""
STUD = 0.038
"""Width of the studs and the depth of the plates (38 x 89 mm timber)."""
STUD_X = (-0.581, -0.2, 0.2, 0.581)
"""Stud centres along the frame: the two end studs and two at ~400 mm centres."""
FRAME_TYPE = "stud_frame"
GAP = 0.015
"""Clearance between an installed frame and its neighbours in a wall line, metres."""
RACK_GAP = 0.02
"""A stored frame stands this far above its rack's bearer and in front of its posts, metres."""
TARGET_Z = FRAME_HEIGHT / 2.0
MATERIAL_Z = 0.10 + RACK_GAP + FRAME_HEIGHT / 2.0
ELEMENT_RADIUS = 1.9
"""Element centres (materials and targets) stand on an arc of this radius about A1, metres."""
ELEMENT_RADII = (1.8, 2.1)
"""Distances of an element centre from A1 that plan, metres: the case study, P-3 and Se-2 were planned with every
element at either end; at 1.7 m lifting a frame off its rack already drives link_3 into it."""
FACING_TOLERANCE_DEG = 0.5
"""A target's normal (a material's reversed picking direction) points at A1 within this, degrees."""

A1_OFFSET = -0.2
"""docs/robots.md: the arm's A1 axis stands about 0.2 m behind the tracked base's centre."""
BASE_FOOTPRINT = (1.8, 1.2)
"""Tracked base outline (x, y) incl. the tracks at y = +-0.46 of width 0.28, metres."""
SUPERVISOR_CLEARANCE = 0.5
"""A supervising robot starts at least this far from anything, metres."""
STRIP_WIDTH = 1.5
"""Width of the free floor strips the supervising robots get, metres."""
STRIP_RING = (1.5, 4.0)
"""Distances from A1 between which the strips must lie, metres."""
SWING_RADIUS = 2.6
"""Walls and columns stand outside this distance of A1, metres: the carried frame's corners sweep out to about
sqrt(2.1^2 + 0.6^2) = 2.2 m, plus the gripper, the approach and a margin."""

WALL = 0.15
WALL_HEIGHT = 3.0
COLUMN = 0.3


def a1_of(base_xy, yaw_deg=0.0) -> np.ndarray:
    """(2,) world position of the A1 axis for a tracked base at base_xy heading yaw_deg."""
    y = math.radians(yaw_deg)
    return np.asarray(base_xy, dtype=float)[:2] + A1_OFFSET * np.array([math.cos(y), math.sin(y)])


A1 = a1_of((0.0, 0.0))


def polar(angle_deg: float, radius: float = ELEMENT_RADIUS) -> tuple[float, float]:
    """World (x, y) at angle_deg (from +x, counter-clockwise) and radius about A1 of the base at the origin."""
    a = math.radians(angle_deg)
    return (round(A1[0] + radius * math.cos(a), 6), round(A1[1] + radius * math.sin(a), 6))


def arc_step_deg(radius: float = ELEMENT_RADIUS, gap: float = GAP) -> float:
    """Angle about A1 between neighbouring frames on an arc, facing A1, whose closest corners are gap apart, degrees.

    Two frames at +-x about their bisector come closest at the corners of the faces towards A1, each
    (R - t/2) sin x - (L/2) cos x from the bisector (R the arc's radius, t the thickness, L the length);
    twice that is the gap, so x = atan2(L/2, R - t/2) + asin(gap / (2 hypot(R - t/2, L/2))).
    """
    r, h = radius - FRAME_THICKNESS / 2, FRAME_LENGTH / 2
    return 2.0 * math.degrees(math.atan2(h, r) + math.asin(gap / (2.0 * math.hypot(r, h))))


ARC_STEP_DEG = arc_step_deg()
"""Angle between the case study's neighbouring targets (36.3 deg for a 15 mm gap at 1.9 m)."""
WALL_LINE_Y = round(A1[1] + ELEMENT_RADIUS, 6)
"""The wall line of a target straight in front of A1's foot (at 90 deg): its centre plane, world y."""


def room(x0, y0, x1, y1, height=WALL_HEIGHT, skip=()) -> list[tuple]:
    """Walls standing on the floor just inside a rectangle's edges: (name, x0, y0, x1, y1, height)."""
    walls = [("wall_south", x0 + WALL, y0, x1 - WALL, y0 + WALL, height),
             ("wall_north", x0 + WALL, y1 - WALL, x1 - WALL, y1, height),
             ("wall_west", x0, y0, x0 + WALL, y1, height),
             ("wall_east", x1 - WALL, y0, x1, y1, height)]
    return [w for w in walls if w[0].split("_")[1] not in skip]


def partition_west(length=1.8, height=FRAME_HEIGHT) -> tuple:
    """An as-built partition in the wall line of the target at 90 deg, ending a gap short of the target's west edge."""
    x1 = A1[0] - FRAME_LENGTH / 2 - GAP
    y = WALL_LINE_Y
    return ("partition_west", round(x1 - length, 6), round(y - FRAME_THICKNESS / 2, 6), round(x1, 6),
            round(y + FRAME_THICKNESS / 2, 6), height)


def target_at(name, angle_deg=90.0, order=1, radius=ELEMENT_RADIUS) -> dict:
    """A target standing on the floor on the arc about A1 at angle_deg, facing A1."""
    x, y = polar(angle_deg, radius)
    n = np.array([A1[0] - x, A1[1] - y])
    n /= np.linalg.norm(n)
    return {"name": name, "xy": (x, y), "normal": (round(float(n[0]), 9) + 0.0, round(float(n[1]), 9) + 0.0, 0.0),
            "order": order}


def exterior_line(x0, x1) -> list[tuple]:
    """Exterior wall segments in the wall line of the target at 90 deg from x0 to x1, leaving the gap it fills."""
    y = WALL_LINE_Y
    ga, gb = A1[0] - FRAME_LENGTH / 2 - GAP, A1[0] + FRAME_LENGTH / 2 + GAP
    y0, y1 = round(y - FRAME_THICKNESS / 2, 6), round(y + FRAME_THICKNESS / 2, 6)
    return [("exterior_wall_west", x0, y0, round(ga, 6), y1, FRAME_HEIGHT),
            ("exterior_wall_east", round(gb, 6), y0, x1, y1, FRAME_HEIGHT)]


# --------------------------------------------------------------------------- the scenes

_SE_NORTH = round(WALL_LINE_Y + FRAME_THICKNESS / 2, 6)  # the floor ends at the exterior wall's outer face
_SE_INNER = round(WALL_LINE_Y - FRAME_THICKNESS / 2, 6)  # the side walls end at its inner face
_SP2_ROOM = (-4.2, -3.8, 3.8, 3.8)
_L_FLOOR = {"rects": [(-4.2, -3.8, 1.8, 3.8), (1.8, -1.8, 3.8, 3.8)]}
_L_WALLS = [("wall_west", -4.2, -3.8, -4.05, 3.8, WALL_HEIGHT), ("wall_north", -4.05, 3.65, 3.8, 3.8, WALL_HEIGHT),
            ("wall_east", 3.65, -1.8, 3.8, 3.65, WALL_HEIGHT),
            ("wall_notch_north", 1.95, -1.8, 3.65, -1.65, WALL_HEIGHT),
            ("wall_notch_west", 1.8, -3.8, 1.95, -1.8, WALL_HEIGHT),
            ("wall_south", -4.05, -3.8, 1.8, -3.65, WALL_HEIGHT),
            ("wall_stub", 2.2, 2.0, 2.35, 3.65, WALL_HEIGHT), partition_west()]

SCENES: dict[str, dict] = {
    "case_study": {
        "title": ("Case study (paper §5): three wall frames installed side by side, a faceted wall on an arc "
                  "about the robot"),
        "formats": {"3dm": "mm", "ifc": "mm", "yaml": "m"},
        "floor": {"rects": [(-4.5, -4.0, 4.5, 4.0)], "holes": [(3.4, -1.0, 4.2, -0.2)]},
        "walls": [("wall_north", -4.5, 3.85, 4.5, 4.0, WALL_HEIGHT), ("wall_east", 4.35, -4.0, 4.5, 3.85, WALL_HEIGHT)],
        "columns": [("column_sw", -3.0, -2.8), ("column_ne", 3.0, 2.8)],
        "targets": [target_at("T1", 90.0 + ARC_STEP_DEG, 1), target_at("T2", 90.0, 2),
                    target_at("T3", 90.0 - ARC_STEP_DEG, 3)],
        "materials": [{"name": "M1", "xy": polar(-90)}, {"name": "M2", "xy": polar(-145)},
                      {"name": "M3", "xy": polar(-35)}],
        "fleet": [("sr1", (-2.0, -3.0)), ("sr2", (2.0, 3.0))],
    },
    "Sp-1": {
        "title": "Space constraints (paper §6.1): partition frame, largest floor",
        "floor": {"rects": [(-5.2, -4.5, 4.8, 4.5)]},
        "walls": room(-5.2, -4.5, 4.8, 4.5) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.2)), ("sr2", (1.8, -2.2))],
    },
    "Sp-2": {
        "title": "Space constraints (paper §6.1): partition frame, medium floor (the layout of P-1)",
        "floor": {"rects": [_SP2_ROOM]},
        "walls": room(*_SP2_ROOM) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.2)), ("sr2", (1.8, -2.2))],
    },
    "Sp-3": {
        "title": "Space constraints (paper §6.1): partition frame, smallest floor",
        "floor": {"rects": [(-3.2, -3.0, 2.8, 3.7)]},
        "walls": room(-3.2, -3.0, 2.8, 3.7) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.2)), ("sr2", (1.6, -2.2))],
    },
    "Se-1": {
        "title": "Space constraints (paper §6.1): exterior wall frame, seen from inside only, larger room",
        "floor": {"rects": [(-4.7, -4.5, 4.3, _SE_NORTH)]},
        "walls": room(-4.7, -4.5, 4.3, _SE_INNER, FRAME_HEIGHT, skip=("north",)) + exterior_line(-4.7, 4.3),
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(20)}],
        "seen_from": "inside",
        "fleet": [("sr1", (-1.8, -2.5)), ("sr2", (1.8, -2.5))],
    },
    "Se-2": {
        "title": "Space constraints (paper §6.1): exterior wall frame, seen from inside only, smallest room",
        "floor": {"rects": [(-3.4, -3.3, 3.0, _SE_NORTH)]},
        "walls": room(-3.4, -3.3, 3.0, _SE_INNER, FRAME_HEIGHT, skip=("north",)) + exterior_line(-3.4, 3.0),
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(20)}],
        "seen_from": "inside",
        "fleet": [("sr1", (-1.6, -2.3)), ("sr2", (1.6, -2.3))],
    },
    "P-1": {
        "title": "Material positioning (paper §6.2): material closest to the target (Sp-2's layout)",
        "floor": {"rects": [_SP2_ROOM]},
        "walls": room(*_SP2_ROOM) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.2)), ("sr2", (1.8, -2.2))],
    },
    "P-2": {
        "title": "Material positioning (paper §6.2): material farther from the target",
        "floor": {"rects": [_SP2_ROOM]},
        "walls": room(*_SP2_ROOM) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(-30)}],
        "fleet": [("sr1", (-1.8, -2.2)), ("sr2", (1.8, -2.6))],
    },
    "P-3": {
        "title": "Material positioning (paper §6.2): material on the robot's other side",
        "floor": {"rects": [_SP2_ROOM]},
        "walls": room(*_SP2_ROOM) + [partition_west()],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(-90)}],
        "fleet": [("sr1", (-2.0, -2.4)), ("sr2", (1.8, -2.2))],
    },
    "L-1": {
        "title": "Environmental complexity (paper §6.3): L-shaped room with a partition and a wall stub",
        "floor": _L_FLOOR,
        "walls": _L_WALLS,
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.4)), ("sr2", (1.2, -2.6))],
    },
    "L-2": {
        "title": ("Environmental complexity (paper §6.3): L-1 with three more partition frames that occlude, one "
                  "beside the target in its wall line"),
        "floor": _L_FLOOR,
        "walls": _L_WALLS,
        "partition_frames": [("partition_frame_1", (round(A1[0] + FRAME_LENGTH + GAP, 6), WALL_LINE_Y), 0.0),
                             ("partition_frame_2", (-1.7, 2.8), 90.0), ("partition_frame_3", (-2.6, -1.8), 90.0)],
        "targets": [target_at("T1")],
        "materials": [{"name": "M1", "xy": polar(30)}],
        "fleet": [("sr1", (-1.8, -2.4)), ("sr2", (1.2, -2.6))],
    },
}
"""One description per scene. Walls: (name, x0, y0, x1, y1, height) standing on the floor; columns: (name, x, y)
of a 0.3 m square column as high as the walls; partition frames: (name, (x, y), yaw in degrees) of as-built stud
frames; targets: name, (x, y) centre, normal, order; materials: name, (x, y) centre, standing on a rack with their
face normal towards A1; seen_from: ``both`` (a partition frame, the default: the floor goes on behind it) or
``inside`` (an exterior wall frame: the floor ends at its outer face). All scenes put the tracked base at the
origin with yaw 0."""


# --------------------------------------------------------------------------- from a description to objects


@dataclass
class Obj:
    """One object of a sample scene, its geometry in its own frame."""

    name: str
    layer: str
    """``as_built``, ``material`` or ``target``."""
    sublayer: str
    """Rhino sub-layer ('' for the layer itself)."""
    ifc_class: str
    object2world: np.ndarray
    boxes: Optional[list] = None
    """[(size (3,), box2object (4, 4))] where the object is a set of boxes."""
    mesh: Optional[tuple] = None
    """(vertices (n, 3), faces (m, 3), file stem) where it is a mesh."""
    attrs: dict = field(default_factory=dict)
    """Canonical attribute key -> value in metres (vectors as tuples)."""
    ifc_predefined: Optional[str] = None

    def local_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        if self.mesh is not None:
            return self.mesh[0], self.mesh[1]
        return boxes_mesh(self.boxes)

    def world_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        v, f = self.local_mesh()
        return transform_points(self.object2world, v), f


def frame_boxes() -> list:
    """The stud frame in its own frame: bottom plate, top plate, four studs (x length, y thickness, z height)."""
    plate = (FRAME_LENGTH, FRAME_THICKNESS, STUD)
    stud = (STUD, FRAME_THICKNESS, FRAME_HEIGHT - 2 * STUD)
    zc = FRAME_HEIGHT / 2 - STUD / 2
    return ([(plate, make_transform(translation=(0, 0, -zc))), (plate, make_transform(translation=(0, 0, zc)))]
            + [(stud, make_transform(translation=(x, 0, 0))) for x in STUD_X])


def frame_mesh() -> tuple[np.ndarray, np.ndarray]:
    return boxes_mesh(frame_boxes())


def rack_boxes() -> list:
    """A rack in its material's frame: a bearer under the frame, two posts and a rail behind it (local -y)."""
    bearer_z = 0.05 - MATERIAL_Z
    back = -(FRAME_THICKNESS / 2 + RACK_GAP + 0.03)
    post_h = 1.85
    return [((1.4, 0.15, 0.10), make_transform(translation=(0, 0, bearer_z))),
            ((0.06, 0.06, post_h), make_transform(translation=(-0.67, back, post_h / 2 - MATERIAL_Z))),
            ((0.06, 0.06, post_h), make_transform(translation=(0.67, back, post_h / 2 - MATERIAL_Z))),
            ((1.28, 0.06, 0.06), make_transform(translation=(0, back, post_h - 0.03 - MATERIAL_Z)))]


def expand(name: str, desc: dict) -> list[Obj]:
    """The objects of one scene description, as-built first, then materials, then targets."""
    objs: list[Obj] = []
    fl = desc["floor"]
    v, f = slab_mesh(fl["rects"], fl.get("holes", ()), z_bottom=-0.2, z_top=0.0)
    stem = "case_study_floor" if name == "case_study" else f"{name}_floor"
    objs.append(Obj("floor_slab", "as_built", "Floor", "IfcSlab", np.eye(4), mesh=(v, f, stem),
                    attrs={"role": "floor"}, ifc_predefined="FLOOR"))
    for wname, x0, y0, x1, y1, h in desc.get("walls", []):
        size = (round(x1 - x0, 6), round(y1 - y0, 6), h)
        T = make_transform(translation=((x0 + x1) / 2, (y0 + y1) / 2, h / 2))
        objs.append(Obj(wname, "as_built", "", "IfcWall", T, boxes=[(size, np.eye(4))]))
    for cname, x, y in desc.get("columns", []):
        T = make_transform(translation=(x, y, WALL_HEIGHT / 2))
        objs.append(Obj(cname, "as_built", "", "IfcColumn", T, boxes=[((COLUMN, COLUMN, WALL_HEIGHT), np.eye(4))]))
    for pname, (x, y), yaw in desc.get("partition_frames", []):
        T = make_transform(rot_z(math.radians(yaw)), (x, y, TARGET_Z))
        objs.append(Obj(pname, "as_built", "Partitions", "IfcWall", T, boxes=frame_boxes(),
                        ifc_predefined="PARTITIONING"))
    materials = []
    for m in desc["materials"]:
        x, y = m["xy"]
        towards_a1 = np.array([A1[0] - x, A1[1] - y, 0.0])
        R = frame_from_normal(towards_a1 / np.linalg.norm(towards_a1))
        T = make_transform(R, (x, y, MATERIAL_Z))
        objs.append(Obj(f"rack_{m['name']}", "as_built", "Racks", "IfcFurniture", T, boxes=rack_boxes()))
        pick = -R[:, 1]
        materials.append(Obj(m["name"], "material", "Rack A", "IfcBuildingElementProxy", T,
                             mesh=(*frame_mesh(), "stud_frame"),
                             attrs={"type": FRAME_TYPE, "position": (x, y, MATERIAL_Z),
                                    "rotation": tuple(matrix_to_quat(R)), "pick_direction": tuple(pick),
                                    "offset": FRAME_THICKNESS / 2}))
    targets = []
    for t in desc["targets"]:
        x, y = t["xy"]
        R = frame_from_normal(t["normal"])
        T = make_transform(R, (x, y, TARGET_Z))
        targets.append(Obj(t["name"], "target", "", "IfcWall", T, mesh=(*frame_mesh(), "stud_frame"),
                           attrs={"type": FRAME_TYPE, "position": (x, y, TARGET_Z), "normal": tuple(t["normal"]),
                                  "order": t["order"]}))
    return objs + materials + targets


# --------------------------------------------------------------------------- design checks


def _footprint(obj: Obj):
    from shapely.geometry import MultiPoint

    v, _ = obj.world_mesh()
    return MultiPoint(v[:, :2]).convex_hull


def _beyond(point, direction, start: float, half_width: float, depth: float = 50.0):
    """The strip straight beyond a face: from point + start * direction on along direction (2,), half_width to
    either side of the line through point along it."""
    from shapely.geometry import Polygon

    d = np.asarray(direction, dtype=float)[:2]
    d /= np.linalg.norm(d)
    t = half_width * np.array([-d[1], d[0]])
    p0 = np.asarray(point, dtype=float)[:2] + start * d
    return Polygon([p0 - t, p0 + t, p0 + t + depth * d, p0 - t + depth * d])


def check_design(name: str, desc: dict, objs: list[Obj]) -> None:
    """Raise AssertionError where the scene breaks a layout rule of the module docstring."""
    from shapely.geometry import Point, box
    from shapely.ops import unary_union

    from viewsel.bim.floor import floor_polygons

    base = box(-BASE_FOOTPRINT[0] / 2, -BASE_FOOTPRINT[1] / 2, BASE_FOOTPRINT[0] / 2, BASE_FOOTPRINT[1] / 2)
    a1 = Point(*A1)
    solid = [o for o in objs if o.attrs.get("role") != "floor"]
    fps = {o.name: _footprint(o) for o in solid}
    for o in solid:
        assert not fps[o.name].intersects(base), f"{name}: {o.name} overlaps the tracked base"
        assert fps[o.name].distance(a1) >= 0.6, f"{name}: {o.name} is within 0.6 m of A1"
    lo, hi = ELEMENT_RADII
    for o in (x for x in objs if x.layer in ("material", "target")):
        centre = o.object2world[:3, 3]
        d = float(np.hypot(*(centre[:2] - A1)))
        # the planner grips a frame at its centre: nearer, the elbow folds into the frame; farther, out of reach
        assert lo - 1e-6 <= d <= hi + 1e-6, f"{name}: {o.name} is {d:.2f} m from A1, outside {lo}-{hi} m"
        assert centre[2] <= 1.6, f"{name}: {o.name}'s centre is {centre[2]:.2f} m high"
        assert o.object2world[2, 2] > 1 - 1e-9, f"{name}: {o.name} does not stand upright"
        facing = -np.asarray(o.attrs["pick_direction"]) if o.layer == "material" else np.asarray(o.attrs["normal"])
        to_a1 = np.append(A1 - centre[:2], 0.0) / d
        off = math.degrees(math.acos(min(1.0, float(np.dot(facing, to_a1)) / float(np.linalg.norm(facing)))))
        assert abs(facing[2]) < 1e-9 and off <= FACING_TOLERANCE_DEG, f"{name}: {o.name} faces {off:.1f} deg off A1"
    stored = {o.name for o in objs if o.layer == "material"}
    for i, a in enumerate(solid):
        for b in solid[i + 1:]:
            pair = {a.name, b.name}
            if any(pair == {m, f"rack_{m}"} for m in stored):
                continue
            overlap = fps[a.name].intersection(fps[b.name]).area
            assert overlap < 1e-6, f"{name}: {a.name} and {b.name} overlap"
    targets = [o for o in objs if o.layer == "target"]
    for t in targets:
        for o in solid:
            if o is not t:
                gap = fps[t.name].distance(fps[o.name])
                assert gap >= GAP - 1e-6, f"{name}: {t.name} stands {1e3 * gap:.1f} mm from {o.name}, less than GAP"
    wall_line = {o.name for o in solid if o.layer == "as_built"
                 and any(fps[o.name].distance(fps[t.name]) <= GAP + 1e-3 for t in targets)}
    for o in solid:
        if o.layer == "as_built" and o.name not in wall_line and not o.name.startswith("rack_"):
            d = fps[o.name].distance(a1)
            assert d >= SWING_RADIUS, f"{name}: {o.name} stands {d:.2f} m from A1, in the arm's swing"
    floor = floor_polygons([o.world_mesh() for o in objs if o.attrs.get("role") == "floor"], 0.01)
    free = unary_union(floor).difference(unary_union(list(fps.values()) + [base]))
    # centres of discs STRIP_WIDTH across that fit on free floor, where a supervising robot can stand and turn
    strips = free.buffer(-STRIP_WIDTH / 2).intersection(a1.buffer(STRIP_RING[1]).difference(a1.buffer(STRIP_RING[0])))
    for t in targets:
        c, n = t.object2world[:2, 3], np.asarray(t.attrs["normal"])
        front = _beyond(c, n, FRAME_THICKNESS / 2, FRAME_LENGTH / 2)
        behind = _beyond(c, -n, FRAME_THICKNESS / 2, FRAME_LENGTH / 2)
        assert not strips.intersection(front).is_empty, f"{name}: no free floor strip in front of {t.name}"
        if desc.get("seen_from", "both") == "both":
            assert not strips.intersection(behind).is_empty, f"{name}: no free floor strip behind {t.name}"
        else:
            assert unary_union(floor).intersection(behind).area < 1e-6, f"{name}: the floor goes on behind {t.name}"
    for rid, (x, y) in desc["fleet"]:
        p = Point(x, y)
        assert any(poly.contains(p) for poly in floor), f"{name}: {rid} starts off the floor"
        assert p.distance(base) >= SUPERVISOR_CLEARANCE, f"{name}: {rid} starts next to the tracked base"
        for o in solid:
            assert fps[o.name].distance(p) >= SUPERVISOR_CLEARANCE, f"{name}: {rid} starts {o.name}'s side"


# --------------------------------------------------------------------------- writers


def _num(x: float, digits: int = 6) -> str:
    s = f"{round(float(x), digits) + 0.0:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _vec(v, scale: float = 1.0, digits: int = 6) -> str:
    return ", ".join(_num(c / scale, digits) for c in v)


def _attr_texts(o: Obj, scale: float) -> dict[str, str]:
    """Attributes as text, lengths in the file's unit (metres per unit = scale)."""
    out = {}
    for k, v in o.attrs.items():
        if k in ("position",):
            out[k] = _vec(v, scale)
        elif k == "offset":
            out[k] = _num(v / scale)
        elif k == "rotation":
            out[k] = _vec(v, digits=9)
        elif k in ("pick_direction", "normal"):
            out[k] = _vec(v, digits=9)
        else:
            out[k] = str(v)
    return out


UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
_LAYER_NAMES = {"as_built": "As-built", "material": "Materials", "target": "Targets"}
_LAYER_COLOURS = {"as_built": (230, 190, 40, 255), "material": (40, 90, 220, 255), "target": (220, 40, 40, 255)}


def write_3dm(path: Path, scene: str, objs: list[Obj], units: str) -> None:
    """A Rhino file: layers As-built (sub-layers Floor, Racks, Partitions), Materials::Rack A, Targets; mesh objects."""
    import rhino3dm

    scale = UNIT_SCALE[units]
    model = rhino3dm.File3dm()
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Millimeters if units == "mm" else rhino3dm.UnitSystem.Meters
    layer_index: dict[tuple[str, str], int] = {}

    def layer(kind: str, sub: str) -> int:
        key = (kind, sub)
        if key in layer_index:
            return layer_index[key]
        lay = rhino3dm.Layer()
        lay.Id = uuid.uuid5(uuid.NAMESPACE_URL, f"viewsel/{scene}/layer/{kind}/{sub}")
        lay.Color = _LAYER_COLOURS[kind]
        if sub:
            parent = model.Layers.FindIndex(layer(kind, ""))
            lay.Name = sub
            lay.ParentLayerId = parent.Id
        else:
            lay.Name = _LAYER_NAMES[kind]
        layer_index[key] = model.Layers.Add(lay)
        return layer_index[key]

    for kind in ("as_built", "material", "target"):
        layer(kind, "")
    for o in objs:
        v, f = o.world_mesh()
        mesh = rhino3dm.Mesh()
        for p in v / scale:
            mesh.Vertices.Add(float(p[0]), float(p[1]), float(p[2]))
        for a, b, c in f:
            mesh.Faces.AddFace(int(a), int(b), int(c))
        attrs = rhino3dm.ObjectAttributes()
        attrs.Name = o.name
        attrs.LayerIndex = layer(o.layer, o.sublayer)
        attrs.Id = uuid.uuid5(uuid.NAMESPACE_URL, f"viewsel/{scene}/object/{o.name}")
        for k, t in _attr_texts(o, scale).items():
            attrs.SetUserString(k, t)
        model.Objects.AddMesh(mesh, attrs)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp, contextlib.chdir(tmp):
        # rhino3dm records the path it was given inside the file: give it the bare file name
        if not model.Write(path.name, 8):
            raise RuntimeError(f"rhino3dm could not write {path}")
        fresh = Path(tmp) / path.name
        # rhino3dm also stamps the time in, so an unchanged scene keeps its old file (and git stays clean)
        if not (path.exists() and same_3dm_content(path, fresh)):
            fresh.replace(path)


def same_3dm_content(a: Path, b: Path) -> bool:
    """True when two .3dm files hold the same unit, objects, layers, user strings and meshes."""
    from viewsel.bim.rhino import read_rhino

    sa, sb = read_rhino(a), read_rhino(b)
    if (sa.units, len(sa.objects)) != (sb.units, len(sb.objects)):
        return False
    for x, y in zip(sa.objects, sb.objects):
        if (x.name, x.layer, x.where, x.attributes) != (y.name, y.layer, y.where, y.attributes):
            return False
        if x.faces.shape != y.faces.shape or not np.array_equal(x.faces, y.faces) or not np.array_equal(x.vertices, y.vertices):
            return False
    return True


_IFC_PSET_NAMES = {"type": "Type", "role": "Role", "position": "Position", "rotation": "Rotation",
                   "pick_direction": "PickDirection", "offset": "Offset", "normal": "Normal", "order": "Order"}
IFC_TIMESTAMP = "2025-01-01T00:00:00"


LENGTH_DECIMALS_M = 9
"""The IFC's lengths are written to 1e-9 m (in the file's units: 9 decimals in metres, 6 in millimetres)."""
DIRECTION_DECIMALS = 9
"""The IFC's direction ratios (IfcDirection) are written to 1e-9."""


def _rounded(value, decimals: int):
    if isinstance(value, float):
        return round(value, decimals) + 0.0  # + 0.0: no negative zero
    if isinstance(value, tuple) and value and all(isinstance(v, (float, tuple)) for v in value):
        return tuple(_rounded(v, decimals) for v in value)
    return value


def round_ifc_numbers(model, length_decimals: int, direction_decimals: int = DIRECTION_DECIMALS) -> None:
    """Round every float attribute of every entity of ``model`` in place, so last-bit noise cannot change the file.

    numpy's sin, cos and norm may differ in their last bit between releases and between processors (its SIMD
    kernels are chosen by the processor), and ifcopenshell writes each float in full (up to 17 digits). Rounded
    to 1e-9 of the number's scale, a value changes only where it lies within that noise (about 2e-16 relative)
    of a rounding boundary: a chance of about 4e-7 per number, under 1e-3 for the case study's ~2,000 numbers.
    Lengths (every float but direction ratios) get ``length_decimals`` decimals in the file's units.
    """
    for entity in model:
        decimals = direction_decimals if entity.is_a("IfcDirection") else length_decimals
        for i in range(len(entity)):
            value = entity[i]
            new = _rounded(value, decimals)
            if new is not value and new != value:
                entity[i] = new


def write_ifc(path: Path, scene: str, objs: list[Obj], units: str) -> None:
    """An IFC4 file: project / site / building / storey, one element per object, property set Viewsel.

    Materials and targets carry their pose as the ObjectPlacement and their mesh in their own frame; as-built
    objects have world meshes. The floor slab gets no Role (the IfcSlab FLOOR mapping makes it the floor) and
    as-built objects no Layer (the default). GlobalIds come from the names and the timestamp is fixed, so the
    file is the same every time it is built.
    """
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.project
    import ifcopenshell.api.pset
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit
    import ifcopenshell.guid

    api = ifcopenshell.api
    scale = UNIT_SCALE[units]
    model = api.project.create_file(version="IFC4")
    project = api.root.create_entity(model, ifc_class="IfcProject", name=f"viewsel {scene}")
    prefix = "MILLI" if units == "mm" else None
    length = api.unit.add_si_unit(model, unit_type="LENGTHUNIT", prefix=prefix)
    api.unit.assign_unit(model, units=[length])
    ctx = api.context.add_context(model, context_type="Model")
    body = api.context.add_context(model, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW",
                                   parent=ctx)
    site = api.root.create_entity(model, ifc_class="IfcSite", name="Site")
    building = api.root.create_entity(model, ifc_class="IfcBuilding", name="Building")
    storey = api.root.create_entity(model, ifc_class="IfcBuildingStorey", name="Ground floor")
    api.aggregate.assign_object(model, products=[site], relating_object=project)
    api.aggregate.assign_object(model, products=[building], relating_object=site)
    api.aggregate.assign_object(model, products=[storey], relating_object=building)
    for o in objs:
        kwargs = {"predefined_type": o.ifc_predefined} if o.ifc_predefined else {}
        el = api.root.create_entity(model, ifc_class=o.ifc_class, name=o.name, **kwargs)
        api.spatial.assign_container(model, products=[el], relating_structure=storey)
        if o.layer == "as_built":
            v, f = o.world_mesh()
            placement = np.eye(4)
        else:
            v, f = o.local_mesh()
            placement = o.object2world
        api.geometry.edit_object_placement(model, product=el, matrix=placement, is_si=True)
        rep = api.geometry.add_mesh_representation(model, context=body, vertices=[v.tolist()],
                                                   faces=[f.tolist()])
        api.geometry.assign_representation(model, product=el, representation=rep)
        props = {}
        if o.layer != "as_built":
            props["Layer"] = _LAYER_NAMES[o.layer]
        for k, text in _attr_texts(o, scale).items():
            if k == "role" and o.ifc_class == "IfcSlab":
                continue
            if k == "order":
                props[_IFC_PSET_NAMES[k]] = int(o.attrs[k])
            elif k == "offset":
                props[_IFC_PSET_NAMES[k]] = float(text)
            else:
                props[_IFC_PSET_NAMES[k]] = text
        if props:
            pset = api.pset.add_pset(model, product=el, name="Viewsel")
            api.pset.edit_pset(model, pset=pset, properties=props)
    # the api keeps relationship members in Python sets; sorted by id, the file is the same every build
    for rel in model.by_type("IfcRelContainedInSpatialStructure"):
        rel.RelatedElements = sorted(rel.RelatedElements, key=lambda x: x.id())
    for rel in model.by_type("IfcRelAggregates"):
        rel.RelatedObjects = sorted(rel.RelatedObjects, key=lambda x: x.id())
    for rel in model.by_type("IfcRelDefinesByProperties"):
        rel.RelatedObjects = sorted(rel.RelatedObjects, key=lambda x: x.id())
    for e in model.by_type("IfcRoot"):
        e.GlobalId = ifcopenshell.guid.compress(uuid.uuid5(uuid.NAMESPACE_URL, f"viewsel/{scene}/ifc/{e.id()}").hex)
    round_ifc_numbers(model, length_decimals=LENGTH_DECIMALS_M + round(math.log10(scale)))  # mm: 6
    model.header.file_name.name = path.name
    model.header.file_name.time_stamp = IFC_TIMESTAMP
    tmp = path.with_suffix(".ifc.tmp")
    model.write(str(tmp))
    tmp.replace(path)


def _flow(values, digits=6) -> str:
    return "[" + ", ".join(_num(x, digits) for x in values) + "]"


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, title: str) -> None:
    """A Wavefront OBJ (text, 1-based faces)."""
    lines = [f"# {title} (written by src/viewsel/examples/bim/build_samples.py)"]
    lines += [f"v {_num(x)} {_num(y)} {_num(z)}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _box_yaml(size, T) -> str:
    parts = [f"size: {_flow(size)}"]
    if np.any(np.abs(T[:3, 3]) > 0):
        parts.append(f"position: {_flow(T[:3, 3])}")
    if not np.allclose(T[:3, :3], np.eye(3)):
        parts.append(f"rotation: {_flow(matrix_to_quat(T[:3, :3]), 9)}")
    return "{" + ", ".join(parts) + "}"


def write_yaml_scene(path: Path, scene: str, title: str, objs: list[Obj], mesh_dir: Path) -> None:
    """A viewsel .yaml scene in metres: walls, columns and racks as boxes, the floor and the frames as mesh files."""
    lines = [f"# viewsel scene: {title}", "# Written by src/viewsel/examples/bim/build_samples.py; edit the description there and rebuild.",
             "units: m", f"description: {json.dumps(title, ensure_ascii=False)}", "objects:"]
    for o in objs:
        lines.append(f"  - name: {o.name}")
        lines.append(f"    layer: {_LAYER_NAMES[o.layer].lower()}")
        for k, v in o.attrs.items():
            if k in ("position",):
                lines.append(f"    {k}: {_flow(v)}")
            elif k in ("rotation", "pick_direction", "normal"):
                lines.append(f"    {k}: {_flow(v, 9)}")
            elif k == "offset":
                lines.append(f"    {k}: {_num(v)}")
            else:
                lines.append(f"    {k}: {v}")
        if o.layer == "as_built" and "position" not in o.attrs and not np.allclose(o.object2world, np.eye(4)):
            lines.append(f"    position: {_flow(o.object2world[:3, 3])}")
            if not np.allclose(o.object2world[:3, :3], np.eye(3)):
                lines.append(f"    rotation: {_flow(matrix_to_quat(o.object2world[:3, :3]), 9)}")
        if o.mesh is not None:
            v, f, stem = o.mesh
            rel = f"{mesh_dir.name}/{stem}.obj"
            write_obj(mesh_dir / f"{stem}.obj", v, f, f"{stem}: {'stud frame in its own frame' if stem == 'stud_frame' else 'floor slab, world'}")
            lines.append(f"    mesh: {rel}")
        elif len(o.boxes) == 1:
            lines.append(f"    box: {_box_yaml(*o.boxes[0])}")
        else:
            lines.append("    boxes:")
            lines += [f"      - {_box_yaml(size, T)}" for size, T in o.boxes]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


CONFIG_TEMPLATE = """\
# viewsel run config: {title}
# Written by src/viewsel/examples/bim/build_samples.py from the scene's description (robot base and fleet
# fit the scene's layout); edit the description there and rebuild. Keys: `viewsel config-schema`.
name: {name}
bim: {bim}    # relative to this file
seed: 0
camera:
  sensor: color          # the D435's colour camera's view is the coverage frustum (docs/results.md: "The camera model")
  fov_h_deg: 69.4        # paper Table 2: colour FOV 69.4 x 42.5 deg (the depth camera's is 87 x 58)
  fov_v_deg: 42.5        # paper Table 2
  near: 0.28             # D435 min-Z at 1280 x 720 (docs/robots.md)
  far: 10.0              # paper Table 2: maximum depth range 10 m
robots:
  construction:
    urdf: kr60_3_tracked
    base_position: {base}    # the tracked base's footprint centre, placed with the scene
    base_yaw_deg: {yaw}
    home_q_deg: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]   # KUKA home: a2 = -90, a3 = +90
  supervising:
    urdf: turtlebot3_omx_d435
    fleet:                 # paper §5: N = 2 supervising robots; starts on free floor
{fleet}
extract_bim:
  voxel_size: 0.05         # not given in the paper (docs/method.md)
  grid_margin: 1.0
  reach_radius: 3.0
plan:
  approach_distance: 0.3
  object_points: 500       # target points P on the element, not given in the paper (docs/method.md)
sample_poses:
  n_poses: 800             # paper §5: 800 camera poses per motion plan
  alpha_threshold_deg: 40.0  # Eq. 10, not given in the paper: about the half-diagonal FOV (docs/method.md)
filter:
  c_single: 0.5            # paper §5: C_single = 0.5 (Eq. 11)
  c_single_target: 0.4     # paper §5: C_single,target = 0.4 (Eq. 12)
optimize:
  population: 200          # paper §5: NSGA-II population of 200
  generations: 70          # paper §5: 70 generations
  coverage_threshold: 0.97 # paper §5: coverage threshold 0.97
visibility:
  epsilon: 0.10            # Eq. 6, not given in the paper (docs/method.md)
"""


def write_config(path: Path, name: str, desc: dict, bim: str) -> None:
    fleet = "\n".join(f"      - {{id: {rid}, start: {_flow(xy)}}}" for rid, xy in desc["fleet"])
    text = CONFIG_TEMPLATE.format(title=desc["title"], name=name, bim=bim, base="[0.0, 0.0, 0.0]", yaw="0.0",
                                  fleet=fleet)
    path.write_text(text, encoding="utf-8")


# --------------------------------------------------------------------------- main


def build_all(out_dir: Path, configs_dir: Path) -> list[Path]:
    """Build every scene into out_dir and every config into configs_dir; returns the files written."""
    from viewsel.config.load import load_config

    out_dir.mkdir(parents=True, exist_ok=True)
    (configs_dir / "scenarios").mkdir(parents=True, exist_ok=True)
    mesh_dir = out_dir / "meshes"
    written: list[Path] = []
    for name, desc in SCENES.items():
        objs = expand(name, desc)
        check_design(name, desc, objs)
        formats = desc.get("formats", {"3dm": "m"})
        for fmt, units in formats.items():
            target = out_dir / f"{name}.{fmt}"
            if fmt == "3dm":
                write_3dm(target, name, objs, units)
            elif fmt == "ifc":
                write_ifc(target, name, objs, units)
            else:
                mesh_dir.mkdir(exist_ok=True)
                write_yaml_scene(target, name, desc["title"], objs, mesh_dir)
            written.append(target)
        if name == "case_study":
            cfg_path = configs_dir / "case_study.yaml"
        else:
            cfg_path = configs_dir / "scenarios" / f"{name}.yaml"
        bim_rel = Path(os.path.relpath(out_dir / f"{name}.3dm", cfg_path.parent)).as_posix()
        write_config(cfg_path, name, desc, bim_rel)
        load_config(cfg_path)
        written.append(cfg_path)
    return written


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE, help="folder for the BIM files")
    ap.add_argument("--configs", type=Path, default=HERE.parent, help="folder for the run configs")
    args = ap.parse_args(argv)
    for p in build_all(args.out, args.configs):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
