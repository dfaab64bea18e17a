"""`allocate` (paper §3.5.2): assign the selected viewpoints to supervising robots by shortest-path cost.

The 2D navigation grid is the op's 3D grid M(E) projected over the supervising
robots' height band, plus the construction robot where it stands at the op's
first state, with every cell outside the floor blocked, inflated by the robots'
footprint radius. Shortest paths (Dijkstra, scipy's csgraph) run on the free
cells, 4- or 8-connected (a diagonal step costs sqrt(2) cells and never cuts a
blocked corner), then (``allocate.smooth_paths``) shortened by line of sight over
the free cells. The path lengths from every robot's current base to every
viewpoint's base form the cost matrix of a linear assignment problem, solved by
the Hungarian method (``scipy.optimize.linear_sum_assignment``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .artifacts import (StagedOutputs, op_dirs, read_json, read_npz, require_op_dir, run_dir_of_op, write_json,
                        write_manifest)
from .bim.scene import Scene, load_scene
from .config import RunConfig
from .errors import ViewselError
from .geometry import obb_corners
from .ogm import Grid, band_occupancy, load_grid

STAGE = "allocate"

# Box edges as pairs of corner indices: DESIGN §4's corner order numbers a corner 4 sx + 2 sy + sz (bits).
_BOX_EDGES = np.array([(i, i ^ b) for i in range(8) for b in (1, 2, 4) if i < i ^ b])


# --------------------------------------------------------------------------- the 2D navigation grid


@dataclass
class NavGrid:
    """A 2D grid of cells the supervising robots' base centre may occupy.

    Cell (i, j) spans origin + [i, i+1) * cell along x and [j, j+1) * cell along y.
    """

    free: np.ndarray
    """(X, Y) bool: the robot's base centre may stand at the cell's centre"""
    blocked_raw: np.ndarray
    """(X, Y) bool: cells blocked before inflation (obstacles, construction robot, outside the floor)"""
    origin: np.ndarray
    """(2,) float, world x, y of cell (0, 0)'s min corner"""
    cell: float
    """edge length, metres"""

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.free.shape)  # type: ignore[return-value]

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world x, y -> (n, 2) int cell indices (may lie outside the grid)."""
        return np.floor((np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin) / self.cell).astype(np.int64)

    def cell_center(self, ij: np.ndarray) -> np.ndarray:
        """(n, 2) int cell indices -> (n, 2) world x, y of the cell centres."""
        return self.origin + (np.asarray(ij, dtype=np.float64).reshape(-1, 2) + 0.5) * self.cell

    def inside(self, ij: np.ndarray) -> np.ndarray:
        """(n, 2) int cell indices -> (n,) bool: which lie inside the grid."""
        ij = np.asarray(ij).reshape(-1, 2)
        return np.all((ij >= 0) & (ij < np.asarray(self.shape)), axis=1)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world x, y -> (n,) bool: inside the grid and in a free cell."""
        ij = self.world_to_cell(xy)
        ok = self.inside(ij)
        out = np.zeros(len(ij), dtype=bool)
        out[ok] = self.free[ij[ok, 0], ij[ok, 1]]
        return out

    def snap(self, xy: Sequence[float], radius: float) -> Optional[np.ndarray]:
        """The free cell (2,) int holding xy, else the free cell whose centre is nearest xy within radius, else None."""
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

    box_center : (L, 3), box_rotation : (L, 3, 3), box_extent : (L, 3), metres. Boxes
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


# --------------------------------------------------------------------------- shortest paths


