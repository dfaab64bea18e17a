"""Occupancy grids: voxelising points, world/index conversion, grid I/O.

A grid is ``occupied`` (X, Y, Z) bool, ``origin`` (3,) the world position of
the min corner of voxel (0, 0, 0), and ``voxel_size`` (metres). Voxel (i, j, k)
spans origin + [i, i+1) * voxel_size along x, and likewise y, z; its centre is
origin + (i + 0.5) * voxel_size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viewsel.geometry.transforms import obb_surface_points
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_npz, write_npz


@dataclass
class Grid:
    """A 3D occupancy grid (see the module docstring for the conventions)."""

    occupied: np.ndarray
    """(X, Y, Z) bool"""
    origin: np.ndarray
    """(3,) float, world position of voxel (0, 0, 0)'s min corner"""
    voxel_size: float
    """edge length, metres"""

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.occupied.shape)  # type: ignore[return-value]

    @property
    def upper(self) -> np.ndarray:
        """(3,) world position of the grid's max corner."""
        return self.origin + np.asarray(self.shape) * self.voxel_size

    def copy(self) -> "Grid":
        return Grid(self.occupied.copy(), self.origin.copy(), float(self.voxel_size))

    def world_to_index(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) world points -> (n, 3) int voxel indices (may lie outside the grid)."""
        return np.floor((np.asarray(points, dtype=np.float64) - self.origin) / self.voxel_size).astype(np.int64)

    def index_to_center(self, idx: np.ndarray) -> np.ndarray:
        """(n, 3) int voxel indices -> (n, 3) world positions of the voxel centres."""
        return self.origin + (np.asarray(idx, dtype=np.float64) + 0.5) * self.voxel_size

    def inside(self, idx: np.ndarray) -> np.ndarray:
        """(n, 3) int indices -> (n,) bool: which lie inside the grid."""
        idx = np.asarray(idx)
        return np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)

    def mark_points(self, points: np.ndarray) -> None:
        """Set every voxel that contains one of the world points (n, 3) to occupied; points outside are ignored."""
        idx = self.world_to_index(points)
        idx = idx[self.inside(idx)]
        self.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True

    def occupied_centers(self) -> np.ndarray:
        """(n, 3) world centres of the occupied voxels."""
        return self.index_to_center(np.argwhere(self.occupied))

    def any_occupied_in_box(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """True if a voxel whose centre lies in the axis-aligned box [lo, hi] (world, (3,)) is occupied."""
        i0 = np.ceil((np.asarray(lo) - self.origin) / self.voxel_size - 0.5).astype(int)
        i1 = np.floor((np.asarray(hi) - self.origin) / self.voxel_size - 0.5).astype(int)
        i0 = np.maximum(i0, 0)
        i1 = np.minimum(i1, np.asarray(self.shape) - 1)
        if np.any(i1 < i0):
            return False
        return bool(self.occupied[i0[0]:i1[0] + 1, i0[1]:i1[1] + 1, i0[2]:i1[2] + 1].any())


MAX_VOXELS = 2_000_000_000
"""The most voxels a grid may have (2 GB as bools): a site of hundreds of metres at 1 cm. A grid past it is
almost always a model in millimetres read as metres, or a voxel size in the wrong unit."""


def empty_grid(lo: np.ndarray, hi: np.ndarray, voxel_size: float) -> Grid:
    """An empty grid whose voxels cover the world box [lo, hi] (3,), its origin snapped to multiples of voxel_size.

    Its size is checked before it is made: past ``MAX_VOXELS`` a ViewselError says how large it would be."""
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ViewselError(f"voxel size {voxel_size!r} m: must be a positive number of metres "
                           "(extract_bim.voxel_size)")
    lo = np.floor(np.asarray(lo, dtype=np.float64) / voxel_size) * voxel_size
    span = np.asarray(hi, dtype=np.float64) - lo
    if not np.all(np.isfinite(span)):
        raise ViewselError(f"grid bounds {lo.tolist()} .. {np.asarray(hi).tolist()}: not finite; check the model's "
                           "geometry for NaN or infinite coordinates")
    n = np.maximum(np.ceil(span / voxel_size - 1e-9), 1)
    total = float(np.prod(n))
    if total > MAX_VOXELS:
        size = total  # bytes: one per voxel
        units = next((f"{size / f:.1f} {u}" for f, u in ((2 ** 50, "PiB"), (2 ** 40, "TiB"), (2 ** 30, "GiB"))
                      if size >= f), f"{size:.0f} B")
        raise ViewselError(f"the grid would be {units} ({' x '.join(f'{int(k):,}' for k in n)} voxels of "
                           f"{voxel_size:g} m over {' x '.join(f'{x:.4g}' for x in span)} m): check the model's "
                           "units (a model in millimetres read as metres is 1000 times too large) or "
                           "extract_bim.voxel_size")
    return Grid(np.zeros(tuple(n.astype(int)), dtype=bool), lo, float(voxel_size))


def voxelize_points(points: np.ndarray, voxel_size: float, lo: np.ndarray | None = None,
                    hi: np.ndarray | None = None) -> Grid:
    """A grid over [lo, hi] (default: the points' bounds) with every voxel that holds a point occupied.

    points : (n, 3) float, world; voxel_size : metres.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if lo is None:
        lo = points.min(axis=0)
    if hi is None:
        hi = points.max(axis=0) + voxel_size
    grid = empty_grid(lo, hi, voxel_size)
    grid.mark_points(points)
    return grid


def save_grid(path: Path | str, grid: Grid) -> Path:
    """Write a grid as an ``env_ogm.npz`` artifact."""
    return write_npz(path, "ogm", occupied=grid.occupied.astype(bool), origin=grid.origin.astype(np.float64),
                     voxel_size=np.float64(grid.voxel_size))


def load_grid(path: Path | str) -> Grid:
    """Read an ``env_ogm.npz`` artifact."""
    d = read_npz(path, "ogm", required=("occupied", "origin", "voxel_size"), hint="re-run extract-bim or plan")
    occ, origin, vs = d["occupied"], d["origin"], d["voxel_size"]
    problem = None
    if occ.ndim != 3 or occ.dtype != bool:
        problem = f"occupied has shape {occ.shape} and dtype {occ.dtype}, expected an (X, Y, Z) bool array"
    elif origin.shape != (3,) or origin.dtype.kind not in "fiu" or not np.all(np.isfinite(origin)):
        problem = f"origin is {origin.tolist()!r:.60}, expected 3 finite numbers"
    elif vs.shape != () or vs.dtype.kind not in "fiu" or not np.isfinite(vs) or float(vs) <= 0:
        problem = f"voxel_size is {vs.tolist()!r:.60}, expected one positive number"
    if problem:
        raise ViewselError(f"{path}: {problem}; re-run extract-bim (bim/env_ogm.npz) or plan (an op's env_ogm.npz)")
    return Grid(occ, origin.astype(np.float64), float(vs))


def obb_surface_voxel_indices(grid: Grid, center: np.ndarray, rotation: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """The voxels of ``grid`` that the surface of one OBB passes through (Eq. 5).

    center : (3,) float, rotation : (3, 3) float (box axes as columns), extent : (3,) float full side lengths, metres.
    returns : (n, 3) int64 unique voxel indices inside the grid, in lexicographic order.

    The surface is sampled at half the voxel size, fine enough that every voxel
    the surface crosses holds at least one sample.
    """
    return point_voxel_indices(grid, obb_surface_points(center, rotation, extent, spacing=grid.voxel_size / 2.0))


def point_voxel_indices(grid: Grid, points: np.ndarray) -> np.ndarray:
    """The distinct voxels of ``grid`` that hold at least one of the points (n, 3), world: (m, 3) int64, inside only."""
    idx = grid.world_to_index(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    idx = idx[grid.inside(idx)]
    # unique on flat indices: much faster than np.unique(axis=0), and C order keeps the lexicographic order
    flat = np.unique(np.ravel_multi_index(idx.T, grid.shape))
    return np.column_stack(np.unravel_index(flat, grid.shape)).astype(np.int64).reshape(-1, 3)


def band_layers(grid: Grid, floor_z: float, height_band: tuple[float, float]) -> slice:
    """The grid's z layers whose lower face lies in [floor_z + lo, floor_z + hi).

    Counting a voxel by its lower face keeps the layer that holds the floor's own
    top surface (lower face at the floor) out of any band that starts above the floor.
    """
    lo, hi = height_band
    oz = float(grid.origin[2])
    k0 = int(math.ceil((floor_z + lo - oz) / grid.voxel_size - 1e-9))
    k1 = int(math.ceil((floor_z + hi - oz) / grid.voxel_size - 1e-9))
    return slice(max(k0, 0), min(max(k1, 0), grid.shape[2]))


def band_occupancy(grid: Grid, floor_z: float, height_band: tuple[float, float]) -> np.ndarray:
    """(X, Y) bool: the columns with an occupied voxel in the height band above the floor (the 2D projection of §3.5.1)."""
    return grid.occupied[:, :, band_layers(grid, floor_z, height_band)].any(axis=2)
