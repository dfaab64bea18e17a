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
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.adapt.intrusions import planned_intrusions
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.navigation import grid2d, grid3d
from viewsel.navigation.fleet import RobotState as Robot, current_robots, load_model, start_point
from viewsel.navigation.grid2d import NavGrid, PathTable, assign
from viewsel.navigation.ways import Ways
from viewsel.records.arrays import camera_entries
from viewsel.records.docs import Assignment, Control
from viewsel.records.op import Op
from viewsel.run.provenance import Outcome
from viewsel.selection.coverage import combination_coverage

STAGE = "allocate"

# --------------------------------------------------------------------------- the op's inputs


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
        flying = "flight_path" in e
        ax.plot(pts[:, 0], pts[:, 1], "--" if flying else "-", color=col, lw=2)
        ax.plot(*e["start"], "^" if flying else "o", color=col, ms=8, mec="k")
        ax.quiver(e["start"][0], e["start"][1], math.cos(robot.yaw), math.sin(robot.yaw), color=col,
                  angles="xy", scale_units="inches", scale=3, width=0.004)
        gx, gy, gyaw = e["goal"]
        ax.plot(gx, gy, "*", color=col, ms=13, mec="k")
        ax.quiver(gx, gy, math.cos(gyaw), math.sin(gyaw), color=col, angles="xy", scale_units="inches", scale=2,
                  width=0.006)
        # v1, v2, ... as in Table 3 (camera index + 1)
        label = e["robot"] + (f" -> v{e['camera'] + 1} ({e['path_length']:.2f} m)" if e["camera"] is not None
                              else " (stays)")
        if flying and e["camera"] is not None:
            label += f", flies at {e['altitude']:.2f} m"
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
    if any("flight_path" in e for e in entries):
        key += [Line2D([], [], color="#444444", lw=2, ls="--", label="a drone's flight, seen from above (it flies "
                                                                     "over the grey cells)"),
                Line2D([], [], color="#444444", marker="^", mec="k", ls="none", label="a drone's start")]
    ax.legend(handles=key, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    # the floor and every path, a metre around them: M(E) reaches the robot's reach beyond the model
    pts = [np.asarray(e["path"], dtype=np.float64).reshape(-1, 2) for e in entries]
    if floor is not None:
        minx, miny, maxx, maxy = floor.bounds
        pts.append(np.array([[minx, miny], [maxx, maxy]]))
    pts = np.vstack(pts)
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    ax.set_xlim(max(lo[0], extent[0]), min(hi[0], extent[1]))
    ax.set_ylim(max(lo[1], extent[2]), min(hi[1], extent[3]))
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None}, bbox_inches="tight")
    plt.close(fig)


def _reachable_solution(op: Op, cfg: RunConfig, ways: Ways, robots: list[Robot], first: Viewpoints) -> tuple[
        Viewpoints, PathTable, list[tuple[int, int]], Optional[str], list[Path]]:
    """The selected solution, or (``allocate.fallback_to_next_solution``) the next-ranked one every viewpoint of
    which gets its own robot: (its viewpoints, their paths, (robot, viewpoint) pairs, why the selection could not
    be allocated or None, the files read for the fall-back)."""
    acfg = cfg.allocate
    chosen = first.solution
    ranking = op.selection.ranking
    later = ranking[ranking.index(chosen) + 1:] if chosen in ranking else [j for j in ranking if j != chosen]
    read: list[Path] = []
    vp = first
    first_reason = None
    tried = 0
    while True:
        tried += 1
        table = ways.table(vp.cameras)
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


