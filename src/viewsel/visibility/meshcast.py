"""Ray casting against exact geometry: the mechanism under the mesh visibility model (Eq. 6 on exact distances).

Where ``raycast`` finds the first occupied voxel of a grid, this module finds
the first surface of the true geometry on a ray ``origin + t * direction``:

- ``TriangleScene``: triangles in one frame, in an Open3D ``RaycastingScene``
  built once (the as-built and material meshes of an op in world, or the held
  element's own mesh in its own frame, where rays are moved into that frame);
- ``obb_entry`` / ``obb_occluded``: solid oriented boxes (the construction
  robot's links at one state), an exact slab test in float64 vectorised over
  rays x boxes with numpy, each ray moved into each box's frame (the fans of
  rays Eq. 6 casts over a whole trajectory go through the same test compiled,
  in ``fancast``);
- ``segment_rays``: Eq. 6's question "is the first hit on the segment camera ->
  p at distance >= |segment| - epsilon?" turned into an occlusion query: the
  segment shortened by epsilon becomes the ray with t in [0, 1], and the point is
  hidden exactly when some surface meets that ray.

Rays keep their parameter under the rigid moves into a box's or the element's
frame (direction vectors are rotated, not normalised), so a hit's t is the same
in every frame. A ray that starts inside a box meets it at t = 0 (the boxes are
solid); a ray that starts inside a closed mesh meets its inside faces (Open3D
has no inside). Open3D works in float32: the triangles and ray origins are taken
relative to the scene's centre, so over a site of tens of metres a hit is placed
to about 1e-5 m; the slab test is exact in float64.

The visibility model that uses them is ``visibility.model.mesh_visibility_masks``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from viewsel.io.open3d_lib import import_open3d


def segment_rays(origins: np.ndarray, targets: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 6's segments as occlusion rays: (directions (R, 3) float64, clear (R,) bool).

    origins, targets : (R, 3) world, metres; epsilon : metres.
    The direction of segment r is (target - origin) scaled to length |target - origin| - epsilon, so a surface meets
    the ray origin + t * direction at some t in [0, 1] exactly when the first surface on the segment lies more
    than epsilon before the target. ``clear`` marks segments no longer than epsilon: nothing on them can lie
    more than epsilon before the target, they are visible whatever they meet (their direction is zero).
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(targets, dtype=np.float64).reshape(-1, 3) - origins
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    clear = length <= epsilon
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(clear, 0.0, 1.0 - epsilon / length)
    return d * scale[:, None], clear


# --------------------------------------------------------------------------- triangles: Open3D


class TriangleScene:
    """Triangles in one frame in an Open3D RaycastingScene, built once and cast against many times.

    vertices : (n, 3) float, metres, in the scene's frame; triangles : (m, 3) int indices into ``vertices``;
    parts : (q + 1,) int, where each part's triangles start (part j is triangles parts[j] .. parts[j + 1] - 1:
    the objects the scene was made of), default one part.
    An empty mesh makes a scene that nothing hits. ``bounds`` is (lo (3,), hi (3,)), the axis-aligned bounds of
    the triangles' vertices in metres; ``offset`` their centre, which Open3D's float32 coordinates are taken from;
    ``part_bounds`` (lo (q, 3), hi (q, 3)) each non-empty part's bounds, grown by ``PART_MARGIN``: nothing in
    the scene is hit outside them.
    """

    PART_MARGIN = 1e-4
    """Metres each part's box is grown by: far above the error of a float32 hit over a site (about 1e-5 m)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, parts: Optional[np.ndarray] = None):
        V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        F = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        self.n_triangles = int(len(F))
        used = V[np.unique(F)] if len(F) else np.zeros((0, 3))
        self.bounds = (used.min(axis=0), used.max(axis=0)) if len(used) else (np.zeros(3), np.zeros(3))
        self.offset = (self.bounds[0] + self.bounds[1]) / 2.0
        starts = np.array([0, len(F)], dtype=np.int64) if parts is None else np.asarray(parts, dtype=np.int64)
        if len(starts) < 1 or starts[0] != 0 or starts[-1] != len(F) or np.any(np.diff(starts) < 0):
            raise ValueError(f"parts must run from 0 to the {len(F)} triangles, not decreasing: {starts.tolist()}")
        lo, hi = [], []
        for a, b in zip(starts[:-1], starts[1:]):
            if b > a:
                corners = V[F[a:b].reshape(-1)]
                lo.append(corners.min(axis=0) - self.PART_MARGIN)
                hi.append(corners.max(axis=0) + self.PART_MARGIN)
        self.part_bounds = (np.array(lo).reshape(-1, 3), np.array(hi).reshape(-1, 3))
        self.scene = None
        if len(F):
            self.o3d = import_open3d()
            self.scene = self.o3d.t.geometry.RaycastingScene()
            self.scene.add_triangles(self.o3d.core.Tensor(np.ascontiguousarray(V - self.offset, dtype=np.float32)),
                                     self.o3d.core.Tensor(np.ascontiguousarray(F, dtype=np.uint32)))

    def _rays(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(R, 6) float32 rows [origin - offset, direction], as Open3D takes them."""
        rays = np.empty((len(origins), 6), dtype=np.float32)
        rays[:, :3] = np.asarray(origins, dtype=np.float64) - self.offset
        rays[:, 3:] = directions
        return rays

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """The first surface on each ray origin + t * direction, t >= 0.

        origins, directions : (R, 3) float, metres, in the scene's frame (directions need not be unit).
        returns : (R,) float64 t of the first hit, in units of each direction's length; inf where none.
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        if self.scene is None or len(origins) == 0:
            return np.full(len(origins), np.inf)
        res = self.scene.cast_rays(self.o3d.core.Tensor.from_numpy(self._rays(origins,
                                                                              np.asarray(directions).reshape(-1, 3))))
        return res["t_hit"].numpy().astype(np.float64)

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Whether a surface meets each ray origin + t * direction at some t in [0, 1] (an any-hit query).

        origins, directions : (R, 3) float, metres, in the scene's frame. returns : (R,) bool.
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        if self.scene is None or len(origins) == 0:
            return np.zeros(len(origins), dtype=bool)
        return self.occluded_rays(self._rays(origins, np.asarray(directions).reshape(-1, 3)))

    def occluded_rays(self, rays: np.ndarray) -> np.ndarray:
        """``occluded`` for rays already laid out as Open3D takes them: (R, 6) float32 rows [origin - offset,
        direction], the origin taken relative to ``offset`` (the scene's centre). returns : (R,) bool."""
        if self.scene is None or len(rays) == 0:
            return np.zeros(len(rays), dtype=bool)
        rays = np.ascontiguousarray(rays, dtype=np.float32)  # shared with Open3D, not copied
        res = self.scene.test_occlusions(self.o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0)
        return res.numpy().astype(bool)


# --------------------------------------------------------------------------- boxes: the slab test in numpy


def slab_interval(x: list, d: list, half: list) -> tuple[np.ndarray, np.ndarray]:
    """The slab test on per-axis arrays: (t_near, t_far) of the rays x + t d against solid boxes |x_a| <= half_a.

    x[a], d[a] : ray origin and direction along box axis a, metres (arrays that broadcast together); half[a] : the
    box's half side along a. returns : t_near = max(0, max_a of the slabs' entry t), t_far = min_a of their exit t;
    the ray meets the box at some t >= 0 when t_near <= t_far (it starts inside when t_near = 0 and t_far >= 0).

    A zero direction component gives slab limits of +-inf (the ray lies in that slab for every t or for none);
    where the origin also lies exactly on the slab's face the limit is NaN and the ray counts as missing the box
    (a ray in the plane of a face only touches it).
    """
    near = far = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(3):
            inv = 1.0 / d[a]
            t1 = (-half[a] - x[a]) * inv
            t2 = (half[a] - x[a]) * inv
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            near = lo if near is None else np.maximum(near, lo)
            far = hi if far is None else np.minimum(far, hi)
    return np.maximum(near, 0.0), far


def slab_hits(x: list, d: list, half: list, limit) -> np.ndarray:
    """Whether each ray x + t d meets its solid box at some t in [0, limit]: bool, the broadcast shape.

    x, d, half : per-axis arrays as ``slab_interval`` takes them; limit : the largest t tested (scalar or array).
    """
    near, far = slab_interval(x, d, half)
    return (near <= far) & (near <= limit)


def obb_entry(origins: np.ndarray, directions: np.ndarray, box_center: np.ndarray, box_rotation: np.ndarray,
              box_extent: np.ndarray) -> np.ndarray:
    """Where each ray enters each solid box: the exact slab test, vectorised over rays x boxes.

    origins, directions : (R, 3) float, metres, world (directions need not be unit);
    box_center : (L, 3), box_rotation : (L, 3, 3) box axes as columns, box_extent : (L, 3) full side lengths, metres.
    returns : (R, L) float64 t_enter = max(t_near, 0) where the ray origin + t * direction (t >= 0) meets box l,
    +inf where it misses it. A ray starting inside a box enters it at 0; a ray that touches an edge or a corner
    meets it (t_near = t_far); a ray lying in a face's plane may count either way.

    Each ray is moved into every box's frame (x_a = (o - c) . axis_a, d_a = direction . axis_a), and the slabs
    |x_a + t d_a| <= extent_a / 2 give t_near = max_a and t_far = min_a of their limits (-+extent_a / 2 - x_a) / d_a.
    """
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(box_center, dtype=np.float64).reshape(-1, 3)
    L = len(c)
    if L == 0 or len(o) == 0:
        return np.full((len(o), L), np.inf)
    axes = np.asarray(box_rotation, dtype=np.float64).reshape(L, 3, 3)
    half = np.asarray(box_extent, dtype=np.float64).reshape(L, 3) / 2.0
    x = [o @ axes[:, :, a].T - np.einsum("li,li->l", c, axes[:, :, a]) for a in range(3)]  # (R, L) each
    d = [dirs @ axes[:, :, a].T for a in range(3)]
    near, far = slab_interval(x, d, [half[:, a] for a in range(3)])
    return np.where(near <= far, near, np.inf)


def obb_occluded(origins: np.ndarray, directions: np.ndarray, box_center: np.ndarray, box_rotation: np.ndarray,
                 box_extent: np.ndarray, chunk: int = 1 << 14) -> np.ndarray:
    """Whether some box meets each ray origin + t * direction at some t in [0, 1]: (R,) bool (every ray against
    every box; shapes and units as ``obb_entry``; rays go through in chunks of ``chunk``)."""
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(o), dtype=bool)
    if len(np.asarray(box_center).reshape(-1, 3)) == 0:
        return out
    for s in range(0, len(o), chunk):
        out[s:s + chunk] = (obb_entry(o[s:s + chunk], dirs[s:s + chunk], box_center, box_rotation,
                                      box_extent) <= 1.0).any(axis=1)
    return out


def move_rays(T_inverse: np.ndarray, origins: np.ndarray, directions: Optional[np.ndarray] = None):
    """Rays moved into another frame by a rigid transform: (origins (R, 3), directions (R, 3) or None).

    T_inverse : (4, 4) world -> that frame (e.g. inverse(object2world[i]) for the element's frame);
    origins, directions : (R, 3) world, metres. The ray parameter t is unchanged (a rigid move keeps lengths).
    """
    R, t = T_inverse[:3, :3], T_inverse[:3, 3]
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3) @ R.T + t
    return o, None if directions is None else np.asarray(directions, dtype=np.float64).reshape(-1, 3) @ R.T
