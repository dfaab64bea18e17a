"""A small URDF reader: links with their collision geometry, joints with origin, axis and limits.

Only what viewsel's kinematics needs is read: the kinematic tree (revolute,
continuous, prismatic and fixed joints, and ``<mimic>`` joints that follow
another), joint origins (xyz, rpy), axes, limits and velocities, and each
link's collision geometry (box, cylinder, sphere, mesh) reduced to a bounding
box in the geometry's own frame. Robot descriptions as ROS users have them
load too: a ``.xacro`` file is expanded first (the ``xacro`` package), and
mesh file names may be ``package://PKG/...`` (searched for in the folders
given, then ROS_PACKAGE_PATH, then AMENT_PREFIX_PATH's ``share``),
``file://`` URIs or paths relative to the URDF file; meshes are STL, OBJ,
DAE (Collada, through pycollada) or anything else trimesh reads, with their
``scale``. Any problem is a ViewselError naming the file and what is wrong.
"""

from __future__ import annotations

import math
import os
import threading
import urllib.parse
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np

from viewsel.geometry.transforms import make_transform, rpy_to_matrix
from viewsel.io.errors import ViewselError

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
    link_bounds: Optional[np.ndarray] = None
    """(2, 3) float, meshes only: the least and greatest link-frame coordinates of the mesh's vertices (the
    box along the link's axes that holds them), so that several geometries of one link are bounded by their
    points rather than by their boxes' corners; None for the other shapes."""
    link_mesh: Optional[tuple] = field(default=None, compare=False, repr=False)
    """meshes only: (vertices (n, 3) float in the link frame, metres, scale applied; triangles (m, 3) int), kept
    for the exact visibility model, which casts against them instead of the link's box."""


@dataclass(frozen=True)
class Link:
    """A URDF link and its collision geometry."""

    name: str
    collisions: tuple[CollisionGeometry, ...]


@dataclass(frozen=True)
class Mimic:
    """A joint's ``<mimic>``: its value is multiplier * (value of ``joint``) + offset."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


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
    mimic: Optional[Mimic] = None
    """Set for a movable joint that follows another (URDF ``<mimic>``): it has no joint variable of its own."""

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE_TYPES


@dataclass(frozen=True)
class Urdf:
    """A parsed URDF: its links, its joints (file order) and the root link."""

    name: str
    path: Path
    """The file read: a .urdf, or the .xacro it was expanded from."""
    links: dict[str, Link]
    joints: tuple[Joint, ...]
    root: str
    resolved_xml: str = ""
    """The URDF as text with every mesh file name (visual and collision) an absolute path: what PyBullet
    loads when the file itself will not do (see ``loads_as_is``)."""
    loads_as_is: bool = True
    """True if ``path`` itself is a plain URDF whose mesh names are file paths (PyBullet can load it as it
    is); False for a .xacro or a URDF with package:// or file:// meshes (load ``resolved_xml`` instead)."""
    packages: tuple[str, ...] = ()
    """The ROS packages the description was searched for (``package://`` meshes, ``$(find PKG)``), sorted."""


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


# --------------------------------------------------------------------------- packages and mesh files

_PACKAGE_KEY = "robots.package_paths"
"""The config key that lists the folders to search for ROS packages."""


def _env_folders(var: str) -> list[Path]:
    return [Path(f) for f in os.environ.get(var, "").split(os.pathsep) if f]


def package_search_path(package_paths: Iterable[Path | str] = ()) -> list[Path]:
    """The folders searched for a ROS package, in order: ``package_paths``, then each folder of
    ROS_PACKAGE_PATH, then ``share`` under each prefix of AMENT_PREFIX_PATH (a sourced ROS 2 workspace)."""
    return ([Path(f) for f in package_paths] + _env_folders("ROS_PACKAGE_PATH")
            + [f / "share" for f in _env_folders("AMENT_PREFIX_PATH")])


def find_package(pkg: str, package_paths: Iterable[Path | str] = ()) -> Optional[Path]:
    """The folder of ROS package ``pkg``, or None: the first folder F of ``package_search_path`` that is
    named ``pkg``, or holds a folder ``pkg``, or holds a folder that holds ``pkg/package.xml`` (one level
    deep: a repository of packages in a workspace's ``src``)."""
    for folder in package_search_path(package_paths):
        if not folder.is_dir():
            continue
        if folder.name == pkg:
            return folder
        if (folder / pkg).is_dir():
            return folder / pkg
        try:
            subs = sorted(d for d in folder.iterdir() if d.is_dir())
        except OSError:
            continue
        for d in subs:
            if (d / pkg / "package.xml").is_file():
                return d / pkg
    return None


