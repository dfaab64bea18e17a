"""Transforms, the camera view (frustum) test, OBB corners and surfaces.

Conventions (docs/formats.md, conventions): a transform is a (4, 4) float64 array ``a2b`` mapping
frame a to frame b; quaternions are (w, x, y, z); the camera frame is OpenCV's
(+z optical axis, +x right, +y down); an OBB is (center (3,), rotation (3, 3)
with the box axes as columns, extent (3,) full side lengths).
"""

from __future__ import annotations

import numpy as np

from viewsel.io.errors import ViewselError

TOL = 1e-9
"""Shared numerical tolerance for geometric comparisons."""

# Corner order of a box (docs/formats.md): for sx, for sy, for sz in (-1, +1).
CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
"""(8, 3) float: the signs of the 8 corners of a box, in the corner order of docs/formats.md."""


def check_transform(T: np.ndarray, name: str = "transform") -> np.ndarray:
    """Return T as a (..., 4, 4) float64 array, or raise a clear error for a bad shape or a non-rigid rotation."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ViewselError(f"{name}: expected a 4 x 4 transform, got shape {T.shape}")
    R = T[..., :3, :3]
    err = np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max() if R.size else 0.0
    if err > 1e-5 or np.any(np.abs(T[..., 3, :] - [0, 0, 0, 1]) > 1e-9):
        raise ViewselError(f"{name}: not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
    return T


def make_transform(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (..., 4, 4)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (4, 4) transform T to points (..., 3); returns (..., 3)."""
    T = np.asarray(T, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def rot_x(a: float) -> np.ndarray:
    """(3, 3) rotation about X by a radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """(3, 3) rotation about Y by a radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    """(3, 3) rotation about Z by a radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes X, Y, Z) in radians to a (3, 3) rotation: Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def quat_to_matrix(q) -> np.ndarray:
    """(w, x, y, z) unit quaternion to (3, 3) rotation."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation to a (w, x, y, z) unit quaternion with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle in radians of the rotation that takes Ra to Rb."""
    c = (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def frame_from_normal(normal, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(3, 3) rotation whose +y column is ``normal`` and whose +z column is ``up`` made orthogonal to it.

    This is viewsel's element frame for a target given by a normal: x along the
    element's length, y its face normal, z its height. Where the normal is
    parallel to ``up`` the world X axis stands in for up.
    """
    n = np.asarray(normal, dtype=np.float64)
    norm = np.linalg.norm(n)
    if norm < TOL:
        raise ViewselError("a target normal must not be the zero vector")
    y = n / norm
    u = np.asarray(up, dtype=np.float64)
    if abs(np.dot(u, y)) > 1 - 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    z = u - np.dot(u, y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


# --------------------------------------------------------------------------- boxes


def obb_corners(center: np.ndarray, rotation: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """The 8 corners of OBBs in the corner order of docs/formats.md.

    center : (..., 3) float, rotation : (..., 3, 3) float, extent : (..., 3) float (full side lengths)
    returns : (..., 8, 3) float
    """
    center = np.asarray(center, dtype=np.float64)
    rotation = np.asarray(rotation, dtype=np.float64)
    extent = np.asarray(extent, dtype=np.float64)
    local = CORNER_SIGNS * (extent[..., None, :] / 2.0)  # (..., 8, 3)
    return center[..., None, :] + np.einsum("...ij,...kj->...ki", rotation, local)


def envelope_points(box_center: np.ndarray, box_rotation: np.ndarray, box_extent: np.ndarray) -> np.ndarray:
    """G(s) (Eq. 1): the 8 corners of every box at every state, state-major, then box, then corner.

    box_center : (K, L, 3), box_rotation : (K, L, 3, 3), box_extent : (L, 3)
    returns : (8 K L, 3) float
    """
    K, L = box_center.shape[:2]
    ext = np.broadcast_to(np.asarray(box_extent, dtype=np.float64), (K, L, 3))
    return obb_corners(box_center, box_rotation, ext).reshape(-1, 3)


def obb_surface_points(center: np.ndarray, rotation: np.ndarray, extent: np.ndarray, spacing: float) -> np.ndarray:
    """Points on the six faces of one OBB, at most ``spacing`` apart (for voxelising its surface, Eq. 5).

    center : (3,), rotation : (3, 3), extent : (3,)  ->  (n, 3) float
    """
    extent = np.asarray(extent, dtype=np.float64)
    half = extent / 2.0
    pts = []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        na = max(int(np.ceil(extent[a] / spacing)) + 1, 2)
        nb = max(int(np.ceil(extent[b] / spacing)) + 1, 2)
        ua = np.linspace(-half[a], half[a], na)
        ub = np.linspace(-half[b], half[b], nb)
        A, B = np.meshgrid(ua, ub, indexing="ij")
        for s in (-1.0, 1.0):
            face = np.empty((A.size, 3))
            face[:, axis] = s * half[axis]
            face[:, a] = A.ravel()
            face[:, b] = B.ravel()
            pts.append(face)
    local = np.concatenate(pts)
    return local @ np.asarray(rotation, dtype=np.float64).T + np.asarray(center, dtype=np.float64)


def aabb_of_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min (3,), max (3,)) of points (n, 3)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p.min(axis=0), p.max(axis=0)


# --------------------------------------------------------------------------- camera view (§4.1.1)


def in_view(points: np.ndarray, cam2world: np.ndarray, fov_h: float, fov_v: float, near: float, far: float) -> np.ndarray:
    """Which points lie in the view frustum of each camera (the view of §4.1.1 that Eq. 2 tests).

    points : (P, 3) world points; cam2world : (4, 4) or (M, 4, 4) camera poses (OpenCV frame);
    fov_h, fov_v : full horizontal / vertical FOV, radians; near, far : metres along +z.
    returns : (P,) bool for one camera, (M, P) bool for M cameras.

    A point is in view when near <= z <= far and |x| <= z tan(fov_h / 2) and
    |y| <= z tan(fov_v / 2) in the camera frame.
    """
    cam2world = np.asarray(cam2world, dtype=np.float64)
    single = cam2world.ndim == 2
    C = cam2world[None] if single else cam2world
    points = np.asarray(points, dtype=np.float64)
    R = C[:, :3, :3]  # (M, 3, 3)
    t = C[:, :3, 3]  # (M, 3)
    # camera coordinates R^T (p - t), as row vectors p R - t R: one batched matmul, no (M, P, 3) difference array
    local = np.matmul(points[None, :, :], R) - np.einsum("mj,mji->mi", t, R)[:, None, :]
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    th = np.tan(fov_h / 2.0)
    tv = np.tan(fov_v / 2.0)
    eps = 1e-12
    mask = (z >= near - eps) & (z <= far + eps) & (np.abs(x) <= z * th + eps) & (np.abs(y) <= z * tv + eps)
    return mask[0] if single else mask


def angle_to_target(cam2world: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Eq. 10: angle between each camera's optical axis (+z) and the direction to ``target``.

    cam2world : (M, 4, 4); target : (3,)  ->  (M,) radians, computed as atan2(|z x r|, z . r).
    """
    C = np.asarray(cam2world, dtype=np.float64)
    z = C[..., :3, 2]
    r = np.asarray(target, dtype=np.float64) - C[..., :3, 3]
    cross = np.linalg.norm(np.cross(z, r), axis=-1)
    dot = np.einsum("...i,...i->...", z, r)
    return np.arctan2(cross, dot)


def oriented_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The oriented bounding box of points (n, 3), as ``trimesh.bounds.oriented_bounds`` gives it: (T (4, 4)
    world to box, the box centred at the origin of its frame; extents (3,)), metres. Where the points span no
    volume it is found in the space they do span, one or more extents 0: an exactly planar mesh by the
    smallest rectangle around it in its plane (shapely's minimum rotated rectangle), points on a line by the
    line, one point by itself. Non-finite points are one ViewselError."""
    v = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(v) or not np.all(np.isfinite(v)):
        raise ViewselError("a geometry with no points, or with non-finite coordinates (NaN, infinity); re-export "
                           "it from its modeller")
    centre = v.mean(axis=0)
    rel = v - centre
    scale = max(float(np.abs(rel).max()), 1e-12)
    _, s, vt = np.linalg.svd(rel / scale, full_matrices=True)
    s = np.concatenate([s, np.zeros(3 - len(s))])
    rank = int(np.sum(s > 1e-9 * max(float(s[0]), 1e-300)))
    if rank == 3:
        import trimesh

        try:
            T, ext = trimesh.bounds.oriented_bounds(v)
            return np.asarray(T, dtype=np.float64), np.asarray(ext, dtype=np.float64)
        except Exception:  # qhull refuses nearly flat hulls: the planar answer below is then the box's
            rank = 2
    axes = np.asarray(vt, dtype=np.float64)               # rows: the principal directions
    if rank == 2:                                           # planar: the smallest rectangle in the plane
        from shapely import MultiPoint

        uv = rel @ axes[:2].T
        rect = np.asarray(MultiPoint(uv).minimum_rotated_rectangle.exterior.coords)[:4]
        e1 = rect[1] - rect[0]
        a1 = e1 / max(np.linalg.norm(e1), 1e-300)
        a2 = np.array([-a1[1], a1[0]])
        u1, u2 = a1 @ axes[:2], a2 @ axes[:2]
        axes = np.array([u1, u2, np.cross(u1, u2)])
    elif rank == 1:                                         # a line: along it, any two axes across
        axes = np.array([axes[0], axes[1], np.cross(axes[0], axes[1])])
    elif rank == 0:
        axes = np.eye(3)
    local = rel @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = (lo + hi) / 2.0
    T = np.eye(4)
    T[:3, :3] = axes
    T[:3, 3] = -(axes @ centre) - mid
    return T, hi - lo