def _graph(nav: NavGrid, connectivity: int):
    """Sparse undirected graph over the free cells (node = rank of the cell in row-major order)."""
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
    """Keep only the turning points of a polyline (m, 2): drop repeated points and points on a straight run."""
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
    """Whether every cell the segment a -> b (world x, y, metres) passes through is free.

    Exact: the segment is cut where it crosses grid lines, and the cell holding the middle of each piece is
    tested; a piece that only touches a cell at a grid corner does not enter it.
    """
    ua = (np.asarray(a, dtype=np.float64) - nav.origin) / nav.cell
    ub = (np.asarray(b, dtype=np.float64) - nav.origin) / nav.cell
    d = ub - ua
    ts = [np.array([0.0, 1.0])]
    for k in range(2):
        if d[k] != 0.0:
            lo, hi = sorted((ua[k], ub[k]))
            lines = np.arange(math.ceil(lo), math.floor(hi) + 1, dtype=np.float64)
            ts.append((lines - ua[k]) / d[k])
    t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
    mids = (t[:-1] + t[1:]) / 2.0 if len(t) > 1 else np.zeros(1)
    cells = np.floor(ua + mids[:, None] * d).astype(np.int64)
    if not nav.inside(cells).all():
        return False
    return bool(nav.free[cells[:, 0], cells[:, 1]].all())


def pull_string(nav: NavGrid, points: np.ndarray) -> np.ndarray:
    """Shorten a free polyline (m, 2) by line of sight: from each kept point, go straight to the last point of
    the rest that it sees over free cells. The ends stay; the result stays in free cells wherever the input did."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts
    keep = [0]
    i = 0
    while i < len(pts) - 1:
        j = i + 1
        while j + 1 < len(pts) and segment_free(nav, pts[i], pts[j + 1]):
            j += 1
        keep.append(j)
        i = j
    return pts[keep]


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (m, 2), metres."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


@dataclass
class PathTable:
    """Shortest paths from every robot to every viewpoint."""

    cost: np.ndarray
    """(R, V) float path lengths, metres; inf where unreachable"""
    paths: list = field(default_factory=list)
    """paths[r][v]: (m, 2) world polyline from the robot to the viewpoint (its corners), or None"""
    start_ok: np.ndarray = None  # type: ignore[assignment]
    """(R,) bool: the robot stands in (or snaps to) a free cell"""
    goal_ok: np.ndarray = None  # type: ignore[assignment]
    """(V,) bool: the viewpoint lies in (or snaps to) a free cell"""


def shortest_paths(nav: NavGrid, starts: np.ndarray, goals: np.ndarray, connectivity: int = 8,
                   snap_radius: float = 0.3, smooth: bool = False) -> PathTable:
    """Dijkstra from every start to every goal on the free cells.

    starts : (R, 2), goals : (V, 2) world x, y, metres. A path runs from the start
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


def assign(cost: np.ndarray) -> Optional[list[tuple[int, int]]]:
    """The Hungarian method on a cost matrix (R, V) with R >= V; inf marks a forbidden pair.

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


# --------------------------------------------------------------------------- the op's inputs


@dataclass
class Robot:
    """A supervising robot's id and current base pose."""

    id: str
    x: float
    y: float
    yaw: float


def floor_of_scene(scene: Scene):
    """(floor polygons as one shapely geometry or None, floor height in metres) of a scene.

    The floor height is the highest vertex of the floor-role meshes (their top
    face), 0 where the scene has no floor object (DESIGN §3).
    """
    import shapely

    polys = [p.buffer(0) for p in scene.floor_polygons]
    floor = shapely.union_all(polys) if polys else None
    return floor, scene.floor_height


def _previous_op(op_dir: Path) -> Optional[Path]:
    ops = op_dirs(run_dir_of_op(op_dir))
    names = [p.name for p in ops]
    if op_dir.name not in names:
        return None
    i = names.index(op_dir.name)
    return ops[i - 1] if i > 0 else None


def current_robots(op_dir: Path, cfg: RunConfig) -> tuple[list[Robot], Optional[Path]]:
    """Where the supervising robots stand before this op, and the assignment.json that says so (None: the config)."""
    fleet = cfg.robots.supervising.fleet
    prev = _previous_op(op_dir)
    if prev is None:
        return [Robot(r.id, float(r.start[0]), float(r.start[1]), math.radians(r.yaw_deg)) for r in fleet], None
    path = prev / "assignment.json"
    data = read_json(path, "assignment", required=("assignments",),
                     hint=f"the previous op leaves the robots there; run `viewsel allocate {prev}` first")
    by_id = {a["robot"]: a for a in data["assignments"]}
    ids = [r.id for r in fleet]
    if sorted(by_id) != sorted(ids):
        raise ViewselError(f"{path}: robots {sorted(by_id)} differ from robots.supervising.fleet {ids}; "
                           f"re-run allocate on the earlier ops with this config")
    robots = []
    for rid in ids:
        gx, gy, gyaw = by_id[rid]["goal"]
        robots.append(Robot(rid, float(gx), float(gy), float(gyaw)))
    return robots, path


