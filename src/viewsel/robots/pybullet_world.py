"""The PyBullet collision world: the one module that speaks PyBullet's conventions.

PyBullet takes positions and (x, y, z, w) quaternions and numbers links by
index; everything that leaves this module is a (4, 4) transform, a link name
or a body name (docs/formats.md, conventions). The world runs in DIRECT mode (no window). It
holds robots loaded from their URDFs, static bodies (meshes, boxes) and
movable bodies (a held element), answers distance queries, and solves
inverse kinematics. Which pairs count as a collision is decided by
``CollisionChecker``.
"""

from __future__ import annotations

import contextlib

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional, Sequence

import numpy as np

from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import CORNER_SIGNS, matrix_to_quat, quat_to_matrix
from viewsel.robots.kinematics import RobotModel


# Bullet collision groups: a pair is tested when each one's group is in the other's mask.
_G_STATIC, _G_ROBOT, _G_BASE, _G_HELD, _G_TIER = 1, 2, 4, 8, 16


@contextlib.contextmanager
def _silenced(*fds: int) -> Iterator[None]:
    """Send what C code writes on the given file descriptors to /dev/null meanwhile."""
    import ctypes
    import os
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                ctypes.CDLL(None).fflush(None)  # C's buffered output, written out while it still goes nowhere
    finally:
        for fd, old in zip(fds, saved):
            os.dup2(old, fd)
            os.close(old)


def pybullet_module():
    """The pybullet module; its first import's banner ("pybullet build time: ...", which its C code writes on
    the process's stderr) goes nowhere, so a command's stderr holds only its progress, notes and errors."""
    import importlib
    import sys

    if "pybullet" not in sys.modules:
        with _silenced(1, 2):
            importlib.import_module("pybullet")
    return sys.modules["pybullet"]


def _write_hull_obj(path: Path, V: np.ndarray) -> None:
    """Write the convex hull of points V (n, 3) as a Wavefront .obj (PyBullet loads a link's mesh from a file)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(V)
    used = np.unique(hull.simplices)
    index = {int(v): k + 1 for k, v in enumerate(used)}
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V[used]]
    lines += ["f " + " ".join(str(index[int(v)]) for v in tri) for tri in hull.simplices]
    path.write_text("\n".join(lines) + "\n")


_PARTS: dict[str, list[tuple[np.ndarray, np.ndarray, bool]]] = {}
"""``_mesh_parts`` by the mesh's bytes: a site's meshes are split once per process, not in every collision world
the planner builds (a few per op, each with the whole site)."""


def _mesh_parts(V: np.ndarray, F) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """The connected parts of a mesh: (vertices (n, 3), faces (m, 3), closed and convex?) each."""
    import hashlib

    import trimesh

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(np.asarray(F, dtype=np.int64).reshape(-1, 3))
    key = hashlib.sha1(V.tobytes() + b"|" + F.tobytes()).hexdigest()
    if key not in _PARTS:
        mesh = trimesh.Trimesh(V, F, process=True)
        # repair=False: an open part stays as it is (hollow: its surface collides); trimesh's repair would fill its
        # holes, changing the shape, and needs networkx, which viewsel does not install
        parts = mesh.split(only_watertight=False, repair=False) if len(mesh.faces) else []
        if len(_PARTS) > 4096:
            _PARTS.clear()
        _PARTS[key] = [(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64),
                        bool(m.is_watertight and m.is_convex)) for m in parts]
    return _PARTS[key]


# --------------------------------------------------------------------------- conversions at the edge


def pose_to_pb(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(4, 4) transform -> (position [x, y, z], PyBullet quaternion [x, y, z, w])."""
    T = np.asarray(T, dtype=np.float64)
    w, x, y, z = matrix_to_quat(T[:3, :3])
    return T[:3, 3].tolist(), [float(x), float(y), float(z), float(w)]


