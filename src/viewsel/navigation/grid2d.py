"""2D navigation for the supervising robots: the inflated grid, shortest paths, line-of-sight shortening, assignment."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from viewsel.geometry.ogm import Grid, band_occupancy
from viewsel.geometry.transforms import obb_corners
from viewsel.navigation import sightlines

# Box edges as pairs of corner indices: the corner order of docs/formats.md numbers a corner 4 sx + 2 sy + sz (bits).
_BOX_EDGES = np.array([(i, i ^ b) for i in range(8) for b in (1, 2, 4) if i < i ^ b])


# --------------------------------------------------------------------------- the 2D navigation grid


class CellGrid:
    """Cell lookups of a grid of ``free`` cells (2D ``NavGrid`` or 3D ``grid3d.FlightGrid``): its ``origin``
    (d,) is cell 0's min corner, ``cell`` the edge length in metres; d is ``free``'s number of axes."""

    free: np.ndarray
    origin: np.ndarray
    cell: float

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.free.shape)

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(n, d) float world coordinates, metres -> (n, d) int64 cell indices (may lie outside the grid)."""
        d = self.free.ndim
        return np.floor((np.asarray(xy, dtype=np.float64).reshape(-1, d) - self.origin) / self.cell).astype(np.int64)

    def cell_center(self, ij: np.ndarray) -> np.ndarray:
        """(n, d) int cell indices -> (n, d) float64 world coordinates of the cell centres, metres."""
        return self.origin + (np.asarray(ij, dtype=np.float64).reshape(-1, self.free.ndim) + 0.5) * self.cell

    def inside(self, ij: np.ndarray) -> np.ndarray:
        """(n, d) int cell indices -> (n,) bool: which lie inside the grid."""
        ij = np.asarray(ij).reshape(-1, self.free.ndim)
        return np.all((ij >= 0) & (ij < np.asarray(self.shape)), axis=1)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """(n, d) float world coordinates, metres -> (n,) bool: inside the grid and in a free cell."""
        ij = self.world_to_cell(xy)
        ok = self.inside(ij)
        out = np.zeros(len(ij), dtype=bool)
        out[ok] = self.free[tuple(ij[ok].T)]
        return out


