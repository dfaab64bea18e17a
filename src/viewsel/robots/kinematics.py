"""Forward kinematics in numpy, vectorised over many configurations: link poses and collision OBBs.

A RobotModel is read from a URDF's joint chain. Joint values ``q`` are (M, J)
(or (J,)) in the order of ``joint_names``; the root link's pose is
``base2world`` (4, 4) or (M, 4, 4). Every result has a leading M axis.
Collision boxes follow docs/formats.md, conventions: centre, rotation (columns = box axes in
world), extent (full side lengths); each link with collision geometry has one
box, the one bounding all of its collision geometry. A joint with a URDF
``<mimic>`` has no entry in q: its value is multiplier * (its joint's value) +
offset (``mimic_joints``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viewsel.geometry.transforms import CORNER_SIGNS
from viewsel.io.errors import ViewselError
from viewsel.robots.urdf import Joint, Urdf


@dataclass(frozen=True)
class _Step:
    """One joint of the tree walk: child pose = parent pose @ origin @ motion(q[qi])."""

    joint: Joint
    parent: int
    child: int
    qi: int
    """Index into q, or -1 for a fixed joint (a mimic joint: the index of the free joint it follows)."""
    multiplier: float = 1.0
    """A mimic joint's value is multiplier * q[qi] + offset."""
    offset: float = 0.0
    mimic: bool = False

    def value(self, q: np.ndarray) -> np.ndarray:
        """(M,) this joint's values for q (M, J)."""
        return q[:, self.qi] * self.multiplier + self.offset if self.mimic else q[:, self.qi]


