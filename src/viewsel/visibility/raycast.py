"""Ray casting over voxel grids: the first occupied voxel on a segment (the mechanism under Eq. 6).

The question every caster answers: for a segment from an origin (a camera
centre) to a target (a point on the element), which voxel is the first
occupied one that the segment passes through, counting voxels from the
origin's voxel up to and including the target's own voxel? In the segment's
parameter t (point = origin + t (target - origin)), these are the voxels whose
entry parameter is at most 1. Voxels outside the grid are free.

Occupancy is the grid's ``occupied`` plus, optionally, a set of extra voxels
(the surfaces of the robot's and the held element's OBBs at one state, Eq. 5),
so the large environment grid is never copied per state.

Casters (``make_caster(name, grid)``):

- ``open3d`` (fast, the default): the exposed faces of the occupied voxels
  (faces between an occupied and a free voxel, merged into runs along a row)
  as triangles in an Open3D ``RaycastingScene``; each quad knows its run of
  voxels, so the first triangle a ray meets, and where along the run it meets
  it, name the first occupied voxel it enters. One static scene holds
  M(E); the extra voxels of a state get their own small scene and the nearer of
  the two hits wins. Triangles are built in voxel units relative to the grid
  origin, so their corners are small integers, exact in float32.
- ``voxel``: Amanatides-Woo traversal vectorised over all rays with numpy (no
  Open3D needed; exact in float64, slower).
- ``reference``: the same traversal one ray at a time in plain Python, the
  yardstick the others are tested against.

Where a ray passes within float rounding of a voxel edge or corner, casters
may name different, equally first, voxels; nothing else may differ.

The visibility model that uses them (Eq. 5-7) is ``visibility.model``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Protocol

import numpy as np

from viewsel.geometry.ogm import Grid
from viewsel.io.errors import ViewselError
from viewsel.io.open3d_lib import import_open3d

RAYCASTERS = ("open3d", "voxel", "reference")
"""Names accepted by ``make_caster`` (and by the config key ``visibility.raycaster``)."""

_NO_HIT = -1


class VoxelCaster(Protocol):
    """What a caster offers: first hits of segments against a grid plus optional extra voxels."""

    grid: Grid

    def first_hits(self, origins: np.ndarray, targets: np.ndarray,
                   extra: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """origins, targets : (R, 3) world; extra : (n, 3) int voxel indices also occupied (outside the grid: ignored).

        returns : (hit (R,) bool, voxel (R, 3) int64, the first occupied voxel, -1 where no hit).
        """


@dataclass
class VoxelBlock:
    """Extra occupied voxels as a dense bool block: voxel (0, 0, 0) of ``block`` is grid index ``lo``.

    What ``visibility.model.StateBoxVoxels.block`` gives; every caster takes it where it takes (n, 3) indices.
    """

    block: np.ndarray
    lo: np.ndarray

    def cropped(self, grid: Grid) -> "VoxelBlock":
        """The part inside the grid (voxels outside it are free)."""
        lo = np.asarray(self.lo, dtype=np.int64)
        a = np.clip(lo, 0, grid.shape)
        b = np.clip(lo + self.block.shape, 0, grid.shape)
        b = np.maximum(a, b)
        sub = self.block[a[0] - lo[0]:b[0] - lo[0], a[1] - lo[1]:b[1] - lo[1], a[2] - lo[2]:b[2] - lo[2]]
        return VoxelBlock(sub, a)

    def indices(self) -> np.ndarray:
        """(n, 3) int64 grid indices of the occupied voxels, in lexicographic order."""
        return np.argwhere(self.block).astype(np.int64) + np.asarray(self.lo, dtype=np.int64)


def _extra_inside(grid: Grid, extra) -> np.ndarray:
    """(n, 3) int64 extra occupied voxels (given as indices or a VoxelBlock), those outside the grid dropped."""
    if extra is None:
        return np.zeros((0, 3), dtype=np.int64)
    if isinstance(extra, VoxelBlock):
        return extra.cropped(grid).indices()
    extra = np.asarray(extra, dtype=np.int64).reshape(-1, 3)
    return extra[grid.inside(extra)]


def _to_voxel_units(grid: Grid, points: np.ndarray) -> np.ndarray:
    """(n, 3) world -> (n, 3) float64 coordinates in voxel units relative to the grid origin."""
    return (np.asarray(points, dtype=np.float64).reshape(-1, 3) - grid.origin) / grid.voxel_size


def _extra_block(grid: Grid, extra) -> tuple[np.ndarray, np.ndarray]:
    """Extra voxels (indices or a VoxelBlock) inside the grid -> (bool block, (3,) int grid index of its voxel 0)."""
    if isinstance(extra, VoxelBlock):
        cropped = extra.cropped(grid)
        return cropped.block, cropped.lo
    inside = _extra_inside(grid, extra)
    if len(inside) == 0:
        return np.zeros((0, 0, 0), dtype=bool), np.zeros(3, dtype=np.int64)
    lo = inside.min(axis=0)
    block = np.zeros(tuple(inside.max(axis=0) - lo + 1), dtype=bool)
    local = inside - lo
    block[local[:, 0], local[:, 1], local[:, 2]] = True
    return block, lo


def _lookup(block: np.ndarray, lo: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(n, 3) int voxel indices -> (n,) bool value of ``block`` (whose voxel (0, 0, 0) is index ``lo``); False outside."""
    local = np.asarray(idx, dtype=np.int64).reshape(-1, 3) - lo
    ok = np.all((local >= 0) & (local < np.asarray(block.shape)), axis=1)
    out = np.zeros(len(local), dtype=bool)
    j = local[ok]
    out[ok] = block[j[:, 0], j[:, 1], j[:, 2]]
    return out


