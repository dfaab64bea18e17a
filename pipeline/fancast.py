"""Compiled kernels for the fans of segments Eq. 6 casts under ``visibility.model: mesh``: camera centres to the
target points, state after state, against the construction robot's solid link boxes.

numpy spent most of the mesh model's time here (gathering ray-box pairs, then the slab test on them); these
numba kernels run the same exact float64 slab test (``meshcast.slab_interval``'s arithmetic, a zero direction
component included) in one pass over every (camera, state, point), on all cores, with no pair arrays:

- ``classify``: the view test (``geometry.in_view``'s frustum), the segments no longer than epsilon (visible
  whatever they meet) and the segments a box meets more than epsilon before the point (hidden), leaving the rest
  for the triangle scenes;
- ``enters_box``, ``segment_rays``: those rest as Open3D rays in the held element's own frame (element scene;
  only the segments that enter its bounding box) and in the world (static scene), each shortened by epsilon so an
  any-hit query on t in [0, 1] answers Eq. 6;
- ``fan_occluded``: boxes against given segments (a supervising robot standing still,
  ``visibility.occluding_robots``).

The kernels compile on first use and are cached beside this file (numba's ``cache=True``), so only the first run
on a machine pays the compile (a few seconds). This module is imported only by the mesh model, never at the CLI's
start-up.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

# numba's own thread pool: the TBB layer would pick up whatever TBB another wheel brought (and warn when it is
# too old), OpenMP needs a libgomp the machine may lack
numba.config.THREADING_LAYER = "workqueue"

OUT_OF_VIEW, CLEAR, BOX_HIDDEN, TO_CAST = 0, 1, 2, 3
"""``classify``'s codes per (camera, state, point): not in view; in view and no longer than epsilon (visible);
in view and hidden by a box; in view and left for the triangle scenes."""

_VIEW_EPS = 1e-12
"""The frustum test's slack, as ``geometry.in_view`` has it."""


@njit(cache=True, inline="always", error_model="numpy")
def _slab_axis(x, d, h, near, far):
    """One slab |x + t d| <= h narrowing (near, far); a zero d keeps the ray only strictly inside the slab (on its
    face the limit is NaN in ``meshcast.slab_interval``, which counts as a miss)."""
    if d == 0.0:
        if abs(x) < h:
            return near, far
        return np.inf, -np.inf
    inv = 1.0 / d
    t1 = (-h - x) * inv
    t2 = (h - x) * inv
    if t1 > t2:
        t1, t2 = t2, t1
    return max(near, t1), min(far, t2)


@njit(cache=True, inline="always", error_model="numpy")
def _slab(xc, w0, w1, w2, bc, bR, half, l, limit):
    """The slab test of box l against the segment from the camera (xc[l] in the box's frame) to the world target
    (w0, w1, w2), t in [0, limit]."""
    near, far = 0.0, np.inf
    for a in range(3):
        xp = (w0 - bc[l, 0]) * bR[l, 0, a] + (w1 - bc[l, 1]) * bR[l, 1, a] + (w2 - bc[l, 2]) * bR[l, 2, a]
        near, far = _slab_axis(xc[l, a], xp - xc[l, a], half[l, a], near, far)
    return near <= far and near <= limit


