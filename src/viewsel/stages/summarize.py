"""The run's summary (paper §5, Table 3): summary.json (one row per op), summary.md and the terminal table.

Everything here is read from the files the stages wrote: ``op.json``,
``assignment.json`` (the one record of the final viewpoints and their metrics),
``sim/simulation.json`` and the stages' manifests. Per camera n, d(G(s), v_n) is
Eq. 8 for camera n alone (``d_envelope``) and d(obj, v_n) is Eq. 9 for camera n
alone (``d_object``). Where ``allocate`` fell back to another Pareto solution,
the row describes the cameras that were actually assigned, and the allocation
table says so.

For a place, each camera's distance spread (the paper's §6: the standard
deviation and variance over the K states of its distance to the element's
centroid, whose mean is ``d_object``) and the combination's distance variance
(the mean of its cameras' variances, as the ``distance_variance`` objective
defines it) are computed here from ``trajectory.npz`` (the centroids,
``records.arrays.Trajectory.object_centroids``) and the assigned cameras' positions,
with ``selection.coverage.object_distance_variance``, so they are reported
whether or not the front was taken over them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
from rich import box
from rich.table import Table

from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, write_json
from viewsel.io.staged import StagedOutputs
from viewsel.records.op import Op
from viewsel.report.adaptation import adaptation_fields
from viewsel.report.pictures import make_report
from viewsel.run.folders import op_dirs
from viewsel.run.provenance import Outcome, read_manifest
from viewsel.run.registry import OP_STAGES, RUN_STAGES
from viewsel.selection.coverage import object_distance_variance

CHOSEN_TOLERANCE = 0.02
"""The chosen solution counts as the render's best when its rendered AvgVis is within this of the best's."""


def _wall(path: Path) -> Optional[float]:
    m = read_manifest(path)
    return None if m is None else m.get("wall_s")


def distance_spread(op: Op, viewpoints: list[dict]) -> Optional[list[float]]:
    """Each camera's variance over the K states of its distance to the element's centroid (§6), m^2, or None
    where the op has no trajectory.npz or its trajectory holds no element (as the visibility stage decides a
    place); viewpoints : assignment.json's cameras (their ``cam2world``, world, metres)."""
    if not op.path("trajectory.npz").exists() or not op.trajectory.holds_element:
        return None
    if not viewpoints:
        return []
    pos = np.array([np.asarray(c["cam2world"], dtype=np.float64)[:3, 3] for c in viewpoints])
    return [float(v) for v in object_distance_variance(pos, op.trajectory.object_centroids)]


def op_row(op_dir: Path) -> dict:
    """The summary row of one op (see the module docstring)."""
    op = Op(op_dir)
    info, asg = op.info, op.assignment
    metrics = asg.metrics
    place = info.is_place
    variance = distance_spread(op, asg.viewpoints) if place else None
    robot_of = {e["camera"]: e for e in asg.assignments if e.get("camera") is not None}
    cams = []
    for n, c in enumerate(asg.viewpoints):
        e = robot_of.get(n)
        cams.append({
            "base": c["base"],
            "candidate": c.get("candidate"),
            "d_envelope": c.get("d_envelope"),
            "d_object": c.get("d_object"),
            "d_object_std": variance[n] ** 0.5 if variance is not None else None,
            "d_object_variance": variance[n] if variance is not None else None,
            "robot": e["robot"] if e else None,
            "path_length": e["path_length"] if e else None,
        })
        if "model" in c:  # a mixed fleet: the camera's robot model and kind
            cams[-1]["model"] = c["model"]
            cams[-1]["robot_kind"] = "aerial" if e is not None and e.get("flight_path") is not None else "ground"
            if e is not None and e.get("altitude") is not None:
                cams[-1]["altitude"] = e["altitude"]
    sim = simulation_fields(op.simulation.data if place and op.path("sim/simulation.json").exists() else None)
    adapted = adaptation_fields(op.dir)
    row = {
        "op": op.name,
        "kind": info.kind,
        "target": info.get("target"),
        "material": info.get("material"),
        "order": info.get("order"),
        "coverage": metrics.get("coverage"),
        "distance": metrics.get("distance"),
        "d_envelope": [c["d_envelope"] for c in cams],
        "d_object": [c["d_object"] for c in cams] if place else None,
        "avg_visibility": metrics.get("avg_visibility") if place else None,
        "distance_variance": float(np.mean(variance)) if variance else None,
        **sim,
        "target_coverage": metrics.get("target_coverage"),
        "cameras": cams,
        "assignment": [{"robot": e["robot"], "camera": e.get("camera"), "path_length": e["path_length"]}
                       for e in asg.assignments],
        "total_path_length": asg.get("total_cost"),
        "solution": asg.get("solution"),
        "fallback_from": asg.get("fallback_from"),
        "stage_wall_s": {s.name: _wall(s.manifest_path(op.dir)) for s in OP_STAGES
                         if s.name != "adapt" or s.manifest_path(op.dir).exists()},
    }
    if adapted is not None:  # an op intrusions entered (adapt/adapt.json)
        row["adaptation"] = adapted
    return row


