"""3D navigation for a supervising drone: the inflated flight grid, shortest paths, line-of-sight shortening.

The 3D counterpart of ``grid2d``: an op's occupancy grid M(E) (fine voxels, typically 0.05 m) is pooled
into coarse cells (default about 0.2 m, so a 15 x 15 x 5 m site has about 10^5 cells), the cells the drone's
centre may occupy are those farther than its radius from every blocked cell, and one Dijkstra run over the
26-connected free cells gives the distance from the drone's start to every cell, so that every candidate
viewpoint costs a lookup (``field_cost``) and only the chosen ones need a path (``path_to``).

Cell (i, j, k) spans origin + [i, i+1) * cell along x, and likewise y, z; its centre is origin + (i + 0.5) * cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import Optional, Sequence

import numpy as np

from viewsel.geometry.ogm import Grid
from viewsel.navigation.grid2d import CellGrid

DEFAULT_CELL = 0.2
"""metres: the default coarse cell is the smallest multiple of the fine voxel size at least this large"""

_EPS = 1e-9

# The 13 forward neighbour offsets of the 26-neighbourhood: the lexicographically positive ones (each unordered
# neighbour pair once).
_OFFSETS = [o for o in product((-1, 0, 1), repeat=3) if o > (0, 0, 0)]


# --------------------------------------------------------------------------- the 3D flight grid


@dataclass
class FlightGrid(CellGrid):
    """A 3D grid of cells the drone's centre may occupy (see the module docstring for the conventions)."""

    free: np.ndarray
    """(X, Y, Z) bool: the drone's centre may be at the cell's centre"""
    blocked_raw: np.ndarray
    """(X, Y, Z) bool: cells blocked before inflation (occupied voxels, outside the height band, the boxes)"""
    origin: np.ndarray
    """(3,) float64, world position of cell (0, 0, 0)'s min corner, metres"""
    cell: float
    """edge length, metres (world_to_cell, cell_center, inside, is_free: ``grid2d.CellGrid``'s)"""

    def snap(self, xyz: Sequence[float], radius: float) -> Optional[np.ndarray]:
        """The centre (3,) float64, metres, of the free cell holding xyz (3,) world metres, else of the free cell
        whose centre is nearest xyz within radius (metres), else None."""
        cells, ok = _snap_cells(self, np.asarray(xyz, dtype=np.float64).reshape(1, 3), radius)
        return self.cell_center(cells)[0] if ok[0] else None


