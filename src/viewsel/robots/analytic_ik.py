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
* elbow 0 ("up"): the forearm is bent against the upper arm in the sense
  that, in the front posture, puts the elbow above the line from the
  shoulder (axis 2) to the wrist centre, "above" meaning along axis 1 from
  joint 1's origin toward the shoulder (up for a floor-mounted arm); 1
  ("down"): the other sense. The bit is the sign of the bend (for the KR60:
  elbow up iff q3 > atan(0.145 / 0.82) = 10.03 degrees, the straight arm;
  its q = 0 is thus elbow down, its home (q2 = -90, q3 = 90 degrees) elbow
  up), so in the back posture, the arm leaning over, elbow 0 puts the elbow
  below that line.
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
(``ACCEPT``) under the model's forward kinematics. On a geometry that has
the required form to 1e-12 (``exact``, the KR60-3's) the closed form is exact
to rounding (about 1e-14); near a singularity, where rounding grows and roots
coincide, and on a geometry only within ``for_model``'s tolerance of the form,
the values are checked by forward kinematics, polished by Newton steps
(least squares on the geometric Jacobian, steps halved until the error
falls), dropped if they stay above ACCEPT, and deduplicated. On such an
approximate geometry, within about 1e-5 rad of the wrist singularity the
misfit the idealised wrist ignores decides q4, so a configuration the pose
came from may be missing (the solutions found still reproduce the pose).

Speed: the arm and wrist are solved in scalar Python over the (at most 8)
branches, with numpy only for the few 3 x 3 products; about 0.1-0.3 ms per
pose for the KR60-3 on a 2-core machine (bench/bench_analytic_ik.py), against
seconds per pick op for the numeric PyBullet path.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from viewsel.robots.kinematics import RobotModel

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

_TIGHT = 1e-6
"""Roots of one branch choice closer than this (in their square-root or angle term) may coincide: deduplicate."""

_LIMIT_TOL = 1e-10
"""Radians a solution may lie outside a joint limit and still be kept (then clipped onto it)."""

_APPROX_SLACK = 1e-4
"""On a geometry only within for_model's tolerance of the form: the elbow-cosine and joint-limit slack (radians)
with which closed-form roots are kept for polishing."""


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


def _turn_angle(w: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
    """Paden-Kahan subproblem 1: the angle (radians) turning vector u (3,) about unit axis w (3,) onto v (3,).

    Only the parts normal to w count (0 if either is zero).
    """
    up, vp = u - w * (u @ w), v - w * (v @ w)
    return float(np.arctan2(np.cross(up, vp) @ w, up @ vp))


class SphericalWristIK:
    """Analytic IK of one tool frame of a RobotModel whose chain is a 6R arm with a spherical wrist.

    Build it with ``for_model`` (None when the chain has not that form); ``solve`` gives every
    configuration within the limits that puts the frame on a target pose; ``branch`` names the
    branch of any configuration. All vectors of the geometry are in the model's root link frame
    at q = 0, metres; angles in radians.
    """

    def __init__(self, model: RobotModel, frame: str, chain_index: np.ndarray, axes: np.ndarray, points: np.ndarray,
                 frame_at_zero: np.ndarray, wrist_centre: np.ndarray, exact: bool = False):
        """Use ``for_model``, which checks the geometry; this only precomputes.

        chain_index : (6,) int, the chain joints' places in the model's q; axes, points : (6, 3) each joint's unit
        axis and a point on it at q = 0, root frame; frame_at_zero : (4, 4) frame2root at q = 0;
        wrist_centre : (3,) the point axes 4-6 meet in at q = 0, root frame; exact : see ``exact``.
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
        """(J,) the values ``solve`` gives the model's joints off the chain (they do not move the frame)."""
        self._whole_model = model.n_joints == 6 and bool(np.all(self.chain_index == np.arange(6)))
        self.axes = np.asarray(axes, dtype=np.float64)
        """(6, 3) unit joint axes at q = 0, root frame."""
        self.points = np.asarray(points, dtype=np.float64)
        """(6, 3) a point on each joint axis (the joint's origin) at q = 0, root frame, metres."""
        self.frame_at_zero = np.asarray(frame_at_zero, dtype=np.float64)
        """(4, 4) frame2root at q = 0."""
        self.wrist_centre = np.asarray(wrist_centre, dtype=np.float64)
        """(3,) the wrist centre at q = 0, root frame, metres."""
        M = self.frame_at_zero
        self.wrist_in_frame = M[:3, :3].T @ (self.wrist_centre - M[:3, 3])
        """(3,) the wrist centre in the tool frame, metres: the same for every q."""

        K, K2 = self._exponentials()
        self._arm_plane()
        self._wrist_constants(K, K2)

        # whole turns k_j with q_j + 2 pi k_j inside the limits for some q_j in [-pi, pi]
        kmin = np.ceil((self.lower - np.pi) / TWO_PI).astype(int)
        kmax = np.floor((self.upper + np.pi) / TWO_PI).astype(int)
        self._shift_list = [[TWO_PI * k for k in range(a, b + 1)] for a, b in zip(kmin.tolist(), kmax.tolist())]
        self._limits = list(zip(self.lower.tolist(), self.upper.tolist()))
        self.exact = bool(exact)
        """True if the geometry has the solver's form to 1e-12 (m, rad): the closed form is then exact to
        rounding, and ``solve`` checks its results by forward kinematics only near singularities."""
        # On an approximate geometry the closed form is off by about the geometry's misfit: keep roots that
        # look a little out of reach or out of the limits until the polished values decide.
        self._reach_eps = _REACH_EPS if self.exact else _APPROX_SLACK
        self._prune_tol = _LIMIT_TOL if self.exact else _APPROX_SLACK

    def _exponentials(self) -> tuple[np.ndarray, np.ndarray]:
        """The joints' twists as (4, 4) matrices, exp(xi_i q) = I + sin(q) X1_i + (1 - cos(q)) X2_i; returns the
        axes' cross-product matrices K and K @ K, (6, 3, 3) each."""
        M = self.frame_at_zero
        w, r = self.axes, self.points
        K = np.stack([_skew(a) for a in w])                      # (6, 3, 3): K_i x = w_i x x
        K2 = K @ K
        # exp(xi_i q) = I + sin(q) X1_i + (1 - cos(q)) X2_i as (4, 4) transforms (rotation about the axis through r_i)
        self._X1 = np.zeros((6, 4, 4))
        self._X2 = np.zeros((6, 4, 4))
        self._X1[:, :3, :3], self._X1[:, :3, 3] = K, -np.einsum("ijk,ik->ij", K, r)
        self._X2[:, :3, :3], self._X2[:, :3, 3] = K2, -np.einsum("ijk,ik->ij", K2, r)
        self._I3, self._I4 = np.eye(3), np.eye(4)
        self._MRt = M[:3, :3].T.copy()
        return K, K2

    def _arm_plane(self) -> None:
        """The arm plane of axes 1-3 and the wrist centre: the arm frame, its lengths and angles."""
        w, r = self.axes, self.points
        # The arm frame F: origin on axis 1, z along axis 1, y along axis 2 (made exactly normal to z), x = y x z.
        z = w[0]
        y = w[1] - z * (z @ w[1])
        y /= np.linalg.norm(y)
        self._F = np.column_stack([np.cross(y, z), y, z])
        self._FT = self._F.T.copy()
        self._o1 = r[0].copy()
        W, P2, P3 = (self._F.T @ (p - self._o1) for p in (self.wrist_centre, r[1], r[2]))
        self._wy = float(W[1])
        """Lateral offset: the arm plane's distance from axis 1 (along axis 2), metres."""
        self._front = 1.0 if W[0] >= 0 else -1.0
        # The arm plane in coordinates (u, v) = (F z, F x): a turn about +y is counter-clockwise there.
        self._P2 = (float(P2[2]), float(P2[0]))
        self._A = (float(P3[2] - P2[2]), float(P3[0] - P2[0]))
        self._B = (float(W[2] - P3[2]), float(W[0] - P3[0]))
        self._L2, self._L3 = math.hypot(*self._A), math.hypot(*self._B)
        self._angA = math.atan2(self._A[1], self._A[0])
        self._beta = math.atan2(self._B[1], self._B[0]) - self._angA
        """The forearm's angle to the upper arm at q = 0 (counter-clockwise about +y), radians."""
        # "up": along axis 1 from joint 1's origin toward the shoulder. Elbow up (bit 0) in the front posture
        # puts the elbow on the up side of the shoulder-wrist line: sin(psi) with the sign front * up, where
        # psi is the forearm's angle to the upper arm and cross(W - P2, E - P2) = -L2 L3 sin(psi) in (u, v).
        up = 1.0 if P2[2] >= 0 else -1.0
        self._elbow0 = self._front * up
        """The sign of sin(psi) of elbow bit 0 (elbow up)."""
        self._s3 = 1.0 if w[2] @ y >= 0 else -1.0
        """+1 if axis 3 points along axis 2, -1 if against it."""

    def _wrist_constants(self, K: np.ndarray, K2: np.ndarray) -> None:
        """The wrist's constants: axes 4-6 as Paden-Kahan subproblem 2, and the wrist singularity."""
        w = self.axes
        # wrist (Paden-Kahan subproblem 2 about axes 4 and 5, written out as dot products with fixed vectors)
        a4, a5, a6 = w[3], w[4], w[5]
        n = np.cross(a4, a5)
        m4, e56 = np.cross(a4, n), np.cross(a5, a6)
        self._k45, self._b56, self._nn45 = float(a4 @ a5), float(a5 @ a6), float(n @ n)
        self._den45 = self._k45**2 - 1.0
        self._h = (float(a4 @ e56), float(n @ e56), float(a4 @ a6), float(n @ a6))
        self._Cq = np.column_stack([a4, a5, n, m4, e56, a6])
        """(3, 6) the vectors whose dot products with axis 6's target direction give q4 and q5."""
        e = np.eye(3)[int(np.argmin(np.abs(a6)))]
        u6 = e - a6 * (a6 @ e)
        u6 /= np.linalg.norm(u6)
        self._Cy = self._MRt @ np.column_stack([a6, u6])
        """(3, 2) axis 6 and a normal u6 to it, mapped so that Rt @ _Cy is where the wrist must send them."""
        ys = [np.cross(a6, u6), u6, np.cross(a5, np.cross(a6, u6)), np.cross(a5, u6), a5]
        self._Cu = np.column_stack(ys + [np.cross(y, a4) for y in ys] + [a4])
        """(3, 11) the vectors whose dot products with u6's target direction give q6 (once q4, q5 are known)."""
        self._a4y = tuple(float(a4 @ y) for y in ys)
        self._a5e6, self._a5u6 = float(a5 @ ys[0]), float(a5 @ u6)
        self._K01, self._K201 = K[[0, 1]].copy(), K2[[0, 1]].copy()
        self.q5_aligned = _turn_angle(a5, a6, a4)
        """q5_0: the q5 that turns axis 6 into line with axis 4 (the wrist singularity), radians."""
        c0 = np.cos(self.q5_aligned) * a6 + np.sin(self.q5_aligned) * e56 \
            + (1.0 - np.cos(self.q5_aligned)) * self._b56 * a5
        self._wsign = 1.0 if n @ np.cross(a5, c0) >= 0 else -1.0
        """The sign of subproblem 2's root that has sin(q5 - q5_0) >= 0 (wrist bit 0)."""
        self._q1_free = float(np.clip(0.0, self.lower[0], self.upper[0]))
        self._q4_free = float(np.clip(0.0, self.lower[3], self.upper[3]))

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
            C = poses[model.joint_origin_link(n)][0]  # the joint frame: its origin on the axis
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
        wrist_miss = float(np.max(np.linalg.norm(np.einsum("kij,kj->ki", proj, W - r[3:]), axis=1)))
        if wrist_miss > tol:
            return None

        def off_axis(p, i):
            d = p - r[i]
            return float(np.linalg.norm(d - w[i] * (d @ w[i])))

        if off_axis(r[2], 1) <= tol or off_axis(W, 2) <= tol:
            return None
        exact = max(abs(w[0] @ w[1]), np.linalg.norm(np.cross(w[1], w[2])), wrist_miss) <= 1e-12
        return cls(model, frame, index, w, r, poses[frame][0], W, exact)

    # ------------------------------------------------------------------ forward kinematics of the chain

    def _exp(self, Q: np.ndarray) -> np.ndarray:
        """(N, 6, 4, 4) the joint motions exp(xi_i q_i) of chain configurations Q (N, 6), root frame."""
        s = np.sin(Q)[..., None, None]
        return self._I4 + s * self._X1 + (1.0 - np.cos(Q))[..., None, None] * self._X2

    def fk(self, Q: np.ndarray) -> np.ndarray:
        """(N, 4, 4) frame2root of chain configurations Q (N, 6), radians: the model's frame_pose, faster."""
        E = self._exp(np.asarray(Q, dtype=np.float64).reshape(-1, 6))
        return E[:, 0] @ E[:, 1] @ E[:, 2] @ E[:, 3] @ E[:, 4] @ E[:, 5] @ self.frame_at_zero

    def _fk_jacobian(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(frame2root (N, 4, 4), geometric Jacobian (N, 6, 6): rows linear velocity of the frame origin, angular
        velocity, root axes; columns the chain joints) at chain configurations Q (N, 6)."""
        E = self._exp(Q)
        N = Q.shape[0]
        P = np.broadcast_to(self._I4, (N, 4, 4))
        wc, rc = np.empty((N, 6, 3)), np.empty((N, 6, 3))
        for i in range(6):
            wc[:, i] = P[:, :3, :3] @ self.axes[i]
            rc[:, i] = P[:, :3, :3] @ self.points[i] + P[:, :3, 3]
            P = P @ E[:, i]
        T = P @ self.frame_at_zero
        Jac = np.concatenate([np.cross(wc, T[:, None, :3, 3] - rc), wc], axis=2).transpose(0, 2, 1)
        return T, Jac

    @staticmethod
    def _errors(T: np.ndarray, Rt: np.ndarray, pt: np.ndarray) -> np.ndarray:
        """(N,) the larger of position error (m) and rotation angle (rad, from the Frobenius distance; exact for
        small angles) of frame poses T (N, 4, 4) against the target (Rt (3, 3), pt (3,))."""
        dp = T[:, :3, 3] - pt
        dR = (T[:, :3, :3] - Rt).reshape(-1, 9)
        return np.sqrt(np.maximum((dp * dp).sum(axis=1), 0.5 * (dR * dR).sum(axis=1)))

    def _polish(self, Q: np.ndarray, err: np.ndarray, Rt: np.ndarray, pt: np.ndarray,
                steps: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """Newton steps on the rows of Q (N, 6) whose pose error err (N,) exceeds _POLISH.

        Each step is the least-squares one (singular values below 1e-12 dropped), at most 0.5 rad per joint,
        halved until the error falls (near a singularity the linear model holds only for short steps).
        returns : (Q (N, 6), err (N,) after the steps)
        """
        Q, err = Q.copy(), err.copy()
        for _ in range(steps):
            bad = np.flatnonzero(err > _POLISH)
            if bad.size == 0:
                break
            T, Jac = self._fk_jacobian(Q[bad])
            X = Rt @ T[:, :3, :3].transpose(0, 2, 1)
            v = _vee(X)
            sn = np.linalg.norm(v, axis=1)
            ang = np.arctan2(sn, 0.5 * (np.trace(X, axis1=1, axis2=2) - 1.0))
            rotvec = v * np.where(sn > 1e-300, ang / np.maximum(sn, 1e-300), 1.0)[:, None]
            e = np.concatenate([pt - T[:, :3, 3], rotvec], axis=1)
            U, sig, Vt = np.linalg.svd(Jac)
            inv = np.where(sig > 1e-12 * np.maximum(sig[:, :1], 1.0), 1.0 / np.maximum(sig, 1e-300), 0.0)
            dq = np.einsum("nji,nj->ni", Vt, inv * np.einsum("nji,nj->ni", U, e))
            dq *= np.minimum(1.0, 0.5 / np.maximum(np.abs(dq).max(axis=1), 1e-300))[:, None]
            for _ in range(6):  # halve the step of the rows it does not improve
                trial = Q[bad] + dq
                e_new = self._errors(self.fk(trial), Rt, pt)
                better = e_new < err[bad]
                Q[bad[better]] = trial[better]
                err[bad[better]] = e_new[better]
                if better.all():
                    break
                bad, dq = bad[~better], 0.5 * dq[~better]
        return Q, err

    # ------------------------------------------------------------------ solving

    def _forms(self, j: int, q: float, tol: float = _LIMIT_TOL) -> list:
        """The values q + 2 pi k of joint j (chain index) within its limits, ascending (clipped onto a limit
        they pass by less than ``tol``); q in [-pi, pi]."""
        lo, hi = self._limits[j]
        out = []
        for s in self._shift_list[j]:
            v = q + s
            if lo <= v <= hi:
                out.append(v)
            elif lo - tol <= v <= hi + tol:
                out.append(lo if v < lo else hi)
        return out

    def _arm(self, pw: np.ndarray) -> tuple[list, bool]:
        """q1, q2, q3 putting the wrist centre on pw (3,), root frame.

        returns : (rows (q1, q2, q3, q2 + s3 q3, forms of q1, q2, q3) of the reachable (shoulder, elbow) choices
        whose joints fit their limits, in the order (0, 0), (0, 1), (1, 0), (1, 1); angles wrapped into
        [-pi, pi]; tight: two shoulder or elbow roots (nearly) coincide)
        """
        fx, fy, fz = (self._FT @ (pw - self._o1)).tolist()
        rho2 = fx * fx + fy * fy
        wy = self._wy
        if rho2 - wy * wy < -2.0 * self._reach_eps * max(abs(wy), 1.0):
            return [], False  # the wrist centre is closer to axis 1 than the lateral offset
        s = math.sqrt(max(rho2 - wy * wy, 0.0))
        if rho2 <= _SINGULAR**2:  # the wrist centre on axis 1: q1 is free
            shoulders = ((self._q1_free, 0.0), (self._q1_free, 0.0))
        else:
            th = math.atan2(fy, fx)
            shoulders = tuple((th - math.atan2(wy, x), x) for x in (self._front * s, -self._front * s))
        L2, L3, s3, beta, e0 = self._L2, self._L3, self._s3, self._beta, self._elbow0
        rows = []
        tight = s <= _TIGHT
        for q1, x in shoulders:
            du, dv = fz - self._P2[0], x - self._P2[1]
            C = (du * du + dv * dv - L2 * L2 - L3 * L3) / (2.0 * L2 * L3)
            if abs(C) > 1.0 + self._reach_eps:
                continue
            q1 = math.remainder(q1, TWO_PI)
            f1 = self._forms(0, q1, self._prune_tol)
            if not f1:
                continue
            a = math.acos(min(max(C, -1.0), 1.0))
            tight = tight or a <= _TIGHT or a >= math.pi - _TIGHT
            toward = math.atan2(dv, du) - self._angA
            for psi in (e0 * a, -e0 * a):
                q2 = math.remainder(toward - math.atan2(L3 * math.sin(psi), L2 + L3 * math.cos(psi)), TWO_PI)
                q3 = math.remainder(s3 * (psi - beta), TWO_PI)
                f2, f3 = self._forms(1, q2, self._prune_tol), self._forms(2, q3, self._prune_tol)
                if f2 and f3:
                    rows.append((q1, q2, q3, q2 + s3 * q3, f1, f2, f3))
        return rows, tight

    def _wrist(self, rows: list, Rt: np.ndarray) -> tuple[list, bool]:
        """q4, q5, q6 for each arm row: exp(xi_4 q4) exp(xi_5 q5) exp(xi_6 q6) = (R1 R2 R3)^T Rt M_R^T.

        rows : arm rows from ``_arm``; Rt : (3, 3) the target rotation, root frame.
        returns : (solutions (q (6,) tuple wrapped into [-pi, pi], [forms of each joint]) whose joints fit their
        limits, per arm row the wrist bit 0 root first; tight: two wrist roots (nearly) coincide). A wrist
        reaches every orientation with the usual layout (axes 4 and 6 normal to axis 5), not always otherwise.
        """
        ang = np.array([(r[0], r[3]) for r in rows])
        s, c = np.sin(ang)[..., None, None], np.cos(ang)[..., None, None]
        R = self._I3 + s * self._K01 + (1.0 - c) * self._K201                           # (N, 2, 3, 3)
        # where axis 6 (qv) and u6 (qu) must point before the wrist turns: (R1 R23)^T Rt M_R^T [a6 u6];
        # all the rest needs only their dot products with fixed vectors (_Cq, _Cu)
        Y = (R[:, 0] @ R[:, 1]).transpose(0, 2, 1) @ (Rt @ self._Cy)                    # (N, 3, 2)
        dots = (Y[:, :, 0] @ self._Cq).tolist(), (Y[:, :, 1] @ self._Cu).tolist()
        k, bp, nn, den = self._k45, self._b56, self._nn45, self._den45
        h1, h2, h3, h4 = self._h
        ay = self._a4y
        out, tight = [], False
        for row, (aq, a5q, nq, m4q, e56q, a6q), du in zip(rows, *dots):
            # subproblem 2: c = exp(xi_5 q5) a6 = alpha a4 + beta a5 + g n, with exp(xi_4 q4) c = qv
            alpha = (k * bp - aq) / den
            beta = (k * aq - bp) / den
            qpp2 = (nq * nq + m4q * m4q) / nn                                            # |qv x a4|^2
            g2 = (qpp2 + (aq - alpha) * (aq + alpha) - beta * beta - 2.0 * k * alpha * beta) / nn
            if g2 < -1e-9:
                continue
            g0 = self._wsign * math.sqrt(max(g2, 0.0))
            singular = qpp2 <= _SINGULAR**2
            tight = tight or abs(g0) <= _TIGHT or singular
            a4v = du[10]
            for g in (g0, -g0):
                if singular:  # axis 6 in line with axis 4: q4 free, c = qv
                    q4 = self._q4_free
                    q5 = math.atan2(e56q, a6q - bp * a5q)
                else:
                    q4 = math.atan2(beta * nq + g * m4q, alpha * aq + beta * a5q - (alpha + beta * k) * aq + g * nq)
                    q5 = math.atan2(alpha * h1 + g * h2, alpha * h3 + beta * bp - bp * (alpha * k + beta) + g * h4)
                f4, f5 = self._forms(3, q4, self._prune_tol), self._forms(4, q5, self._prune_tol)
                if not (f4 and f5):
                    continue
                # q6: v = R5^T R4^T qu against u6 and a6 x u6, from v1 = R4^T qu's dot products
                s4, c4, s5, c5 = math.sin(q4), math.cos(q4), math.sin(q5), math.cos(q5)
                c4v = (1.0 - c4) * a4v
                E = c4 * du[0] - s4 * du[5] + c4v * ay[0]
                U = c4 * du[1] - s4 * du[6] + c4v * ay[1]
                E5 = c4 * du[2] - s4 * du[7] + c4v * ay[2]
                U5 = c4 * du[3] - s4 * du[8] + c4v * ay[3]
                P = c4 * du[4] - s4 * du[9] + c4v * ay[4]
                q6 = math.atan2(c5 * E + s5 * E5 + (1.0 - c5) * self._a5e6 * P,
                                c5 * U + s5 * U5 + (1.0 - c5) * self._a5u6 * P)
                f6 = self._forms(5, q6, self._prune_tol)
                if f6:
                    out.append(((row[0], row[1], row[2], q4, q5, q6), [row[4], row[5], row[6], f4, f5, f6]))
        return out, tight

    def solve(self, target2world: np.ndarray, base2world: np.ndarray | None = None) -> list[np.ndarray]:
        """Every configuration within the joint limits that puts ``frame`` on target2world.

        target2world : (4, 4) the frame's pose in world; base2world : (4, 4) the root link's pose in world
        (as for ``RobotModel.frame_pose``; default identity).
        returns : [(J,) q, radians, in the model's joint order], ordered by branch (see the module docstring)
        and then by whole-turn shifts; distinct; each reproducing the pose to ``ACCEPT`` (1e-9 m, 1e-9 rad).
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
        rows, tight = self._arm(Rt @ self.wrist_in_frame + pt)
        if not rows:
            return []
        sols, tight_wrist = self._wrist(rows, Rt)
        if not sols:
            return []
        if tight or tight_wrist or not self.exact:
            sols = self._checked(sols, Rt, pt)
        out = [q for _, forms in sols for q in itertools.product(*forms)]
        if not out:
            return []
        Q = np.array(out)
        if not self._whole_model:
            full = np.broadcast_to(self.rest, (Q.shape[0], self.rest.shape[0])).copy()
            full[:, self.chain_index] = Q
            Q = full
        return list(Q)

    def _checked(self, sols: list, Rt: np.ndarray, pt: np.ndarray) -> list:
        """The solutions of ``_wrist`` checked by forward kinematics, polished where needed, dropped where the
        pose error stays above ACCEPT, deduplicated (near singular poses two roots coincide)."""
        Q = np.array([q for q, _ in sols])
        err = self._errors(self.fk(Q), Rt, pt)
        if np.any(err > _POLISH):
            Q, err = self._polish(Q, err, Rt, pt)
        out: list = []
        for q in _wrap(Q[err <= ACCEPT]).tolist():
            if any(max(abs(math.remainder(a - b, TWO_PI)) for a, b in zip(q, o)) < 1e-7 for o, _ in out):
                continue
            forms = [self._forms(j, v) for j, v in enumerate(q)]
            if all(forms):
                out.append((tuple(q), forms))
        return out

    def branch(self, q: np.ndarray) -> np.ndarray:
        """(..., 3) int: the (shoulder, elbow, wrist) bits of configurations q (..., J), radians; 0 or 1 each.

        Bits as in the module docstring; a solution of ``solve`` in branch b = 4 * shoulder + 2 * elbow + wrist.
        Configurations on a singularity get 0 for the bit that is undefined there (wrist centre on axis 1: shoulder).
        """
        qc = np.asarray(q, dtype=np.float64)[..., self.chain_index]
        phi = self._s3 * qc[..., 2]
        # the wrist centre's F x in the arm plane turned by q1: (P2 + Rot(q2) (A + Rot(phi) B)).v
        Bu = np.cos(phi) * self._B[0] - np.sin(phi) * self._B[1]
        Bv = np.sin(phi) * self._B[0] + np.cos(phi) * self._B[1]
        Vu, Vv = self._A[0] + Bu, self._A[1] + Bv
        x = self._P2[1] + np.sin(qc[..., 1]) * Vu + np.cos(qc[..., 1]) * Vv
        shoulder = x * self._front < -_SINGULAR
        elbow = np.sin(self._beta + phi) * self._elbow0 < 0
        wrist = np.sin(qc[..., 4] - self.q5_aligned) < 0
        return np.stack([shoulder, elbow, wrist], axis=-1).astype(int)