def _package_not_found(pkg: str, package_paths: Sequence[Path]) -> str:
    """The part of the message for a ROS package that is nowhere: where it was looked for, and the fix."""
    given = ", ".join(str(f) for f in package_paths) or "empty"
    ros = os.environ.get("ROS_PACKAGE_PATH", "") or "unset"
    return (f"ROS package '{pkg}' is in no folder of {_PACKAGE_KEY} ({given}) nor of ROS_PACKAGE_PATH ({ros}); "
            f"set {_PACKAGE_KEY} (folders relative to the config file) or ROS_PACKAGE_PATH to the folder that "
            f"holds '{pkg}' (a workspace's src)")


def resolve_mesh_path(filename: str, urdf_path: Path, where: str, package_paths: Sequence[Path] = (),
                      used: Optional[set] = None) -> Path:
    """The file a URDF ``<mesh filename>`` names: ``package://PKG/rest`` (PKG found by ``find_package``),
    ``file:///absolute/path``, or a path (relative ones to the URDF file's folder). Does not check that it
    exists; an unknown package or URL scheme is a ViewselError. ``used`` collects the packages looked for."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, sub = rest.partition("/")
        if not pkg:
            raise ViewselError(f"{where}: mesh '{filename}' names no package; write package://PKG/path")
        if used is not None:
            used.add(pkg)
        folder = find_package(pkg, package_paths)
        if folder is None:
            raise ViewselError(f"{where}: mesh '{filename}': {_package_not_found(pkg, package_paths)}")
        return folder / urllib.parse.unquote(sub)
    if filename.startswith("file://"):
        p = Path(urllib.parse.unquote(urllib.parse.urlparse(filename).path))
        return p if p.is_absolute() else urdf_path.parent / p
    if "://" in filename:
        raise ViewselError(f"{where}: mesh '{filename}' uses a URL ({filename.split('://')[0]}://); give a "
                           "package://PKG/path, a file:// URI or a path relative to the URDF file")
    p = Path(filename)
    return p if p.is_absolute() else urdf_path.parent / p


def _collada_unit(mesh_path: Path) -> float:
    """The metres per unit that a Collada file's ``<asset><unit meter=..>`` declares (1 if none).

    ROS's tools and PyBullet scale by it; trimesh only notes it. The ``<up_axis>`` is left alone, as
    PyBullet's collision shapes and Gazebo do."""
    try:
        for _, elem in ET.iterparse(mesh_path, events=("end",)):
            tag = elem.tag.rsplit("}", 1)[-1]
            if tag == "unit":
                return float(elem.get("meter", "1"))
            if tag == "asset":
                break
    except (ET.ParseError, ValueError, OSError):
        pass
    return 1.0