@njit(cache=True, inline="always", error_model="numpy")
def _meets_boxes(xc, view, u, v, z, w0, w1, w2, bc, bR, half, limit, last):
    """The first box found to meet the segment from the camera to w at some t in [0, limit] (t = 1 at w), or -1.

    xc, view : the camera's view of the boxes (``_boxes_from``); u, v, z : w in the camera's image (x / z, y / z)
    and depth; (w0, w1, w2) : the world target; bc : (L, 3) centres, bR : (L, 3, 3) axes as columns, half : (L, 3)
    half sides, metres; last : the box that hid the previous target (tried first), or -1.
    A box is slab-tested only where it covers the tile of the target's image and reaches the segment's depth (every
    box where the target is not in front of the camera, z <= 0).
    """
    if last >= 0 and _slab(xc, w0, w1, w2, bc, bR, half, last, limit):
        return last
    cols, rows, zmin, lo_u, lo_v, scale_u, scale_v = view
    T = cols.shape[1]
    reach = z * limit
    for word in range(cols.shape[0]):
        if z > 0.0:
            tu = int(min(T - 1.0, max(0.0, (u - lo_u) * scale_u)))  # clipped as floats: u may be huge
            tv = int(min(T - 1.0, max(0.0, (v - lo_v) * scale_v)))
            m = cols[word, tu] & rows[word, tv]
        else:
            m = np.uint64(0xFFFFFFFFFFFFFFFF)
        l = word * 64
        while m != np.uint64(0) and l < bc.shape[0]:
            if m & np.uint64(1) and l != last and (z <= 0.0 or reach >= zmin[l]) and \
                    _slab(xc, w0, w1, w2, bc, bR, half, l, limit):
                return l
            m = m >> np.uint64(1)
            l += 1
    return -1


TILES = 32
"""Image tiles per side of a view, over the frustum's span (the coarse cull of ``_boxes_from``)."""