def simulation_fields(simulation: Optional[dict]) -> dict:
    """A place op's row fields from its sim/simulation.json content (None: not simulated, or a pick).

    rendered_avg_visibility, grid_avg_visibility_at_rendered_states and their absolute difference
    (shares of the target points in [0, 1]); where ``simulate.all_solutions`` ran: the Spearman rho of the
    grid and rendered rankings of the Pareto solutions, the render's best solution, ``render_best_gap`` (its
    rendered AvgVis minus that of the solution the grid ranking chose) and ``chosen_is_render_best`` (the
    gap at most ``CHOSEN_TOLERANCE``); None where a value does not apply.
    """
    vis = (simulation or {}).get("visibility") or {}
    sols = (simulation or {}).get("solutions")
    rendered, grid = vis.get("rendered_avg"), vis.get("grid_avg_at_rendered_states")
    return {
        "rendered_avg_visibility": rendered,
        "grid_avg_visibility_at_rendered_states": grid,
        "rendered_visibility_abs_difference": (round(abs(rendered - grid), 6)
                                               if rendered is not None and grid is not None else None),
        "solutions_spearman_rho": sols.get("spearman_rho") if sols else None,
        "render_best_solution": sols.get("render_best") if sols else None,
        "render_best_gap": sols.get("gap") if sols else None,
        "chosen_is_render_best": bool(sols["gap"] <= CHOSEN_TOLERANCE) if sols else None,
    }


def build_summary(run_dir: Path | str, cfg: Optional[RunConfig] = None) -> dict:
    """summary.json's content: the run's name, N, one row per op in order, the run-level stages' times."""
    run_dir = Path(run_dir)
    ops = op_dirs(run_dir)
    if not ops:
        raise ViewselError(f"{run_dir}: no op folders in ops/; run `viewsel plan {run_dir}` and the op stages first")
    rows = [op_row(p) for p in ops]
    n = max([len(r["cameras"]) for r in rows] + ([cfg.robots.supervising.n_robots] if cfg is not None else []))
    return {
        "run": cfg.run_name if cfg is not None else run_dir.name,
        "n_cameras": n,
        "ops": rows,
        "stage_wall_s": {s.name: _wall(s.manifest_path(run_dir)) for s in RUN_STAGES},
    }


# --------------------------------------------------------------------------- the Table 3 layout


def _f(x, digits: int) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _cols(values, n: int, digits: int) -> list[str]:
    values = list(values or [])
    return [_f(values[k] if k < len(values) else None, digits) for k in range(n)]


