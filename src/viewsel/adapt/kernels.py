"""Compiled kernels for what an intrusion hides: the tests of ``geometry.occluders``, one pass over the pairs.

``mark_hidden`` takes the (camera, state, group) pairs worth asking about and,
for each, first the quick test (the segment from the camera to the group's
centre against the shape grown by the group's reach), then every point of the
group: the segment to it shortened by epsilon (``meshcast.segment_rays``' rule:
no longer than epsilon, nothing hides it) against the shape. The arithmetic is
that of ``occluders.capsule_blocks``, ``box_blocks`` and ``cloud_blocks``, with
their ``TOL`` (tests/test_adapt_kernels.py checks they agree).

The shape of each state is one row of ``shape`` (S, 15):

- capsule (``CAPSULE``): axis p (0:3), q (3:6), radius (6);
- box (``BOX``): centre (0:3), rotation row-major (3:12), half extent (12:15);
- cloud (``CLOUD``): its points in ``cloud`` (n, 3), each a ball of radius ``shape[s, 6]``; ``shape[s, 7:10]``
  and ``[10:13]`` the cloud's bounding box.

They compile on first use and are cached beside this file (numba's ``cache=True``); ``warm`` compiles them at
set-up, as ``visibility.fancast.warm`` does its own.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from viewsel.geometry.transforms import TOL

numba.config.THREADING_LAYER = "workqueue"

CAPSULE, BOX, CLOUD = 0, 1, 2


@njit(cache=True, inline="always")
def _seg_seg2(ax, ay, az, bx, by, bz, p, q):
    """Squared shortest distance between segments a b and p q (Ericson 5.1.9, as ``occluders``)."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    d2x, d2y, d2z = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    rx, ry, rz = ax - p[0], ay - p[1], az - p[2]
    aa = d1x * d1x + d1y * d1y + d1z * d1z
    ee = d2x * d2x + d2y * d2y + d2z * d2z
    f = rx * d2x + ry * d2y + rz * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    bb = d1x * d2x + d1y * d2y + d1z * d2z
    s = 0.0
    t = 0.0
    if ee <= TOL * TOL:
        if aa > TOL * TOL:
            s = min(max(-c / aa, 0.0), 1.0)
    else:
        denom = aa * ee - bb * bb
        if denom > TOL * max(aa * ee, TOL):
            s = min(max((bb * f - c * ee) / denom, 0.0), 1.0)
        tt = (bb * s + f) / ee
        t = min(max(tt, 0.0), 1.0)
        if (tt < 0.0 or tt > 1.0) and aa > TOL * TOL:
            s = min(max((t * bb - c) / aa, 0.0), 1.0)
    gx = ax + s * d1x - (p[0] + t * d2x)
    gy = ay + s * d1y - (p[1] + t * d2y)
    gz = az + s * d1z - (p[2] + t * d2z)
    return gx * gx + gy * gy + gz * gz


@njit(cache=True, inline="always")
def _box_hit(ax, ay, az, bx, by, bz, row, grow):
    """Segment a b meets the box of ``row`` (half extent grown by ``grow``, less TOL) in more than a touch."""
    t0 = 0.0
    t1 = 1.0
    for k in range(3):
        # the segment in the box's frame: the rotation's column k
        rk0, rk1, rk2 = row[3 + k], row[6 + k], row[9 + k]
        la = (ax - row[0]) * rk0 + (ay - row[1]) * rk1 + (az - row[2]) * rk2
        dk = (bx - ax) * rk0 + (by - ay) * rk1 + (bz - az) * rk2
        h = row[12 + k] + grow - TOL
        if abs(dk) <= TOL:
            if abs(la) >= h:
                return False
            continue
        e0 = (-h - la) / dk
        e1 = (h - la) / dk
        lo = min(e0, e1)
        hi = max(e0, e1)
        t0 = max(t0, lo)
        t1 = min(t1, hi)
    return t0 < t1


@njit(cache=True, inline="always")
def _cloud_hit(ax, ay, az, bx, by, bz, cloud, radius):
    r = radius - TOL
    lox, loy, loz = min(ax, bx) - r, min(ay, by) - r, min(az, bz) - r
    hix, hiy, hiz = max(ax, bx) + r, max(ay, by) + r, max(az, bz) + r
    dx, dy, dz = bx - ax, by - ay, bz - az
    dd = max(dx * dx + dy * dy + dz * dz, TOL * TOL)
    for i in range(cloud.shape[0]):
        px, py, pz = cloud[i, 0], cloud[i, 1], cloud[i, 2]
        if px < lox or px > hix or py < loy or py > hiy or pz < loz or pz > hiz:
            continue
        rx, ry, rz = px - ax, py - ay, pz - az
        t = min(max((rx * dx + ry * dy + rz * dz) / dd, 0.0), 1.0)
        gx, gy, gz = rx - t * dx, ry - t * dy, rz - t * dz
        if gx * gx + gy * gy + gz * gz < r * r:
            return True
    return False