def _mesh_vertices(mesh_path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) float vertices of a mesh file in metres (a Collada file's unit applied), its scene graph's node
    transforms applied, and its (m, 3) int triangles."""
    import trimesh

    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
    except ImportError as e:
        raise ViewselError(f"{where}: cannot read mesh {mesh_path} ({e}); install the missing package") from e
    except Exception as e:  # trimesh raises many kinds on a file it cannot read
        raise ViewselError(f"{where}: cannot read mesh {mesh_path} ({type(e).__name__}: {e}); "
                           "give an STL, OBJ or DAE file") from e
    V = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    if len(V) == 0:
        raise ViewselError(f"{where}: mesh {mesh_path} has no vertices; fix the mesh file or the URDF")
    if mesh_path.suffix.lower() == ".dae":
        V = V * _collada_unit(mesh_path)
    F = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return V, F


def _mesh_box(geom: ET.Element, urdf_path: Path, where: str, package_paths: Sequence[Path] = (),
              origin: Optional[np.ndarray] = None, cache: Optional[dict] = None,
              used: Optional[set] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """(centre (3,), extent (3,)) of the box along the geometry frame's axes that holds every vertex of the
    mesh, scale applied, the (2, 3) least and greatest coordinates of those vertices in the link frame
    (``origin``, the geometry frame in the link frame, applied) and the mesh itself in the link frame
    (vertices, triangles)."""
    filename = geom.get("filename", "")
    if not filename:
        raise ViewselError(f"{where}: <mesh> without a filename; name the mesh file")
    mesh_path = resolve_mesh_path(filename, urdf_path, where, package_paths, used)
    if not mesh_path.exists():
        raise ViewselError(f"{where}: mesh file {mesh_path} not found; fix the path in the URDF")
    scale = _floats(geom.get("scale"), 3, (1.0, 1.0, 1.0), f"{where} mesh scale")
    key = str(mesh_path.resolve())
    VF = cache.get(key) if cache is not None else None
    if VF is None:
        VF = _mesh_vertices(mesh_path, where)
        if cache is not None:
            cache[key] = VF
    V, F = VF
    V = V * scale
    lo, hi = V.min(axis=0), V.max(axis=0)
    T = np.eye(4) if origin is None else origin
    W = V @ T[:3, :3].T + T[:3, 3]
    return (lo + hi) / 2.0, hi - lo, np.array([W.min(axis=0), W.max(axis=0)]), (W, F)


def _collision(elem: ET.Element, urdf_path: Path, where: str, package_paths: Sequence[Path] = (),
               cache: Optional[dict] = None, used: Optional[set] = None) -> CollisionGeometry:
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
        center, extent, bounds, mesh = _mesh_box(geom, urdf_path, where, package_paths, origin, cache, used)
        return CollisionGeometry("mesh", origin, center, extent, bounds, mesh)
    raise ViewselError(f"{where}: unsupported collision geometry <{geom.tag}>; use box, cylinder, sphere or mesh")


# --------------------------------------------------------------------------- xacro

_XACRO_LOCK = threading.Lock()
"""The xacro package keeps its state in module globals: one expansion at a time."""


def expand_xacro(path: Path | str, package_paths: Sequence[Path | str] = (),
                 mappings: Optional[dict[str, str]] = None, used: Optional[set] = None) -> str:
    """A .xacro file expanded to URDF text by the ``xacro`` package; ``$(find PKG)`` is the folder
    ``find_package`` finds (``package_paths``, then ROS_PACKAGE_PATH, then AMENT_PREFIX_PATH), so no ROS
    install is needed. ``mappings``: xacro arguments (``name:=value``); ``used`` collects the packages looked
    for. Any error is one ViewselError line naming the file."""
    path = Path(path)
    try:
        import xacro
        from xacro import substitution_args
    except ImportError as e:
        raise ViewselError(f"{path}: expanding a .xacro needs the xacro package ({e}); pip install xacro") from e
    folders = [Path(f) for f in package_paths]
    missing: list[str] = []

    def find(pkg: str) -> str:
        if used is not None:
            used.add(pkg)
        folder = find_package(pkg, folders)
        if folder is None:
            missing.append(pkg)
            raise substitution_args.SubstitutionException(f"$(find {pkg}): no such package")
        return str(folder)

    with _XACRO_LOCK:
        saved = substitution_args._eval_find, substitution_args._eval_dict.get("find")
        substitution_args._eval_find = find          # $(find PKG)
        substitution_args._eval_dict["find"] = find  # $(eval find('PKG'))
        try:
            doc = xacro.process_file(str(path.resolve()), mappings=dict(mappings or {}))
            return doc.toxml()
        except Exception as e:  # xacro raises XacroException, ExpatError, NameError, ... for a bad file
            stack = [f for f in (getattr(xacro, "filestack", None) or []) if f]
            inner = f" (in {stack[-1]})" if stack and Path(stack[-1]).resolve() != path.resolve() else ""
            if missing:
                raise ViewselError(f"{path}: xacro could not expand it{inner}: $(find {missing[-1]}): "
                                   f"{_package_not_found(missing[-1], folders)}") from e
            msg = " ".join((str(e) or repr(e)).split())
            raise ViewselError(f"{path}: xacro could not expand it{inner}: {msg}; fix the .xacro") from e
        finally:
            substitution_args._eval_find = saved[0]
            if saved[1] is not None:
                substitution_args._eval_dict["find"] = saved[1]
            else:
                substitution_args._eval_dict.pop("find", None)


# --------------------------------------------------------------------------- the URDF


def _mimic(je: ET.Element, where: str) -> Optional[Mimic]:
    me = je.find("mimic")
    if me is None:
        return None
    target = me.get("joint")
    if not target:
        raise ViewselError(f"{where}: <mimic> without joint=..; name the joint it follows")
    try:
        return Mimic(target, float(me.get("multiplier", "1")), float(me.get("offset", "0")))
    except ValueError as e:
        raise ViewselError(f"{where}: <mimic> multiplier / offset must be numbers; fix the URDF") from e


def _check_mimics(path: Path, joints: Sequence[Joint]) -> None:
    by_name = {j.name: j for j in joints}
    for j in joints:
        if j.mimic is None:
            continue
        where = f"{path}: joint '{j.name}'"
        seen = {j.name}
        m = j.mimic
        while True:
            t = by_name.get(m.joint)
            if t is None:
                raise ViewselError(f"{where}: <mimic joint='{m.joint}'> names no joint; fix the name")
            if not t.movable:
                raise ViewselError(f"{where}: <mimic joint='{m.joint}'> follows a {t.type} joint; "
                                   "mimic a revolute, continuous or prismatic joint")
            if t.name in seen:
                raise ViewselError(f"{where}: <mimic> joints follow each other in a loop; one must be free")
            seen.add(t.name)
            if t.mimic is None:
                break
            m = t.mimic


def _rewrite_meshes(root_elem: ET.Element, path: Path, package_paths: Sequence[Path], used: set) -> bool:
    """Make every <mesh filename> of the tree an absolute path; True if one was a URI (package://, file://)."""
    uri = False
    for le in root_elem.findall("link"):
        lname = le.get("name") or "?"
        for tag in ("visual", "collision"):
            for e in le.findall(tag):
                for mesh in e.iter("mesh"):
                    fn = mesh.get("filename")
                    if not fn:
                        continue
                    uri = uri or "://" in fn
                    resolved = resolve_mesh_path(fn, path, f"{path}: link '{lname}'", package_paths, used)
                    mesh.set("filename", str(resolved.resolve()))
    return uri


def parse_urdf(path: Path | str, package_paths: Sequence[Path | str] = ()) -> Urdf:
    """Read a URDF (or .xacro) file into links, joints and the root link; raise ViewselError on any problem.

    package_paths : folders searched for the ROS packages that ``package://`` meshes and ``$(find PKG)``
    name, before ROS_PACKAGE_PATH (``robots.package_paths``, resolved against the config file's folder).
    """
    path = Path(path)
    package_paths = tuple(Path(f) for f in package_paths)
    if not path.exists():
        raise ViewselError(f"{path}: URDF file not found")
    is_xacro = path.suffix.lower() == ".xacro"
    used: set[str] = set()
    try:
        if is_xacro:
            root_elem = ET.fromstring(expand_xacro(path, package_paths, used=used))
        else:
            root_elem = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ViewselError(f"{path}: not valid XML ({e}); fix the {'.xacro' if is_xacro else 'URDF'}") from e
    if root_elem.tag != "robot":
        raise ViewselError(f"{path}: the top element is <{root_elem.tag}>, a URDF needs <robot>")

    links: dict[str, Link] = {}
    mesh_cache: dict[str, np.ndarray] = {}
    for le in root_elem.findall("link"):
        name = le.get("name")
        if not name:
            raise ViewselError(f"{path}: a <link> without a name; name every link")
        if name in links:
            raise ViewselError(f"{path}: link '{name}' is defined twice; link names must be unique")
        cols = tuple(_collision(ce, path, f"{path}: link '{name}'", package_paths, mesh_cache, used)
                     for ce in le.findall("collision"))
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
        mimic = None
        if jtype in MOVABLE_TYPES:
            axis = _floats(je.find("axis").get("xyz") if je.find("axis") is not None else None, 3, (1.0, 0.0, 0.0),
                           f"{where} axis")
            n = np.linalg.norm(axis)
            if n < 1e-12:
                raise ViewselError(f"{where}: zero axis; give a unit vector")
            axis = axis / n
            mimic = _mimic(je, where)
            lim = je.find("limit")
            try:
                velocity = float(lim.get("velocity", "0")) if lim is not None else 0.0
                if jtype == "continuous":
                    lower, upper = -_CONTINUOUS_RANGE, _CONTINUOUS_RANGE
                elif lim is not None and lim.get("lower") is not None and lim.get("upper") is not None:
                    lower, upper = float(lim.get("lower")), float(lim.get("upper"))
                elif mimic is None:
                    raise ViewselError(f"{where}: a {jtype} joint needs <limit lower=.. upper=..>; add it")
            except ValueError as e:
                raise ViewselError(f"{where}: <limit> values must be numbers; fix the URDF") from e
            # a mimic joint's value follows its joint's: its own limits and speed are not used
            if mimic is None and lower > upper:
                raise ViewselError(f"{where}: limit lower {lower} is above upper {upper}; swap them")
            if mimic is None and velocity <= 0:
                raise ViewselError(f"{where}: needs a positive <limit velocity=..> (trajectory timing uses it)")
        joints.append(Joint(name, jtype, parent, child, origin, axis, lower, upper, velocity, mimic))
    _check_mimics(path, joints)

    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise ViewselError(f"{path}: expected one root link, found {len(roots)} ({', '.join(roots[:5])}); "
                           "connect every link to the tree")
    uri = _rewrite_meshes(root_elem, path, package_paths, used)
    return Urdf(root_elem.get("name", path.stem), path, links, tuple(joints), roots[0],
                resolved_xml=ET.tostring(root_elem, encoding="unicode"), loads_as_is=not (is_xacro or uri),
                packages=tuple(sorted(used)))
