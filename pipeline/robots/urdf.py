"""A small URDF reader: links with their collision geometry, joints with origin, axis and limits.

Only what viewsel's kinematics needs is read: the kinematic tree (revolute,
continuous, prismatic and fixed joints), joint origins (xyz, rpy), axes,
limits and velocities, and each link's collision geometry (box, cylinder,
sphere, mesh) reduced to a bounding box in the geometry's own frame. Any
problem is a ViewselError naming the file and what is wrong.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ViewselError
from ..geometry import make_transform, rpy_to_matrix

MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
"""Joint types that carry a joint variable."""

_CONTINUOUS_RANGE = math.pi
"""A continuous joint is given the limits (-pi, pi): one full turn, enough for sampling and planning."""


@dataclass(frozen=True)
class CollisionGeometry:
    """One collision element of a link, reduced to a box in its own frame."""

    kind: str
    """`box`, `cylinder`, `sphere` or `mesh`."""
    origin: np.ndarray
    """(4, 4) float: the geometry frame in the link frame (URDF `<origin>`)."""
    center: np.ndarray
    """(3,) float: centre of the geometry's bounding box in the geometry frame (non-zero only for meshes)."""
    extent: np.ndarray
    """(3,) float: full side lengths of that bounding box (a cylinder: 2r, 2r, length along its z), metres."""


@dataclass(frozen=True)
class Link:
    """A URDF link and its collision geometry."""

    name: str
    collisions: tuple[CollisionGeometry, ...]


@dataclass(frozen=True)
class Joint:
    """A URDF joint."""

    name: str
    type: str
    """`revolute`, `continuous`, `prismatic` or `fixed`."""
    parent: str
    child: str
    origin: np.ndarray
    """(4, 4) float: the child frame at zero joint value, in the parent link's frame."""
    axis: np.ndarray
    """(3,) float unit vector in the child frame (zero for fixed joints)."""
    lower: float
    """Lower limit, radians or metres."""
    upper: float
    """Upper limit, radians or metres."""
    velocity: float
    """Largest speed, rad/s or m/s."""

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE_TYPES


@dataclass(frozen=True)
class Urdf:
    """A parsed URDF: its links, its joints (file order) and the root link."""

    name: str
    path: Path
    links: dict[str, Link]
    joints: tuple[Joint, ...]
    root: str


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> URDF roll, pitch, yaw (radians) with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = np.asarray(R, dtype=np.float64)
    sp = -R[2, 0]
    if abs(sp) > 1 - 1e-12:
        return np.array([0.0, math.copysign(math.pi / 2, sp), math.atan2(-R[0, 1], R[1, 1])])
    return np.array([math.atan2(R[2, 1], R[2, 2]), math.asin(sp), math.atan2(R[1, 0], R[0, 0])])


def _floats(text: str | None, n: int, default: tuple[float, ...], where: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=np.float64)
    try:
        vals = [float(v) for v in text.split()]
    except ValueError as e:
        raise ViewselError(f"{where}: expected {n} numbers, got '{text}'; fix the URDF") from e
    if len(vals) != n:
        raise ViewselError(f"{where}: expected {n} numbers, got '{text}'; fix the URDF")
    return np.array(vals, dtype=np.float64)


def _origin(elem: ET.Element | None, where: str) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    xyz = _floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} origin xyz")
    rpy = _floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} origin rpy")
    return make_transform(rpy_to_matrix(rpy), xyz)


def _mesh_box(geom: ET.Element, urdf_path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    filename = geom.get("filename", "")
    if "://" in filename:
        raise ViewselError(f"{where}: mesh '{filename}' uses a URL ({filename.split('://')[0]}://); "
                           "give a path relative to the URDF file")
    mesh_path = (urdf_path.parent / filename) if not Path(filename).is_absolute() else Path(filename)
    if not mesh_path.exists():
        raise ViewselError(f"{where}: mesh file {mesh_path} not found; fix the path in the URDF")
    scale = _floats(geom.get("scale"), 3, (1.0, 1.0, 1.0), f"{where} mesh scale")
    mesh = trimesh.load(mesh_path, force="mesh", process=False)
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64) * scale
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return (lo + hi) / 2.0, hi - lo