# --------------------------------------------------------------------------- reference: one ray at a time


def traverse_reference(origin: np.ndarray, target: np.ndarray) -> list[tuple[int, int, int]]:
    """Amanatides-Woo: the voxels (in voxel units) the segment origin -> target passes, in order.

    origin, target : (3,) float in voxel units (world minus grid origin, over voxel size).
    returns : voxel indices from the origin's voxel to the target's, each with entry parameter t <= 1.
    Where two axes cross at exactly the same t, the lower axis steps first.
    """
    o = [float(v) for v in origin]
    d = [float(b) - float(a) for a, b in zip(origin, target)]
    idx = [math.floor(v) for v in o]
    step, t_max, t_delta = [0, 0, 0], [math.inf] * 3, [math.inf] * 3
    for a in range(3):
        if d[a] > 0:
            step[a], t_max[a], t_delta[a] = 1, (idx[a] + 1 - o[a]) / d[a], 1.0 / d[a]
        elif d[a] < 0:
            step[a], t_max[a], t_delta[a] = -1, (idx[a] - o[a]) / d[a], -1.0 / d[a]
    out = [tuple(idx)]
    while True:
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        if t_max[a] > 1.0:
            return out
        idx[a] += step[a]
        t_max[a] += t_delta[a]
        out.append(tuple(idx))


class ReferenceCaster:
    """Plain-Python Amanatides-Woo traversal, one ray at a time (slow; the yardstick for the others)."""

    def __init__(self, grid: Grid):
        self.grid = grid

    def first_hits(self, origins, targets, extra=None):
        uo = _to_voxel_units(self.grid, origins)
        ut = _to_voxel_units(self.grid, targets)
        occupied = self.grid.occupied
        nx, ny, nz = self.grid.shape
        extra_set = set(map(tuple, _extra_inside(self.grid, extra).tolist()))
        hit = np.zeros(len(uo), dtype=bool)
        voxel = np.full((len(uo), 3), _NO_HIT, dtype=np.int64)
        for r in range(len(uo)):
            for v in traverse_reference(uo[r], ut[r]):
                i, j, k = v
                inside = 0 <= i < nx and 0 <= j < ny and 0 <= k < nz
                if (inside and occupied[i, j, k]) or v in extra_set:
                    hit[r] = True
                    voxel[r] = v
                    break
        return hit, voxel