@njit(cache=True, error_model="numpy")
def _boxes_from(o, R, bc, bR, half, tan_h, tan_v):
    """The boxes as seen from a camera at o with axes R (columns): (xc (L, 3) o in each box's frame, view).

    view = (cols (W, T) uint64, rows (W, T) uint64, zmin (L,), lo_u, lo_v, scale_u, scale_v): the image
    (x / z, y / z) over [-tan_h, tan_h] x [-tan_v, tan_v] cut into T x T tiles; bit l % 64 of word l // 64 is set in
    the tile columns and rows that box l's image may cover: the bounding rectangle of its projected corners, widened
    by a hair so rounding never culls a hit, or every tile where a corner is not in front of the camera. Targets
    outside the span fall into the edge tiles, and so do the rectangles, so the cull stays conservative. zmin[l] is
    the least depth of the box's corners (-inf where one is not in front). A segment from the camera to a target
    projects onto the target's image point and reaches the depth z t, and the box projects inside the rectangle of
    its corners.
    """
    L = bc.shape[0]
    T = TILES
    W = max(1, (L + 63) // 64)
    xc = np.empty((L, 3))
    cols = np.zeros((W, T), dtype=np.uint64)
    rows = np.zeros((W, T), dtype=np.uint64)
    zmin = np.empty(L)
    lo_u, lo_v = -tan_h, -tan_v
    scale_u, scale_v = T / (2.0 * tan_h), T / (2.0 * tan_v)
    for l in range(L):
        b0, b1, b2 = o[0] - bc[l, 0], o[1] - bc[l, 1], o[2] - bc[l, 2]
        for a in range(3):
            xc[l, a] = b0 * bR[l, 0, a] + b1 * bR[l, 1, a] + b2 * bR[l, 2, a]
        u0, u1, v0, v1, zl = np.inf, -np.inf, np.inf, -np.inf, np.inf
        for k in range(8):
            q0, q1, q2 = bc[l, 0] - o[0], bc[l, 1] - o[1], bc[l, 2] - o[2]
            for a in range(3):
                sgn = 1.0 if (k >> a) & 1 else -1.0
                q0 += sgn * half[l, a] * bR[l, 0, a]
                q1 += sgn * half[l, a] * bR[l, 1, a]
                q2 += sgn * half[l, a] * bR[l, 2, a]
            x = q0 * R[0, 0] + q1 * R[1, 0] + q2 * R[2, 0]
            y = q0 * R[0, 1] + q1 * R[1, 1] + q2 * R[2, 1]
            z = q0 * R[0, 2] + q1 * R[1, 2] + q2 * R[2, 2]
            zl = min(zl, z)
            if z > 0.0:
                u0, u1 = min(u0, x / z), max(u1, x / z)
                v0, v1 = min(v0, y / z), max(v1, y / z)
        bit = np.uint64(1) << np.uint64(l % 64)
        if zl <= 1e-6:
            zmin[l] = -np.inf
            cu0, cu1, cv0, cv1 = 0, T - 1, 0, T - 1
        else:
            zmin[l] = zl * (1.0 - 1e-9) - 1e-12
            du, dv = 1e-9 * (1.0 + u1 - u0), 1e-9 * (1.0 + v1 - v0)
            # clipped into the span at both ends: a rectangle past an edge keeps that edge's tile, where the targets
            # past it fall
            cu0 = int(min(T - 1.0, max(0.0, np.floor((u0 - du - lo_u) * scale_u - 1e-6))))
            cu1 = int(min(T - 1.0, max(0.0, np.floor((u1 + du - lo_u) * scale_u + 1e-6))))
            cv0 = int(min(T - 1.0, max(0.0, np.floor((v0 - dv - lo_v) * scale_v - 1e-6))))
            cv1 = int(min(T - 1.0, max(0.0, np.floor((v1 + dv - lo_v) * scale_v + 1e-6))))
        for t in range(cu0, cu1 + 1):
            cols[l // 64, t] |= bit
        for t in range(cv0, cv1 + 1):
            rows[l // 64, t] |= bit
    return xc, (cols, rows, zmin, lo_u, lo_v, scale_u, scale_v)


@njit(cache=True, parallel=True, error_model="numpy")
def classify(points, cam_o, cam_R, tan_h, tan_v, near, far, epsilon, box_c, box_R, half):
    """Eq. 6 up to the triangles, for every (camera, state, point): (C, S, P) int8 codes (module constants).

    points : (S, P, 3) world targets at each state; cam_o : (C, 3) camera centres, cam_R : (C, 3, 3) camera axes as
    columns (OpenCV, +z forward); tan_h, tan_v : tangents of the half fields of view; near, far, epsilon : metres;
    box_c : (S, L, 3), box_R : (S, L, 3, 3), half : (L, 3): the solid boxes at each state.
    """
    S, P = points.shape[0], points.shape[1]
    C = cam_o.shape[0]
    out = np.zeros((C, S, P), dtype=np.int8)
    for row in prange(C * S):
        c = row // S
        s = row - c * S
        o = cam_o[c]
        xc, view = _boxes_from(o, cam_R[c], box_c[s], box_R[s], half, tan_h, tan_v)
        last = -1
        bc, bR = box_c[s], box_R[s]
        o0, o1, o2 = o[0], o[1], o[2]
        for p in range(P):
            w0, w1, w2 = points[s, p, 0], points[s, p, 1], points[s, p, 2]
            v0, v1, v2 = w0 - o0, w1 - o1, w2 - o2
            x = v0 * cam_R[c, 0, 0] + v1 * cam_R[c, 1, 0] + v2 * cam_R[c, 2, 0]
            y = v0 * cam_R[c, 0, 1] + v1 * cam_R[c, 1, 1] + v2 * cam_R[c, 2, 1]
            z = v0 * cam_R[c, 0, 2] + v1 * cam_R[c, 1, 2] + v2 * cam_R[c, 2, 2]
            if not (z >= near - _VIEW_EPS and z <= far + _VIEW_EPS and abs(x) <= z * tan_h + _VIEW_EPS
                    and abs(y) <= z * tan_v + _VIEW_EPS):
                continue
            length = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if length <= epsilon:
                out[c, s, p] = CLEAR
                continue
            hit = _meets_boxes(xc, view, x / z, y / z, z, w0, w1, w2, bc, bR, half, 1.0 - epsilon / length,
                               last)
            if hit >= 0:
                last = hit
                out[c, s, p] = BOX_HIDDEN
            else:
                out[c, s, p] = TO_CAST
    return out


def arr(a, dtype=np.float64) -> np.ndarray:
    """An array as the kernels take it: C-contiguous, writeable, of ``dtype`` (a copy only where needed), so each
    kernel compiles to one cached specialisation (numba types a readonly or strided array apart)."""
    return np.require(a, dtype=dtype, requirements=["C", "W"])


def row_starts(flat: np.ndarray, C: int, S: int, P: int) -> np.ndarray:
    """Where each (camera, state) row of a (C, S, P) array starts in the sorted flat indices ``flat``: (C S + 1,)
    int64, row c S + s holding flat[starts[c S + s]:starts[c S + s + 1]]. The kernels below walk rows so they never
    divide a flat index (64-bit division costs more than the rest of a ray)."""
    return np.searchsorted(flat, np.arange(C * S + 1, dtype=np.int64) * P)


@njit(cache=True, inline="always", error_model="numpy")
def _segment(T, o, targets, s, p, epsilon):
    """The segment from the world point o to target p of state s, in the frame T : (4, 4) world -> that frame
    moves o into, shortened by epsilon (it is longer than epsilon): (origin x, y, z, direction x, y, z).
    targets : (S, P, 3) in that frame, or (1, P, 3) the same at every state."""
    e0 = T[0, 0] * o[0] + T[0, 1] * o[1] + T[0, 2] * o[2] + T[0, 3]
    e1 = T[1, 0] * o[0] + T[1, 1] * o[1] + T[1, 2] * o[2] + T[1, 3]
    e2 = T[2, 0] * o[0] + T[2, 1] * o[1] + T[2, 2] * o[2] + T[2, 3]
    q = s if targets.shape[0] > 1 else 0
    d0, d1, d2 = targets[q, p, 0] - e0, targets[q, p, 1] - e1, targets[q, p, 2] - e2
    k = 1.0 - epsilon / np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return e0, e1, e2, d0 * k, d1 * k, d2 * k


@njit(cache=True, parallel=True, error_model="numpy")
def enters_box(flat, starts, S, P, frames, targets, cam_o, epsilon, lo, hi):
    """Whether each segment ``flat`` (sorted indices into a (C, S, P) array, rows at ``starts``), shortened by
    epsilon and moved into the frame of ``frames``, enters the box [lo, hi] of that frame: (n,) bool. The
    element's mesh lies in its bounding box, so a segment that stays out of it cannot meet the mesh.

    frames : (S, 4, 4) world -> the box's frame at each state; targets : (S, P, 3) or (1, P, 3) the targets in that
    frame; cam_o : (C, 3) world camera centres; lo, hi : (3,) the box's corners, metres.
    """
    out = np.empty(flat.shape[0], dtype=np.bool_)
    c0, c1, c2 = (lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0
    h0, h1, h2 = (hi[0] - lo[0]) / 2.0, (hi[1] - lo[1]) / 2.0, (hi[2] - lo[2]) / 2.0
    for row in prange(starts.shape[0] - 1):
        c = row // S
        s = row - c * S
        for r in range(starts[row], starts[row + 1]):
            e0, e1, e2, d0, d1, d2 = _segment(frames[s], cam_o[c], targets, s, flat[r] - row * P, epsilon)
            near, far = _slab_axis(e0 - c0, d0, h0, 0.0, np.inf)
            near, far = _slab_axis(e1 - c1, d1, h1, near, far)
            near, far = _slab_axis(e2 - c2, d2, h2, near, far)
            out[r] = near <= far and near <= 1.0
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def segment_rays(flat, starts, S, P, frames, targets, cam_o, epsilon, offset):
    """The segments ``flat`` (sorted indices into a (C, S, P) array, rows at ``starts``, each longer than epsilon)
    as Open3D rays shortened by epsilon in the frame of ``frames``: (n, 6) float32 rows [origin - offset,
    direction], t = 1 epsilon before the target.

    frames : (S, 4, 4) world -> the scene's frame at each state (the element's inverse pose; identity for the
    world); targets : (S, P, 3) or (1, P, 3) the targets in that frame; cam_o : (C, 3) world camera centres;
    offset : (3,) the scene's centre.
    """
    out = np.empty((flat.shape[0], 6), dtype=np.float32)
    for row in prange(starts.shape[0] - 1):
        c = row // S
        s = row - c * S
        for r in range(starts[row], starts[row + 1]):
            e0, e1, e2, d0, d1, d2 = _segment(frames[s], cam_o[c], targets, s, flat[r] - row * P, epsilon)
            out[r, 0], out[r, 1], out[r, 2] = e0 - offset[0], e1 - offset[1], e2 - offset[2]
            out[r, 3], out[r, 4], out[r, 5] = d0, d1, d2
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def fan_occluded(cam_o, cam_R, points, active, limit, box_c, box_R, half):
    """Whether some box of its state meets the segment from camera c to point p of state s at some t in
    [0, limit[s, c, p]] (t = 1 at the point): (S, C, P) bool, False where not ``active``.

    cam_o : (C, 3) world camera centres, cam_R : (C, 3, 3) camera axes as columns (any frame with +z forward
    serves; it only orders the cull); points : (S, P, 3) world targets; active : (S, C, P) bool; limit :
    (S, C, P) float; box_c : (S, L, 3), box_R : (S, L, 3, 3) axes as columns, half : (L, 3) half sides, metres.
    """
    S, C, P = active.shape
    out = np.zeros((S, C, P), dtype=np.bool_)
    for row in prange(S * C):
        s = row // C
        c = row - s * C
        xc, view = _boxes_from(cam_o[c], cam_R[c], box_c[s], box_R[s], half, 1.0, 1.0)
        last = -1
        for p in range(P):
            if active[s, c, p]:
                w0, w1, w2 = points[s, p, 0], points[s, p, 1], points[s, p, 2]
                q0, q1, q2 = w0 - cam_o[c, 0], w1 - cam_o[c, 1], w2 - cam_o[c, 2]
                z = q0 * cam_R[c, 0, 2] + q1 * cam_R[c, 1, 2] + q2 * cam_R[c, 2, 2]
                zs = z if z > 0.0 else 1.0
                u = (q0 * cam_R[c, 0, 0] + q1 * cam_R[c, 1, 0] + q2 * cam_R[c, 2, 0]) / zs
                v = (q0 * cam_R[c, 0, 1] + q1 * cam_R[c, 1, 1] + q2 * cam_R[c, 2, 1]) / zs
                hit = _meets_boxes(xc, view, u, v, z, w0, w1, w2, box_c[s], box_R[s], half, limit[s, c, p], last)
                if hit >= 0:
                    last = hit
                    out[s, c, p] = True
    return out


def warm() -> None:
    """Compile every kernel once, on tiny inputs of the types the mesh model passes (C-contiguous float64 arrays,
    int64 indices, Python floats), so the cache beside this module holds them (``make setup`` calls it; a run
    that finds the cache skips the compile)."""
    S, P, C, L = 2, 4, 2, 3
    rng = np.random.default_rng(0)
    points = rng.random((S, P, 3)) + np.array([0.0, 0.0, 2.0])
    cam_o = np.zeros((C, 3))
    cam_R = np.ascontiguousarray(np.broadcast_to(np.eye(3), (C, 3, 3)))
    box_c = rng.random((S, L, 3)) + np.array([0.0, 0.0, 1.0])
    box_R = np.ascontiguousarray(np.broadcast_to(np.eye(3), (S, L, 3, 3)))
    half = np.full((L, 3), 0.1)
    code = classify(points, cam_o, cam_R, 1.0, 1.0, 0.1, 10.0, 0.05, box_c, box_R, half)
    flat = np.flatnonzero(code >= 0)
    starts = row_starts(flat, C, S, P)
    local = rng.random((P, 3))
    inverse = np.ascontiguousarray(np.broadcast_to(np.eye(4), (S, 4, 4)))
    enters_box(flat, starts, S, P, inverse, local[None], cam_o, 0.05, np.zeros(3), np.ones(3))
    segment_rays(flat, starts, S, P, inverse, local[None], cam_o, 0.05, np.zeros(3))
    segment_rays(flat, starts, S, P, inverse, points, cam_o, 0.05, np.zeros(3))
    fan_occluded(cam_o[:1], cam_R[:1], points, np.ones((S, 1, P), dtype=bool), np.ones((S, 1, P)), box_c, box_R, half)
