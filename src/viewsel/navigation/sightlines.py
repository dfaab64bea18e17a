"""Compiled line-of-sight tests over the 2D grid: ``grid2d.segment_free`` and ``grid2d.pull_string``'s loop.

String pulling tests a path's points against each other, a few hundred
segments per path, each cut where it crosses grid lines; numba runs the same
float64 arithmetic as the plain-Python description in ``grid2d.segment_free``
(the crossings clipped to [0, 1], sorted, repeats dropped, the cell under the
middle of each piece tested). The kernels compile on first use and are cached
beside this file (``warm`` compiles them at set-up).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit

numba.config.THREADING_LAYER = "workqueue"


@njit(cache=True)
def segment_free(free, ox, oy, cell, ax, ay, bx, by):
    """Whether every cell of ``free`` (X, Y) bool the segment a -> b (world metres) passes through is free."""
    uax, uay = (ax - ox) / cell, (ay - oy) / cell
    ubx, uby = (bx - ox) / cell, (by - oy) / cell
    dx, dy = ubx - uax, uby - uay
    n = 2
    if dx != 0.0:
        n += int(math.floor(max(uax, ubx))) - int(math.ceil(min(uax, ubx))) + 1
    if dy != 0.0:
        n += int(math.floor(max(uay, uby))) - int(math.ceil(min(uay, uby))) + 1
    ts = np.empty(max(n, 2))
    ts[0], ts[1] = 0.0, 1.0
    m = 2
    for k in range(2):
        u0, u1, d = (uax, ubx, dx) if k == 0 else (uay, uby, dy)
        if d != 0.0:
            lo, hi = min(u0, u1), max(u0, u1)
            for line in range(int(math.ceil(lo)), int(math.floor(hi)) + 1):
                ts[m] = min(max((float(line) - u0) / d, 0.0), 1.0)
                m += 1
    ts = np.sort(ts[:m])
    X, Y = free.shape
    prev = ts[0]
    for j in range(1, m):
        t = ts[j]
        if t == prev:
            continue
        mid = (prev + t) / 2.0
        i, jj = int(math.floor(uax + mid * dx)), int(math.floor(uay + mid * dy))
        if i < 0 or i >= X or jj < 0 or jj >= Y or not free[i, jj]:
            return False
        prev = t
    if prev == ts[0]:  # a point: the one piece is its own cell
        i, jj = int(math.floor(uax)), int(math.floor(uay))
        return 0 <= i < X and 0 <= jj < Y and free[i, jj]
    return True


@njit(cache=True)
def pull(free, ox, oy, cell, pts):
    """The indices ``grid2d.pull_string`` keeps of the polyline pts (m, 2)."""
    m = pts.shape[0]
    keep = np.empty(m, dtype=np.int64)
    keep[0] = 0
    n = 1
    i = 0
    while i < m - 1:
        j = i + 1
        while j + 1 < m and segment_free(free, ox, oy, cell, pts[i, 0], pts[i, 1], pts[j + 1, 0], pts[j + 1, 1]):
            j += 1
        keep[n] = j
        n += 1
        i = j
    return keep[:n]


def warm() -> None:
    """Compile both kernels on a tiny grid."""
    free = np.ones((4, 4), dtype=np.bool_)
    pull(free, 0.0, 0.0, 1.0, np.array([[0.5, 0.5], [1.5, 1.5], [3.5, 0.5]]))