def _moves(robots: list[Robot], vp: Viewpoints, table: PathTable, pairs: list[tuple[int, int]], ways: Ways,
           mixed: bool) -> list[dict]:
    """assignment.json's entry per robot: its start, goal and path; a robot without a viewpoint stays. A drone's
    entry adds its ``altitude`` at the goal and its 3D ``flight_path``; a mixed fleet's entries name their model."""
    by_robot = {r: v for r, v in pairs}
    entries = []
    for r, robot in enumerate(robots):
        m = ways.models[robot.model]
        v = by_robot.get(r)
        if v is None:
            e = {"robot": robot.id, "camera": None, "start": [robot.x, robot.y],
                 "goal": [robot.x, robot.y, robot.yaw], "path": [[robot.x, robot.y]], "path_length": 0.0}
            if m.aerial:
                e["altitude"] = robot.z
                e["flight_path"] = [start_point(robot, m, ways.floor_z).tolist()] if robot.z is not None else \
                    [[robot.x, robot.y, ways.floor_z]]
        else:
            base = vp.cameras[v]["base"]
            e = {"robot": robot.id, "camera": v, "start": [robot.x, robot.y],
                 "goal": [float(base[0]), float(base[1]), float(base[2])],
                 "path": table.paths[r][v].tolist(), "path_length": float(table.cost[r, v])}
            if m.aerial:
                e["altitude"] = float(vp.cameras[v]["arm"][0])
                e["flight_path"] = table.flight[r][v].tolist()
        if mixed:
            e = {"robot": e.pop("robot"), "model": m.name, **e}
        entries.append(e)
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
    ways = Ways(op, cfg, robots)
    ahead = planned_intrusions(cfg, op.name)  # adapt.plan_ahead: the known intrusions there at state 0 block ways
    if ahead:
        lo, hi = (ways.floor_z + h for h in acfg.height_band)
        ways = ways.moved(robots, [f for f in (i.footprint(np.array([0]), op.trajectory.t, lo, hi, ways.floor_z)
                                               for i in ahead) if f is not None])
    inputs += ways.read
    nav, floor, floor_z = ways.nav, ways.floor, ways.floor_z

    chosen = selection["solution"]
    first = Viewpoints(solution=chosen, cameras=list(selection.cameras), metrics=dict(selection["metrics"]))
    if len(first.cameras) > len(robots):
        raise ViewselError(f"{op.path('selection.json')}: {len(first.cameras)} viewpoints but only {len(robots)} "
                           "supervising robots in robots.supervising.fleet; add robots or re-run optimize with this "
                           "config")
    vp, table, pairs, first_reason, read = _reachable_solution(op, cfg, ways, robots, first)
    inputs += read

    mixed = cfg.robots.supervising.mixed
    entries = _moves(robots, vp, table, pairs, ways, mixed)
    fell_back = vp is not first
    out = {
        "solution": vp.solution,
        "fallback_from": chosen if fell_back else None,
        "fallback_reason": first_reason if fell_back else None,
        "viewpoints": [{k: c[k] for k in ("candidate", "model", "base", "arm", "cam2world", "d_envelope", "d_object")
                        if k in c} for c in vp.cameras],
        "assignments": entries,
        "total_cost": float(sum(e["path_length"] for e in entries)),
        "cost_matrix": [[float(x) if np.isfinite(x) else None for x in row] for row in table.cost],
        "grid": {"cell": nav.cell, "origin": nav.origin.tolist(), "shape": list(nav.shape), "floor_z": floor_z,
                 "height_band": list(acfg.height_band), "footprint_radius": ways.footprint_radius,
                 "connectivity": acfg.connectivity},
        "metrics": vp.metrics,
    }
    if ways.flights:
        out["flight_grids"] = {ways.models[g].name: {"cell": fg.cell, "origin": fg.origin.tolist(),
                                                     "shape": list(fg.free.shape),
                                                     "altitude": list(ways.models[g].altitude),
                                                     "body_radius": ways.models[g].body_radius}
                               for g, fg in ways.flights.items()}
    details = {"nav": nav, "floor": floor, "robots": robots, "inputs": inputs, "fell_back": fell_back,
               "reason": first_reason, "ways": ways}
    return out, details