@dataclass
class NavGrid(CellGrid):
    """A 2D grid of cells the supervising robots' base centre may occupy.

    Cell (i, j) spans origin + [i, i+1) * cell along x and [j, j+1) * cell along y.
    """

    free: np.ndarray
    """(X, Y) bool: the robot's base centre may stand at the cell's centre"""
    blocked_raw: np.ndarray
    """(X, Y) bool: cells blocked before inflation (obstacles, construction robot, outside the floor)"""
    origin: np.ndarray
    """(2,) float64, world x, y of cell (0, 0)'s min corner, metres"""
    cell: float
    """edge length, metres"""

    def snap(self, xy: Sequence[float], radius: float) -> Optional[np.ndarray]:
        """The free cell (2,) int64 holding xy (2,) world metres, else the free cell whose centre is nearest xy
        within radius (metres), else None."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        ij = self.world_to_cell(xy)[0]
        if self.inside(ij[None])[0] and self.free[ij[0], ij[1]]:
            return ij
        r = int(math.ceil(radius / self.cell)) + 1
        lo = np.maximum(ij - r, 0)
        hi = np.minimum(ij + r + 1, np.asarray(self.shape))
        if np.any(hi <= lo):
            return None
        window = np.argwhere(self.free[lo[0]:hi[0], lo[1]:hi[1]]) + lo
        if len(window) == 0:
            return None
        d = np.linalg.norm(self.cell_center(window) - xy, axis=1)
        best = int(np.argmin(d))  # argwhere is row-major, so ties go to the lowest index: deterministic
        return window[best] if d[best] <= radius else None


def box_footprints(box_center: np.ndarray, box_rotation: np.ndarray, box_extent: np.ndarray,
                   z_lo: float, z_hi: float) -> list:
    """The 2D footprints (shapely Polygons) of the parts of OBBs between the heights z_lo and z_hi.

    box_center : (L, 3) float, box_rotation : (L, 3, 3) float, box_extent : (L, 3) float full side lengths;
    z_lo, z_hi : world heights; all in metres. Boxes
    that do not reach into the slab are left out. A box cut by the slab is convex,
    so its footprint is the convex hull of its corners inside the slab and its
    edges' crossings of the slab's two planes.
    """
    import shapely

    out = []
    for c, R, e in zip(np.asarray(box_center).reshape(-1, 3), np.asarray(box_rotation).reshape(-1, 3, 3),
                       np.asarray(box_extent).reshape(-1, 3)):
        corners = obb_corners(c, R, e).reshape(8, 3)
        pts = [corners[(corners[:, 2] >= z_lo) & (corners[:, 2] <= z_hi)]]
        a, b = corners[_BOX_EDGES[:, 0]], corners[_BOX_EDGES[:, 1]]
        dz = b[:, 2] - a[:, 2]
        for z in (z_lo, z_hi):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (z - a[:, 2]) / dz
            hit = (np.abs(dz) > 1e-12) & (t >= 0) & (t <= 1)
            pts.append(a[hit] + t[hit, None] * (b[hit] - a[hit]))
        pts = np.concatenate(pts)
        if len(pts) < 3:
            continue
        hull = shapely.MultiPoint(pts[:, :2]).convex_hull
        if hull.area > 0:
            out.append(hull)
    return out


def build_nav_grid(grid: Grid, floor, floor_z: float, height_band: tuple[float, float], radius: float,
                   obstacles: Sequence = ()) -> NavGrid:
    """The inflated 2D navigation grid.

    grid : the op's 3D grid M(E) (its x, y cells become the 2D cells); floor : a
    shapely (Multi)Polygon, cells whose centre lies outside it are blocked (None:
    no floor bound); floor_z : floor height, metres; height_band : (lo, hi) above
    the floor, metres; radius : the robots' footprint radius, metres; obstacles :
    extra shapely polygons (the construction robot), cells within half a cell of
    them are blocked. A cell stays free when its centre is at least radius + cell/2
    from the centre of every blocked cell, so the footprint disk never overlaps a
    blocked cell's square.
    """
    import shapely
    from scipy import ndimage

    vs = float(grid.voxel_size)
    blocked = band_occupancy(grid, floor_z, height_band)
    origin = np.asarray(grid.origin[:2], dtype=np.float64)
    X, Y = blocked.shape
    cx = origin[0] + (np.arange(X) + 0.5) * vs
    cy = origin[1] + (np.arange(Y) + 0.5) * vs
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    if floor is not None:
        blocked |= ~shapely.contains_xy(floor, gx, gy)
    for poly in obstacles:
        blocked |= shapely.contains_xy(poly.buffer(vs / 2.0), gx, gy)
    if blocked.all():
        free = np.zeros_like(blocked)
    else:
        dist = ndimage.distance_transform_edt(~blocked, sampling=vs)
        free = dist >= radius + vs / 2.0 - 1e-9
    return NavGrid(free=free, blocked_raw=blocked, origin=origin, cell=vs)


def with_obstacles(nav: NavGrid, polygons: Sequence, radius: float) -> NavGrid:
    """``nav`` with more shapely polygons blocked (cells within half a cell of them, as ``build_nav_grid``) and
    inflated again by ``radius``; only the cells under the polygons' bounds are tested against them."""
    import shapely
    from scipy import ndimage

    polygons = [p for p in polygons if p is not None and not p.is_empty]
    if not polygons:
        return nav
    blocked = nav.blocked_raw.copy()
    X, Y = blocked.shape
    for poly in polygons:
        grown = poly.buffer(nav.cell / 2.0)
        x0, y0, x1, y1 = grown.bounds
        i0, j0 = (int(np.floor(v)) for v in (np.array([x0, y0]) - nav.origin) / nav.cell)
        i1, j1 = (int(np.ceil(v)) for v in (np.array([x1, y1]) - nav.origin) / nav.cell)
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, X), min(j1, Y)
        if i0 >= i1 or j0 >= j1:
            continue
        gx, gy = np.meshgrid(nav.origin[0] + (np.arange(i0, i1) + 0.5) * nav.cell,
                             nav.origin[1] + (np.arange(j0, j1) + 0.5) * nav.cell, indexing="ij")
        blocked[i0:i1, j0:j1] |= shapely.contains_xy(grown, gx, gy)
    added = blocked & ~nav.blocked_raw
    if not added.any():
        return NavGrid(free=nav.free, blocked_raw=blocked, origin=nav.origin, cell=nav.cell)
    # a cell stays free when it is free already and far enough from every added cell (build_nav_grid's rule,
    # the minimum of the distances to the old and the new blocked cells); the added cells' distances are
    # measured in a window that holds every cell nearer than the threshold to one of them
    limit = radius + nav.cell / 2.0 - 1e-9
    pad = int(np.ceil(limit / nav.cell)) + 1
    ii, jj = np.nonzero(added)
    i0, i1 = max(int(ii.min()) - pad, 0), min(int(ii.max()) + pad + 1, X)
    j0, j1 = max(int(jj.min()) - pad, 0), min(int(jj.max()) + pad + 1, Y)
    dist = ndimage.distance_transform_edt(~added[i0:i1, j0:j1], sampling=nav.cell)
    free = nav.free.copy()
    free[i0:i1, j0:j1] &= dist >= limit
    return NavGrid(free=free, blocked_raw=blocked, origin=nav.origin, cell=nav.cell)


