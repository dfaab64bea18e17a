"""`allocate` (paper §3.5.2): assign the selected viewpoints to supervising robots by shortest-path cost.

The 2D navigation grid is the op's 3D grid M(E) projected over the supervising
robots' height band, plus the construction robot where it stands at the op's
first state, with every cell outside the floor blocked, inflated by the robots'
footprint radius. Shortest paths (Dijkstra, scipy's csgraph) run on the free
cells, 4- or 8-connected (a diagonal step costs sqrt(2) cells and never cuts a
blocked corner), then (``allocate.smooth_paths``) shortened by line of sight over
the free cells. The path lengths from every robot's current base to every
viewpoint's base form the cost matrix of a linear assignment problem, solved by
the Hungarian method (``scipy.optimize.linear_sum_assignment``). The grid, the
paths and the assignment are ``navigation``'s; this module reads the op's
inputs, falls back to the next-ranked solution and writes the result.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from .artifacts import StagedOutputs, write_manifest
from .bim.scene import Scene
from .config import RunConfig
from .errors import ViewselError
from .navigation import NavGrid, PathTable, assign, box_footprints, build_nav_grid, shortest_paths
from .records import Assignment, Op, camera_entries
from .selection.coverage import combination_coverage

STAGE = "allocate"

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
    face), 0 where the scene has no floor object (docs/formats.md, conventions).
    """
    import shapely

    polys = [p.buffer(0) for p in scene.floor_polygons]
    floor = shapely.union_all(polys) if polys else None
    return floor, scene.floor_height


def current_robots(op: Op, cfg: RunConfig) -> tuple[list[Robot], Optional[Path]]:
    """Where the supervising robots stand before this op, and the assignment.json that says so (None: the config)."""
    fleet = cfg.robots.supervising.fleet
    prev = op.previous
    if prev is None:
        return [Robot(r.id, float(r.start[0]), float(r.start[1]), math.radians(r.yaw_deg)) for r in fleet], None
    path = prev.path("assignment.json")
    if not path.exists():
        raise ViewselError(f"{path}: assignment file not found; the previous op leaves the robots there; run "
                           f"`viewsel allocate {prev.dir}` first")
    by_id = {a["robot"]: a for a in prev.assignment.assignments}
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
    """The cameras of one Pareto solution and their metrics, as allocate needs them."""

    solution: Optional[int]
    cameras: list
    """each: dict with base [x, y, yaw], arm, cam2world, candidate, d_envelope and (place) d_object"""
    metrics: dict
    """coverage, distance and, for a place, avg_visibility, visibility_per_state, target_coverage"""


def _solution_viewpoints(op: Op, j: int) -> Viewpoints:
    """The cameras of pareto.json's solution j (candidates.npz, poses.npz) and their metrics (pareto.json, and
    for a place visibility.npz and the target masks)."""
    combo = op.pareto.combos[j]
    sol = op.pareto["solutions"][j]
    cand = op.candidates
    metrics: dict = {"coverage": sol.get("coverage"), "distance": sol.get("distance")}
    if cand.has_target:
        vis = op.visibility
        metrics["avg_visibility"] = float(vis.solution_avg_visibility[j])
        metrics["visibility_per_state"] = vis.solution_vis_per_state[j].tolist()
        metrics["target_coverage"] = combination_coverage(cand.target_mask, combo, 8 * int(op.info["K"]))
    else:
        metrics["avg_visibility"] = None
    return Viewpoints(solution=j, cameras=camera_entries(cand, op.poses, combo), metrics=metrics)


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
    fig, ax = plt.subplots(figsize=(7, 7), dpi=150)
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
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    key = [Patch(fc="#ffffff", ec="#999999", label="free cell"),
           Patch(fc="#d9d9d9", ec="#999999", label="blocked for the base's centre: the footprint would touch"),
           Patch(fc="#6e6e6e", ec="#999999", label="blocked: an obstacle in the height band, the construction "
                                                   "robot, no floor"),
           Line2D([], [], color="#2b7bba", lw=1.2, label="floor outline"),
           Line2D([], [], color="#444444", lw=2, label="path (colour: robot)"),
           Line2D([], [], color="#444444", marker="o", mec="k", ls="none", label="start (arrow: heading)"),
           Line2D([], [], color="#444444", marker="*", ms=11, mec="k", ls="none",
                  label="goal, the viewpoint's base (arrow: heading)")]
    ax.legend(handles=key, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None}, bbox_inches="tight")
    plt.close(fig)