# --------------------------------------------------------------------------- numpy: all rays in lockstep


class NumpyCaster:
    """Amanatides-Woo traversal vectorised over rays with numpy, exact in float64."""

    def __init__(self, grid: Grid, chunk: int = 1 << 16):
        self.grid = grid
        self.chunk = chunk

    def first_hits(self, origins, targets, extra=None):
        uo = _to_voxel_units(self.grid, origins)
        ut = _to_voxel_units(self.grid, targets)
        occ = self.grid.occupied
        extra = _extra_inside(self.grid, extra)
        if len(extra):
            occ = occ.copy()
            occ[extra[:, 0], extra[:, 1], extra[:, 2]] = True
        hit = np.zeros(len(uo), dtype=bool)
        voxel = np.full((len(uo), 3), _NO_HIT, dtype=np.int64)
        for s in range(0, len(uo), self.chunk):
            h, v = _lockstep_first_hits(occ, uo[s:s + self.chunk], ut[s:s + self.chunk])
            hit[s:s + self.chunk], voxel[s:s + self.chunk] = h, v
        return hit, voxel


def _lockstep_first_hits(occ: np.ndarray, uo: np.ndarray, ut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First occupied voxel of each segment uo -> ut (voxel units) inside the grid ``occ``; traversal in lockstep."""
    n = len(uo)
    shape = np.asarray(occ.shape, dtype=np.int64)
    d = ut - uo
    hit = np.zeros(n, dtype=bool)
    voxel = np.full((n, 3), _NO_HIT, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        # Clip each segment to the grid box [0, shape] (slab method) so the walk starts inside it.
        t0 = np.where(d != 0, (0.0 - uo) * inv, -np.inf)
        t1 = np.where(d != 0, (shape - uo) * inv, np.inf)
        t_lo = np.minimum(t0, t1)
        t_hi = np.maximum(t0, t1)
        inside0 = (uo >= 0) & (uo < shape)
        t_lo = np.where(d == 0, np.where(inside0, -np.inf, np.inf), t_lo)
        t_hi = np.where(d == 0, np.where(inside0, np.inf, -np.inf), t_hi)
    t_enter = np.maximum(t_lo.max(axis=1), 0.0)
    t_exit = t_hi.min(axis=1)
    live = (t_enter <= np.minimum(t_exit, 1.0)) & (t_enter < t_exit)
    rows = np.flatnonzero(live)
    if len(rows) == 0:
        return hit, voxel
    o, dd, iv = uo[rows], d[rows], inv[rows]
    start = o + t_enter[rows, None] * dd
    idx = np.floor(start).astype(np.int64)
    # A walk that starts on the grid's far face belongs to the last voxel along that axis.
    idx = np.clip(idx, 0, shape - 1)
    # Where the walk starts at the origin itself, keep floor(origin): the same start voxel as the reference.
    at_origin = t_enter[rows] == 0.0
    idx[at_origin] = np.clip(np.floor(o[at_origin]).astype(np.int64), 0, shape - 1)
    step = np.sign(dd).astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        plane = idx + (step > 0)
        t_max = np.where(step != 0, (plane - o) * iv, np.inf)
        t_delta = np.where(step != 0, np.abs(iv), np.inf)
    # Plane crossings left along each axis before the walk leaves the grid (counted, not compared in t,
    # since accumulated t_max values drift from the grid's exit parameter by rounding).
    left = np.where(step > 0, shape - 1 - idx, np.where(step < 0, idx, 0))
    strides = np.array([occ.shape[1] * occ.shape[2], occ.shape[2], 1], dtype=np.int64)
    flat_occ = occ.ravel()
    flat = idx @ strides
    flat_step = step * strides
    ar = np.arange(len(rows))
    while len(rows):
        h = flat_occ[flat]
        if h.any():
            hr = rows[h]
            hit[hr] = True
            voxel[hr] = np.stack(np.unravel_index(flat[h], occ.shape), axis=1)
        a = np.argmin(t_max, axis=1)
        ar_n = ar[:len(rows)]
        t_next = t_max[ar_n, a]
        # t_next <= 1 keeps the target's own voxel; no crossings left means the next voxel is outside the grid.
        keep = ~h & (t_next <= 1.0) & (left[ar_n, a] > 0)
        if not keep.all():
            rows, a, t_next = rows[keep], a[keep], t_next[keep]
            flat, t_max, t_delta, flat_step, left = flat[keep], t_max[keep], t_delta[keep], flat_step[keep], left[keep]
            ar_n = ar[:len(rows)]
        flat = flat + flat_step[ar_n, a]
        t_max[ar_n, a] = t_next + t_delta[ar_n, a]
        left[ar_n, a] -= 1
    return hit, voxel


# --------------------------------------------------------------------------- open3d: triangles of exposed faces


def _exposed_faces(occ: np.ndarray, max_run: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Faces between occupied and free voxels of a bool (X, Y, Z) block (outside the block is free), merged into runs.

    Faces of one orientation that follow each other along one axis in the same plane become one quad (up to
    ``max_run`` voxels long), so a floor or a wall costs a few triangles per row instead of two per voxel.
    returns : vertices (4Q, 3) float32 in voxel units of the block, triangles (2Q, 3) uint32, and per quad
    run_start (Q, 3) int64 its first voxel, run_axis (Q,) int64 the axis it runs along, run_length (Q,) int64.
    """
    occ = np.asarray(occ, dtype=bool)
    quads, starts, axes, lengths = [], [], [], []
    for axis in range(3):
        run = 2 if axis != 2 else 1
        other = 3 - axis - run
        perm = [other, axis, run]
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        for side in (0, 1):
            # occupied voxels whose neighbour on this side is free (outside the block counts as free)
            exposed = occ.copy()
            if side:
                exposed[tuple(lo)] &= ~occ[tuple(hi)]
            else:
                exposed[tuple(hi)] &= ~occ[tuple(lo)]
            # nonzero of the axes in (other, axis, run) order lists the faces sorted by those keys
            faces = np.column_stack(np.nonzero(exposed.transpose(perm))).astype(np.int64)
            if len(faces) == 0:
                continue
            new = np.ones(len(faces), dtype=bool)
            new[1:] = np.any(faces[1:, :2] != faces[:-1, :2], axis=1) | (faces[1:, 2] != faces[:-1, 2] + 1)
            first = np.flatnonzero(new)
            length = np.diff(np.append(first, len(faces)))
            # Long thin quads make a poor bounding-volume hierarchy: split runs at max_run voxels.
            pieces = -(-length // max_run)
            piece = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
            first = np.repeat(first, pieces) + piece * max_run
            length = np.minimum(np.repeat(length, pieces) - piece * max_run, max_run)
            voxel = np.empty((len(first), 3), dtype=np.int64)
            voxel[:, perm] = faces[first]
            corner = voxel.astype(np.float64)
            corner[:, axis] += side
            q = np.repeat(corner[:, None, :], 4, axis=1)
            q[:, 1, other] += 1
            q[:, 2, other] += 1
            q[:, 2, run] += length
            q[:, 3, run] += length
            quads.append(q)
            starts.append(voxel)
            axes.append(np.full(len(first), run, dtype=np.int64))
            lengths.append(length.astype(np.int64))
    if not quads:
        z = np.zeros(0, dtype=np.int64)
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), np.zeros((0, 3), np.int64), z, z
    q = np.concatenate(quads)
    base = (np.arange(len(q), dtype=np.uint32) * 4)[:, None]
    tris = np.concatenate([base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)], axis=1)
    return (q.reshape(-1, 3).astype(np.float32), tris.reshape(-1, 3), np.concatenate(starts),
            np.concatenate(axes), np.concatenate(lengths))