def _headings(points: np.ndarray, start_yaw: float, goal_yaw: float) -> list[list[float]]:
    """Drive waypoints [x, y, heading]: the start at its current heading, each turning point heading for the next,
    and the goal turned to the viewpoint's heading (a differential drive turns in place at each)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = [[float(pts[0, 0]), float(pts[0, 1]), float(start_yaw)]]
    for k in range(len(pts) - 1):
        d = pts[k + 1] - pts[k]
        if np.linalg.norm(d) < 1e-9:
            continue
        out.append([float(pts[k, 0]), float(pts[k, 1]), math.atan2(d[1], d[0])])
    out.append([float(pts[-1, 0]), float(pts[-1, 1]), float(goal_yaw)])
    return out


def _path_clear(points: np.ndarray, grid, segment_free) -> bool:
    """Whether every segment of a path ((m, d) world points) passes free cells of ``grid`` (``segment_free(grid, a,
    b)``), the connector from a start or goal that stands in a cell that is not free excepted: an exact test
    passed it, and it snapped to the nearest free cell."""
    for k, (a, b) in enumerate(zip(points[:-1], points[1:])):
        connector = (k == 0 and not grid.is_free(a[None])[0]) or \
                    (k == len(points) - 2 and not grid.is_free(b[None])[0])
        if not connector and not segment_free(grid, a, b):
            return False
    return True


def control(op: Op, cfg: RunConfig, out: dict, ways: "Ways") -> tuple[dict, list[Path]]:
    """control.json's content (and the URDFs that name the joints): per robot its drive (or flight) and joint targets, each path checked against the
    op's grid: a ground robot's every segment over free cells of the inflated 2D grid (a connector from a start or
    goal snapped off a blocked cell excepted), a drone's every segment after its take-off over free cells of its
    3D flight grid."""
    robots = []
    names = {}
    urdfs = []
    for e, robot in zip(out["assignments"], ways.robots):
        m = ways.models[robot.model]
        if m.index not in names:
            model = load_model(cfg, m)
            names[m.index] = list(model.joint_names)
            urdfs.append(model.urdf_path)
        cam = out["viewpoints"][e["camera"]] if e["camera"] is not None else None
        q = list(cam["arm"]) if cam is not None else None
        entry = {"robot": e["robot"], "model": m.name, "kind": m.kind, "camera": e["camera"]}
        if m.aerial:
            pts = np.asarray(e["flight_path"], dtype=np.float64).reshape(-1, 3)
            flying = pts[1:] if robot.z is None and len(pts) > 1 else pts
            ok = _path_clear(flying, ways.flights[m.index], grid3d.segment_free3d)
            yaw0, yaw1 = robot.yaw, e["goal"][2]
            wps = []
            for k, p in enumerate(pts):
                if k + 1 < len(pts) and np.linalg.norm(pts[k + 1, :2] - p[:2]) > 1e-9:
                    yaw = math.atan2(pts[k + 1, 1] - p[1], pts[k + 1, 0] - p[0])
                else:
                    yaw = yaw1 if k == len(pts) - 1 else (wps[-1][3] if wps else yaw0)
                wps.append([float(p[0]), float(p[1]), float(p[2]), float(yaw)])
            entry["flight"] = {"waypoints": wps, "length": e["path_length"]}
        else:
            pts = np.asarray(e["path"], dtype=np.float64).reshape(-1, 2)
            ok = _path_clear(pts, ways.navs[m.index], grid2d.segment_free)
            entry["drive"] = {"waypoints": _headings(pts, robot.yaw, e["goal"][2]), "length": e["path_length"]}
        entry["collision_free"] = bool(ok)
        entry["joints"] = {n: float(v) for n, v in zip(names[m.index], q)} if q is not None else {}
        robots.append(entry)
    return {"op": op.name, "robots": robots}, urdfs


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """`viewsel allocate OP_DIR`: write assignment.json, control.json (and allocation.png); the runner writes the manifest."""
    op_dir = Path(op_dir)
    out, det = allocate_op(op_dir, cfg)
    outputs = ["assignment.json", "control.json"] + (["allocation.png"] if cfg.allocate.picture else [])
    ctl, urdfs = control(Op(op_dir), cfg, out, det["ways"])
    with StagedOutputs(op_dir) as st:
        Assignment(out, st / "assignment.json").save(st / "assignment.json")
        Control(ctl, st / "control.json").save(st / "control.json")
        if cfg.allocate.picture:
            note = f", fallback to solution {out['solution']}" if det["fell_back"] else ""
            _draw(st / "allocation.png", det["nav"], det["floor"], det["robots"], out["assignments"],
                  f"{op_dir.name}: total path {out['total_cost']:.2f} m{note}")
    moves = []
    for e in out["assignments"]:
        if e["camera"] is None:
            moves.append(f"{e['robot']} stays at {_fmt_xy(e['start'])}")
        else:
            moves.append(f"{e['robot']} -> viewpoint {e['camera']} at {_fmt_xy(e['goal'])} ({e['path_length']:.2f} m)")
    msg = f"allocate {op_dir.name}: " + "; ".join(moves) + f"; total {out['total_cost']:.2f} m"
    blocked = [r["robot"] for r in ctl["robots"] if not r["collision_free"]]
    if blocked:
        msg += f"; WARNING: the paths of {', '.join(blocked)} cross blocked cells of the op's grid (control.json)"
    if det["fell_back"]:
        msg += (f". Fell back from Pareto solution {out['fallback_from']} to solution {out['solution']}: "
                f"{det['reason']}")
    message = msg + f"; wrote {op_dir / 'assignment.json'}"
    return Outcome(message, inputs=det["inputs"] + urdfs, outputs=[op_dir / f for f in outputs])