def pb_to_pose(position: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    """PyBullet (position, [x, y, z, w]) -> (4, 4) transform."""
    x, y, z, w = quat_xyzw
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix((w, x, y, z))
    T[:3, 3] = position
    return T


@dataclass(frozen=True)
class Contact:
    """A pair of bodies (or links) closer than the query distance."""

    body_a: str
    link_a: str
    body_b: str
    link_b: str
    distance: float
    """Signed distance, metres (negative: penetration)."""

    def describe(self) -> str:
        a = self.body_a if not self.link_a else f"{self.body_a}/{self.link_a}"
        b = self.body_b if not self.link_b else f"{self.body_b}/{self.link_b}"
        return f"{a} and {b} ({self.distance * 1000:+.1f} mm)"


class RobotHandle:
    """A robot loaded into a World: its body id and the map between its names and PyBullet's link indices."""

    def __init__(self, world: "World", body: int, model: RobotModel, name: str, base2world: np.ndarray):
        p = pybullet_module()
        self.world = world
        self.body = body
        self.model = model
        self.name = name
        self.base2world = np.asarray(base2world, dtype=np.float64)
        cid = world.client
        link_index: dict[str, int] = {model.root_link: -1}
        joint_index: dict[str, int] = {}
        dofs: list[int] = []  # the non-fixed joints, in the order of calculateInverseKinematics' result
        for i in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, i, physicsClientId=cid)
            joint_index[info[1].decode()] = i
            link_index[info[12].decode()] = i
            if info[2] != p.JOINT_FIXED:
                dofs.append(i)
        mimics = model.mimic_joints
        missing = [j for j in list(model.joint_names) + [m[0] for m in mimics] if j not in joint_index]
        if missing:
            raise ViewselError(f"{model.urdf_path}: PyBullet did not load joints {missing}; check the URDF")
        self.link_index = link_index
        self.link_name = {i: n for n, i in link_index.items()}
        self.joint_indices = [joint_index[j] for j in model.joint_names]
        # PyBullet ignores <mimic>: those joints are set from the joints they follow
        self._mimic = [(joint_index[name], qi, m, o) for name, qi, m, o in mimics]
        self.state_indices = self.joint_indices + [m[0] for m in self._mimic]
        """The PyBullet joints ``state_values`` sets: the model's joints, then the mimic joints."""
        self._ik_columns = [dofs.index(i) for i in self.joint_indices]

    def state_values(self, q: np.ndarray) -> list[float]:
        """The values of ``state_indices`` at joint values q (J,): q, then each mimic joint's."""
        q = np.asarray(q, dtype=np.float64)
        return [float(v) for v in q] + [float(m * q[qi] + o) for _, qi, m, o in self._mimic]

    def set_q(self, q: np.ndarray) -> None:
        """Put the robot at joint values q (J,) (its mimic joints where they follow)."""
        p = pybullet_module()
        for i, v in zip(self.state_indices, self.state_values(q)):
            p.resetJointState(self.body, i, v, physicsClientId=self.world.client)

    def q(self) -> np.ndarray:
        """(J,) current joint values."""
        p = pybullet_module()
        states = p.getJointStates(self.body, self.joint_indices, physicsClientId=self.world.client)
        return np.array([s[0] for s in states], dtype=np.float64)

    def link_pose(self, name: str) -> np.ndarray:
        """(4, 4) pose of a link at the current joint values, from PyBullet's own forward kinematics."""
        p = pybullet_module()
        i = self.link_index[name]
        if i < 0:
            pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.world.client)
            return pb_to_pose(pos, orn)
        st = p.getLinkState(self.body, i, computeForwardKinematics=True, physicsClientId=self.world.client)
        return pb_to_pose(st[4], st[5])

    def set_base_pose(self, base2world: np.ndarray) -> None:
        p = pybullet_module()
        pos, orn = pose_to_pb(base2world)
        p.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=self.world.client)
        self.base2world = np.asarray(base2world, dtype=np.float64)

    def ik_step(self, frame: str, target2world: np.ndarray, iterations: int = 20, residual: float = 1e-5) -> np.ndarray:
        """One PyBullet IK solve for ``frame`` to reach ``target2world`` from the current joint values; (J,) result.

        PyBullet's damped least squares starts at the joint values the body is
        at; the caller resets and re-solves to iterate, and checks limits.
        """
        p = pybullet_module()
        pos, orn = pose_to_pb(target2world)
        sol = p.calculateInverseKinematics(self.body, self.link_index[frame], pos, orn,
                                           maxNumIterations=int(iterations), residualThreshold=float(residual),
                                           physicsClientId=self.world.client)
        return np.asarray(sol, dtype=np.float64)[self._ik_columns]

    def solve_ik(self, frame: str, target2world: np.ndarray, seed: np.ndarray, iterations: int,
                 position_tolerance: float, orientation_tolerance: float) -> tuple[np.ndarray, float, float]:
        """Iterated PyBullet IK for ``frame`` from ``seed`` (J,): reset, re-solve, wrap into the limits.

        Stops as soon as the frame is within the tolerances (metres, radians).
        returns : (q (J,), position error m, orientation error rad) of the last iterate.
        """
        target2world = np.asarray(target2world, dtype=np.float64)
        q = self.model.wrap_into_limits(seed)
        pe = oe = float("inf")

        def errors(q):
            T = self.model.frame_pose(frame, q, self.base2world)[0]
            c = (np.trace(T[:3, :3].T @ target2world[:3, :3]) - 1.0) / 2.0
            return float(np.linalg.norm(T[:3, 3] - target2world[:3, 3])), float(np.arccos(np.clip(c, -1.0, 1.0)))

        for _ in range(int(iterations)):
            self.set_q(q)
            q = self.model.wrap_into_limits(self.ik_step(frame, target2world))
            pe, oe = errors(q)
            if pe <= 20 * position_tolerance and oe <= 20 * orientation_tolerance:
                # close: PyBullet's damped steps crawl from here, Newton steps on the numpy FK converge at once
                q = self.model.refine_ik(frame, target2world, q, self.base2world)
                pe, oe = errors(q)
                if pe <= position_tolerance and oe <= orientation_tolerance:
                    break
        self.set_q(q)
        return q, pe, oe


