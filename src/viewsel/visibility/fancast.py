"""Compiled kernels for the fans of segments Eq. 6 casts under ``visibility.model: mesh``: camera centres to the
target points, state after state, against the construction robot's solid link boxes.

numpy spent most of the mesh model's time here (gathering ray-box pairs, then the slab test on them); these
numba kernels run the same exact float64 slab test (``meshcast.slab_interval``'s arithmetic, a zero direction
component included) in one pass over every (camera, state, point), on all cores, with no pair arrays:

- ``classify``: the view test (``transforms.in_view``'s frustum), the segments no longer than epsilon (visible
  whatever they meet), the segments a box meets more than epsilon before the point (hidden), and of the rest the
  bounding-box tests that say which triangle scenes could hide them: the held element's (the segment enters its
  mesh's box in its own frame) and the static one's (it meets the box of a static part); a segment with neither
  is visible without a cast;
- ``segment_rays``: the segments left as Open3D rays in the element's own frame or in the world, each shortened
  by epsilon so an any-hit query on t in [0, 1] answers Eq. 6;
- ``pairs_occluded``: still box sets against the segments each camera sees (the other supervising robots standing
  at their viewpoints, ``visibility.occluding_robots``), many (camera, robot) pairs in one pass.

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

OUT_OF_VIEW, CLEAR, HIDDEN, TO_ELEMENT, TO_STATIC = 0, 1, 2, 4, 8
"""``classify``'s codes per (camera, state, point): not in view; in view and nothing can hide it (no longer than
epsilon, or meeting no box and entering neither the element's nor any static part's bounding box: visible);
in view and hidden (by a box, in ``classify``); and the flags of a segment left for the element's scene and for
the static scene (either or both, 4 | 8)."""

_VIEW_EPS = 1e-12
"""The frustum test's slack, as ``transforms.in_view`` has it."""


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
def _tile(view, u, v, z):
    """The tile (column, row) of a view (``_boxes_from``) that holds the image point (u, v) at depth z, or (-1, -1)
    where z <= 0 (not in front of the camera: every box is a candidate). Points past the span fall into the edge
    tiles (clipped as floats: u may be huge)."""
    if z <= 0.0:
        return -1, -1
    cols, rows, zmin, lo_u, lo_v, scale_u, scale_v = view
    T = cols.shape[1]
    return int(min(T - 1.0, max(0.0, (u - lo_u) * scale_u))), int(min(T - 1.0, max(0.0, (v - lo_v) * scale_v)))


@njit(cache=True, inline="always", error_model="numpy")
def _meets_boxes(xc, view, tu, tv, z, w0, w1, w2, bc, bR, half, limit, last):
    """The first box found to meet the segment from the camera to w at some t in [0, limit] (t = 1 at w), or -1.

    xc, view : the camera's view of the boxes (``_boxes_from``); tu, tv : w's tile in it (``_tile``), z : w's
    depth; (w0, w1, w2) : the world target; bc : (L, 3) centres, bR : (L, 3, 3) axes as columns, half : (L, 3)
    half sides, metres; last : the box that hid the previous target (tried first), or -1.
    A box is slab-tested only where it covers the tile of the target's image and reaches the segment's depth (every
    box where the target is not in front of the camera, z <= 0).
    """
    if last >= 0 and _slab(xc, w0, w1, w2, bc, bR, half, last, limit):
        return last
    cols, rows, zmin = view[0], view[1], view[2]
    reach = z * limit
    for word in range(cols.shape[0]):
        m = cols[word, tu] & rows[word, tv] if tu >= 0 else np.uint64(0xFFFFFFFFFFFFFFFF)
        l = word * 64
        while m != np.uint64(0) and l < bc.shape[0]:
            if m & np.uint64(1) and l != last and (z <= 0.0 or reach >= zmin[l]) and \
                    _slab(xc, w0, w1, w2, bc, bR, half, l, limit):
                return l
            m = m >> np.uint64(1)
            l += 1
    return -1


@njit(cache=True, inline="always", error_model="numpy")
def _slab3(x0, x1, x2, d0, d1, d2, h0, h1, h2):
    """The slab test: whether the segment x + t d, t in [0, 1], meets the box |y| <= h (x relative to the box's
    centre, in its axes; h its half sides)."""
    near, far = _slab_axis(x0, d0, h0, 0.0, 1.0)
    near, far = _slab_axis(x1, d1, h1, near, far)
    near, far = _slab_axis(x2, d2, h2, near, far)
    return near <= far


