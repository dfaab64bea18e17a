"""Ray casting against exact geometry: the mechanism under the mesh visibility model (Eq. 6 on exact distances).

Where ``raycast`` finds the first occupied voxel of a grid, this module finds
the first surface of the true geometry on a ray ``origin + t * direction``:

- ``TriangleScene``: triangles in one frame, in an Open3D ``RaycastingScene``
  built once (the as-built and material meshes of an op in world, or the held
  element's own mesh in its own frame, where rays are moved into that frame);
- ``obb_entry`` / ``obb_occluded``: solid oriented boxes (the construction
  robot's links at one state), an exact slab test in float64 vectorised over
  rays x boxes with numpy, each ray moved into each box's frame; ``FanBoxes``
  the same test for the fans of rays Eq. 6 casts (camera centres to target
  points), run only on the ray-box pairs whose images overlap;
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

The visibility model that uses them is ``visibility_model.mesh_visibility_masks``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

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

    vertices : (n, 3) float, metres, in the scene's frame; triangles : (m, 3) int indices into ``vertices``.
    An empty mesh makes a scene that nothing hits. ``bounds`` is (lo (3,), hi (3,)), the axis-aligned bounds of
    the triangles' vertices in metres; ``offset`` their centre, which Open3D's float32 coordinates are taken from.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        F = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        self.n_triangles = int(len(F))
        used = V[np.unique(F)] if len(F) else np.zeros((0, 3))
        self.bounds = (used.min(axis=0), used.max(axis=0)) if len(used) else (np.zeros(3), np.zeros(3))
        self.offset = (self.bounds[0] + self.bounds[1]) / 2.0
        self.scene = None
        if len(F):
            from ._open3d import import_open3d

            self.o3d = import_open3d()
            self.scene = self.o3d.t.geometry.RaycastingScene()
            self.scene.add_triangles(self.o3d.core.Tensor(np.ascontiguousarray(V - self.offset, dtype=np.float32)),
                                     self.o3d.core.Tensor(np.ascontiguousarray(F, dtype=np.uint32)))

    def _rays(self, origins: np.ndarray, directions: np.ndarray):
        rays = np.empty((len(origins), 6), dtype=np.float32)
        rays[:, :3] = np.asarray(origins, dtype=np.float64) - self.offset
        rays[:, 3:] = directions
        return self.o3d.core.Tensor(rays)

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """The first surface on each ray origin + t * direction, t >= 0.

        origins, directions : (R, 3) float, metres, in the scene's frame (directions need not be unit).
        returns : (R,) float64 t of the first hit, in units of each direction's length; inf where none.
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        if self.scene is None or len(origins) == 0:
            return np.full(len(origins), np.inf)
        res = self.scene.cast_rays(self._rays(origins, np.asarray(directions).reshape(-1, 3)))
        return res["t_hit"].numpy().astype(np.float64)

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Whether a surface meets each ray origin + t * direction at some t in [0, 1] (an any-hit query).

        origins, directions : (R, 3) float, metres, in the scene's frame. returns : (R,) bool.
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        if self.scene is None or len(origins) == 0:
            return np.zeros(len(origins), dtype=bool)
        return self.occluded_rays(self._rays(origins, np.asarray(directions).reshape(-1, 3)).numpy())

    def occluded_rays(self, rays: np.ndarray) -> np.ndarray:
        """``occluded`` for rays already laid out as Open3D takes them: (R, 6) float32 rows [origin - offset,
        direction], the origin taken relative to ``offset`` (the scene's centre). returns : (R,) bool."""
        if self.scene is None or len(rays) == 0:
            return np.zeros(len(rays), dtype=bool)
        res = self.scene.test_occlusions(self.o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32)),
                                         tnear=0.0, tfar=1.0)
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


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