def _link_box(urdf_link) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The OBB (center (3,), rotation (3, 3), extent (3,)) bounding a link's collision geometry, in the link frame.

    One geometry keeps its own frame (a box stays exact); several are bounded
    by one box along the link's axes (a mesh by its vertices, the other shapes
    by their boxes' corners).
    """
    cols = urdf_link.collisions
    if not cols:
        return None
    if len(cols) == 1:
        g = cols[0]
        R = g.origin[:3, :3]
        return g.origin[:3, 3] + R @ g.center, R.copy(), g.extent.copy()
    corners = []
    for g in cols:
        if g.link_bounds is not None:
            corners.append(np.asarray(g.link_bounds, dtype=np.float64))
            continue
        local = g.center + CORNER_SIGNS * (g.extent / 2.0)
        corners.append(local @ g.origin[:3, :3].T + g.origin[:3, 3])
    pts = np.concatenate(corners)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2.0, np.eye(3), hi - lo


def _motion(joint: Joint, q: np.ndarray) -> np.ndarray:
    """(M, 4, 4) transform of a movable joint at values q (M,): rotation about / translation along its axis."""
    M = q.shape[0]
    T = np.broadcast_to(np.eye(4), (M, 4, 4)).copy()
    a = joint.axis
    if joint.type == "prismatic":
        T[:, :3, 3] = q[:, None] * a
        return T
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
    T[:, :3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return T


class RobotModel:
    """A robot read from a URDF: joints, limits, numpy forward kinematics and collision boxes."""

    def __init__(self, urdf: Urdf):
        self.urdf = urdf
        self.name: str = urdf.name
        self.urdf_path: Path = urdf.path
        self.root_link: str = urdf.root

        by_parent: dict[str, list[Joint]] = {}
        for j in urdf.joints:
            by_parent.setdefault(j.parent, []).append(j)
        # Depth-first from the root, children in file order: the order of link_names and joint_names.
        order: list[str] = []
        steps: list[_Step] = []
        movable: list[Joint] = []
        stack = [urdf.root]
        index: dict[str, int] = {}
        while stack:
            name = stack.pop()
            index[name] = len(order)
            order.append(name)
            for j in reversed(by_parent.get(name, [])):
                stack.append(j.child)
        if len(order) != len(urdf.links):
            missing = sorted(set(urdf.links) - set(order))
            raise ViewselError(f"{urdf.path}: links {', '.join(missing[:5])} are not connected to the root "
                               f"'{urdf.root}'; fix the joints")
        parent_joint: dict[str, Joint] = {j.child: j for j in urdf.joints}
        by_name = {j.name: j for j in urdf.joints}
        free: dict[str, int] = {}
        for name in order[1:]:
            j = parent_joint[name]
            if j.movable and j.mimic is None:
                free[j.name] = len(movable)
                movable.append(j)
        mimics: list[tuple[str, int, float, float]] = []
        for name in order[1:]:
            j = parent_joint[name]
            if not j.movable:
                steps.append(_Step(j, index[j.parent], index[name], -1))
            elif j.mimic is None:
                steps.append(_Step(j, index[j.parent], index[name], free[j.name]))
            else:
                # follow a chain of mimics to the free joint: value = m * q + o
                m, o, target = 1.0, 0.0, j
                while target.mimic is not None:
                    m, o = m * target.mimic.multiplier, m * target.mimic.offset + o
                    target = by_name[target.mimic.joint]
                if target.name not in free:
                    raise ViewselError(f"{urdf.path}: joint '{j.name}' mimics '{target.name}', which is not "
                                       f"connected to the root '{urdf.root}'; fix the joints")
                steps.append(_Step(j, index[j.parent], index[name], free[target.name], m, o, True))
                mimics.append((j.name, free[target.name], m, o))
        self._steps = steps
        self._index = index
        self._parent_joint = parent_joint
        self._step_of: dict[str, _Step] = {st.joint.name: st for st in steps}
        """Joint name -> its step."""
        self._child_step: dict[str, _Step] = {order[st.child]: st for st in steps}
        """Link name -> the step of its parent joint."""

        self.link_names: tuple[str, ...] = tuple(order)
        """Every link, root first, in depth-first order."""
        self.joint_names: tuple[str, ...] = tuple(j.name for j in movable)
        """(J,) the movable joints, in the order of q; mimic joints, which follow one of these, are left out."""
        self.lower: np.ndarray = np.array([j.lower for j in movable], dtype=np.float64)
        """(J,) lower joint limits, radians (metres for prismatic joints)."""
        self.upper: np.ndarray = np.array([j.upper for j in movable], dtype=np.float64)
        """(J,) upper joint limits."""
        self.max_velocity: np.ndarray = np.array([j.velocity for j in movable], dtype=np.float64)
        """(J,) largest joint speeds, rad/s (m/s)."""
        self.joint_types: tuple[str, ...] = tuple(j.type for j in movable)
        self.mimic_joints: tuple[tuple[str, int, float, float], ...] = tuple(mimics)
        """The joints with a URDF <mimic>, which q leaves out: (name, index into q of the free joint it follows,
        multiplier, offset), its value being multiplier * q[index] + offset (a chain of mimics resolved)."""

        boxes = [(n, _link_box(urdf.links[n])) for n in order]
        boxes = [(n, b) for n, b in boxes if b is not None]
        self.box_names: tuple[str, ...] = tuple(n for n, _ in boxes)
        """(L,) the links with collision geometry, in link order: the order of collision_boxes."""
        self.box_local_center: np.ndarray = np.array([b[0] for _, b in boxes]).reshape(-1, 3)
        """(L, 3) box centres in their link frames."""
        self.box_local_rotation: np.ndarray = np.array([b[1] for _, b in boxes]).reshape(-1, 3, 3)
        """(L, 3, 3) box axes in their link frames."""
        self.box_extent: np.ndarray = np.array([b[2] for _, b in boxes]).reshape(-1, 3)
        """(L, 3) full side lengths, metres."""

    # ------------------------------------------------------------------ structure

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def has_frame(self, name: str) -> bool:
        """True if the URDF has a link of this name."""
        return name in self._index

    def require_frame(self, name: str, key: str) -> None:
        """Raise a ViewselError naming the config key if the URDF has no link ``name``."""
        if not self.has_frame(name):
            raise ViewselError(f"{self.urdf_path}: no link '{name}' (config key {key}); add that frame to the URDF "
                               f"or set {key} to one of its links ({', '.join(self.link_names[-4:])}, ...)")

    def parent_link(self, name: str) -> str | None:
        """The parent link of ``name`` (None for the root)."""
        j = self._parent_joint.get(name)
        return j.parent if j is not None else None

    def rigid_groups(self) -> dict[str, int]:
        """Link -> id of its rigid group: links joined by fixed joints share a group (the root's is 0)."""
        group: dict[str, int] = {self.root_link: 0}
        n = 1
        for st in self._steps:
            child = self.link_names[st.child]
            if st.qi < 0:
                group[child] = group[self.link_names[st.parent]]
            else:
                group[child] = n
                n += 1
        return group

    def adjacent_groups(self) -> set[tuple[int, int]]:
        """Pairs (a, b), a < b, of rigid groups joined by one movable joint."""
        g = self.rigid_groups()
        out = set()
        for st in self._steps:
            if st.qi >= 0:
                a, b = g[self.link_names[st.parent]], g[self.link_names[st.child]]
                out.add((min(a, b), max(a, b)))
        return out

    def _chain_steps(self, frame: str) -> list[_Step]:
        """The steps of the movable joints (mimic ones included) from the root to ``frame``, root first."""
        if not self.has_frame(frame):
            raise ViewselError(f"{self.urdf_path}: no link '{frame}'")
        out = []
        name = frame
        while name in self._child_step:
            st = self._child_step[name]
            if st.qi >= 0:
                out.append(st)
            name = st.joint.parent
        return out[::-1]

    def _travel(self, st: _Step) -> float:
        """How far a prismatic joint's value gets from 0 within the limits (a mimic joint: through the limits of
        the joint it follows), metres."""
        if st.mimic:
            lo, hi = self.lower[st.qi], self.upper[st.qi]
            return float(max(abs(st.multiplier * lo + st.offset), abs(st.multiplier * hi + st.offset)))
        return max(abs(st.joint.lower), abs(st.joint.upper))

    def chain_joints(self, frame: str) -> list[str]:
        """Names of the joints of q (``joint_names``) on the chain from the root to ``frame``, root first: one per
        movable joint, a mimic joint standing as the free joint it follows (so a name can repeat)."""
        return [self.joint_names[st.qi] for st in self._chain_steps(frame)]

    def reach(self, frame: str) -> tuple[str, float]:
        """(first movable joint on the chain to ``frame``, an upper bound on the frame's distance from that joint's origin).

        The bound is the sum of the joint-origin offsets after that joint, so
        a point farther than it from the joint is certainly out of reach.
        """
        chain = self._chain_steps(frame)
        if not chain:
            return "", 0.0
        first = chain[0].joint.name
        total = 0.0
        name = frame
        while True:
            j = self._parent_joint[name]
            if j.name == first:
                break
            total += float(np.linalg.norm(j.origin[:3, 3]))
            if j.type == "prismatic":
                total += self._travel(self._step_of[j.name])
            name = j.parent
        return first, total

    def joint_origin_link(self, joint_name: str) -> str:
        """The child link of a joint (its frame sits at the joint's origin)."""
        for st in self._steps:
            if st.joint.name == joint_name:
                return self.link_names[st.child]
        raise ViewselError(f"{self.urdf_path}: no joint '{joint_name}'")

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(M,) bool (or () for q (J,)): every joint within its limits."""
        q = np.asarray(q, dtype=np.float64)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def self_collision_pairs(self, reference_q: np.ndarray | None = None) -> list[tuple[str, str]]:
        """Pairs of box links to check for self-collision, in box order.

        Left out (MoveIt's "adjacent" and "default" rules): links of one rigid
        group (joined by fixed joints), of two groups joined by one joint, and
        pairs whose boxes overlap at the reference configuration (default: zero,
        clipped into the limits), since those touch by construction.
        """
        groups = self.rigid_groups()
        adjacent = self.adjacent_groups()
        ref = np.clip(np.zeros(self.n_joints), self.lower, self.upper) if reference_q is None else reference_q
        _, c, R, e = self.collision_boxes(ref)
        names = self.box_names
        out = []
        for i, a in enumerate(names):
            for k in range(i + 1, len(names)):
                b = names[k]
                ga, gb = groups[a], groups[b]
                if ga == gb or (min(ga, gb), max(ga, gb)) in adjacent:
                    continue
                if obb_overlap(c[0, i], R[0, i], e[i], c[0, k], R[0, k], e[k]):
                    continue
                out.append((a, b))
        return out

    def sweep_radii(self, carried_frame: str | None = None, carried_radius: float = 0.0) -> np.ndarray:
        """(J,) for each joint, a bound on how far any collision point downstream of it lies from its axis, metres.

        A joint step dq moves no point of the robot by more than
        sum_j |dq_j| radii_j (prismatic joints count 1 per metre). A body
        carried at ``carried_frame`` whose points lie within ``carried_radius``
        of that frame's origin is included.
        """
        corner_r = {n: float(np.max(np.linalg.norm(
            self.box_local_center[i] + (CORNER_SIGNS * self.box_extent[i] / 2) @ self.box_local_rotation[i].T,
            axis=1))) for i, n in enumerate(self.box_names)}
        radii = np.zeros(self.n_joints)
        for st in self._steps:
            if st.qi < 0:
                continue
            # a mimic joint moves by |multiplier| times its free joint's step: it adds to that joint's radius
            w = abs(st.multiplier) if st.mimic else 1.0
            if st.joint.type == "prismatic":
                radii[st.qi] += w
                continue
            best = 0.0
            for name in self.link_names:
                dist = self._chain_length(self.link_names[st.child], name)
                if dist is None:
                    continue
                if name in corner_r:
                    best = max(best, dist + corner_r[name])
                if carried_frame == name:
                    best = max(best, dist + carried_radius)
            radii[st.qi] += w * best
        return radii

    def pair_sweep_radii(self, a: str, b: str) -> np.ndarray:
        """(J,) for the joints between links a and b, a bound on how far they move one link's box corners from its axis.

        The relative motion of two links under a joint step dq is at most
        sum_j |dq_j| radii_j; joints not on the path between them get 0.
        """
        ja, jb = self._chain_steps(a), self._chain_steps(b)
        k = 0
        while k < min(len(ja), len(jb)) and ja[k] is jb[k]:
            k += 1
        radii = np.zeros(self.n_joints)
        for link, steps in ((a, ja[k:]), (b, jb[k:])):
            i = self.box_names.index(link)
            corner = float(np.max(np.linalg.norm(
                self.box_local_center[i] + (CORNER_SIGNS * self.box_extent[i] / 2) @ self.box_local_rotation[i].T,
                axis=1)))
            for st in steps:
                w = abs(st.multiplier) if st.mimic else 1.0  # a mimic joint adds to its free joint's radius
                if st.joint.type == "prismatic":
                    radii[st.qi] += w
                else:
                    radii[st.qi] += w * (self._chain_length(self.link_names[st.child], link) + corner)
        return radii

    def _chain_length(self, ancestor: str, link: str) -> float | None:
        """Sum of joint-origin offsets from ``ancestor``'s frame down to ``link``'s (None if not a descendant)."""
        total = 0.0
        name = link
        while name != ancestor:
            j = self._parent_joint.get(name)
            if j is None:
                return None
            total += float(np.linalg.norm(j.origin[:3, 3]))
            if j.type == "prismatic":
                total += self._travel(self._step_of[j.name])
            name = j.parent
        return total

    def wrap_into_limits(self, q: np.ndarray) -> np.ndarray:
        """q (..., J) with revolute joints shifted by whole turns into their limits where a turn fits, then clipped."""
        q = np.array(q, dtype=np.float64)
        rev = np.array([t != "prismatic" for t in self.joint_types])
        two_pi = 2.0 * np.pi
        lo, hi = self.lower, self.upper
        above = rev & (q > hi)
        q = np.where(above, q - two_pi * np.ceil((q - hi) / two_pi), q)
        below = rev & (q < lo)
        q = np.where(below, q + two_pi * np.ceil((lo - q) / two_pi), q)
        return np.clip(q, lo, hi)

    # ------------------------------------------------------------------ kinematics

    def _inputs(self, q, base2world) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"q must be (M, {self.n_joints}) or ({self.n_joints},), got {q.shape}")
        B = np.eye(4) if base2world is None else np.asarray(base2world, dtype=np.float64)
        if B.ndim == 2:
            B = B[None]
        M = max(q.shape[0], B.shape[0])
        if q.shape[0] not in (1, M) or B.shape[0] not in (1, M):
            raise ValueError(f"q has {q.shape[0]} configurations and base2world {B.shape[0]} poses")
        return np.broadcast_to(q, (M, self.n_joints)), np.broadcast_to(B, (M, 4, 4))

    def _fk(self, q, base2world, wanted: set[int] | None) -> dict[int, np.ndarray]:
        q, B = self._inputs(q, base2world)
        poses: dict[int, np.ndarray] = {0: np.array(B)}
        needed = None
        if wanted is not None:
            needed = set()
            for i in wanted:
                name = self.link_names[i]
                while True:
                    needed.add(self._index[name])
                    p = self.parent_link(name)
                    if p is None:
                        break
                    name = p
        for st in self._steps:
            if needed is not None and st.child not in needed:
                continue
            T = poses[st.parent] @ st.joint.origin
            if st.qi >= 0:
                T = T @ _motion(st.joint, st.value(q))
            poses[st.child] = T
        return poses

    def link_poses(self, q, base2world=None) -> dict[str, np.ndarray]:
        """Every link's pose: name -> (M, 4, 4) link2world.

        q : (M, J) or (J,) joint values; base2world : (4, 4) or (M, 4, 4) pose of the root link (default identity).
        """
        poses = self._fk(q, base2world, None)
        return {self.link_names[i]: T for i, T in poses.items()}

    def frame_pose(self, name: str, q, base2world=None) -> np.ndarray:
        """(M, 4, 4) pose of one link (a frame such as ``gripper_tcp`` or ``camera_optical_frame``) in world."""
        if not self.has_frame(name):
            raise ViewselError(f"{self.urdf_path}: no link '{name}'")
        i = self._index[name]
        return self._fk(q, base2world, {i})[i]

    def jacobian(self, frame: str, q: np.ndarray, base2world=None) -> tuple[np.ndarray, np.ndarray]:
        """Geometric Jacobian of ``frame`` at one configuration q (J,), in world axes.

        returns : (frame2world (4, 4), jacobian (6, J): rows 0-2 linear velocity, 3-5 angular velocity per unit joint speed)
        """
        wanted = {self._index[frame]}
        poses = self._fk(q, base2world, wanted)
        T = poses[self._index[frame]][0]
        Jac = np.zeros((6, self.n_joints))
        for st in self._chain_steps(frame):
            C = poses[st.child][0]  # the joint frame (its origin lies on the axis)
            a = C[:3, :3] @ st.joint.axis
            w = st.multiplier if st.mimic else 1.0  # a mimic joint turns w times as fast as its free joint
            if st.joint.type == "prismatic":
                Jac[:3, st.qi] += w * a
            else:
                Jac[:3, st.qi] += w * np.cross(a, T[:3, 3] - C[:3, 3])
                Jac[3:, st.qi] += w * a
        return T, Jac

    def refine_ik(self, frame: str, target2world: np.ndarray, q: np.ndarray, base2world=None,
                  iterations: int = 20, damping: float = 1e-3) -> np.ndarray:
        """Damped least-squares Newton steps that bring ``frame`` onto target2world from a nearby q (J,).

        Each step is clipped to the joint limits; returns the final q (J,).
        """
        from scipy.spatial.transform import Rotation

        q = np.array(q, dtype=np.float64)
        target2world = np.asarray(target2world, dtype=np.float64)
        for _ in range(int(iterations)):
            T, Jac = self.jacobian(frame, q, base2world)
            err = np.concatenate([target2world[:3, 3] - T[:3, 3],
                                  Rotation.from_matrix(target2world[:3, :3] @ T[:3, :3].T).as_rotvec()])
            if np.max(np.abs(err)) < 1e-9:
                break
            dq = Jac.T @ np.linalg.solve(Jac @ Jac.T + damping**2 * np.eye(6), err)
            q = np.clip(q + dq, self.lower, self.upper)
        return q

    def link_meshes(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Links whose every collision element is a mesh with triangles: name -> (vertices (n, 3) float in the link
        frame, metres; triangles (m, 3) int), their meshes merged. The exact visibility model casts against
        these instead of the links' boxes (which bound them)."""
        out = {}
        for name in self.box_names:
            cols = self.urdf.links[name].collisions
            if not cols or any(g.kind != "mesh" or g.link_mesh is None or len(g.link_mesh[1]) == 0 for g in cols):
                continue
            Vs, Fs, n = [], [], 0
            for g in cols:
                V, F = g.link_mesh
                Vs.append(V)
                Fs.append(F + n)
                n += len(V)
            out[name] = (np.vstack(Vs), np.vstack(Fs))
        return out

    def link_poses_from_boxes(self, names, box_center: np.ndarray, box_rotation: np.ndarray) -> np.ndarray:
        """(..., 4, 4) link-to-world poses of the links ``names`` from their boxes' poses (..., 3) and (..., 3, 3)
        (``collision_boxes``' output, or trajectory.npz's): the inverse of the box's fixed place in its link."""
        idx = [list(self.box_names).index(n) for n in names]
        R_local, c_local = self.box_local_rotation[idx], self.box_local_center[idx]
        R = np.einsum("...ij,...kj->...ik", box_rotation, R_local)  # R_box R_local^T
        T = np.zeros(box_center.shape[:-1] + (4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = box_center - np.einsum("...ij,...j->...i", R, c_local)
        T[..., 3, 3] = 1.0
        return T

    def collision_boxes(self, q, base2world=None) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
        """The OBB of every link with collision geometry.

        returns : names (L,), center (M, L, 3), rotation (M, L, 3, 3), extent (L, 3)
        """
        idx = [self._index[n] for n in self.box_names]
        poses = self._fk(q, base2world, set(idx))
        T = np.stack([poses[i] for i in idx], axis=1)  # (M, L, 4, 4)
        R = T[..., :3, :3]
        center = np.einsum("mlij,lj->mli", R, self.box_local_center) + T[..., :3, 3]
        rotation = np.einsum("mlij,ljk->mlik", R, self.box_local_rotation)
        return self.box_names, center, rotation, self.box_extent.copy()


def clearances(model: RobotModel, margin: float, sweep: float, carried_frame: str | None = None,
               carried_radius: float = 0.0) -> tuple[float, dict[tuple[str, str], float], np.ndarray]:
    """How much to grow shapes so that states checked ``sweep`` apart keep ``margin`` in between.

    States are checked so close that sum_j |dq_j| radii_j <= sweep between two
    checks (radii: ``sweep_radii``), so no point moves more than ``sweep``; a
    moving shape grown by margin + sweep / 2 that touches nothing at both ends
    keeps ``margin`` from the static world all along. The two links of a self
    pair move against each other by at most sweep * max_j(pair radius_j /
    radius_j), so each is grown by half of margin plus that.
    returns : (pad for robot and held body against the world, {(a, b): growth of each link of a self pair},
    radii (J,) for spacing the checks)
    """
    radii = model.sweep_radii(carried_frame, carried_radius)
    pad = margin + 0.5 * sweep
    safe = np.where(radii > 0, radii, 1.0)
    pairs = {(a, b): 0.5 * (margin + sweep * float(np.max(model.pair_sweep_radii(a, b) / safe)))
             for a, b in model.self_collision_pairs()}
    return pad, pairs, radii


def obb_overlap(c1: np.ndarray, R1: np.ndarray, e1: np.ndarray, c2: np.ndarray, R2: np.ndarray, e2: np.ndarray,
                tol: float = 1e-9) -> bool:
    """True if two OBBs (centre (3,), rotation (3, 3), extent (3,)) overlap or touch (separating-axis test)."""
    h1, h2 = np.asarray(e1) / 2.0, np.asarray(e2) / 2.0
    d = np.asarray(c2) - np.asarray(c1)
    axes = [R1[:, i] for i in range(3)] + [R2[:, i] for i in range(3)]
    for i in range(3):
        for k in range(3):
            a = np.cross(R1[:, i], R2[:, k])
            n = np.linalg.norm(a)
            if n > 1e-9:
                axes.append(a / n)
    for a in axes:
        r1 = np.sum(h1 * np.abs(R1.T @ a))
        r2 = np.sum(h2 * np.abs(R2.T @ a))
        if abs(d @ a) > r1 + r2 + tol:
            return False
    return True


def planar_base2world(x, y, yaw) -> np.ndarray:
    """(M, 4, 4) poses of a base on the floor (z = 0) at (x, y) with heading yaw (radians) about world Z.

    x, y, yaw : scalars or (M,) arrays.
    """
    x, y, yaw = np.broadcast_arrays(np.atleast_1d(np.asarray(x, dtype=np.float64)),
                                    np.atleast_1d(np.asarray(y, dtype=np.float64)),
                                    np.atleast_1d(np.asarray(yaw, dtype=np.float64)))
    M = x.shape[0]
    T = np.zeros((M, 4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = 1.0
    T[:, 0, 3], T[:, 1, 3] = x, y
    T[:, 3, 3] = 1.0
    return T