@njit(cache=True, inline="always")
def _blocks(kind, ax, ay, az, bx, by, bz, row, cloud, grow):
    if kind == CAPSULE:
        r = row[6] + grow - TOL
        return _seg_seg2(ax, ay, az, bx, by, bz, row[0:3], row[3:6]) < r * r
    if kind == BOX:
        return _box_hit(ax, ay, az, bx, by, bz, row, grow)
    # a cloud: first its bounding box grown by the radius and the reach, then the points
    g = row[6] + grow
    if max(ax, bx) < row[7] - g or min(ax, bx) > row[10] + g or max(ay, by) < row[8] - g or \
            min(ay, by) > row[11] + g or max(az, bz) < row[9] - g or min(az, bz) > row[12] + g:
        return False
    if grow > 0.0:
        return _cloud_hit(ax, ay, az, bx, by, bz, cloud, row[6] + grow)
    return _cloud_hit(ax, ay, az, bx, by, bz, cloud, row[6])


@njit(cache=True, parallel=True)
def mark_hidden(origins, targets, centre, reach, pc, ps, pg, kind, shape, cloud, epsilon, out, out_s):
    """For the pairs (pc, ps, pg) (camera, state row, group): set ``out[c, out_s[s], g, k]`` where the shape
    hides target k of the group from the camera (nothing is cleared, so several shapes OR into one ``out``).
    origins (C, 3); targets (S, G, Q, 3); centre (S, G, 3) and reach (S, G) each group's ball; shape (S, 15) as
    the module says; cloud (n, 3); out (C, S', G, Q) bool; out_s (S,) the state rows' places in ``out``."""
    n = pc.shape[0]
    Q = targets.shape[2]
    for j in prange(n):
        c, s, g = pc[j], ps[j], pg[j]
        ax, ay, az = origins[c, 0], origins[c, 1], origins[c, 2]
        row = shape[s]
        if not _blocks(kind, ax, ay, az, centre[s, g, 0], centre[s, g, 1], centre[s, g, 2], row, cloud,
                       reach[s, g] + 1e-9):
            continue
        for k in range(Q):
            dx = targets[s, g, k, 0] - ax
            dy = targets[s, g, k, 1] - ay
            dz = targets[s, g, k, 2] - az
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            if length <= epsilon:
                continue
            f = 1.0 - epsilon / length
            if _blocks(kind, ax, ay, az, ax + f * dx, ay + f * dy, az + f * dz, row, cloud, 0.0):
                out[c, out_s[s], g, k] = True


def hidden_pairs(origins, targets, centre, reach, pc, ps, pg, kind, shape, cloud, epsilon):
    """(n, Q) bool for the pairs (pc, ps, pg): which of the group's Q targets the shape hides from the camera
    (``mark_hidden`` with each pair made its own camera, state and group)."""
    n, Q = len(pc), targets.shape[2]
    rows = np.arange(n, dtype=np.int64)
    out = np.zeros((n, 1, 1, Q), dtype=np.bool_)
    mark_hidden(np.ascontiguousarray(origins[pc]), np.ascontiguousarray(targets[ps, pg][:, None]),
                np.ascontiguousarray(centre[ps, pg][:, None]), np.ascontiguousarray(reach[ps, pg][:, None]), rows,
                rows, np.zeros(n, dtype=np.int64), kind, np.ascontiguousarray(shape[ps]), cloud, epsilon, out,
                np.zeros(n, dtype=np.int64))
    return out[:, 0, 0]


def warm() -> None:
    """Compile every kernel once on tiny inputs of the types ``adapt.masks`` passes."""
    origins = np.zeros((1, 3))
    targets = np.ones((1, 1, 2, 3))
    centre = np.ones((1, 1, 3))
    reach = np.zeros((1, 1))
    idx = np.zeros(1, dtype=np.int64)
    shape = np.zeros((1, 15))
    shape[0, 6] = 0.1
    for kind in (CAPSULE, BOX, CLOUD):
        mark_hidden(origins, targets, centre, reach, idx, idx, idx, kind, shape, np.zeros((1, 3)), 0.05,
                    np.zeros((1, 1, 1, 2), dtype=np.bool_), idx)