class World:
    """A PyBullet DIRECT-mode world with named bodies; use as a context manager (or call close())."""

    def __init__(self):
        p = pybullet_module()
        self.client = p.connect(p.DIRECT)
        self._names: dict[int, str] = {}
        self._by_name: dict[str, int] = {}
        self._tmp: Optional[tempfile.TemporaryDirectory] = None

    def close(self) -> None:
        if self.client is not None:
            pybullet_module().disconnect(physicsClientId=self.client)
            self.client = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ bodies

    def _register(self, body: int, name: str) -> int:
        if name in self._by_name:
            raise ViewselError(f"two bodies named '{name}' in the collision world; object names must be unique")
        self._names[body] = name
        self._by_name[name] = body
        return body

    def body_name(self, body: int) -> str:
        return self._names.get(body, str(body))

    def body(self, name: str) -> int:
        return self._by_name[name]

    @property
    def names(self) -> list[str]:
        """The named bodies, in the order they were added."""
        return list(self._by_name)

    def add_robot(self, model: RobotModel, base2world: np.ndarray, name: str = "robot",
                  inflate: Optional[float] = None, carried: Optional["Carried"] = None) -> RobotHandle:
        """Load a robot with a fixed base at ``base2world``.

        inflate None: the URDF as written (exact shapes). A number: every link's
        collision geometry replaced by its box (``RobotModel.box_*``) grown by
        that much on every side, for ContactChecker; ``carried`` then adds the
        held element as one more link (``CARRIED_LINK``, its convex hull grown
        alike) fixed to its frame. Self-collision is on for every pair; the
        checkers switch pairs off.
        """
        p = pybullet_module()
        if inflate is not None:
            path = self._box_urdf(model, float(inflate), carried)
        elif model.urdf.loads_as_is:
            path = model.urdf_path
        else:  # a .xacro, or package:// meshes: the expanded URDF with absolute mesh paths
            path = self._tmp_dir() / f"{model.urdf_path.stem}_{len(list(self._tmp_dir().iterdir()))}.urdf"
            path.write_text(model.urdf.resolved_xml)
        pos, orn = pose_to_pb(base2world)
        flags = p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_INCLUDE_PARENT
        body = p.loadURDF(str(path), pos, orn, useFixedBase=True, flags=flags, physicsClientId=self.client)
        self._register(body, name)
        handle = RobotHandle(self, body, model, name, base2world)
        for i in handle.link_index.values():
            p.setCollisionFilterGroupMask(body, i, _G_ROBOT, _G_STATIC | _G_HELD | _G_ROBOT | _G_BASE,
                                          physicsClientId=self.client)
        return handle

    def _tmp_dir(self) -> Path:
        if self._tmp is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="viewsel_pb_")
        return Path(self._tmp.name)

    def _box_urdf(self, model: RobotModel, pad: float, carried: Optional["Carried"]) -> Path:
        """A copy of the robot's URDF with one grown box per link (and the carried element), in a temporary folder."""
        import xml.etree.ElementTree as ET

        from viewsel.robots.urdf import matrix_to_rpy

        tmp = self._tmp_dir()
        stem = f"{model.urdf_path.stem}_{len(list(tmp.iterdir()))}"
        # a .xacro is read expanded (its visuals and collisions are dropped below, so mesh names do not matter)
        tree = (ET.parse(model.urdf_path) if model.urdf.loads_as_is
                else ET.ElementTree(ET.fromstring(model.urdf.resolved_xml)))
        root = tree.getroot()
        boxes = {n: i for i, n in enumerate(model.box_names)}
        for le in root.findall("link"):
            for tag in ("visual", "collision"):
                for e in le.findall(tag):
                    le.remove(e)
            i = boxes.get(le.get("name"))
            if i is None:
                continue
            col = ET.SubElement(le, "collision")
            rpy = matrix_to_rpy(model.box_local_rotation[i])
            ET.SubElement(col, "origin", xyz=" ".join(f"{v:.9g}" for v in model.box_local_center[i]),
                          rpy=" ".join(f"{v:.12g}" for v in rpy))
            geom = ET.SubElement(col, "geometry")
            ET.SubElement(geom, "box", size=" ".join(f"{v + 2 * pad:.9g}" for v in model.box_extent[i]))
        if carried is not None:
            V = carried.vertices_in_frame()
            V = (V[:, None, :] + CORNER_SIGNS[None] * pad).reshape(-1, 3)
            obj = tmp / f"{stem}_carried.obj"
            _write_hull_obj(obj, V)
            le = ET.SubElement(root, "link", name=CARRIED_LINK)
            inertial = ET.SubElement(le, "inertial")
            ET.SubElement(inertial, "origin", xyz="0 0 0")
            ET.SubElement(inertial, "mass", value="1")
            ET.SubElement(inertial, "inertia", ixx="0.1", ixy="0", ixz="0", iyy="0.1", iyz="0", izz="0.1")
            col = ET.SubElement(le, "collision")
            geom = ET.SubElement(col, "geometry")
            ET.SubElement(geom, "mesh", filename=obj.name)
            je = ET.SubElement(root, "joint", name=f"{CARRIED_LINK}_joint", type="fixed")
            ET.SubElement(je, "parent", link=carried.frame)
            ET.SubElement(je, "child", link=CARRIED_LINK)
            ET.SubElement(je, "origin", xyz="0 0 0", rpy="0 0 0")
        out = tmp / f"{stem}.urdf"
        tree.write(out)
        return out

    def add_object(self, name: str, vertices: np.ndarray, faces: Optional[np.ndarray], body2world: np.ndarray,
                   movable: bool = False, inflate: float = 0.0) -> int:
        """A body from a triangle mesh in its own frame (vertices (n, 3), faces (m, 3)), placed at body2world.

        Static bodies keep their shape piece by piece: every connected part of
        the mesh that is a closed convex solid becomes its convex hull (solid),
        any other part a static triangle mesh (hollow: only its surface
        collides). A movable body (one that is carried) is the convex hull of
        all its vertices, grown by ``inflate`` on every side (the hull of the
        vertices moved to the corners of a cube of that half-size), and has
        mass, so Bullet's contact pass pairs it with static bodies.
        """
        p = pybullet_module()
        V = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
        cid = self.client
        if movable or faces is None:
            if inflate > 0:
                V = (V[:, None, :] + CORNER_SIGNS[None] * inflate).reshape(-1, 3)
            shapes = [p.createCollisionShape(p.GEOM_MESH, vertices=V.tolist(), physicsClientId=cid)]
        else:
            shapes = []
            for part_v, part_f, convex in _mesh_parts(V, faces):
                if convex:
                    shapes.append(p.createCollisionShape(p.GEOM_MESH, vertices=part_v.tolist(), physicsClientId=cid))
                else:
                    shapes.append(p.createCollisionShape(
                        p.GEOM_MESH, vertices=part_v.tolist(), indices=part_f.reshape(-1).tolist(),
                        flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid))
        if not shapes or min(shapes) < 0:
            raise ViewselError(f"the mesh of '{name}' could not be made a collision shape (degenerate mesh?); check it")
        pos, orn = pose_to_pb(body2world)
        n = len(shapes) - 1
        body = p.createMultiBody(baseMass=1.0 if movable else 0.0, baseCollisionShapeIndex=shapes[0],
                                 basePosition=pos, baseOrientation=orn,
                                 linkMasses=[0.0] * n, linkCollisionShapeIndices=shapes[1:],
                                 linkVisualShapeIndices=[-1] * n, linkPositions=[[0, 0, 0]] * n,
                                 linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
                                 linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
                                 linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
                                 physicsClientId=cid)
        group, mask = (_G_HELD, _G_STATIC | _G_ROBOT | _G_BASE) if movable else (_G_STATIC, _G_ROBOT | _G_HELD)
        for link in range(-1, n):
            p.setCollisionFilterGroupMask(body, link, group, mask, physicsClientId=cid)
        return self._register(body, name)

    def set_body_pose(self, body: int, body2world: np.ndarray) -> None:
        pos, orn = pose_to_pb(body2world)
        pybullet_module().resetBasePositionAndOrientation(body, pos, orn, physicsClientId=self.client)

    def body_pose(self, body: int) -> np.ndarray:
        pos, orn = pybullet_module().getBasePositionAndOrientation(body, physicsClientId=self.client)
        return pb_to_pose(pos, orn)

    def remove_body(self, body: int) -> None:
        pybullet_module().removeBody(body, physicsClientId=self.client)
        name = self._names.pop(body, None)
        if name is not None:
            self._by_name.pop(name, None)

    # ------------------------------------------------------------------ queries

    def closest_points(self, body_a: int, body_b: int, distance: float, link_a: Optional[int] = None,
                       link_b: Optional[int] = None) -> list[tuple[int, int, float]]:
        """(link index a, link index b, signed distance) of every pair closer than ``distance``."""
        p = pybullet_module()
        kw = {}
        if link_a is not None:
            kw["linkIndexA"] = link_a
        if link_b is not None:
            kw["linkIndexB"] = link_b
        pts = p.getClosestPoints(body_a, body_b, float(distance), physicsClientId=self.client, **kw)
        return [(pt[3], pt[4], pt[8]) for pt in pts]