def _snap_cells(fg: FlightGrid, xyz: np.ndarray, radius: float,
                chunk_entries: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Snap points to free cells, vectorised.

    xyz : (n, 3) float world points, metres; radius : metres.
    returns : (cells (n, 3) int64, ok (n,) bool): the point's own cell if it is free, else the free cell whose
    centre is nearest the point within radius (ties: the lowest index in row-major order); ok False (cells
    undefined) where there is none.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cells = fg.world_to_cell(xyz)
    ok = fg.is_free(xyz)
    todo = np.flatnonzero(~ok)
    if len(todo) == 0 or not fg.free.any() or not radius >= 0:
        return cells, ok
    r = int(math.ceil(radius / fg.cell)) + 1
    span = np.arange(-r, r + 1)
    offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)  # row-major order
    # leave out offsets whose cells cannot come within radius of any point of the own cell
    offsets = offsets[np.linalg.norm(np.maximum(np.abs(offsets) - 0.5, 0), axis=1) * fg.cell <= radius + _EPS]
    shape = np.asarray(fg.shape)
    step = max(1, chunk_entries // len(offsets))  # points per chunk: bounded memory for many points
    for lo in range(0, len(todo), step):
        idx = todo[lo:lo + step]
        cand = cells[idx, None, :] + offsets[None, :, :]  # (m, o, 3)
        inside = np.all((cand >= 0) & (cand < shape), axis=2)
        c = np.clip(cand, 0, shape - 1)
        good = inside & fg.free[c[..., 0], c[..., 1], c[..., 2]]
        d = np.linalg.norm(fg.origin + (cand + 0.5) * fg.cell - xyz[idx, None, :], axis=2)
        d[~good] = np.inf
        best = np.argmin(d, axis=1)  # first minimum: the lowest offset in row-major order
        dbest = d[np.arange(len(idx)), best]
        hit = np.isfinite(dbest) & (dbest <= radius + _EPS)
        cells[idx[hit]] = cand[np.flatnonzero(hit), best[hit]]
        ok[idx[hit]] = True
    return cells, ok


def _coarse_any(occupied: np.ndarray, voxel_size: float, cell: float) -> np.ndarray:
    """(X, Y, Z) bool fine voxels -> (X', Y', Z') bool coarse cells holding an occupied fine voxel's centre.

    The coarse grid shares the fine grid's origin and covers its bounds rounded up to whole cells (for a cell that
    is a multiple of the voxel size, X' = ceil(X / f)); needs cell >= voxel_size.
    """
    out = occupied
    for axis, n in enumerate(occupied.shape):
        coarse_of_fine = np.floor((np.arange(n) + 0.5) * (voxel_size / cell)).astype(np.int64)
        starts = np.flatnonzero(np.diff(coarse_of_fine, prepend=-1))
        out = np.logical_or.reduceat(out, starts, axis=axis)
    return out


def _mark_boxes(blocked: np.ndarray, origin: np.ndarray, cell: float, boxes) -> None:
    """Set every cell whose centre lies in one of the oriented boxes grown by half a cell.

    boxes : (center (B, 3), rotation (B, 3, 3) box axes as columns, extent (B, 3) full side lengths), metres.
    One box at a time, each over the sub-block of its axis-aligned bounds only.
    """
    center, rotation, extent = boxes
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    rotation = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
    extent = np.asarray(extent, dtype=np.float64).reshape(-1, 3)
    shape = np.asarray(blocked.shape)
    for c, R, e in zip(center, rotation, extent):
        half = e / 2.0 + cell / 2.0
        reach = np.abs(R) @ half  # half-sizes of the grown box's axis-aligned bounds
        lo = np.maximum(np.floor((c - reach - origin) / cell - 0.5).astype(np.int64), 0)
        hi = np.minimum(np.ceil((c + reach - origin) / cell - 0.5).astype(np.int64) + 1, shape)
        if np.any(hi <= lo):
            continue
        axes = [origin[a] + (np.arange(lo[a], hi[a]) + 0.5) * cell - c[a] for a in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)  # (a, b, c, 3) centre - box centre
        local = g @ R  # coordinates along the box axes
        inside = np.all(np.abs(local) <= half + _EPS, axis=-1)
        blocked[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] |= inside


def build_flight_grid(grid: Grid, floor_z: float, radius: float, band: tuple[float, float],
                      cell: float | None = None, boxes=None, closed: bool = False) -> FlightGrid:
    """The inflated 3D flight grid.

    grid : the op's occupancy grid M(E); floor_z : floor height, metres; radius : the drone's radius, metres;
    band : (lo, hi) heights above the floor, metres, between which the drone may fly; cell : coarse cell edge,
    metres (default: the smallest multiple of grid.voxel_size >= 0.2 m; at least grid.voxel_size); boxes :
    optional (center (B, 3), rotation (B, 3, 3), extent (B, 3) full sizes) oriented boxes in metres (the
    construction robot standing still while the drone flies).

    The cells share the fine grid's origin and cover its bounds rounded up to whole cells. A cell is blocked_raw
    when it holds (the centre of) an occupied fine voxel, when its centre lies outside [floor_z + lo, floor_z +
    hi], or when its centre lies in a box grown by half a cell. A cell is free when its centre is farther than
    radius from the centre of every blocked_raw cell (Euclidean distance transform, sampling = cell): the band's
    limits are inflated like obstacles, so the drone's centre keeps about radius inside the band. The clearance
    to the fine voxels themselves is therefore radius minus up to (cell - voxel_size) * sqrt(3) / 2. Space
    beyond the grid's bounds counts as neither blocked nor part of the grid (``closed``: as blocked, so the
    centre keeps ``radius`` inside the grid's sides, top and bottom).
    """
    from scipy import ndimage

    vs = float(grid.voxel_size)
    if cell is None:
        cell = max(1, int(math.ceil(DEFAULT_CELL / vs - 1e-6))) * vs
    cell = float(cell)
    if not (np.isfinite(cell) and cell >= vs * (1 - 1e-9)):
        raise ValueError(f"flight grid cell {cell!r} m: must be at least the voxel size {vs:g} m")
    origin = np.asarray(grid.origin, dtype=np.float64).reshape(3).copy()
    blocked = _coarse_any(np.asarray(grid.occupied, dtype=bool), vs, cell)
    zc = origin[2] + (np.arange(blocked.shape[2]) + 0.5) * cell
    out_of_band = (zc < floor_z + band[0] - _EPS) | (zc > floor_z + band[1] + _EPS)
    blocked[:, :, out_of_band] = True
    if boxes is not None:
        _mark_boxes(blocked, origin, cell, boxes)
    if blocked.all():
        free = np.zeros_like(blocked)
    elif not blocked.any() and not closed:
        free = np.ones_like(blocked)
    else:
        if closed:  # the grid's outside counts as blocked: a border of blocked cells around it
            padded = np.pad(~blocked, 1, constant_values=False)
            free = (ndimage.distance_transform_edt(padded, sampling=cell) > radius + _EPS)[1:-1, 1:-1, 1:-1]
        else:
            free = ndimage.distance_transform_edt(~blocked, sampling=cell) > radius + _EPS
    return FlightGrid(free=free, blocked_raw=blocked, origin=origin, cell=cell)


# --------------------------------------------------------------------------- the distance field


@dataclass
class FieldResult:
    """Shortest distances through the free cells from one start."""

    dist: np.ndarray
    """(X, Y, Z) float64 metres from the snapped start cell's centre through free cells; inf where unreachable"""
    predecessors: np.ndarray
    """(n_free,) int32 as csgraph.dijkstra returns them: each node's previous node, -9999 for the start and the
    unreachable nodes"""
    node: np.ndarray
    """(X, Y, Z) int64: each free cell's node (its rank among the free cells in row-major order), -1 elsewhere"""
    cells: np.ndarray
    """(n_free, 3) int64: each node's cell"""
    start_cell: Optional[np.ndarray]
    """(3,) int64 the cell the start snapped to, or None when it could not be snapped"""
    start_xyz: np.ndarray
    """(3,) float64 the start as given, world metres"""


def _graph(fg: FlightGrid):
    """Sparse undirected graph over the free cells, 26-connected without corner cutting.

    A move of offset o joins cells a and a + o when both are free and so is every a + s for s a partial offset
    of o (the other cells of the unit square or cube the move crosses). Its length is cell * sqrt(|o|_1).
    returns : (graph (n, n) scipy CSR float64 metres, one entry per neighbour pair, node (X, Y, Z) int64, cells
    (n, 3) int64).
    """
    from scipy.sparse import coo_matrix

    free = fg.free
    shape = free.shape
    node = -np.ones(shape, dtype=np.int64)
    cells = np.argwhere(free)
    n = len(cells)
    node[free] = np.arange(n)
    rows, cols, w = [], [], []

    def view(lo, ext, shift):
        """Slices of the cells a + shift for the base cells a in [lo, lo + ext) per axis."""
        return tuple(slice(lo[a] + shift[a], lo[a] + shift[a] + ext[a]) for a in range(3))

    for o in _OFFSETS:
        lo = [max(0, -d) for d in o]
        ext = [shape[a] - abs(o[a]) for a in range(3)]
        if min(ext) <= 0:
            continue
        zero = (0, 0, 0)
        ok = free[view(lo, ext, zero)] & free[view(lo, ext, o)]
        moved = [a for a in range(3) if o[a]]
        for mask in product((0, 1), repeat=len(moved)):
            if 0 < sum(mask) < len(moved):
                s = [0, 0, 0]
                for a, m in zip(moved, mask):
                    s[a] = o[a] * m
                ok &= free[view(lo, ext, s)]
        rows.append(node[view(lo, ext, zero)][ok])
        cols.append(node[view(lo, ext, o)][ok])
        w.append(np.full(len(rows[-1]), fg.cell * math.sqrt(len(moved))))
    if rows:
        rows, cols, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    else:
        rows = cols = np.zeros(0, dtype=np.int64)
        w = np.zeros(0)
    return coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr(), node, cells


def distance_field(fg: FlightGrid, start_xyz: Sequence[float], snap_radius: float = 0.5) -> FieldResult:
    """One Dijkstra run from the drone's start (3,) world metres, snapped to a free cell within snap_radius
    (metres), over the 26-connected free cells (``_graph``). dist is all inf when the start cannot be snapped."""
    from scipy.sparse.csgraph import dijkstra

    start_xyz = np.asarray(start_xyz, dtype=np.float64).reshape(3)
    graph, node, cells = _graph(fg)
    n = len(cells)
    dist = np.full(fg.shape, np.inf)
    pred = np.full(n, -9999, dtype=np.int32)
    sc, ok = _snap_cells(fg, start_xyz[None], snap_radius)
    if not ok[0]:
        return FieldResult(dist, pred, node, cells, None, start_xyz)
    start_cell = sc[0]
    src = int(node[start_cell[0], start_cell[1], start_cell[2]])
    d, pred = dijkstra(graph, directed=False, indices=src, return_predecessors=True)
    dist[fg.free] = d
    return FieldResult(dist, pred, node, cells, start_cell, start_xyz)


def field_cost(fg: FlightGrid, field: FieldResult, xyz: np.ndarray, snap_radius: float) -> np.ndarray:
    """The flight cost to each point (n, 3) world metres -> (n,) float64 metres: the distance field at the point's
    cell (snapped to the nearest free cell within snap_radius if its own cell is not free) plus the straight
    distance from that cell's centre to the point; inf where there is no such cell or it is unreachable.

    This is the unsmoothed path length from the start cell's centre to the point (``path_to`` with smooth=False
    adds the start's own connector to its cell centre)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cells, ok = _snap_cells(fg, xyz, snap_radius)
    out = np.full(len(xyz), np.inf)
    c = cells[ok]
    out[ok] = field.dist[c[:, 0], c[:, 1], c[:, 2]] + np.linalg.norm(fg.cell_center(c) - xyz[ok], axis=1)
    return out


# --------------------------------------------------------------------------- paths


def segment_free3d(fg: FlightGrid, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether every cell the segment a -> b ((3,) float world metres) passes through is free.

    Exact (a 3D DDA): the segment is cut where it crosses the cells' faces and the cell holding the middle of
    each piece is tested; a piece that only touches a cell along an edge or at a corner does not enter it.
    """
    ua = (np.asarray(a, dtype=np.float64).reshape(3) - fg.origin) / fg.cell
    ub = (np.asarray(b, dtype=np.float64).reshape(3) - fg.origin) / fg.cell
    d = ub - ua
    ts = [np.array([0.0, 1.0])]
    for k in range(3):
        if d[k] != 0.0:
            lo, hi = sorted((ua[k], ub[k]))
            planes = np.arange(math.ceil(lo), math.floor(hi) + 1, dtype=np.float64)
            ts.append((planes - ua[k]) / d[k])
    t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
    mids = (t[:-1] + t[1:]) / 2.0 if len(t) > 1 else np.zeros(1)
    cells = np.floor(ua + mids[:, None] * d).astype(np.int64)
    if not fg.inside(cells).all():
        return False
    return bool(fg.free[cells[:, 0], cells[:, 1], cells[:, 2]].all())


def pull_string3d(fg: FlightGrid, points: np.ndarray) -> np.ndarray:
    """Shorten a free polyline (m, 3) float world metres by line of sight: from each kept point, go straight to
    the last point of the rest that it sees over free cells (``segment_free3d``). The ends stay; the result
    ((k, 3) float64, a subset of the points) stays in free cells wherever the input did."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) <= 2:
        return pts
    keep = [0]
    i = 0
    while i < len(pts) - 1:
        j = i + 1
        while j + 1 < len(pts) and segment_free3d(fg, pts[i], pts[j + 1]):
            j += 1
        keep.append(j)
        i = j
    return pts[keep]


def _corners(points: np.ndarray) -> np.ndarray:
    """Keep only the turning points of a polyline (m, 3) float64 metres: drop repeated points and points on a
    straight run; returns (k, 3) float64, k <= m."""
    pts = [points[0]]
    for p in points[1:]:
        if np.linalg.norm(p - pts[-1]) > 1e-9:
            pts.append(p)
    pts = np.asarray(pts)
    if len(pts) <= 2:
        return pts
    keep = [pts[0]]
    for k in range(1, len(pts) - 1):
        u, v = pts[k] - keep[-1], pts[k + 1] - pts[k]
        if (np.linalg.norm(np.cross(u, v)) > 1e-9 * max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12)
                or float(u @ v) < 0):
            keep.append(pts[k])
    keep.append(pts[-1])
    return np.asarray(keep)


def path_to(fg: FlightGrid, field: FieldResult, goal_xyz: Sequence[float], snap_radius: float,
            smooth: bool = True) -> Optional[np.ndarray]:
    """The drone's path from the field's start to goal_xyz (3,) world metres: (P, 3) float64 world metres, its
    turning points, or None when the goal cannot be snapped (snap_radius, metres) or is unreachable.

    It runs from the start's exact point to its cell's centre, through the cell centres of the shortest path (the
    field's predecessors), to the goal cell's centre and on to the goal's exact point. ``smooth``: shortened by
    line of sight over the free cells (``pull_string3d``); a start or goal snapped from a blocked cell keeps its
    short connector to the free cell it snapped to.
    """
    goal_xyz = np.asarray(goal_xyz, dtype=np.float64).reshape(3)
    if field.start_cell is None:
        return None
    gc, ok = _snap_cells(fg, goal_xyz[None], snap_radius)
    if not ok[0]:
        return None
    g = int(field.node[gc[0, 0], gc[0, 1], gc[0, 2]])
    s = int(field.node[field.start_cell[0], field.start_cell[1], field.start_cell[2]])
    if not np.isfinite(field.dist[gc[0, 0], gc[0, 1], gc[0, 2]]):
        return None
    chain = [g]
    while chain[-1] != s:
        chain.append(int(field.predecessors[chain[-1]]))
    centres = fg.cell_center(field.cells[np.asarray(chain[::-1])])
    start = field.start_xyz
    if smooth:
        head = [start[None]] if fg.is_free(start[None])[0] else []
        tail = [goal_xyz[None]] if fg.is_free(goal_xyz[None])[0] else []
        pulled = pull_string3d(fg, np.vstack(head + [centres] + tail))
        centres = pulled[1 if head else 0:len(pulled) - (1 if tail else 0)]
    return _corners(np.vstack([start[None], centres.reshape(-1, 3), goal_xyz[None]]))


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (m, d) float (any dimension d), metres."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or len(points) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