def _collision(elem: ET.Element, urdf_path: Path, where: str) -> CollisionGeometry:
    geom_parent = elem.find("geometry")
    shapes = list(geom_parent) if geom_parent is not None else []
    if not shapes:
        raise ViewselError(f"{where}: collision without geometry; add <geometry> or remove the <collision>")
    geom = shapes[0]
    origin = _origin(elem.find("origin"), where)
    zero = np.zeros(3)
    if geom.tag == "box":
        return CollisionGeometry("box", origin, zero, _floats(geom.get("size"), 3, (), f"{where} box size"))
    if geom.tag == "cylinder":
        r = float(_floats(geom.get("radius"), 1, (), f"{where} cylinder radius")[0])
        length = float(_floats(geom.get("length"), 1, (), f"{where} cylinder length")[0])
        return CollisionGeometry("cylinder", origin, zero, np.array([2 * r, 2 * r, length]))
    if geom.tag == "sphere":
        r = float(_floats(geom.get("radius"), 1, (), f"{where} sphere radius")[0])
        return CollisionGeometry("sphere", origin, zero, np.full(3, 2 * r))
    if geom.tag == "mesh":
        center, extent = _mesh_box(geom, urdf_path, where)
        return CollisionGeometry("mesh", origin, center, extent)
    raise ViewselError(f"{where}: unsupported collision geometry <{geom.tag}>; use box, cylinder, sphere or mesh")


def parse_urdf(path: Path | str) -> Urdf:
    """Read a URDF file into links, joints and the root link; raise ViewselError on any problem."""
    path = Path(path)
    if not path.exists():
        raise ViewselError(f"{path}: URDF file not found")
    try:
        root_elem = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ViewselError(f"{path}: not valid XML ({e}); fix the URDF") from e
    if root_elem.tag != "robot":
        raise ViewselError(f"{path}: the top element is <{root_elem.tag}>, a URDF needs <robot>")

    links: dict[str, Link] = {}
    for le in root_elem.findall("link"):
        name = le.get("name")
        if not name:
            raise ViewselError(f"{path}: a <link> without a name; name every link")
        if name in links:
            raise ViewselError(f"{path}: link '{name}' is defined twice; link names must be unique")
        cols = tuple(_collision(ce, path, f"{path}: link '{name}'") for ce in le.findall("collision"))
        links[name] = Link(name, cols)
    if not links:
        raise ViewselError(f"{path}: no <link> elements; not a robot description")

    joints: list[Joint] = []
    children: set[str] = set()
    for je in root_elem.findall("joint"):
        name = je.get("name") or "?"
        where = f"{path}: joint '{name}'"
        jtype = je.get("type", "")
        if jtype not in MOVABLE_TYPES + ("fixed",):
            raise ViewselError(f"{where}: joint type '{jtype}' is not supported; "
                               "use revolute, continuous, prismatic or fixed")
        pe, ce = je.find("parent"), je.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        for role, ln in (("parent", parent), ("child", child)):
            if ln not in links:
                raise ViewselError(f"{where}: {role} link '{ln}' is not defined; add the <link> or fix the name")
        if child in children:
            raise ViewselError(f"{where}: link '{child}' has two parent joints; a URDF is a tree")
        children.add(child)
        origin = _origin(je.find("origin"), where)
        axis = np.zeros(3)
        lower = upper = 0.0
        velocity = 0.0
        if jtype in MOVABLE_TYPES:
            axis = _floats(je.find("axis").get("xyz") if je.find("axis") is not None else None, 3, (1.0, 0.0, 0.0),
                           f"{where} axis")
            n = np.linalg.norm(axis)
            if n < 1e-12:
                raise ViewselError(f"{where}: zero axis; give a unit vector")
            axis = axis / n
            lim = je.find("limit")
            velocity = float(lim.get("velocity", "0")) if lim is not None else 0.0
            if jtype == "continuous":
                lower, upper = -_CONTINUOUS_RANGE, _CONTINUOUS_RANGE
            else:
                if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                    raise ViewselError(f"{where}: a {jtype} joint needs <limit lower=.. upper=..>; add it")
                lower, upper = float(lim.get("lower")), float(lim.get("upper"))
                if lower > upper:
                    raise ViewselError(f"{where}: limit lower {lower} is above upper {upper}; swap them")
            if velocity <= 0:
                raise ViewselError(f"{where}: needs a positive <limit velocity=..> (trajectory timing uses it)")
        joints.append(Joint(name, jtype, parent, child, origin, axis, lower, upper, velocity))

    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise ViewselError(f"{path}: expected one root link, found {len(roots)} ({', '.join(roots[:5])}); "
                           "connect every link to the tree")
    return Urdf(root_elem.get("name", path.stem), path, links, tuple(joints), roots[0])