def table3(summary: dict) -> tuple[list[str], list[list[str]]]:
    """The paper's Table 3 as (header, rows): one row per target, its pick and place side by side.

    Columns: Target | Pick C(V), d(G(s), v_1..N) | Place C(V), d(G(s), v_1..N), d(obj, v_1..N), AvgVis(V).
    """
    n = summary["n_cameras"]
    mixed = any("model" in c for r in summary["ops"] for c in r["cameras"])
    header = (["Target", "Pick C(V)"] + [f"Pick d(G(s),v{k + 1})" for k in range(n)] + ["Place C(V)"]
              + [f"Place d(G(s),v{k + 1})" for k in range(n)] + [f"d(obj,v{k + 1})" for k in range(n)] + ["AvgVis(V)"])
    if mixed:
        header[2 + n:2 + n] = [f"Pick kind v{k + 1}" for k in range(n)]
        header += [f"Place kind v{k + 1}" for k in range(n)]
    targets: dict = {}
    for r in summary["ops"]:
        targets.setdefault(r["target"], {})[r["kind"]] = r
    rows = []
    for target, ops in targets.items():
        pick, place = ops.get("pick"), ops.get("place")
        row = [str(target)]
        row += ([_f(pick["coverage"], 3)] + _cols(pick["d_envelope"], n, 2)) if pick else ["–"] * (1 + n)
        if mixed:
            row += _kinds(pick, n)
        if place:
            row += [_f(place["coverage"], 3)] + _cols(place["d_envelope"], n, 2) + _cols(place["d_object"], n, 2)
            row += [_f(place["avg_visibility"], 2)]
        else:
            row += ["–"] * (2 + 2 * n)
        if mixed:
            row += _kinds(place, n)
        rows.append(row)
    return header, rows


def _kinds(r: Optional[dict], n: int) -> list[str]:
    """A mixed fleet's Table 3 cells: each camera's robot kind (``aerial`` with its altitude), or –."""
    cams = (r or {}).get("cameras") or []
    out = []
    for k in range(n):
        c = cams[k] if k < len(cams) else None
        if c is None or "robot_kind" not in c:
            out.append("–")
        elif c["robot_kind"] == "aerial":
            out.append(f"aerial {c['altitude']:.1f} m" if c.get("altitude") is not None else "aerial")
        else:
            out.append("ground")
    return out


def allocation_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Per op: which robot goes to which camera and how far, and the total path length."""
    header = ["Op", "Assignment (robot -> camera: path)", "Total path (m)", "Note"]
    rows = []
    for r in summary["ops"]:
        moves = ", ".join(f"{a['robot']} -> v{a['camera'] + 1}: {a['path_length']:.2f} m" if a["camera"] is not None
                          else f"{a['robot']} stays" for a in r["assignment"])
        note = (f"fell back from solution {r['fallback_from']} to {r['solution']}"
                if r["fallback_from"] is not None else "")
        rows.append([r["op"], moves, _f(r["total_path_length"], 2), note])
    return header, rows


def _chosen_cell(r: dict) -> str:
    """Whether the solution the grid ranking chose is the render's best, within CHOSEN_TOLERANCE, or not."""
    gap = r.get("render_best_gap")
    if gap is None:
        return "–"
    if gap <= 0:
        return "yes"
    verdict = f"within {CHOSEN_TOLERANCE:g}" if gap <= CHOSEN_TOLERANCE else "no"
    return f"{verdict} (best: solution {r['render_best_solution']}, +{gap:.3f})"


def simulation_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Per place op that was simulated: the grid estimate AvgVis (Eq. 4, all states) beside the rendered one,
    the grid estimate at the rendered states and its absolute difference from the rendered one; where
    ``simulate.all_solutions`` ran on some op, also the Spearman rho of the grid and rendered rankings of the
    Pareto solutions and whether the chosen solution is the render's best (or within CHOSEN_TOLERANCE)."""
    sim = [r for r in summary["ops"] if r.get("rendered_avg_visibility") is not None]
    header = ["Op", "AvgVis(V), grid (Eq. 4)", "AvgVis(V), rendered", "grid at the rendered states",
              "abs. difference"]
    rows = [[r["op"], _f(r["avg_visibility"], 2), _f(r["rendered_avg_visibility"], 2),
             _f(r.get("grid_avg_visibility_at_rendered_states"), 2), _f(r.get("rendered_visibility_abs_difference"), 2)]
            for r in sim]
    if any(r.get("render_best_gap") is not None for r in sim):
        header += ["Spearman rho (solutions)", "chosen = render's best"]
        for row, r in zip(rows, sim):
            row += [_f(r.get("solutions_spearman_rho"), 2), _chosen_cell(r)]
    return header, rows