@njit(cache=True, inline="always", error_model="numpy")
def _aabb(x0, x1, x2, d0, d1, d2, h0, h1, h2):
    """``_slab3`` after the bounds of the segment against the box (most static boxes lie apart from a segment:
    six comparisons, no division)."""
    if min(x0, x0 + d0) > h0 or max(x0, x0 + d0) < -h0 or min(x1, x1 + d1) > h1 or \
            max(x1, x1 + d1) < -h1 or min(x2, x2 + d2) > h2 or max(x2, x2 + d2) < -h2:
        return False
    return _slab3(x0, x1, x2, d0, d1, d2, h0, h1, h2)


@njit(cache=True, inline="always", error_model="numpy")
def _meets_aabbs(xo, view, tu, tv, z, d0, d1, d2, half, last):
    """The first axis-aligned box found to meet the segment from the camera along (d0, d1, d2) at some t in
    [0, 1], or -1: ``_meets_boxes`` for boxes without rotation, the segment already scaled to its limit.

    xo : (M, 3) the camera's position relative to each box's centre; view : (cols, rows, zmin) of the boxes'
    ``_boxes_from`` view;
    tu, tv : the target's tile in it (``_tile``), z : its depth; half : (M, 3) half sides, metres; last : the box
    found for the previous target (tried first), or -1.
    """
    if last >= 0 and _aabb(xo[last, 0], xo[last, 1], xo[last, 2], d0, d1, d2, half[last, 0], half[last, 1],
                           half[last, 2]):
        return last
    cols, rows, zmin = view[0], view[1], view[2]
    for word in range(cols.shape[0]):
        m = cols[word, tu] & rows[word, tv] if tu >= 0 else np.uint64(0xFFFFFFFFFFFFFFFF)
        l = word * 64
        while m != np.uint64(0) and l < xo.shape[0]:
            if m & np.uint64(1) and l != last and (z <= 0.0 or z >= zmin[l]) and \
                    _aabb(xo[l, 0], xo[l, 1], xo[l, 2], d0, d1, d2, half[l, 0], half[l, 1], half[l, 2]):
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
def classify(points, cam_o, cam_R, tan_h, tan_v, near, far, epsilon, box_c, box_R, half, to_element, local,
             element_lo, element_hi, use_element, static_c, static_R, static_half):
    """Eq. 6 up to the triangles, for every (camera, state, point): (C, S, P) int8 codes (module constants).

    points : (S, P, 3) world targets at each state; cam_o : (C, 3) camera centres, cam_R : (C, 3, 3) camera axes as
    columns (OpenCV, +z forward); tan_h, tan_v : tangents of the half fields of view; near, far, epsilon : metres;
    box_c : (S, L, 3), box_R : (S, L, 3, 3), half : (L, 3): the solid boxes at each state;
    to_element : (S, 4, 4) world -> the held element's frame at each state, local : (P, 3) the targets in that
    frame, element_lo, element_hi : (3,) the element mesh's bounding box there (tested only if use_element);
    static_c : (M, 3), static_R : (M, 3, 3), static_half : (M, 3): boxes that hold every static triangle (the
    static parts' bounding boxes), metres.
    A segment in view that no box meets is flagged TO_ELEMENT where, shortened by epsilon, it enters the element's
    box, and TO_STATIC where it meets a static part's box; with neither it is CLEAR.
    """
    S, P = points.shape[0], points.shape[1]
    C = cam_o.shape[0]
    M = static_c.shape[0]
    out = np.zeros((C, S, P), dtype=np.int8)
    # the static boxes as each camera sees them, the same at every state
    Ws = max(1, (M + 63) // 64)
    xs = np.empty((C, M, 3))
    cols_s = np.empty((C, Ws, TILES), dtype=np.uint64)
    rows_s = np.empty((C, Ws, TILES), dtype=np.uint64)
    zmin_s = np.empty((C, M))
    for c in prange(C):
        xc, view = _boxes_from(cam_o[c], cam_R[c], static_c, static_R, static_half, tan_h, tan_v)
        xs[c], cols_s[c], rows_s[c], zmin_s[c] = xc, view[0], view[1], view[2]
    ec, eh = (element_lo + element_hi) / 2.0, (element_hi - element_lo) / 2.0  # the element's box: centre, half
    for row in prange(C * S):
        c = row // S
        s = row - c * S
        o = cam_o[c]
        xc, view = _boxes_from(o, cam_R[c], box_c[s], box_R[s], half, tan_h, tan_v)
        static_view = (cols_s[c], rows_s[c], zmin_s[c])
        last, last_s = -1, -1
        bc, bR = box_c[s], box_R[s]
        o0, o1, o2 = o[0], o[1], o[2]
        T = to_element[s]  # the camera relative to the element's box, in the element's frame
        e0 = T[0, 0] * o0 + T[0, 1] * o1 + T[0, 2] * o2 + T[0, 3] - ec[0]
        e1 = T[1, 0] * o0 + T[1, 1] * o1 + T[1, 2] * o2 + T[1, 3] - ec[1]
        e2 = T[2, 0] * o0 + T[2, 1] * o1 + T[2, 2] * o2 + T[2, 3] - ec[2]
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
            limit = 1.0 - epsilon / length
            tu, tv = _tile(view, x / z, y / z, z)  # the robot's and the static views share their tiles
            hit = _meets_boxes(xc, view, tu, tv, z, w0, w1, w2, bc, bR, half, limit, last)
            if hit >= 0:
                last = hit
                out[c, s, p] = HIDDEN
                continue
            code = 0
            # the shortened segment in the element's frame (as long as in the world), t in [0, 1]
            if use_element and _slab3(e0, e1, e2, (local[p, 0] - ec[0] - e0) * limit,
                                      (local[p, 1] - ec[1] - e1) * limit, (local[p, 2] - ec[2] - e2) * limit,
                                      eh[0], eh[1], eh[2]):
                code |= TO_ELEMENT
            hit = _meets_aabbs(xs[c], static_view, tu, tv, z, v0 * limit, v1 * limit, v2 * limit, static_half, last_s)
            if hit >= 0:
                last_s = hit
                code |= TO_STATIC
            out[c, s, p] = code if code else CLEAR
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
def pairs_occluded(cam_o, cam_R, points, visible, epsilon, pair_cam, pair_boxes, box_start, box_c, box_R, half):
    """Whether a still box set hides each point a camera sees: (Q, K, P) bool, pair q being camera pair_cam[q]
    against box set pair_boxes[q] (boxes box_start[b] .. box_start[b + 1] - 1), True where some box of the set
    meets the segment from the camera to point p of state k more than epsilon before the point.

    cam_o : (C, 3) world camera centres, cam_R : (C, 3, 3) camera axes as columns (they only order the cull);
    points : (K, P, 3) world targets; visible : (C, K, P) bool, only these points are tested (a segment no longer
    than epsilon never is); epsilon : metres; box_c : (B, 3), box_R : (B, 3, 3) axes as columns, half : (B, 3)
    half sides, metres, every set's boxes one after the other.
    """
    K, P = points.shape[0], points.shape[1]
    Q = pair_cam.shape[0]
    out = np.zeros((Q, K, P), dtype=np.bool_)
    for row in prange(Q * K):
        q = row // K
        k = row - q * K
        c, b = pair_cam[q], pair_boxes[q]
        b0, b1 = box_start[b], box_start[b + 1]
        if b1 == b0:
            continue
        bc, bR, hf = box_c[b0:b1], box_R[b0:b1], half[b0:b1]
        xc, view = _boxes_from(cam_o[c], cam_R[c], bc, bR, hf, 1.0, 1.0)
        last = -1
        for p in range(P):
            if not visible[c, k, p]:
                continue
            w0, w1, w2 = points[k, p, 0], points[k, p, 1], points[k, p, 2]
            q0, q1, q2 = w0 - cam_o[c, 0], w1 - cam_o[c, 1], w2 - cam_o[c, 2]
            length = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
            if length <= epsilon:
                continue
            z = q0 * cam_R[c, 0, 2] + q1 * cam_R[c, 1, 2] + q2 * cam_R[c, 2, 2]
            zs = z if z > 0.0 else 1.0
            u = (q0 * cam_R[c, 0, 0] + q1 * cam_R[c, 1, 0] + q2 * cam_R[c, 2, 0]) / zs
            v = (q0 * cam_R[c, 0, 1] + q1 * cam_R[c, 1, 1] + q2 * cam_R[c, 2, 1]) / zs
            tu, tv = _tile(view, u, v, z)
            hit = _meets_boxes(xc, view, tu, tv, z, w0, w1, w2, bc, bR, hf, 1.0 - epsilon / length, last)
            if hit >= 0:
                last = hit
                out[q, k, p] = True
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
    local = rng.random((P, 3))
    inverse = np.ascontiguousarray(np.broadcast_to(np.eye(4), (S, 4, 4)))
    static_R = np.ascontiguousarray(np.broadcast_to(np.eye(3), (L, 3, 3)))
    code = classify(points, cam_o, cam_R, 1.0, 1.0, 0.1, 10.0, 0.05, box_c, box_R, half, inverse, local,
                    np.zeros(3), np.ones(3), True, box_c[0], static_R, half)
    flat = np.flatnonzero(code >= 0)
    starts = row_starts(flat, C, S, P)
    segment_rays(flat, starts, S, P, inverse, local[None], cam_o, 0.05, np.zeros(3))
    segment_rays(flat, starts, S, P, inverse, points, cam_o, 0.05, np.zeros(3))
    pairs_occluded(cam_o, cam_R, points, np.ones((C, S, P), dtype=bool), 0.05, np.zeros(1, dtype=np.int64),
                   np.zeros(1, dtype=np.int64), np.array([0, L], dtype=np.int64), box_c[0], box_R[0], half)