@dataclass
class Viewpoints:
    """The cameras of one Pareto solution, as allocate needs them."""

    solution: Optional[int]
    cameras: list
    """each: dict with base [x, y, yaw], arm, cam2world, candidate, d_envelope and (place) d_object"""
    coverage: Optional[float] = None
    distance: Optional[float] = None


def _solution_viewpoints(op_dir: Path, pareto: dict, j: int, cache: dict) -> Viewpoints:
    """The cameras of pareto.json's solution j, from candidates.npz and poses.npz."""
    if "cand" not in cache:
        cache["cand"] = read_npz(op_dir / "candidates.npz", "candidates",
                                 required=("pose_index", "cam2world", "d_envelope"))
        cache["poses"] = read_npz(op_dir / "poses.npz", "poses", required=("base", "arm"))
    cand, poses = cache["cand"], cache["poses"]
    sol = pareto["solutions"][j]
    cams = []
    for c in sol["candidates"]:
        c = int(c)
        pi = int(cand["pose_index"][c])
        cam = {"candidate": c, "cam2world": cand["cam2world"][c].tolist(), "base": poses["base"][pi].tolist(),
               "arm": poses["arm"][pi].tolist(), "d_envelope": float(cand["d_envelope"][c])}
        if "d_object" in cand:
            cam["d_object"] = float(cand["d_object"][c])
        cams.append(cam)
    return Viewpoints(solution=j, cameras=cams, coverage=sol.get("coverage"), distance=sol.get("distance"))


# --------------------------------------------------------------------------- the stage


def _fmt_xy(xy) -> str:
    return f"({xy[0]:.2f}, {xy[1]:.2f})"


def _unreachable_reason(vp: Viewpoints, table: PathTable, robots: list[Robot]) -> str:
    """Which viewpoints of a solution no robot can reach (index and base), or why they cannot all be matched."""
    dead = [v for v in range(len(vp.cameras)) if not np.isfinite(table.cost[:, v]).any()]
    if dead:
        parts = []
        for v in dead:
            why = "" if table.goal_ok[v] else " (it stands in a blocked cell)"
            parts.append(f"viewpoint {v} at base {_fmt_xy(vp.cameras[v]['base'])}{why}")
        return "; ".join(parts) + " cannot be reached by any supervising robot"
    reach = ", ".join(f"viewpoint {v}: " + "/".join(robots[r].id for r in range(len(robots))
                                                    if np.isfinite(table.cost[r, v]))
                      for v in range(len(vp.cameras)))
    return f"the viewpoints cannot each get their own robot ({reach})"


