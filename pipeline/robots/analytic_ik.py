"""Closed-form inverse kinematics of 6R arms with a spherical wrist (the KR60-3 and the usual industrial layout).

The arm is read from the model's own joint chain: at q = 0 every joint i has a
unit axis ``w_i`` (3,) through a point ``r_i`` (3,), both in the root link's
frame, and the tool frame sits at ``M`` (4, 4); forward kinematics is the
product of exponentials T(q) = exp(xi_1 q_1) ... exp(xi_6 q_6) M, the same
poses as ``RobotModel.frame_pose`` (base2world = identity). The solver needs

* axes 4, 5, 6 meeting in one point, the wrist centre W (so W's position
  depends on q1..q3 only and lies at a fixed point of the tool frame);
* axes 2 and 3 parallel and perpendicular to axis 1.

Any shoulder offset (a1, the distance of axis 2 from axis 1), shoulder
height, elbow offset (the KR60's 0.145 m, the IRB's a3), lateral offset of
the arm plane from axis 1 (UR-like) and any axis signs or link-frame
rotations of the URDF are read, none is assumed. Solving: W from the target;
q1 so that W falls into the arm plane (two roots, shoulder front and back);
q2, q3 as a planar two-link arm in that plane (two roots, the elbow); q4, q5
from the direction of axis 6 (Paden-Kahan subproblem 2, two roots, the
wrist flip) and q6 from what rotation is left (subproblem 1). Up to 8
branches; each is then offered in every form shifted by whole turns that its
joints' limits allow. Angles in radians, lengths in metres.

Branch convention (``SphericalWristIK.branch`` gives the bits of any q):

* shoulder 0 ("front"): the wrist centre lies on the side of axis 1 that
  the arm points to at q = 0 (measured in the arm plane turned by q1);
  1 ("back"): the other side, the arm leaning over axis 1.
* elbow 0: the forearm is bent against the upper arm in the same sense as at
  q = 0 (for the KR60, whose forearm points 10 degrees up at q = 0, and the
  front shoulder: elbow up); 1: the other sense (front: elbow down). With
  the back shoulder the picture turns over: elbow 0 is then elbow down.
* wrist 0: sin(q5 - q5_0) >= 0, where q5_0 is the q5 that aligns axis 6
  with axis 4 (0 for the KR60: q5 >= 0); 1: q5 on the other side (the flip).

Solutions come out ordered by branch number 4 * shoulder + 2 * elbow +
wrist, and within one branch by ascending whole-turn shifts (joint 1 first).

Singular poses give solutions, never NaN:

* wrist singularity (axis 6 in line with axis 4, q5 = q5_0): only q4 + q6
  counts; the solver sets q4 = 0 (clipped into q4's limits) and puts the
  whole turn into q6. The two wrist branches are then one.
* shoulder singularity (the wrist centre on axis 1, possible only without a
  lateral offset): q1 is free; the solver sets q1 = 0 (clipped into q1's
  limits) and returns the branches of that q1 (front and back are one).
* full stretch (elbow straight) and the wrist centre on axis 2 are exact
  limits of the formulas: the two elbow roots coincide.

A pose that is out of reach, or reachable only outside the joint limits,
gives []. Every returned solution reproduces the pose to 1e-9 m and 1e-9 rad
under the model's forward kinematics: the closed-form values are checked and,
when the URDF's geometry is only within ``tol`` of the required form (or
near a singularity where rounding grows), polished by a few Newton steps.
Measured: about 0.1-0.2 ms per pose for the KR60-3 (bench/bench_analytic_ik.py),
against seconds for the numeric PyBullet path.
"""

from __future__ import annotations

import numpy as np

from .kinematics import RobotModel

TWO_PI = 2.0 * np.pi

GEOMETRY_TOL = 1e-6
"""Default tolerance of ``for_model``'s checks: metres for axis distances, radians (sines) for axis angles."""

_SINGULAR = 1e-12
"""Below this (metres from axis 1, or sine of the wrist's alignment angle) a joint is free: the convention applies."""

_REACH_EPS = 1e-10
"""How far past full stretch (in the elbow cosine, about metres) a target is still taken as reachable."""

_POLISH = 1e-11
"""Solutions whose pose error (metres, radians) exceeds this get Newton steps."""

ACCEPT = 1e-9
"""A returned solution's largest pose error under the forward kinematics: metres and radians."""

