"""The PyBullet collision world: the one module that speaks PyBullet's conventions.

PyBullet takes positions and (x, y, z, w) quaternions and numbers links by
index; everything that leaves this module is a (4, 4) transform, a link name
or a body name (docs/formats.md, conventions). The world runs in DIRECT mode (no window). It
holds robots loaded from their URDFs, static bodies (meshes, boxes) and
movable bodies (a held element), answers distance queries, and solves
inverse kinematics. Which pairs count as a collision is decided by
the checkers of ``pybullet_collision`` (``ContactChecker``, ``DistanceChecker``).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional, Sequence

import numpy as np

from viewsel.geometry.transforms import CORNER_SIGNS, matrix_to_quat, quat_to_matrix
from viewsel.io.errors import ViewselError
from viewsel.robots.kinematics import RobotModel
from viewsel.robots.urdf import matrix_to_rpy


# Bullet collision groups: a pair is tested when each one's group is in the other's mask.
GROUP_STATIC, GROUP_ROBOT, GROUP_BASE, GROUP_HELD, GROUP_TIER = 1, 2, 4, 8, 16


@contextlib.contextmanager
def _silenced(*fds: int) -> Iterator[None]:
    """Send what C code writes on the given file descriptors to /dev/null meanwhile."""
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


CARRIED_LINK = "viewsel_carried"
"""Name of the extra link that holds the carried element in ContactChecker's robot."""


PARKED = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -1.0e4], [0, 0, 0, 1.0]])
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
            p.setCollisionFilterGroupMask(body, i, GROUP_ROBOT, GROUP_STATIC | GROUP_HELD | GROUP_ROBOT | GROUP_BASE,
                                          physicsClientId=self.client)
        return handle

    def _tmp_dir(self) -> Path:
        if self._tmp is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="viewsel_pb_")
        return Path(self._tmp.name)

    def _box_urdf(self, model: RobotModel, pad: float, carried: Optional["Carried"]) -> Path:
        """A copy of the robot's URDF with one grown box per link (and the carried element), in a temporary folder."""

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
        group, mask = (GROUP_HELD, GROUP_STATIC | GROUP_ROBOT | GROUP_BASE) if movable else (GROUP_STATIC, GROUP_ROBOT | GROUP_HELD)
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