# --------------------------------------------------------------------------- collision checking

_TOUCH = 1e-6
"""Query distance for "touching or overlapping": PyBullet returns no points at all for a distance of exactly 0."""


@dataclass
class Attached:
    """A body carried by a robot link: its pose is link2world @ object_in_link."""

    body: int
    link: str
    object_in_link: np.ndarray
    """(4, 4) the body's frame in the carrying link's frame."""
    ignore_links: frozenset[str] = field(default_factory=frozenset)
    """Robot links the body may touch (the ones holding it)."""


class Checker:
    """What both checkers share: the robot, the static bodies, the held body, names of allowed pairs."""

    def __init__(self, world: World, robot: RobotHandle, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]]):
        self.world = world
        self.robot = robot
        model = robot.model
        groups = model.rigid_groups()
        base_group = groups[model.root_link]
        self.base_links = [n for n in model.box_names if groups[n] == base_group]
        """Links that never move during an op (the root's rigid group)."""
        self.moving_links = [n for n in model.box_names if groups[n] != base_group]
        self.self_pairs = [tuple(p) for p in self_pairs]
        self.static: list[int] = []
        self._static_ids: set[int] = set()
        self.attached: Optional[Attached] = None
        for b in static_bodies:
            self.add_static(b)

    def add_static(self, body: int) -> None:
        """Check the robot (and a held body) against this static body too."""
        self.static.append(body)
        self._static_ids.add(body)

    def remove_static(self, body: int) -> None:
        self.static.remove(body)
        self._static_ids.discard(body)

    def attach(self, attached: Optional[Attached]) -> None:
        """Carry a body (or None to carry nothing)."""
        self.attached = attached

    def set_state(self, q: np.ndarray) -> None:
        """Move the robot (and the held body) to q (J,)."""
        self.robot.set_q(q)
        if self.attached is not None:
            T = self.robot.link_pose(self.attached.link) @ self.attached.object_in_link
            self.world.set_body_pose(self.attached.body, T)

    def is_free(self, q: np.ndarray, allowed: frozenset[tuple[str, str]] = frozenset()) -> bool:
        """True if nothing but the allowed pairs collides at q."""
        return not self.contacts(q, allowed, first_only=True)

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:  # pragma: no cover - abstract
        raise NotImplementedError