_LIMIT_TOL = 1e-10
"""Radians a solution may lie outside a joint limit and still be kept (then clipped onto it)."""


def _skew(a: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix of a (3,) vector."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _wrap(q: np.ndarray) -> np.ndarray:
    """Angles shifted by whole turns into [-pi, pi]."""
    return q - TWO_PI * np.round(q / TWO_PI)


def _vee(X: np.ndarray) -> np.ndarray:
    """(..., 3) axial vector of the skew part of (..., 3, 3) matrices: sin(angle) * axis for a rotation."""
    return 0.5 * np.stack([X[..., 2, 1] - X[..., 1, 2], X[..., 0, 2] - X[..., 2, 0], X[..., 1, 0] - X[..., 0, 1]],
                          axis=-1)


def _turn_angle(w: np.ndarray, u: np.ndarray, v: np.ndarray, singular: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Paden-Kahan subproblem 1: the angle (N,) turning vectors u (N, 3) about unit axis w (3,) onto v (N, 3).

    Only the parts normal to w count. returns : (angle (N,), free (N,) bool: u's or v's normal part is shorter
    than ``singular``, so any angle does and the returned one is meaningless).
    """
    up = u - np.outer(u @ w, w)
    vp = v - np.outer(v @ w, w)
    ang = np.arctan2(np.cross(up, vp) @ w, np.einsum("ij,ij->i", up, vp))
    free = (np.einsum("ij,ij->i", up, up) <= singular**2) | (np.einsum("ij,ij->i", vp, vp) <= singular**2)
    return ang, free


class SphericalWristIK:
    """Analytic IK of one tool frame of a RobotModel whose chain is a 6R arm with a spherical wrist.

    Build it with ``for_model`` (None when the chain has not that form); ``solve`` gives every
    configuration within the limits that puts the frame on a target pose. All vectors of the
    geometry are in the model's root link frame at q = 0.
    """

    def __init__(self, model: RobotModel, frame: str, chain_index: np.ndarray, axes: np.ndarray, points: np.ndarray,
                 frame_at_zero: np.ndarray, wrist_centre: np.ndarray):
        """Use ``for_model``, which checks the geometry; this only precomputes.

        chain_index : (6,) int, the chain joints' places in the model's q; axes, points : (6, 3) each joint's unit
        axis and a point on it at q = 0, root frame; frame_at_zero : (4, 4) frame2root at q = 0;
        wrist_centre : (3,) the point axes 4-6 meet in, root frame, metres.
        """
        self.model = model
        self.frame = frame
        self.chain_index = np.asarray(chain_index, dtype=int)
        """(6,) the chain joints' indices into the model's q (``model.joint_names``)."""
        self.lower = model.lower[self.chain_index].copy()
        """(6,) the chain joints' lower limits, radians."""
        self.upper = model.upper[self.chain_index].copy()
        """(6,) the chain joints' upper limits, radians."""
        self.rest = np.clip(np.zeros(model.n_joints), model.lower, model.upper)
        """(J,) the values given to the model's joints off the chain (they do not move the frame)."""
        self.axes = np.asarray(axes, dtype=np.float64)
        self.points = np.asarray(points, dtype=np.float64)
        self.frame_at_zero = np.asarray(frame_at_zero, dtype=np.float64)
        self.wrist_centre = np.asarray(wrist_centre, dtype=np.float64)
        """(3,) the wrist centre at q = 0, root frame."""
        M = self.frame_at_zero
        self.wrist_in_frame = M[:3, :3].T @ (self.wrist_centre - M[:3, 3])
        """(3,) the wrist centre in the tool frame: constant, whatever q."""

        w = self.axes
        self._K = np.stack([_skew(a) for a in w])                      # (6, 3, 3)
        self._K2 = self._K @ self._K
        self._Kr = np.einsum("ijk,ik->ij", self._K, self.points)       # (6, 3): K r, for the twists' translations
        self._K2r = np.einsum("ijk,ik->ij", self._K2, self.points)

        # The arm frame F: origin on axis 1, z along axis 1, y along axis 2 (made exactly normal to z), x = y x z.
        z = w[0]
        y = w[1] - z * (z @ w[1])
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        self._F = np.column_stack([x, y, z])
        self._o1 = self.points[0]
        to_f = lambda p: self._F.T @ (p - self._o1)  # noqa: E731
        W, P2, P3 = to_f(self.wrist_centre), to_f(self.points[1]), to_f(self.points[2])
        self._wy = float(W[1])
        """Lateral offset: the arm plane's distance from axis 1 (along axis 2), metres."""
        self._front = 1.0 if W[0] >= 0 else -1.0
        # The arm plane in coordinates (u, v) = (F z, F x): a turn about +y is counter-clockwise there.
        self._P2 = np.array([P2[2], P2[0]])
        A = np.array([P3[2] - P2[2], P3[0] - P2[0]])
        B = np.array([W[2] - P3[2], W[0] - P3[0]])
        self._L2, self._L3 = float(np.hypot(*A)), float(np.hypot(*B))
        self._A, self._B = A, B
        self._angA = float(np.arctan2(A[1], A[0]))
        self._beta = float(np.arctan2(B[1], B[0]) - self._angA)
        """The forearm's angle to the upper arm at q = 0 (counter-clockwise about +y), radians."""
        self._elbow0 = 1.0 if np.sin(self._beta) >= 0 else -1.0
        self._s3 = 1.0 if w[2] @ y >= 0 else -1.0
        """+1 if axis 3 points along axis 2, -1 if against it."""

        a4, a5, a6 = w[3], w[4], w[5]
        self._k45 = float(a4 @ a5)
        self._n45 = np.cross(a4, a5)
        self._nn45 = float(self._n45 @ self._n45)
        q50, _ = _turn_angle(a5, a6[None], a4[None])
        self.q5_aligned = float(q50[0])
        """q5_0: the q5 that turns axis 6 into line with axis 4 (the wrist singularity), radians."""
        self._q1_free = float(np.clip(0.0, self.lower[0], self.upper[0]))
        self._q4_free = float(np.clip(0.0, self.lower[3], self.upper[3]))
        # whole turns k with q + 2 pi k inside the limits for some q in [-pi, pi]
        kmin = np.ceil((self.lower - np.pi) / TWO_PI).astype(int)
        kmax = np.floor((self.upper + np.pi) / TWO_PI).astype(int)
        self._shifts = [np.arange(a, b + 1) * TWO_PI for a, b in zip(kmin, kmax)]

    # ------------------------------------------------------------------ construction

    @classmethod
    def for_model(cls, model: RobotModel, frame: str, tol: float = GEOMETRY_TOL) -> "SphericalWristIK | None":
        """The solver for ``frame`` of ``model``, or None if its chain is not a 6R arm of the supported form.

        Supported: exactly 6 revolute (or continuous) joints from the root to ``frame``, axes 4, 5 and 6
        meeting in one point (within ``tol`` metres; 4 and 5, 5 and 6 not parallel), axes 2 and 3 parallel
        and both normal to axis 1 (sines / cosines within ``tol``), axis 3 off axis 2 and the wrist centre
        off axis 3 (by more than ``tol``). Joints of the model off the chain are allowed. None tells the
        caller to use the numeric solver. A ``frame`` the URDF lacks is a ViewselError.
        """
        names = model.chain_joints(frame)
        if len(names) != 6:
            return None
        index = np.array([model.joint_names.index(n) for n in names])
        if any(model.joint_types[i] not in ("revolute", "continuous") for i in index):
            return None
        joints = {j.name: j for j in model.urdf.joints}
        poses = model.link_poses(np.zeros(model.n_joints))
        axes, points = [], []
        for n in names:
            C = poses[model.joint_origin_link(n)][0]
            a = C[:3, :3] @ joints[n].axis
            axes.append(a / np.linalg.norm(a))
            points.append(C[:3, 3])
        w, r = np.array(axes), np.array(points)

        if abs(w[0] @ w[1]) > tol or np.linalg.norm(np.cross(w[1], w[2])) > tol:
            return None
        if np.linalg.norm(np.cross(w[3], w[4])) <= tol or np.linalg.norm(np.cross(w[4], w[5])) <= tol:
            return None
        # the point nearest the three wrist axes (least squares), and how far it is from each
        proj = np.eye(3)[None] - w[3:, :, None] * w[3:, None, :]  # (3, 3, 3) projections normal to each axis
        W = np.linalg.solve(proj.sum(0), np.einsum("kij,kj->i", proj, r[3:]))
        if np.max(np.linalg.norm(np.einsum("kij,kj->ki", proj, W - r[3:]), axis=1)) > tol:
            return None

        def off_axis(p, i):
            d = p - r[i]
            return float(np.linalg.norm(d - w[i] * (d @ w[i])))

        if off_axis(r[2], 1) <= tol or off_axis(W, 2) <= tol:
            return None
        return cls(model, frame, index, w, r, poses[frame][0], W)

    # ------------------------------------------------------------------ kinematics of the chain

    def _fk(self, Q: np.ndarray, jacobian: bool = False):
        """Frame poses of chain configurations Q (N, 6) in the root frame, by the product of exponentials.

        returns : (rotation (N, 3, 3), position (N, 3)) and, with ``jacobian``, the geometric Jacobian
        (N, 6, 6) (rows: linear velocity of the frame's origin, angular velocity; root axes).
        """
        N = Q.shape[0]
        s, c = np.sin(Q)[..., None, None], np.cos(Q)[..., None, None]
        R = np.eye(3) + s * self._K + (1.0 - c) * self._K2                        # (N, 6, 3, 3)
        t = -(s[..., 0] * self._Kr + (1.0 - c[..., 0]) * self._K2r)             # (N, 6, 3): (I - R) r
        PR = np.broadcast_to(np.eye(3), (N, 3, 3))
        Pp = np.zeros((N, 3))
        if jacobian:
            wc, rc = np.empty((N, 6, 3)), np.empty((N, 6, 3))
        for i in range(6):
            if jacobian:
                wc[:, i] = PR @ self.axes[i]
                rc[:, i] = PR @ self.points[i] + Pp
            Pp = Pp + np.einsum("nij,nj->ni", PR, t[:, i])
            PR = PR @ R[:, i]
        M = self.frame_at_zero
        rot = PR @ M[:3, :3]
        pos = PR @ M[:3, 3] + Pp
        if not jacobian:
            return rot, pos
        Jac = np.concatenate([np.cross(wc, pos[:, None, :] - rc), wc], axis=2).transpose(0, 2, 1)
        return rot, pos, Jac

    @staticmethod
    def _pose_error(Rt: np.ndarray, pt: np.ndarray, rot: np.ndarray, pos: np.ndarray):
        """(twist (N, 6): position error m, rotation vector rad, target minus reached; position error (N,); angle (N,))."""
        dp = pt - pos
        X = Rt @ rot.transpose(0, 2, 1)
        v = _vee(X)
        sn = np.linalg.norm(v, axis=1)
        ang = np.arctan2(sn, 0.5 * (np.trace(X, axis1=1, axis2=2) - 1.0))
        scale = np.where(sn > 1e-300, ang / np.maximum(sn, 1e-300), 1.0)
        return np.concatenate([dp, v * scale[:, None]], axis=1), np.linalg.norm(dp, axis=1), ang

    def _polish(self, Q: np.ndarray, Rt: np.ndarray, pt: np.ndarray, steps: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """Newton steps (damped least squares) on the rows of Q (N, 6) whose pose error exceeds _POLISH.

        returns : (Q (N, 6), error (N,): the larger of position error m and angle rad after the steps)
        """
        Q = Q.copy()
        rot, pos = self._fk(Q)
        _, ep, ea = self._pose_error(Rt, pt, rot, pos)
        err = np.maximum(ep, ea)
        for _ in range(steps):
            bad = np.flatnonzero(err > _POLISH)
            if bad.size == 0:
                break
            rot, pos, Jac = self._fk(Q[bad], jacobian=True)
            e, _, _ = self._pose_error(Rt, pt, rot, pos)
            JJt = Jac @ Jac.transpose(0, 2, 1) + 1e-12 * np.eye(6)
            Q[bad] += np.einsum("nji,nj->ni", Jac, np.linalg.solve(JJt, e[..., None])[..., 0])
            rot, pos = self._fk(Q[bad])
            _, ep, ea = self._pose_error(Rt, pt, rot, pos)
            err[bad] = np.maximum(ep, ea)
        return Q, err

    # ------------------------------------------------------------------ solving

    def _branches(self, Rt: np.ndarray, pt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 8 closed-form branches for the frame at (Rt (3, 3), pt (3,)) in the root frame.

        returns : (Q (8, 6) chain joint values, row 4 * shoulder + 2 * elbow + wrist; valid (8,) bool: the branch
        exists (reach, and for a general wrist the orientation))
        """
        w = self.axes
        pw = Rt @ self.wrist_in_frame + pt
        f = self._F.T @ (pw - self._o1)
        rho2 = f[0] * f[0] + f[1] * f[1]
        wy = self._wy
        if rho2 - wy * wy < -2 * _REACH_EPS * max(abs(wy), 1.0):
            return np.zeros((8, 6)), np.zeros(8, dtype=bool)  # the wrist centre is inside the lateral offset
        s = np.sqrt(max(rho2 - wy * wy, 0.0))
        xs = np.array([self._front * s, -self._front * s])
        if rho2 <= _SINGULAR**2:  # wrist centre on axis 1: q1 free
            q1 = np.full(2, self._q1_free)
            xs[:] = 0.0
        else:
            q1 = np.arctan2(f[1], f[0]) - np.arctan2(wy, xs)

        # planar two-link arm, per shoulder root, then per elbow root: rows (shoulder, elbow)
        du = f[2] - self._P2[0]
        dv = xs - self._P2[1]
        L2, L3 = self._L2, self._L3
        C = (du * du + dv * dv - L2 * L2 - L3 * L3) / (2.0 * L2 * L3)
        reach_ok = np.abs(C) <= 1.0 + _REACH_EPS
        psi0 = np.arccos(np.clip(C, -1.0, 1.0))
        psi = (self._elbow0 * np.array([1.0, -1.0])[None, :] * psi0[:, None]).ravel()      # (4,)
        q1 = np.repeat(q1, 2)
        q2 = (np.repeat(np.arctan2(dv, du), 2) - self._angA
              - np.arctan2(L3 * np.sin(psi), L2 + L3 * np.cos(psi)))
        q3 = self._s3 * (psi - self._beta)
        reach_ok = np.repeat(reach_ok, 2)

        # wrist: exp(w4 q4) exp(w5 q5) exp(w6 q6) = Rw
        Q3 = np.column_stack([q1, q2, q3])
        s3, c3 = np.sin(Q3)[..., None, None], np.cos(Q3)[..., None, None]
        R = np.eye(3) + s3 * self._K[:3] + (1.0 - c3) * self._K2[:3]                     # (4, 3, 3, 3)
        R123 = R[:, 0] @ R[:, 1] @ R[:, 2]
        Rw = R123.transpose(0, 2, 1) @ (Rt @ self.frame_at_zero[:3, :3].T)               # (4, 3, 3)
        a4, a5, a6 = w[3], w[4], w[5]
        qv = Rw @ a6                                                                      # (4, 3)
        k = self._k45
        aq, bp = qv @ a4, float(a5 @ a6)
        den = k * k - 1.0
        alpha = (k * bp - aq) / den
        beta = (k * aq - bp) / den
        qpp = qv - np.outer(aq, a4)
        g2 = (np.einsum("ij,ij->i", qpp, qpp) + (aq - alpha) * (aq + alpha) - beta * beta
              - 2.0 * alpha * beta * k) / self._nn45
        orient_ok = g2 >= -1e-9
        gamma = np.sqrt(np.maximum(g2, 0.0))
        # axis 6 after joint 5 (before joint 4), both roots: (4, 2, 3) -> (8, 3)
        cvec = ((alpha[:, None] * a4 + beta[:, None] * a5)[:, None, :]
                + np.array([1.0, -1.0])[None, :, None] * gamma[:, None, None] * self._n45).reshape(8, 3)
        qv2 = np.repeat(qv, 2, axis=0)
        q4, _ = _turn_angle(a4, cvec, qv2)
        sing = np.repeat(np.einsum("ij,ij->i", qpp, qpp) <= _SINGULAR**2, 2)
        q4 = np.where(sing, self._q4_free, q4)
        # wrist singular: axis 6 must end up on qv itself (then q4 is free)
        cvec = np.where(sing[:, None], qv2, cvec)
        q5, _ = _turn_angle(a5, np.broadcast_to(a6, (8, 3)), cvec)
        s45, c45 = np.sin(np.column_stack([q4, q5]))[..., None, None], np.cos(np.column_stack([q4, q5]))[..., None, None]
        R45 = np.eye(3) + s45 * self._K[3:5] + (1.0 - c45) * self._K2[3:5]              # (8, 2, 3, 3)
        X = (R45[:, 0] @ R45[:, 1]).transpose(0, 2, 1) @ np.repeat(Rw, 2, axis=0)
        q6 = np.arctan2(_vee(X) @ a6, 0.5 * (np.trace(X, axis1=1, axis2=2) - 1.0))

        Q = np.column_stack([np.repeat(Q3, 2, axis=0), q4, q5, q6])
        # wrist bit: the root with sin(q5 - q5_0) >= 0 first
        Q = Q.reshape(4, 2, 6)
        flip = np.sin(Q[:, 0, 4] - self.q5_aligned) < 0
        Q[flip] = Q[flip, ::-1]
        valid = np.repeat(reach_ok & orient_ok, 2)
        return Q.reshape(8, 6), valid

    def solve(self, target2world: np.ndarray, base2world: np.ndarray | None = None) -> list[np.ndarray]:
        """Every configuration within the joint limits that puts ``frame`` on target2world.

        target2world : (4, 4) the frame's pose in world; base2world : (4, 4) the root link's pose in world
        (as ``RobotModel.frame_pose``; default identity).
        returns : [(J,) q, radians, in the model's joint order], ordered by branch (see the module docstring)
        and then by whole-turn shift; distinct; each reproducing the pose to ``ACCEPT`` (1e-9 m, 1e-9 rad).
        Joints off the chain get ``rest``. [] if the pose is out of reach or reachable only outside the limits.
        """
        T = np.asarray(target2world, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"target2world must be (4, 4), got {T.shape}")
        Rt, pt = T[:3, :3], T[:3, 3]
        if base2world is not None:
            B = np.asarray(base2world, dtype=np.float64)
            if B.shape != (4, 4):
                raise ValueError(f"base2world must be (4, 4), got {B.shape}")
            Rt, pt = B[:3, :3].T @ Rt, B[:3, :3].T @ (pt - B[:3, 3])
        Q, valid = self._branches(Rt, pt)
        Q = _wrap(Q[valid])
        if Q.shape[0] == 0:
            return []
        Q, err = self._polish(Q, Rt, pt)
        Q = _wrap(Q[err <= ACCEPT])
        if Q.shape[0] > 1:  # singular poses give coinciding branches
            d = np.max(np.abs(_wrap(Q[:, None, :] - Q[None, :, :])), axis=2)
            dup = np.any(np.tril(d < 1e-7, k=-1), axis=1)
            Q = Q[~dup]
        # every whole-turn form within the limits, joint by joint
        lo, hi = self.lower - _LIMIT_TOL, self.upper + _LIMIT_TOL
        for j in range(6):
            cand = Q[:, j, None] + self._shifts[j][None, :]
            rows, cols = np.nonzero((cand >= lo[j]) & (cand <= hi[j]))
            Q = Q[rows]
            Q[:, j] = cand[rows, cols]
        if Q.shape[0] == 0:
            return []
        Q = np.clip(Q, self.lower, self.upper)
        out = np.broadcast_to(self.rest, (Q.shape[0], self.rest.shape[0])).copy()
        out[:, self.chain_index] = Q
        return list(out)

    def branch(self, q: np.ndarray) -> np.ndarray:
        """(..., 3) int: the (shoulder, elbow, wrist) bits of configurations q (..., J), 0 or 1 each.

        Bits as in the module docstring; a solution of ``solve`` in branch b has bits b // 4, b // 2 % 2, b % 2.
        """
        qc = np.asarray(q, dtype=np.float64)[..., self.chain_index]
        phi = self._s3 * qc[..., 2]
        psi = self._beta + phi
        # the wrist centre's x in the arm plane turned by q1: (P2 + Rot(q2) (A + Rot(phi) B)).v
        Bv = np.sin(phi) * self._B[0] + np.cos(phi) * self._B[1]
        Bu = np.cos(phi) * self._B[0] - np.sin(phi) * self._B[1]
        Vu, Vv = self._A[0] + Bu, self._A[1] + Bv
        x = self._P2[1] + np.sin(qc[..., 1]) * Vu + np.cos(qc[..., 1]) * Vv
        shoulder = x * self._front < -_SINGULAR
        elbow = np.sin(psi) * self._elbow0 < 0
        wrist = np.sin(qc[..., 4] - self.q5_aligned) < 0
        return np.stack([shoulder, elbow, wrist], axis=-1).astype(int)