def spread_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Per place op: each camera's standard deviation of d(obj, v_n) over the states, m, and the combination's
    distance variance (the mean of its cameras' variances), m^2 (§6)."""
    n = summary["n_cameras"]
    header = ["Op"] + [f"sd d(obj,v{k + 1})" for k in range(n)] + ["Var(V) (m²)"]
    rows = []
    for r in summary["ops"]:
        if r["kind"] != "place" or r.get("distance_variance") is None:
            continue
        rows.append([r["op"]] + _cols([c.get("d_object_std") for c in r["cameras"]], n, 2)
                    + [_f(r["distance_variance"], 3)])
    return header, rows


def adaptation_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Per op an intrusion entered: its decisions and moves, the score (AvgVis; a pick's C(V)) of the plan with
    nothing intruding, of the plan kept with the intrusions and of the adapted schedule, and the render's AvgVis
    of the kept and the adapted cameras after the first move where simulate ran."""
    header = ["Op", "decisions", "moves (state: robot -> candidate, path)", "planned", "kept", "adapted",
              "rendered kept", "rendered adapted", "decision (ms, median)"]
    rows = []
    for r in summary["ops"]:
        a = r.get("adaptation")
        if a is None:
            continue
        moves = "; ".join(f"{m['state']}: {m['robot']} -> {m['candidate']}, {m['path_length']:.2f} m"
                          for m in a.get("moves", []))
        rows.append([r["op"], str(a["n_decisions"]), moves or "–", _f(a["planned"], 3),
                     _f(a["kept"], 3), _f(a["adapted"], 3), _f(a.get("rendered_kept"), 3),
                     _f(a.get("rendered_adapted"), 3), _f(a["decision_ms_median"], 0)])
    return header, rows


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def markdown(summary: dict) -> str:
    """summary.md: Table 3, the allocation table, the simulation's visibility where it ran and the place ops'
    distance spread per camera (no wall times, so the file depends only on the results)."""
    h, rows = table3(summary)
    ah, arows = allocation_rows(summary)
    sh, srows = simulation_rows(summary)
    sim = ""
    all_solutions = any(r.get("render_best_gap") is not None for r in summary["ops"])
    if srows:
        sim = ("\n## Simulation\n\nThe place ops' AvgVis from the grid (the visibility stage, by which the "
               "solution was chosen) and from the rendered frames of `simulate` (segmentation and depth, at its "
               "rendered states), with the grid estimate at those same states and its absolute difference from "
               "the rendered one"
               + ("; where `simulate.all_solutions` ran, Spearman's rho between the grid and the rendered "
                  "rankings of all Pareto solutions and whether the solution the grid chose is the render's best "
                  f"(or within {CHOSEN_TOLERANCE:g} of it)" if all_solutions else "")
               + ".\n\n" + _md_table(sh, srows))
    sections = [
        ("Distance spread per camera", spread_rows(summary),
         "The place ops' cameras: the standard deviation over the trajectory's states of each camera's distance to "
         "the element's centroid (whose mean is d(obj, v_n), Eq. 9), and Var(V), the mean of the cameras' variances "
         "(the paper's §6; the `distance_variance` objective). Metres, square metres."),
        ("Adaptation", adaptation_rows(summary),
         "The ops intrusions entered (adapt/adapt.json): the element's AvgVis over the op for the plan with nothing "
         "intruding, the plan kept while the intrusions are there and the adapted schedule; where simulate ran, "
         "the rendered AvgVis of the kept and the adapted cameras from the first move on."),
    ]
    for title, (header, rows_), text in sections:
        if rows_:
            sim += f"\n## {title}\n\n{text}\n\n" + _md_table(header, rows_)
    return (f"# viewsel run `{summary['run']}`\n\n"
            "Distances in metres. d(G(s), v_n): Eq. 8 for camera n alone; d(obj, v_n): Eq. 9 for camera n alone; "
            "C(V): Eq. 3; AvgVis(V): Eq. 4.\n\n"
            "## Distance and coverage / visibility (the paper's Table 3)\n\n" + _md_table(h, rows)
            + "\n## Allocation\n\n" + _md_table(ah, arows) + sim)


def op_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Table 3's cells, one row per op (narrow terminals): Op | C(V) | d(G(s), v_n) | d(obj, v_n) | AvgVis(V)."""
    n = summary["n_cameras"]
    header = (["Op", "C(V)"] + [f"d(G(s),v{k + 1})" for k in range(n)] + [f"d(obj,v{k + 1})" for k in range(n)]
              + ["AvgVis(V)"])
    rows = []
    for r in summary["ops"]:
        rows.append([r["op"], _f(r["coverage"], 3)] + _cols(r["d_envelope"], n, 2)
                    + (_cols(r["d_object"], n, 2) if r["d_object"] is not None else ["–"] * n)
                    + [_f(r["avg_visibility"], 2)])
    return header, rows


def rich_table(summary: dict, width: Optional[int] = None):
    """Table 3 as a rich Table for the terminal.

    Pick and place side by side as in the paper (the cells of summary.md), or,
    where that is wider than ``width`` characters, one row per op.
    """
    header, rows = table3(summary)
    labels = [(("Pick" if h.startswith("Pick") else "Place"), h.removeprefix("Pick ").removeprefix("Place ")
               .replace("d(G(s),", "d(G,")) for h in header[1:]]
    cols = [max(len(a), len(b), *(len(r[k + 1]) for r in rows)) for k, (a, b) in enumerate(labels)]
    needed = max([len("Target")] + [len(r[0]) for r in rows]) + sum(cols) + 2 * (len(cols) + 1) + 2
    title = f"{summary['run']}: distance (m) and coverage / visibility (the paper's Table 3)"
    t = Table(title=title, box=box.SIMPLE_HEAD, padding=(0, 1))
    if width is not None and needed > width:
        header, rows = op_rows(summary)
        for k, name in enumerate(header):
            t.add_column(name.replace("d(G(s),", "d(G,"), justify="right" if k else "left", no_wrap=True)
    else:
        t.add_column(header[0], justify="left", no_wrap=True)
        for group, label in labels:
            t.add_column(f"{group}\n{label}", justify="right", style="cyan" if group == "Pick" else "magenta",
                         no_wrap=True)
    for row in rows:
        t.add_row(*row)
    return t


def stage_times_line(summary: dict) -> str:
    """Total wall time of every stage over the run, from the manifests."""
    totals = {s: v for s, v in summary["stage_wall_s"].items() if v is not None}
    for r in summary["ops"]:
        for s, v in r["stage_wall_s"].items():
            if v is not None:
                totals[s] = totals.get(s, 0.0) + v
    total = sum(totals.values())
    return "stage times: " + ", ".join(f"{s} {v:.1f} s" for s, v in totals.items()) + f"; total {total:.1f} s"


def run(run_dir: Path | str, cfg: Optional[RunConfig] = None, console=None) -> Outcome:
    """`viewsel summarize RUN_DIR`: write summary.json, summary.md and report/, print Table 3 to the console.
    The outcome lists what it wrote; it has no manifest (it always runs), so what it read is not listed."""
    run_dir = Path(run_dir)
    summary = build_summary(run_dir, cfg)
    # summary.json, summary.md and the pictures land together or not at all; pictures of ops no longer there go
    with StagedOutputs(run_dir, replaces=["report/*"] if cfg is not None else []) as st:
        write_json(st / "summary.json", "summary", summary)
        atomic_write_bytes(st / "summary.md", markdown(summary).encode("utf-8"))
        staged = (make_report(run_dir, cfg, st / "report", table=table3(summary))
                  if cfg is not None and cfg.summarize.pictures else [])
    pictures = [run_dir / "report" / p.name for p in staged]
    if console is not None:
        console.print(rich_table(summary, console.width))
    message = (f"{stage_times_line(summary)}\nwrote {run_dir / 'summary.json'}, {run_dir / 'summary.md'} and "
               f"{len(pictures)} picture(s) in {run_dir / 'report'}")
    return Outcome(message, outputs=[run_dir / "summary.json", run_dir / "summary.md", *pictures])