CARRIED_LINK = "viewsel_carried"
"""Name of the extra link that holds the carried element in ContactChecker's robot."""

_PARKED = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -1.0e4], [0, 0, 0, 1.0]])
"""Where the held-element probe waits between queries: far below everything."""


@dataclass
class Carried:
    """An element the robot holds: its mesh in its own frame and its pose in the holding frame."""

    name: str
    frame: str
    vertices: np.ndarray
    """(n, 3) the element's mesh vertices in its own frame."""
    object_in_frame: np.ndarray
    """(4, 4) the element's frame in the holding frame."""
    ignore_links: frozenset[str] = field(default_factory=frozenset)
    """Robot links it may touch (the ones holding it)."""

    def vertices_in_frame(self) -> np.ndarray:
        return np.asarray(self.vertices, dtype=np.float64) @ self.object_in_frame[:3, :3].T + self.object_in_frame[:3, 3]


class ContactChecker(Checker):
    """The planner's checker: grown shapes, one Bullet contact pass per state (tens of microseconds).

    Robot against the world: the robot's boxes, grown by ``pad``, against the
    static bodies; a carried element is one more link of that robot (its
    convex hull grown alike), so it moves with the joints at no extra cost.
    "No contact" then means every moving point is at least ``pad`` from every
    static body (Bullet reports touching shapes as slightly penetrating, which
    errs on the safe side). Self-collision: each checked pair of links is grown
    by its own amount (``pair_inflation``, half the clearance it must keep), on
    extra copies of the robot, one per size tier, so that a wrist pair is not
    held to the clearance that the arm needs against its base. The base's own
    links, and the carried element against the arm, sit in the main copy,
    grown by ``pad``. Bullet's group masks keep the copies apart; pairs never
    checked are switched off in its collision filter.
    """

    def __init__(self, world: World, model: RobotModel, base2world: np.ndarray, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]], pad: float, pair_inflation: dict[tuple[str, str], float],
                 name: str = "robot", carried: Optional[Carried] = None, max_tiers: int = 3):
        p = pybullet_module()
        self._cid = world.client
        robot = world.add_robot(model, base2world, name, inflate=pad, carried=carried)
        super().__init__(world, robot, (), self_pairs)
        self.carried = carried
        base = set(self.base_links)
        idx = robot.link_index
        for link in model.box_names:
            group, mask = ((_G_BASE, _G_ROBOT | _G_HELD) if link in base
                           else (_G_ROBOT, _G_STATIC | _G_HELD | _G_BASE))
            p.setCollisionFilterGroupMask(robot.body, idx[link], group, mask, physicsClientId=self._cid)
        main_pairs = [pr for pr in self.self_pairs if pr[0] in base or pr[1] in base]
        arm_pairs = [pr for pr in self.self_pairs if pr[0] not in base and pr[1] not in base]
        extra: list[str] = []
        self._carried_index: Optional[int] = None
        if carried is not None:
            self._carried_index = idx[CARRIED_LINK]
            p.setCollisionFilterGroupMask(robot.body, idx[CARRIED_LINK], _G_ROBOT, _G_STATIC | _G_BASE | _G_ROBOT,
                                          physicsClientId=self._cid)
            main_pairs += [(CARRIED_LINK, n) for n in model.box_names if n not in carried.ignore_links]
            extra = [CARRIED_LINK]
            self._probe = world.add_object(f"{name}#probe:{carried.name}", carried.vertices, None, _PARKED,
                                           movable=True, inflate=pad)
            self._exact = world.add_object(f"{name}#exact:{carried.name}", carried.vertices, None, _PARKED,
                                           movable=True)
        self._switch_off_all_but(robot, main_pairs, extra)
        self._copies: list[RobotHandle] = []
        self.tier_sizes: list[float] = []
        """How much each self-collision copy of the robot is grown, metres."""
        for k, (size, pairs) in enumerate(_tiers(arm_pairs, pair_inflation, max_tiers)):
            copy = world.add_robot(model, base2world, f"{name}#self{k}", inflate=size)
            bit = _G_TIER << k
            for link in model.box_names:
                p.setCollisionFilterGroupMask(copy.body, idx[link], bit, bit, physicsClientId=self._cid)
            self._switch_off_all_but(copy, pairs, [])
            self._copies.append(copy)
            self.tier_sizes.append(size)
        self._bodies = [robot.body] + [c.body for c in self._copies]
        self._handles = {h.body: h for h in [robot] + self._copies}
        self._allowed_cache: dict[frozenset, set[tuple[int, int, int]]] = {}
        for b in static_bodies:
            self.add_static(b)

    def _switch_off_all_but(self, handle: RobotHandle, keep_pairs, extra_links: Sequence[str]) -> None:
        p = pybullet_module()
        idx = handle.link_index
        keep = {frozenset((idx[a], idx[b])) for a, b in keep_pairs}
        links = sorted(idx[n] for n in list(handle.model.box_names) + list(extra_links))
        for i, a in enumerate(links):
            for b in links[i + 1:]:
                if frozenset((a, b)) not in keep:
                    p.setCollisionFilterPair(handle.body, handle.body, a, b, 0, physicsClientId=self._cid)

    def attach(self, attached: Optional[Attached]) -> None:
        raise TypeError("ContactChecker carries its element as a link of its robot: pass carried= when making it")

    def _allowed_ids(self, allowed: frozenset[tuple[str, str]]) -> set[tuple[int, int, int]]:
        """(moving body, its link, static body) for every allowed pair of names."""
        if allowed not in self._allowed_cache:
            out = set()
            w, r = self.world, self.robot
            for a, b in allowed:
                if b not in w._by_name:
                    continue
                if self.carried is not None and a == self.carried.name:
                    out.add((r.body, self._carried_index, w.body(b)))
                elif a in r.link_index:
                    out.add((r.body, r.link_index[a], w.body(b)))
            self._allowed_cache[allowed] = out
        return self._allowed_cache[allowed]

    def _probe_contacts(self, object2world: np.ndarray) -> list[tuple[str, float, np.ndarray]]:
        """(static body's name, signed distance, contact normal on that body (3,)) of every contact point the
        carried element (as grown) makes when put at object2world, in Bullet's order."""
        p = pybullet_module()
        self.world.set_body_pose(self._probe, object2world)
        p.performCollisionDetection(physicsClientId=self._cid)
        out = [(self.world.body_name(cp[2]), float(cp[8]), np.asarray(cp[7], dtype=np.float64))
               for cp in p.getContactPoints(bodyA=self._probe, physicsClientId=self._cid)
               if cp[8] < 0.0 and cp[2] in self._static_ids]
        self.world.set_body_pose(self._probe, _PARKED)
        return out

    def held_contacts(self, object2world: np.ndarray) -> list[str]:
        """Names of the static bodies the carried element (as grown) touches when put at object2world, sorted."""
        return sorted({name for name, _, _ in self._probe_contacts(object2world)})

    def held_touching(self, object2world: np.ndarray) -> dict[str, tuple[float, np.ndarray, float]]:
        """The static bodies the carried element (as grown) touches when put at object2world: name -> (its deepest
        signed distance to that body as grown, metres, negative inside; the unit direction (3,) world that moves
        the element out of it, the contacts' normals weighted by their depth; how deep the element itself, not
        grown, overlaps the body, metres, 0 where it only comes near)."""
        p = pybullet_module()
        out: dict[str, list] = {}
        for name, d, normal in self._probe_contacts(object2world):
            deep, push = out.setdefault(name, [0.0, np.zeros(3)])
            out[name] = [min(deep, d), push - d * normal]
        self.world.set_body_pose(self._exact, object2world)
        res = {}
        for name, (deep, push) in sorted(out.items()):
            norm = float(np.linalg.norm(push))
            pts = p.getClosestPoints(self._exact, self.world.body(name), 0.0, physicsClientId=self._cid)
            overlap = max([0.0] + [-float(pt[8]) for pt in pts])
            res[name] = (deep, push / norm if norm > 1e-12 else np.zeros(3), overlap)
        self.world.set_body_pose(self._exact, _PARKED)
        return res

    def set_state(self, q: np.ndarray) -> None:
        p = pybullet_module()
        values = [[v] for v in self.robot.state_values(q)]
        joints = self.robot.state_indices
        for body in self._bodies:
            p.resetJointStatesMultiDof(body, joints, values, physicsClientId=self._cid)

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:
        p = pybullet_module()
        self.set_state(q)
        p.performCollisionDetection(physicsClientId=self._cid)
        skip = self._allowed_ids(allowed) if allowed else ()
        static = self._static_ids
        out = []
        for cp in p.getContactPoints(physicsClientId=self._cid):
            if cp[8] >= 0.0:
                continue
            if skip:
                if cp[2] in static and (cp[1], cp[3], cp[2]) in skip:
                    continue
                if cp[1] in static and (cp[2], cp[4], cp[1]) in skip:
                    continue
            out.append(self._describe((cp[1], cp[3], cp[2], cp[4]), cp[8]))
            if first_only:
                break
        return out

    def _describe(self, key: tuple[int, int, int, int], d: float) -> Contact:
        w, r = self.world, self.robot

        def name(body, link):
            h = self._handles.get(body)
            if h is None:
                return w.body_name(body), ""
            if self.carried is not None and body == r.body and link == self._carried_index:
                return self.carried.name, ""
            return r.name, h.link_name.get(link, str(link))

        return Contact(*name(key[0], key[1]), *name(key[2], key[3]), d)