# --------------------------------------------------------------------------- shortest paths


def _graph(nav: NavGrid, connectivity: int):
    """Sparse undirected graph over the free cells (node = rank of the cell in row-major order).

    returns : (graph, node): graph (n, n) scipy CSR, float64 edge lengths in metres (the upper triangle, one
    entry per neighbour pair); node (X, Y) int64, each free cell's node, -1 for the others.
    """
    from scipy.sparse import coo_matrix

    free = nav.free
    X, Y = free.shape
    node = -np.ones(free.shape, dtype=np.int64)
    node[free] = np.arange(int(free.sum()))
    steps = [(1, 0), (0, 1)] + ([(1, 1), (1, -1)] if connectivity == 8 else [])
    rows, cols, w = [], [], []
    for di, dj in steps:
        # a and b are the cells (i, j) and (i + di, j + dj) wherever both lie in the grid
        ia, ib = slice(0, X - di), slice(di, X)
        ja, jb = (slice(0, Y - dj), slice(dj, Y)) if dj >= 0 else (slice(-dj, Y), slice(0, Y + dj))
        ok = free[ia, ja] & free[ib, jb]
        if di and dj:
            # no corner cutting: both orthogonal neighbours must be free as well
            ok &= free[ib, ja] & free[ia, jb]
        rows.append(node[ia, ja][ok])
        cols.append(node[ib, jb][ok])
        w.append(np.full(int(ok.sum()), nav.cell * (math.sqrt(2.0) if di and dj else 1.0)))
    n = int(free.sum())
    return coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr(), node


def _corners(points: np.ndarray) -> np.ndarray:
    """Keep only the turning points of a polyline (m, 2) float64, metres: drop repeated points and points on a
    straight run; returns (k, 2) float64, k <= m."""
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
        cross = u[0] * v[1] - u[1] * v[0]
        if abs(cross) > 1e-9 * max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12) or float(u @ v) < 0:
            keep.append(pts[k])
    keep.append(pts[-1])
    return np.asarray(keep)


