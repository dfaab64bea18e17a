"""Which sight lines a shape blocks: segments against capsules, oriented boxes and point clouds, vectorised.

The question of Eq. 6 for a shape that is not in the BIM (a worker, a pallet, what
a sensor saw): does the segment from a camera centre ``a`` to a target point
``b`` pass through it? Each test takes the segments as two (n, 3) arrays and
returns (n,) bool. A segment that only ends inside a shape counts as blocked
(the target point inside a worker is not seen), one that grazes a surface
within ``TOL`` does not.

- capsule: the points within ``radius`` of an axis segment (a standing person is
  a vertical capsule from the floor to their height less the radius);
- box: an oriented box (center, rotation with the box axes as columns, full
  extent), the slab test in the box's frame;
- cloud: points, each a ball of ``radius`` (what a depth sensor saw of a shape,
  inflated by the sensor's spacing).
"""

from __future__ import annotations

import numpy as np

from viewsel.geometry.transforms import TOL

CLOUD_CHUNK = 1 << 22
"""Segment-point pairs per block of the cloud test (memory stays at a few hundred MB)."""


def _as_segments(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    a, b = np.broadcast_arrays(a, b)
    return a, b


def segment_segment_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(n,) shortest distance between segments a_i b_i and p q (points (3,), or (n, 3): a segment of its own for
    each); either may be a point. The closest pair is found in closed form and clamped to both segments (Ericson,
    Real-Time Collision Detection, 5.1.9)."""
    a, b = _as_segments(a, b)
    n = len(a)
    p = np.broadcast_to(np.asarray(p, dtype=np.float64), (n, 3))
    q = np.broadcast_to(np.asarray(q, dtype=np.float64), (n, 3))
    d1 = b - a
    d2 = q - p
    r = a - p
    aa = np.einsum("ij,ij->i", d1, d1)
    ee = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", r, d2)
    c = np.einsum("ij,ij->i", d1, r)
    bb = np.einsum("ij,ij->i", d1, d2)
    s = np.zeros(n)
    t = np.zeros(n)
    point2 = ee <= TOL**2                       # the second segment is a point
    ok = point2 & (aa > TOL**2)
    s[ok] = np.clip(-c[ok] / aa[ok], 0.0, 1.0)
    seg = ~point2
    denom = aa * ee - bb * bb
    line = seg & (denom > TOL * np.maximum(aa * ee, TOL))
    s[line] = np.clip((bb[line] * f[line] - c[line] * ee[line]) / denom[line], 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = np.where(seg, (bb * s + f) / np.where(seg, ee, 1.0), 0.0)
    fix = seg & ((tt < 0.0) | (tt > 1.0)) & (aa > TOL**2)
    t = np.where(seg, np.clip(tt, 0.0, 1.0), t)
    s[fix] = np.clip((t[fix] * bb[fix] - c[fix]) / aa[fix], 0.0, 1.0)
    closest_a = a + s[:, None] * d1
    closest_p = p + t[:, None] * d2
    return np.linalg.norm(closest_a - closest_p, axis=1)


def capsule_blocks(a: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: segment a_i b_i passes within ``radius`` of the capsule's axis p q (less ``TOL``); p, q (3,) or
    (n, 3), one capsule per segment."""
    return segment_segment_distance(a, b, p, q) < float(radius) - TOL


def box_blocks(a: np.ndarray, b: np.ndarray, center: np.ndarray, rotation: np.ndarray,
               extent: np.ndarray) -> np.ndarray:
    """(n,) bool: segment a_i b_i meets the oriented box (center (3,), rotation (3, 3) with the box axes as
    columns, extent (3,) full side lengths) in more than a touch: the slab test in the box's frame, each slab
    shrunk by ``TOL``."""
    a, b = _as_segments(a, b)
    R = np.asarray(rotation, dtype=np.float64)
    half = 0.5 * np.asarray(extent, dtype=np.float64) - TOL
    la = (a - center) @ R           # the segment in the box's frame
    d = (b - a) @ R
    t0 = np.zeros(len(a))
    t1 = np.ones(len(a))
    for k in range(3):
        dk, ak = d[:, k], la[:, k]
        flat = np.abs(dk) <= TOL
        outside = flat & (np.abs(ak) >= half[k])
        with np.errstate(divide="ignore", invalid="ignore"):
            e0 = (-half[k] - ak) / dk
            e1 = (half[k] - ak) / dk
        lo = np.where(flat, -np.inf, np.minimum(e0, e1))
        hi = np.where(flat, np.inf, np.maximum(e0, e1))
        t0 = np.maximum(t0, lo)
        t1 = np.minimum(t1, hi)
        t1[outside] = -np.inf
    return t0 < t1


def cloud_blocks(a: np.ndarray, b: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: some point of the cloud (m, 3) lies within ``radius`` of segment a_i b_i (less ``TOL``).

    Points outside the segments' bounding box grown by ``radius`` cannot block and are dropped first; the rest
    are tested in blocks of ``CLOUD_CHUNK`` segment-point pairs."""
    a, b = _as_segments(a, b)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(a), dtype=bool)
    if not len(pts) or not len(a):
        return out
    r = float(radius) - TOL
    lo = np.minimum(a, b).min(axis=0) - r
    hi = np.maximum(a, b).max(axis=0) + r
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    if not len(pts):
        return out
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), TOL**2)
    step = max(1, CLOUD_CHUNK // len(pts))
    for i in range(0, len(a), step):
        ai, di, ddi = a[i:i + step], d[i:i + step], dd[i:i + step]
        rel = pts[None, :, :] - ai[:, None, :]                          # (s, m, 3)
        t = np.clip(np.einsum("smk,sk->sm", rel, di) / ddi[:, None], 0.0, 1.0)
        gap = rel - t[:, :, None] * di[:, None, :]
        out[i:i + step] = (np.einsum("smk,smk->sm", gap, gap) < r * r).any(axis=1)
    return out
