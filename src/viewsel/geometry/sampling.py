"""Points on triangle meshes: a dense deterministic cover (for occupancy grids) and uniform random points (P_obj).

``sample_surface`` puts points on every triangle no farther apart than a
spacing, with no randomness, so every voxel a surface crosses holds one
(M(E), the element's own voxels); ``sample_uniform`` draws n points uniformly
over the surface area, the element's target points for visibility (Eq. 6).
"""

from __future__ import annotations

import numpy as np

from viewsel.io.errors import ViewselError


def _barycentric_grid(n: int) -> np.ndarray:
    """(p, 2) weights (a, b) = (i / n, j / n) with i + j <= n: the points of a triangle's n-fold subdivision."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = (i + j) <= n
    return np.stack([i[keep], j[keep]], axis=1).astype(np.float64) / n


def sample_surface(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle, no two neighbours farther apart than ``spacing``; no randomness.

    vertices : (n, 3) float, faces : (m, 3) int, spacing : metres.
    Each triangle is subdivided n-fold, n = ceil(longest edge / spacing), and
    the grid points v0 + a (v1 - v0) + b (v2 - v0) are returned, so the steps
    along all three edge directions are at most ``spacing`` and every point of
    the surface is within ``spacing`` of a sample. Points on shared edges repeat.
    returns : (p, 3) float
    """
    if spacing <= 0:
        raise ViewselError(f"sample spacing must be positive, got {spacing}")
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros((0, 3))
    tri = v[f]
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    longest = np.max(np.stack([np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1),
                               np.linalg.norm(e2 - e1, axis=1)]), axis=0)
    n = np.maximum(np.ceil(longest / spacing - 1e-9).astype(np.int64), 1)
    out = []
    for k in np.unique(n):
        sel = n == k
        w = _barycentric_grid(int(k))  # (p, 2)
        pts = tri[sel, None, 0] + w[None, :, :1] * e1[sel, None] + w[None, :, 1:] * e2[sel, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


def sample_uniform(V: np.ndarray, F: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points uniformly at random on a triangle mesh's surface (area-weighted triangles, uniform barycentrics).

    V : (v, 3) float, F : (f, 3) int; rng : the stage's Generator (its draws, in this order, make the points).
    returns : (n, 3) float. The target points P_obj on the element (``plan.object_points``) come from here.
    """
    if n == 0:
        return np.zeros((0, 3))
    tri = np.asarray(V, dtype=np.float64)[np.asarray(F, dtype=np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[idx]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