def _draw(path: Path, nav: NavGrid, floor, robots: list[Robot], entries: list[dict], title: str) -> None:
    """allocation.png: the 2D grid (blocked, inflated), the floor outline, starts, paths and goals with headings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    X, Y = nav.shape
    extent = (nav.origin[0], nav.origin[0] + X * nav.cell, nav.origin[1], nav.origin[1] + Y * nav.cell)
    layer = np.where(nav.blocked_raw, 2, np.where(nav.free, 0, 1)).T
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    ax.imshow(layer, origin="lower", extent=extent, cmap=ListedColormap(["#ffffff", "#d9d9d9", "#6e6e6e"]),
              vmin=0, vmax=2, interpolation="nearest")
    if floor is not None:
        geoms = getattr(floor, "geoms", [floor])
        for g in geoms:
            for ring in [g.exterior, *g.interiors]:
                xs, ys = ring.xy
                ax.plot(xs, ys, color="#2b7bba", lw=1.2)
    colors = plt.get_cmap("tab10")
    for k, (robot, e) in enumerate(zip(robots, entries)):
        col = colors(k % 10)
        pts = np.asarray(e["path"], dtype=np.float64).reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], "-", color=col, lw=2)
        ax.plot(*e["start"], "o", color=col, ms=8, mec="k")
        ax.quiver(e["start"][0], e["start"][1], math.cos(robot.yaw), math.sin(robot.yaw), color=col,
                  angles="xy", scale_units="inches", scale=3, width=0.004)
        gx, gy, gyaw = e["goal"]
        ax.plot(gx, gy, "*", color=col, ms=13, mec="k")
        ax.quiver(gx, gy, math.cos(gyaw), math.sin(gyaw), color=col, angles="xy", scale_units="inches", scale=2,
                  width=0.006)
        # v1, v2, ... as in Table 3 (camera index + 1)
        label = e["robot"] + (f" -> v{e['camera'] + 1} ({e['path_length']:.2f} m)" if e["camera"] is not None
                              else " (stays)")
        ax.annotate(label, (e["start"][0], e["start"][1]), textcoords="offset points", xytext=(6, 6), fontsize=8,
                    color=col)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None})
    plt.close(fig)


def allocate_op(op_dir: Path, cfg: RunConfig) -> tuple[dict, dict]:
    """Compute an op's assignment: (assignment.json content, details: nav grid, floor, robots, inputs, note)."""
    op_dir = require_op_dir(Path(op_dir))
    acfg = cfg.allocate
    sel_path = op_dir / "selection.json"
    selection = read_json(sel_path, "selection", required=("cameras",), hint=f"run `viewsel visibility {op_dir}` first")
    robots, prev_path = current_robots(op_dir, cfg)
    inputs = [sel_path, op_dir / "env_ogm.npz"]
    if prev_path is not None:
        inputs.append(prev_path)

    run_dir = run_dir_of_op(op_dir)
    scene_path = run_dir / "bim" / "scene.json"
    floor, floor_z = floor_of_scene(load_scene(run_dir))
    inputs.append(scene_path)
    grid = load_grid(op_dir / "env_ogm.npz")
    obstacles = []
    traj_path = op_dir / "trajectory.npz"
    if acfg.block_construction_robot and traj_path.exists():
        traj = read_npz(traj_path, "trajectory", required=("box_center", "box_rotation", "box_extent"))
        if len(traj["box_center"]):
            lo, hi = acfg.height_band
            obstacles = box_footprints(traj["box_center"][0], traj["box_rotation"][0], traj["box_extent"],
                                       floor_z + lo, floor_z + hi)
        inputs.append(traj_path)
    nav = build_nav_grid(grid, floor, floor_z, acfg.height_band, cfg.robots.supervising.footprint_radius, obstacles)
    starts = np.array([[r.x, r.y] for r in robots], dtype=np.float64)

    chosen = selection.get("solution")
    first = Viewpoints(solution=chosen, cameras=list(selection["cameras"]),
                       coverage=(selection.get("metrics") or {}).get("coverage"),
                       distance=(selection.get("metrics") or {}).get("distance"))
    if len(first.cameras) > len(robots):
        raise ViewselError(f"{sel_path}: {len(first.cameras)} viewpoints but only {len(robots)} supervising robots in "
                           f"robots.supervising.fleet; add robots or re-run optimize with this config")

    ranking = [int(j) for j in selection.get("ranking") or []]
    later = ranking[ranking.index(chosen) + 1:] if chosen in ranking else [j for j in ranking if j != chosen]
    cache: dict = {}
    pareto = None
    vp = first
    first_reason = None
    tried = 0
    while True:
        tried += 1
        goals = np.array([[c["base"][0], c["base"][1]] for c in vp.cameras], dtype=np.float64).reshape(-1, 2)
        table = shortest_paths(nav, starts, goals, acfg.connectivity, acfg.snap_radius, acfg.smooth_paths)
        pairs = assign(table.cost)
        if pairs is not None:
            break
        reason = _unreachable_reason(vp, table, robots)
        if first_reason is None:
            first_reason = reason
        if not acfg.fallback_to_next_solution:
            raise ViewselError(f"{op_dir.name}: {reason}; set allocate.fallback_to_next_solution: true to use the "
                               f"next-ranked Pareto solution, or move the robots' starts (robots.supervising.fleet)")
        if pareto is None and later:
            pareto = read_json(op_dir / "pareto.json", "pareto", required=("solutions",))
            inputs += [op_dir / "pareto.json", op_dir / "candidates.npz", op_dir / "poses.npz"]
        vp = None
        while later and vp is None:
            nxt = _solution_viewpoints(op_dir, pareto, later.pop(0), cache)
            vp = nxt if len(nxt.cameras) <= len(robots) else None
        if vp is None:
            why = "selection.json has no ranking" if not ranking else f"tried {tried} ranked Pareto solution(s)"
            raise ViewselError(f"{op_dir.name}: {first_reason}, and no other Pareto solution can be reached ({why}); "
                               f"free the way or move the robots' starts (robots.supervising.fleet)")

    by_robot = {r: v for r, v in pairs}
    entries = []
    for r, robot in enumerate(robots):
        v = by_robot.get(r)
        if v is None:
            entries.append({"robot": robot.id, "camera": None, "start": [robot.x, robot.y],
                            "goal": [robot.x, robot.y, robot.yaw], "path": [[robot.x, robot.y]], "path_length": 0.0})
            continue
        base = vp.cameras[v]["base"]
        entries.append({"robot": robot.id, "camera": v, "start": [robot.x, robot.y],
                        "goal": [float(base[0]), float(base[1]), float(base[2])],
                        "path": table.paths[r][v].tolist(), "path_length": float(table.cost[r, v])})
    fell_back = vp is not first
    out = {
        "solution": vp.solution,
        "fallback_from": chosen if fell_back else None,
        "fallback_reason": first_reason if fell_back else None,
        "viewpoints": [{k: c[k] for k in ("candidate", "base", "arm", "cam2world", "d_envelope", "d_object") if k in c}
                       for c in vp.cameras],
        "assignments": entries,
        "total_cost": float(sum(e["path_length"] for e in entries)),
        "cost_matrix": [[float(x) if np.isfinite(x) else None for x in row] for row in table.cost],
        "grid": {"cell": nav.cell, "origin": nav.origin.tolist(), "shape": list(nav.shape), "floor_z": floor_z,
                 "height_band": list(acfg.height_band), "footprint_radius": cfg.robots.supervising.footprint_radius,
                 "connectivity": acfg.connectivity},
    }
    if fell_back:
        out["metrics"] = {"coverage": vp.coverage, "distance": vp.distance}
    details = {"nav": nav, "floor": floor, "robots": robots, "inputs": inputs, "fell_back": fell_back,
               "reason": first_reason}
    return out, details