def _tiers(pairs: Sequence[tuple[str, str]], inflation: dict[tuple[str, str], float],
           max_tiers: int) -> list[tuple[float, list[tuple[str, str]]]]:
    """Group pairs into at most max_tiers sizes, each sqrt(2) below the last from the largest.

    A pair goes to the smallest size that covers its own growth.
    """
    if not pairs:
        return []
    top = max(inflation[pr] for pr in pairs)
    sizes = [top / 2 ** (k / 2) for k in range(max_tiers)][::-1]
    groups: dict[float, list] = {}
    for pr in pairs:
        size = next((s for s in sizes if s >= inflation[pr] - 1e-15), top)
        groups.setdefault(size, []).append(pr)
    return sorted(groups.items())


class DistanceChecker(Checker):
    """The exact checker: true shapes, a pair collides when closer than ``margin`` (getClosestPoints).

    About ten times slower than ContactChecker; it verifies trajectories and
    names the bodies when a state is in collision.
    """

    def __init__(self, world: World, robot: RobotHandle, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]], margin: float):
        super().__init__(world, robot, static_bodies, self_pairs)
        self.margin = float(margin)
        idx = robot.link_index
        self._pairs_idx = [(idx[a], idx[b]) for a, b in self.self_pairs]
        self._moving_idx = {idx[n] for n in self.moving_links}

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:
        m = self.margin
        self.set_state(q)
        w, r = self.world, self.robot
        out: list[Contact] = []

        def add(c: Contact) -> bool:
            out.append(c)
            return first_only

        for body in self.static:
            bname = w.body_name(body)
            for la, _, d in w.closest_points(r.body, body, m):
                lname = r.link_name.get(la, "")
                if la in self._moving_idx and (lname, bname) not in allowed:
                    if add(Contact(r.name, lname, bname, "", d)):
                        return out
        for la, lb in self._pairs_idx:
            pts = w.closest_points(r.body, r.body, m, la, lb)
            if pts and add(Contact(r.name, r.link_name[la], r.name, r.link_name[lb], min(d for *_, d in pts))):
                return out
        a = self.attached
        if a is not None:
            aname = w.body_name(a.body)
            for body in self.static:
                bname = w.body_name(body)
                pts = w.closest_points(a.body, body, m)
                if pts and (aname, bname) not in allowed:
                    if add(Contact(aname, "", bname, "", min(d for *_, d in pts))):
                        return out
            for _, lb, d in w.closest_points(a.body, r.body, m):
                lname = r.link_name.get(lb, "")
                if lname not in a.ignore_links and add(Contact(aname, "", r.name, lname, d)):
                    return out
        return out

    def base_overlaps(self, depth: float) -> list[Contact]:
        """Links of the robot's fixed base that penetrate a static body by more than ``depth`` metres."""
        w, r = self.world, self.robot
        base = {r.link_index[n] for n in self.base_links}
        out = []
        for body in self.static:
            for la, _, d in w.closest_points(r.body, body, _TOUCH):
                if la in base and d < -depth:
                    out.append(Contact(r.name, r.link_name[la], w.body_name(body), "", d))
        return out