def segment_free(nav: NavGrid, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether every cell the segment a -> b ((2,) float world x, y, metres) passes through is free.

    Exact: the segment is cut where it crosses grid lines, and the cell holding the middle of each piece is
    tested; a piece that only touches a cell at a grid corner does not enter it (``sightlines.segment_free``).
    """
    return bool(sightlines.segment_free(nav.free, float(nav.origin[0]), float(nav.origin[1]), float(nav.cell),
                                        float(a[0]), float(a[1]), float(b[0]), float(b[1])))


def pull_string(nav: NavGrid, points: np.ndarray) -> np.ndarray:
    """Shorten a free polyline (m, 2) float world x, y, metres by line of sight: from each kept point, go straight
    to the last point of the rest that it sees over free cells. The ends stay; the result ((k, 2) float64, a
    subset of the points) stays in free cells wherever the input did."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    if len(pts) <= 2:
        return pts
    return pts[sightlines.pull(nav.free, float(nav.origin[0]), float(nav.origin[1]), float(nav.cell), pts)]


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (m, 2) float, metres."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


@dataclass
class PathTable:
    """Shortest paths from every robot to every viewpoint."""

    cost: np.ndarray
    """(R, V) float64 path lengths, metres; inf where unreachable"""
    paths: list = field(default_factory=list)
    """paths[r][v]: (m, 2) float64 world polyline, metres, from the robot to the viewpoint (its corners), or None"""
    start_ok: np.ndarray = None  # type: ignore[assignment]
    """(R,) bool: the robot stands in (or snaps to) a free cell"""
    goal_ok: np.ndarray = None  # type: ignore[assignment]
    """(V,) bool: the viewpoint lies in (or snaps to) a free cell"""


def shortest_paths(nav: NavGrid, starts: np.ndarray, goals: np.ndarray, connectivity: int = 8,
                   snap_radius: float = 0.3, smooth: bool = False) -> PathTable:
    """Dijkstra from every start to every goal on the free cells.

    starts : (R, 2), goals : (V, 2) float world x, y, metres; connectivity : 4 or 8; snap_radius : how far
    (metres) a start or goal in a blocked cell may move to a free one. A path runs from the start
    to its cell's centre, along the cells, to the goal cell's centre and on to the
    goal; it is returned as its turning points, and its cost is its length.
    ``smooth``: shorten each path by line of sight over the free cells (``pull_string``); a start or goal
    snapped from a blocked cell keeps its short connector to the free cell it snapped to.
    """
    from scipy.sparse.csgraph import dijkstra

    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    R, V = len(starts), len(goals)
    table = PathTable(cost=np.full((R, V), np.inf), paths=[[None] * V for _ in range(R)],
                      start_ok=np.zeros(R, dtype=bool), goal_ok=np.zeros(V, dtype=bool))
    if R == 0 or V == 0 or not nav.free.any():
        return table
    graph, node = _graph(nav, connectivity)
    s_cells = [nav.snap(p, snap_radius) for p in starts]
    g_cells = [nav.snap(p, snap_radius) for p in goals]
    table.start_ok[:] = [c is not None for c in s_cells]
    table.goal_ok[:] = [c is not None for c in g_cells]
    src = [r for r in range(R) if s_cells[r] is not None]
    if not src:
        return table
    src_nodes = [int(node[s_cells[r][0], s_cells[r][1]]) for r in src]
    dist, pred = dijkstra(graph, directed=False, indices=src_nodes, return_predecessors=True)
    cell_of_node = np.argwhere(nav.free)
    for row, r in enumerate(src):
        for v in range(V):
            if g_cells[v] is None:
                continue
            g = int(node[g_cells[v][0], g_cells[v][1]])
            if not np.isfinite(dist[row, g]):
                continue
            chain = [g]
            while chain[-1] != src_nodes[row]:
                chain.append(int(pred[row, chain[-1]]))
            centres = nav.cell_center(cell_of_node[np.asarray(chain[::-1])])
            if smooth:
                head = [starts[r]] if nav.is_free(starts[r][None])[0] else []
                tail = [goals[v]] if nav.is_free(goals[v][None])[0] else []
                pulled = pull_string(nav, np.vstack(head + [centres] + tail))
                centres = pulled[1 if head else 0:len(pulled) - (1 if tail else 0)]
            path = _corners(np.vstack([starts[r], centres, goals[v]]))
            table.paths[r][v] = path
            table.cost[r, v] = polyline_length(path)
    return table


def distance_field(nav: NavGrid, start: Sequence[float], connectivity: int = 8, snap_radius: float = 0.3) -> np.ndarray:
    """(X, Y) float64 path length in metres from ``start`` ((2,) world x, y) to every cell's centre over the free
    cells (one Dijkstra), the start's own way to its cell's centre included; inf where unreachable, and
    everywhere when the start cannot snap to a free cell. A viewpoint's cost is then a lookup
    (``field_lookup``), not a path search; it is the grid path's length, before ``pull_string`` shortens it."""
    from scipy.sparse.csgraph import dijkstra

    out = np.full(nav.shape, np.inf)
    cell = nav.snap(start, snap_radius) if nav.free.any() else None
    if cell is None:
        return out
    graph, node = _graph(nav, connectivity)
    dist = dijkstra(graph, directed=False, indices=int(node[cell[0], cell[1]]))
    lead = float(np.linalg.norm(nav.cell_center(np.asarray(cell)[None])[0] - np.asarray(start, dtype=np.float64)))
    out[nav.free] = dist + lead
    return out


def field_lookup(nav: NavGrid, field_: np.ndarray, xy: np.ndarray, snap_radius: float = 0.3) -> np.ndarray:
    """(n,) float64 metres: a distance field's value at points xy (n, 2) (``distance_field``), plus the way from
    each point to the centre of the free cell it stands in or snaps to; inf where it snaps to none."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(xy), np.inf)
    for k, p in enumerate(xy):
        cell = nav.snap(p, snap_radius)
        if cell is not None:
            out[k] = field_[cell[0], cell[1]] + float(np.linalg.norm(nav.cell_center(np.asarray(cell)[None])[0] - p))
    return out


def assign(cost: np.ndarray) -> Optional[list[tuple[int, int]]]:
    """The Hungarian method on a cost matrix (R, V) float (path lengths, metres) with R >= V; inf marks a
    forbidden pair.

    returns : (robot, viewpoint) pairs, one per viewpoint, with the least total
    cost; None when no assignment gives every viewpoint its own robot.
    """
    from scipy.optimize import linear_sum_assignment

    cost = np.asarray(cost, dtype=np.float64)
    if cost.shape[1] == 0:
        return []
    try:
        rows, cols = linear_sum_assignment(cost)
    except ValueError:
        return None
    if len(cols) < cost.shape[1] or not np.all(np.isfinite(cost[rows, cols])):
        return None
    return sorted(zip(rows.tolist(), cols.tolist()))