def run(op_dir: Path, cfg: RunConfig) -> str:
    """`viewsel allocate OP_DIR`: write assignment.json (and allocation.png) and allocate.manifest.json."""
    t0 = time.perf_counter()
    op_dir = Path(op_dir)
    out, det = allocate_op(op_dir, cfg)
    outputs = ["assignment.json"] + (["allocation.png"] if cfg.allocate.picture else [])
    with StagedOutputs(op_dir) as st:
        write_json(st / "assignment.json", "assignment", out)
        if cfg.allocate.picture:
            note = f", fallback to solution {out['solution']}" if det["fell_back"] else ""
            _draw(st / "allocation.png", det["nav"], det["floor"], det["robots"], out["assignments"],
                  f"{op_dir.name}: total path {out['total_cost']:.2f} m{note}")
    wall = time.perf_counter() - t0
    write_manifest(op_dir / f"{STAGE}.manifest.json", STAGE, cfg.section(STAGE), det["inputs"],
                   [op_dir / f for f in outputs], wall)
    moves = []
    for e in out["assignments"]:
        if e["camera"] is None:
            moves.append(f"{e['robot']} stays at {_fmt_xy(e['start'])}")
        else:
            moves.append(f"{e['robot']} -> viewpoint {e['camera']} at {_fmt_xy(e['goal'])} ({e['path_length']:.2f} m)")
    msg = f"allocate {op_dir.name}: " + "; ".join(moves) + f"; total {out['total_cost']:.2f} m"
    if det["fell_back"]:
        msg += (f". Fell back from Pareto solution {out['fallback_from']} to solution {out['solution']}: "
                f"{det['reason']}")
    return msg + f"; wrote {op_dir / 'assignment.json'}"