class _FaceScene:
    """An Open3D RaycastingScene of the exposed faces of a block of voxels at an index offset."""

    def __init__(self, occ: np.ndarray, offset: np.ndarray, o3d):
        self.o3d = o3d
        verts, tris, start, self.run_axis, self.run_length = _exposed_faces(occ)
        self.run_start = start + np.asarray(offset, dtype=np.int64)
        self.offset = np.asarray(offset, dtype=np.float64)
        self.scene = None
        if len(tris):
            self.scene = o3d.t.geometry.RaycastingScene()
            self.scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(tris))

    def cast(self, uo: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays from uo along d (voxel units, global): (t_hit (R,) float64, inf where none; voxel (R, 3) int64)."""
        t = np.full(len(uo), np.inf)
        voxel = np.full((len(uo), 3), _NO_HIT, dtype=np.int64)
        if self.scene is None or len(uo) == 0:
            return t, voxel
        rays = np.empty((len(uo), 6), dtype=np.float32)
        rays[:, :3] = uo - self.offset
        rays[:, 3:] = d
        res = self.scene.cast_rays(self.o3d.core.Tensor(rays))
        th = res["t_hit"].numpy().astype(np.float64)
        ok = np.flatnonzero(np.isfinite(th))
        quad = res["primitive_ids"].numpy()[ok].astype(np.int64) // 2
        t[ok] = th[ok]
        # Which voxel of the run: where along the run axis the ray meets the quad.
        axis, first = self.run_axis[quad], self.run_start[quad]
        along = uo[ok, axis] + th[ok] * d[ok, axis]
        v = first.copy()
        v[np.arange(len(ok)), axis] = np.clip(np.floor(along).astype(np.int64), first[np.arange(len(ok)), axis],
                                              first[np.arange(len(ok)), axis] + self.run_length[quad] - 1)
        voxel[ok] = v
        return t, voxel


class Open3DCaster:
    """Open3D RaycastingScene over the exposed voxel faces (see the module docstring)."""

    def __init__(self, grid: Grid):
        self.grid = grid
        self.o3d = import_open3d()
        self._env = _FaceScene(grid.occupied, np.zeros(3, dtype=np.int64), self.o3d)

    def first_hits(self, origins, targets, extra=None):
        uo = _to_voxel_units(self.grid, origins)
        d = _to_voxel_units(self.grid, targets) - uo
        t, voxel = self._env.cast(uo, d)
        block, lo = _extra_block(self.grid, extra)
        # A ray that starts inside an occupied voxel never crosses that voxel's exposed face inwards.
        start = np.floor(uo).astype(np.int64)
        in_start = _lookup(self.grid.occupied, np.zeros(3, dtype=np.int64), start)
        if block.any():
            t2, v2 = _FaceScene(block, lo, self.o3d).cast(uo, d)
            nearer = t2 < t
            t[nearer], voxel[nearer] = t2[nearer], v2[nearer]
            in_start |= _lookup(block, lo, start)
        t[in_start], voxel[in_start] = 0.0, start[in_start]
        hit = t <= 1.0
        voxel[~hit] = _NO_HIT
        return hit, voxel


def make_caster(name: str, grid: Grid) -> VoxelCaster:
    """The caster called ``name`` (one of RAYCASTERS) over ``grid``."""
    if name == "open3d":
        return Open3DCaster(grid)
    if name == "voxel":
        return NumpyCaster(grid)
    if name == "reference":
        return ReferenceCaster(grid)
    raise ViewselError(f"visibility.raycaster: unknown caster '{name}'; use one of {', '.join(RAYCASTERS)}")