class FanBoxes:
    """Solid boxes against fans of rays (from a few camera centres to many points, state after state, as Eq. 6
    casts them): the exact slab test, run only on the (ray, box) pairs whose images overlap.

    Each view (a camera at a state) has its image plane (x / z, y / z in the camera's frame) cut into ``tiles`` x
    ``tiles`` tiles over the span of its active targets; a box whose 8 corners lie in front of the camera covers
    the tiles of its projected corners' bounding rectangle (every tile where a corner does not), and a ray is tested
    against a box only where the ray's tile is covered. The cull drops no hit: a point of the segment from the
    camera to a target projects where the target does, and a box's projection lies in the rectangle of its
    projected corners. Coverage is kept as bit masks over the boxes (16 to a word), one per tile column and one per
    tile row of each view, so a ray's candidate boxes are the AND of two looked-up words.
    """

    WORD = 16
    """Boxes per coverage word."""

    def __init__(self, tiles: int = 32):
        self.tiles = int(tiles)
        m = np.arange(1 << self.WORD, dtype=np.uint32)
        bits = ((m[:, None] >> np.arange(self.WORD, dtype=np.uint32)) & 1).astype(bool)
        self._count = bits.sum(axis=1)
        self._start = np.concatenate([[0], np.cumsum(self._count)[:-1]])
        self._bit = np.nonzero(bits)[1].astype(np.int64)  # the set bits of every mask, mask by mask

    def occluded(self, cam_origin: np.ndarray, cam_rotation: np.ndarray, points: np.ndarray, local: np.ndarray,
                 active: np.ndarray, limit: np.ndarray, box_center: np.ndarray, box_rotation: np.ndarray,
                 box_extent: np.ndarray, span: Optional[tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
        """Whether some box of its state meets the ray from camera c to point p of state s at some t in
        [0, limit[s, c, p]] (t = 1 at the point): (S, C, P) bool, False where not ``active``.

        cam_origin : (C, 3) world camera centres; cam_rotation : (C, 3, 3) camera axes as columns (world, +z
        forward); points : (S, P, 3) world targets at each of S states, metres; local : (S, C, P, 3) the same
        targets in each camera's frame, (points - origin) @ rotation; active : (S, C, P) bool rays to test;
        limit : (S, C, P) float; box_center : (S, L, 3), box_rotation : (S, L, 3, 3) axes as columns at each
        state, box_extent : (L, 3) full sides, metres; span : (lo (2,), hi (2,)) the image coordinates (x / z,
        y / z) the tiles cover in every view (a frustum's +-tan(fov / 2)); by default each view's span of its
        active targets. Targets outside the span fall into the edge tiles, so the cull stays conservative.
        """
        S, C, P = active.shape
        out = np.zeros(S * C * P, dtype=bool)
        L = box_center.shape[1]
        if L == 0 or not active.any():
            return out.reshape(S, C, P)
        T = self.tiles
        half = np.asarray(box_extent, dtype=np.float64) / 2.0
        # the rays' tiles in image coordinates
        z = local[..., 2]
        front = active & (z > 0)
        zs = np.where(front, z, 1.0)
        uv = [local[..., 0] / zs, local[..., 1] / zs]  # (S, C, P) each
        if span is None:
            lo = np.stack([a.min(axis=2, where=front, initial=np.inf) for a in uv], -1)  # (S, C, 2)
            hi = np.stack([a.max(axis=2, where=front, initial=-np.inf) for a in uv], -1)
            lo = np.where(np.isfinite(lo), lo, 0.0)
        else:
            lo = np.broadcast_to(np.asarray(span[0], dtype=np.float64), (S, C, 2))
            hi = np.broadcast_to(np.asarray(span[1], dtype=np.float64), (S, C, 2))
        scale = T / np.where(hi > lo, hi - lo, 1.0)
        view_row = (np.arange(S * C).reshape(S, C, 1) * T)
        word_at = [view_row + np.clip((uv[k] - lo[:, :, k, None]) * scale[:, :, k, None], 0, T - 1).astype(np.int64)
                   for k in range(2)]  # (S, C, P): the row of each ray's tile column / row in the coverage words
        # the boxes' rectangles in each view's image, in tiles: (S, C, L, 2)
        corners = np.matmul(_CORNERS[None, None] * half[None, :, None], np.swapaxes(box_rotation, 2, 3)) + \
            box_center[:, :, None]  # (S, L, 8, 3) world
        cl = np.matmul(corners.reshape(S, 1, L * 8, 3) - cam_origin[None, :, None], cam_rotation[None])
        cz = cl[..., 2].reshape(S, C, L, 8)
        ahead = (cz > 0).all(axis=3)
        cuv = cl[..., :2].reshape(S, C, L, 8, 2) / np.where(cz > 0, cz, 1.0)[..., None]
        # a hair of slack, so a ray through a box's corner falls into a covered tile whatever the rounding
        t0 = np.floor((cuv.min(axis=3) - lo[:, :, None]) * scale[:, :, None] - 1e-6)
        t1 = np.floor((cuv.max(axis=3) - lo[:, :, None]) * scale[:, :, None] + 1e-6)
        t0 = np.where(ahead[..., None], np.clip(t0, 0, T), 0).astype(np.int64)
        t1 = np.where(ahead[..., None], np.clip(t1, -1, T - 1), T - 1).astype(np.int64)
        # camera centres and targets in every box's frame: rows (s C + c) L + l and (s P + p) L + l; the slab limits
        # of a ray from camera c are (-+half - x_cam) / d, so their numerators are tabled per view and box
        axes = np.ascontiguousarray(box_rotation.transpose(0, 2, 1, 3)).reshape(S, 3, 3 * L)  # [s, j, 3 l + a]
        shift = np.einsum("sli,slia->sla", box_center, box_rotation).reshape(S, 1, 3 * L)
        x_cam = (np.matmul(cam_origin[None], axes) - shift).reshape(-1, L, 3)
        x_pt = (np.matmul(points, axes) - shift).reshape(-1, 3)
        per_view_box = np.concatenate([x_cam, -half[None] - x_cam, half[None] - x_cam], axis=2).reshape(-1, 9)
        tiles = np.arange(T)
        flat_front = front.reshape(-1)
        flat_active = active.reshape(-1)
        for w0 in range(0, L, self.WORD):
            w1 = min(L, w0 + self.WORD)
            weight = np.uint32(1) << np.arange(w1 - w0, dtype=np.uint32)
            words = [((tiles >= t0[:, :, w0:w1, k, None]) & (tiles <= t1[:, :, w0:w1, k, None])
                      ).astype(np.uint32).transpose(0, 1, 3, 2).dot(weight).reshape(-1) for k in range(2)]
            m = (words[0][word_at[0]] & words[1][word_at[1]]).reshape(-1)
            m[~flat_front] = (1 << (w1 - w0)) - 1  # a target behind its camera: every box
            m[~flat_active] = 0
            cand = np.flatnonzero(m)  # flat (s C + c) P + p
            if len(cand) == 0:
                continue
            mr = m[cand]
            cnt = self._count[mr]
            rep = np.repeat(cand, cnt)
            k = np.arange(len(rep)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            box = w0 + self._bit[np.repeat(self._start[mr], cnt) + k]
            view = rep // P
            vb = np.take(per_view_box, view * L + box, axis=0)  # (n, 9): x_cam, -half - x_cam, half - x_cam
            d = np.take(x_pt, ((view // C) * P + (rep - view * P)) * L + box, axis=0) - vb[:, :3]
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / d
                t1, t2 = vb[:, 3:6] * inv, vb[:, 6:] * inv
                tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
            near = np.maximum(np.maximum(tn[:, 0], tn[:, 1]), np.maximum(tn[:, 2], 0.0))
            far = np.minimum(np.minimum(tf[:, 0], tf[:, 1]), tf[:, 2])
            hit = (near <= far) & (near <= np.take(limit.reshape(-1), rep))
            out[rep[hit]] = True
        return out.reshape(S, C, P)


def move_rays(T_inverse: np.ndarray, origins: np.ndarray, directions: Optional[np.ndarray] = None):
    """Rays moved into another frame by a rigid transform: (origins (R, 3), directions (R, 3) or None).

    T_inverse : (4, 4) world -> that frame (e.g. inverse(object2world[i]) for the element's frame);
    origins, directions : (R, 3) world, metres. The ray parameter t is unchanged (a rigid move keeps lengths).
    """
    R, t = T_inverse[:3, :3], T_inverse[:3, 3]
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3) @ R.T + t
    return o, None if directions is None else np.asarray(directions, dtype=np.float64).reshape(-1, 3) @ R.T