def _op_nav_grid(op: Op, cfg: RunConfig) -> tuple[NavGrid, object, float, list[Path]]:
    """The op's inflated 2D grid: (grid, floor geometry or None, floor height in metres, the files it read)."""
    acfg = cfg.allocate
    floor, floor_z = floor_of_scene(op.scene)
    read = [op.scene_path]
    obstacles = []
    if acfg.block_construction_robot and op.path("trajectory.npz").exists():
        tr = op.trajectory
        lo, hi = acfg.height_band
        obstacles = box_footprints(tr.box_center[0], tr.box_rotation[0], tr.box_extent, floor_z + lo, floor_z + hi)
        read.append(op.path("trajectory.npz"))
    nav = build_nav_grid(op.grid, floor, floor_z, acfg.height_band, cfg.robots.supervising.footprint_radius,
                         obstacles)
    return nav, floor, floor_z, read


def _reachable_solution(op: Op, cfg: RunConfig, nav: NavGrid, robots: list[Robot], first: Viewpoints) -> tuple[Viewpoints, PathTable, list[tuple[int, int]], Optional[str],
                                                    list[Path]]:
    """The selected solution, or (``allocate.fallback_to_next_solution``) the next-ranked one every viewpoint of
    which gets its own robot: (its viewpoints, their paths, (robot, viewpoint) pairs, why the selection could not
    be allocated or None, the files read for the fall-back)."""
    acfg = cfg.allocate
    starts = np.array([[r.x, r.y] for r in robots], dtype=np.float64)
    chosen = first.solution
    ranking = op.selection.ranking
    later = ranking[ranking.index(chosen) + 1:] if chosen in ranking else [j for j in ranking if j != chosen]
    read: list[Path] = []
    vp = first
    first_reason = None
    tried = 0
    while True:
        tried += 1
        goals = np.array([[c["base"][0], c["base"][1]] for c in vp.cameras], dtype=np.float64).reshape(-1, 2)
        table = shortest_paths(nav, starts, goals, acfg.connectivity, acfg.snap_radius, acfg.smooth_paths)
        pairs = assign(table.cost)
        if pairs is not None:
            return vp, table, pairs, first_reason, read
        reason = _unreachable_reason(vp, table, robots)
        if first_reason is None:
            first_reason = reason
        if not acfg.fallback_to_next_solution:
            raise ViewselError(f"{op.name}: {reason}; set allocate.fallback_to_next_solution: true to use the "
                               f"next-ranked Pareto solution, or move the robots' starts (robots.supervising.fleet)")
        if not read and later:
            read += [op.path(f) for f in ("pareto.json", "candidates.npz", "poses.npz")]
            if op.candidates.has_target:
                read.append(op.path("visibility.npz"))
        vp = None
        while later and vp is None:
            nxt = _solution_viewpoints(op, later.pop(0))
            vp = nxt if len(nxt.cameras) <= len(robots) else None
        if vp is None:
            why = "selection.json has no ranking" if not ranking else f"tried {tried} ranked Pareto solution(s)"
            raise ViewselError(f"{op.name}: {first_reason}, and no other Pareto solution can be reached ({why}); "
                               f"free the way or move the robots' starts (robots.supervising.fleet)")


def _moves(robots: list[Robot], vp: Viewpoints, table: PathTable, pairs: list[tuple[int, int]]) -> list[dict]:
    """assignment.json's entry per robot: its start, goal and path; a robot without a viewpoint stays."""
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
    return entries


def allocate_op(op_dir: Path, cfg: RunConfig) -> tuple[dict, dict]:
    """Compute an op's assignment: (assignment.json content, details: nav grid, floor, robots, inputs, note)."""
    op = Op(op_dir)
    acfg = cfg.allocate
    selection = op.selection
    robots, prev_path = current_robots(op, cfg)
    inputs = [op.path("selection.json"), op.path("env_ogm.npz")]
    if prev_path is not None:
        inputs.append(prev_path)
    nav, floor, floor_z, read = _op_nav_grid(op, cfg)
    inputs += read

    chosen = selection["solution"]
    first = Viewpoints(solution=chosen, cameras=list(selection.cameras), metrics=dict(selection["metrics"]))
    if len(first.cameras) > len(robots):
        raise ViewselError(f"{op.path('selection.json')}: {len(first.cameras)} viewpoints but only {len(robots)} "
                           "supervising robots in robots.supervising.fleet; add robots or re-run optimize with this "
                           "config")
    vp, table, pairs, first_reason, read = _reachable_solution(op, cfg, nav, robots, first)
    inputs += read

    entries = _moves(robots, vp, table, pairs)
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
        "metrics": vp.metrics,
    }
    details = {"nav": nav, "floor": floor, "robots": robots, "inputs": inputs, "fell_back": fell_back,
               "reason": first_reason}
    return out, details


def run(op_dir: Path, cfg: RunConfig, console=None) -> str:
    """`viewsel allocate OP_DIR`: write assignment.json (and allocation.png) and allocate.manifest.json."""
    t0 = time.perf_counter()
    op_dir = Path(op_dir)
    out, det = allocate_op(op_dir, cfg)
    outputs = ["assignment.json"] + (["allocation.png"] if cfg.allocate.picture else [])
    with StagedOutputs(op_dir) as st:
        Assignment(out, st / "assignment.json").save(st / "assignment.json")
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
