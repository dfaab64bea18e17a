"""`viewsel sweep CONFIG --grid KEY=V1,V2,... [--grid ...] [--seeds N]`: one run per point of a parameter grid.

The points are the cartesian product of the ``--grid`` values (each read as YAML, as ``--set`` reads one), times
``selection_seed`` = 0 .. N-1 with ``--seeds N``. Each point is a whole run folder, ``OUT/points/NNN_KEY=V_...``,
made by the same stages as ``run-all`` with the point's values as ``--set`` overrides (after the sweep's own
``--set``; ``summarize.pictures`` is off unless set, so a point writes summary.json but no report/).

Reuse: points whose extract-bim and plan would read the same config are one group; one point of each group (the
first) runs extract-bim and plan, and every other point of the group takes a copy of those files (hard links)
whose manifests are fresh under its own config, so its run-all skips them. When only selection keys vary
(sample_poses, filter, optimize, visibility, allocate, simulate, selection_seed), extract-bim and plan run once for
the whole sweep. Re-running a sweep runs only what is missing: a point whose stages are all fresh and whose
summary is written is read, not run.

A point that fails (a value its config refuses, or a stage that cannot succeed with it) is a row with its error,
and the sweep goes on. The points run on the executor (``--jobs``, ``--executor dask``), one point per worker.

Writes, together (``StagedOutputs``): ``sweep.csv`` and ``sweep.parquet`` (one row per point and op: the swept
values, the seed, the op, every Table 3 metric, the error), ``sweep.md`` (the mean and spread over seeds per
point and op), ``sweep.json`` (the points and their overrides) and ``plots/<metric>_vs_<key>.png`` (+ .svg):
each metric against each swept key, every run a dot, the mean per op a line.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from viewsel.config.load import load_config
from viewsel.config.reads import read_key
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, read_json
from viewsel.io.staged import StagedOutputs
from viewsel.report.pictures import save_figure
from viewsel.run.executor import check_executor, for_each, make_executor
from viewsel.run.lock import folder_lock, run_lock
from viewsel.run.provenance import is_fresh, read_manifest
from viewsel.run.registry import SUMMARIZE, stage
from viewsel.run.runner import Runner, run_stages

METRICS = ("coverage", "d_envelope_v1", "d_envelope_v2", "d_object_v1", "d_object_v2", "avg_visibility",
           "distance", "total_path_length")
"""The columns of a row's metrics: Table 3's (coverage C(V), each camera's distance to the envelope G(s) and to
the element, AvgVis) and the objective distance and the robots' total path length."""

PLOTTED = {"coverage": "C(V)", "d_envelope": "mean d(G(s), v) (m)", "d_object": "mean d(obj, v) (m)",
           "avg_visibility": "AvgVis(V)"}
"""What the pictures show against each key (d_envelope and d_object: the mean of the op's cameras)."""

RUN_LEVEL = ("extract-bim", "plan")
OUTPUTS = ("sweep.csv", "sweep.parquet", "sweep.md", "sweep.json", "plots/")
"""What a sweep writes into its folder, besides points/."""


@dataclass
class Point:
    """One point of the grid: its index, its values (key -> value, ``selection_seed`` included with --seeds),
    its folder name and its ``--set`` overrides."""

    index: int
    values: dict[str, Any]
    name: str
    overrides: list[str]


def _split_values(text: str) -> list[str]:
    """``V1,V2,...`` split at the commas outside brackets and quotes (so ``[1, 2],[3, 4]`` is two values)."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_grid(grids: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``["KEY=V1,V2", ...]`` -> [(key, [values read as YAML]), ...] in the order given; one clear line for a
    malformed or repeated ``--grid``."""
    out: list[tuple[str, list[Any]]] = []
    for g in grids:
        key, sep, rest = g.partition("=")
        key = key.strip()
        if not sep or not key or not rest.strip():
            raise ViewselError(f"--grid {g!r}: expected KEY=V1,V2,... (e.g. visibility.epsilon=0.05,0.10)")
        if key in [k for k, _ in out]:
            raise ViewselError(f"--grid {key}: given twice; list all its values in one --grid")
        raw = _split_values(rest)
        if any(r == "" for r in raw):
            raise ViewselError(f"--grid {g!r}: an empty value; separate the values by single commas")
        try:
            values = [yaml.safe_load(r) for r in raw]
        except yaml.YAMLError as e:
            raise ViewselError(f"--grid {g!r}: a value is not YAML ({str(e).splitlines()[0]})") from None
        if len({_text(v) for v in values}) != len(values):
            raise ViewselError(f"--grid {key}: a value is repeated; give each once")
        out.append((key, values))
    return out


def _text(v: Any) -> str:
    """A value as the YAML text a ``--set`` gives."""
    return yaml.safe_dump(v, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()


def _slug(values: dict[str, Any]) -> str:
    """A folder name from a point's values (``visibility.epsilon=0.05_seed=1``)."""
    parts = [f"{'seed' if k == 'selection_seed' else k}={_text(v)}" for k, v in values.items()]
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", "_".join(parts))[:120]


def make_points(grid: list[tuple[str, list[Any]]], seeds: Optional[int]) -> list[Point]:
    """The cartesian product of the grid (first key slowest), times ``selection_seed`` 0 .. seeds-1."""
    keys = [k for k, _ in grid]
    if seeds is not None and seeds < 1:
        raise ViewselError(f"--seeds {seeds}: must be 1 or more")
    if seeds is not None and "selection_seed" in keys:
        raise ViewselError("--grid selection_seed and --seeds both set the seed; use one of them")
    combos = list(itertools.product(*[vals for _, vals in grid])) if grid else [()]
    points = []
    for combo in combos:
        for s in (range(seeds) if seeds is not None else [None]):
            values = dict(zip(keys, combo))
            if s is not None:
                values["selection_seed"] = s
            i = len(points)
            points.append(Point(i, values, f"{i:03d}_{_slug(values)}",
                                [f"{k}={_text(v)}" for k, v in values.items()]))
    return points


def _check_keys(cfg, grid: list[tuple[str, list[Any]]]) -> None:
    """Every swept key is a key of ``cfg`` (a typo stops the sweep before it starts, not as N failed rows)."""
    for key, _ in grid:
        if key == "bim" or key in RunConfig.model_fields:
            continue
        value = read_key(cfg, key)
        if isinstance(value, dict) and "unknown key" in value:
            raise ViewselError(f"--grid {key}: no such config key; see `viewsel config-schema` for the keys")


def _group_key(cfg) -> str:
    """What extract-bim and plan read, as one string: points with the same one share those stages' files."""
    return json.dumps([cfg.section(s) for s in RUN_LEVEL] + [read_key(cfg, "bim")], sort_keys=True, default=str)


def _adopt(donor: Path, run_dir: Path, cfg) -> bool:
    """Give ``run_dir`` the donor's extract-bim and plan files (hard links, else copies) when their manifests are
    fresh under ``cfg`` and ``run_dir``'s own are not; returns whether it did."""

    def fresh(root: Path) -> bool:
        return all(is_fresh(stage(n), root, cfg) for n in RUN_LEVEL)

    if fresh(run_dir) or not fresh(donor):
        return False
    for n in RUN_LEVEL:
        m = stage(n).manifest_path(donor)
        files = [m] + [m.parent / e["path"] for e in read_manifest(m)["outputs"]]
        for src in files:
            dst = run_dir / src.relative_to(donor)
            dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = dst.with_name(f".{dst.name}.tmp")
            tmp.unlink(missing_ok=True)
            try:
                os.link(src, tmp)
            except OSError:
                shutil.copy2(src, tmp)
            os.replace(tmp, dst)
    return True


def point_task(config: str, overrides: list[str], run_dir: str, donor: Optional[str] = None,
               names: Optional[list[str]] = None) -> dict[str, Any]:
    """One point on a worker: its config (the sweep's and its own ``--set``), the donor's run-level files if they
    fit, every stage not fresh (``names``: only these, and no summary), the summary when anything ran or none is
    written. Returns {"ran", "skipped", "seconds", "adopted", "ops" (summary.json's op rows), "error"}."""

    t0 = time.perf_counter()
    out: dict[str, Any] = {"ran": [], "skipped": [], "adopted": False, "ops": [], "error": None}
    run_dir_p = Path(run_dir)
    try:
        cfg = load_config(config, overrides)
        with run_lock(run_dir_p):
            if donor is not None and Path(donor) != run_dir_p:
                out["adopted"] = _adopt(Path(donor), run_dir_p, cfg)
            runner = Runner(cfg, console=Console(stderr=True, quiet=True))
            try:
                run_stages(cfg, run_dir_p, names, runner=runner)
            finally:
                out["ran"], out["skipped"] = runner.ran, runner.skipped
            if names is None:
                if runner.ran or not (run_dir_p / "summary.json").exists():
                    SUMMARIZE.load().run(run_dir_p, cfg, console=None)
                out["ops"] = read_json(run_dir_p / "summary.json", "summary")["ops"]
    except ViewselError as e:
        out["error"] = str(e)
    out["seconds"] = time.perf_counter() - t0
    return out


def _pair(values: Any) -> tuple[Optional[float], Optional[float]]:
    vals = list(values or [])
    return (vals[0] if len(vals) > 0 else None), (vals[1] if len(vals) > 1 else None)


def rows_of(point: Point, result: dict[str, Any]) -> list[dict[str, Any]]:
    """The point's rows: one per op (its values, the seed, the op and the metrics), or one with its error."""
    base: dict[str, Any] = {"point": point.name}
    for k, v in point.values.items():
        base["seed" if k == "selection_seed" else k] = v
    if result.get("error") is not None or not result.get("ops"):
        return [{**base, "op": None, "kind": None, "target": None, **{m: None for m in METRICS},
                 "error": result.get("error") or "no op finished"}]
    rows = []
    for op in result["ops"]:
        de, do = _pair(op.get("d_envelope")), _pair(op.get("d_object"))
        rows.append({**base, "op": op["op"], "kind": op.get("kind"), "target": op.get("target"),
                     "coverage": op.get("coverage"), "d_envelope_v1": de[0], "d_envelope_v2": de[1],
                     "d_object_v1": do[0], "d_object_v2": do[1], "avg_visibility": op.get("avg_visibility"),
                     "distance": op.get("distance"), "total_path_length": op.get("total_path_length"),
                     "error": None})
    return rows


@dataclass
class SweepResult:
    """What a sweep did: its folder, its points, the rows of sweep.csv, and which points ran extract-bim and plan."""

    out: Path
    points: list[Point]
    rows: list[dict[str, Any]]
    ran: dict[str, list[str]] = field(default_factory=dict)
    elapsed_s: float = 0.0
    files: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["error"] is not None]

    def message(self) -> str:
        n_ran = sum(len(v) for v in self.ran.values())
        run_level = {n: sum(1 for v in self.ran.values() if any(s == n for s in v)) for n in RUN_LEVEL}
        return (f"sweep {self.out}: {len(self.points)} point(s), {len(self.rows)} row(s), "
                f"{len(self.failed)} failed; ran {n_ran} stage(s) (extract-bim {run_level['extract-bim']}x, "
                f"plan {run_level['plan']}x) in {self.elapsed_s:.1f} s\n"
                f"wrote {', '.join(str(p) for p in self.files[:4])} and {len(self.files) - 4} picture(s)")

    def to_json(self) -> dict[str, Any]:
        return {"command": "sweep", "out": str(self.out), "elapsed_s": round(self.elapsed_s, 3),
                "points": [{"name": p.name, "values": p.values} for p in self.points], "ran": self.ran,
                "rows": self.rows, "files": [str(p) for p in self.files]}


def run(config: Path | str, grids: Sequence[str], seeds: Optional[int] = None, out: Optional[Path] = None,
        overrides: Sequence[str] = (), executor: str = "local", jobs: Optional[int] = None, scheduler: Any = None,
        console=None, wait: bool = True, notify: Optional[Callable[[str], None]] = None) -> SweepResult:
    """The sweep (module docstring); ``console`` gets the progress and one line per finished point."""
    config = Path(config).resolve()
    grid = parse_grid(grids)
    if not grid and seeds is None:
        raise ViewselError("sweep: nothing to sweep; give --grid KEY=V1,V2,... and/or --seeds N")
    overrides = list(overrides)
    if not any(o.split("=", 1)[0].strip() == "summarize.pictures" for o in overrides):
        overrides = ["summarize.pictures=false"] + overrides
    base = load_config(config, overrides)
    _check_keys(base, grid)
    check_executor(executor, jobs, scheduler)
    points = make_points(grid, seeds)
    out = (Path(out) if out is not None else Path("runs") / f"{base.run_name}-sweep").resolve()
    console = console or Console(stderr=True)
    t0 = time.perf_counter()
    results: dict[int, dict[str, Any]] = {}
    with folder_lock(out, True, wait, notify):
        (out / "points").mkdir(parents=True, exist_ok=True)
        donor_of = _donors(config, overrides, points, results)
        run_dirs = {p.index: str(out / "points" / p.name) for p in points}
        columns = (SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("points"), TimeElapsedColumn())
        with Progress(*columns, console=console) as progress, \
                make_executor(executor, jobs, scheduler, n_tasks=max(1, len(points) - len(results))) as ex:
            if ex.name != "inline":
                progress.console.print(f"[dim]points on a {ex.describe()}[/dim]")
            task = progress.add_task("extract-bim and plan", total=len(set(donor_of.values())))
            donor_ran, failed = _plan_donors(ex, progress, task, config, overrides, points, donor_of, run_dirs)
            progress.update(task, description="points", completed=0, total=len(points))
            progress.advance(task, len(results))
            _run_points(ex, progress, task, config, overrides, points, donor_of, run_dirs, failed, results)
        rows = [r for p in points for r in rows_of(p, results[p.index])]
        files = write_outputs(out, grid, points, rows, seeds)
    ran = {p.name: donor_ran.get(p.index, []) + list(results[p.index].get("ran", [])) for p in points}
    return SweepResult(out, points, rows, ran, time.perf_counter() - t0, files)


def _donors(config: Path, overrides: list[str], points: list[Point], results: dict[int, dict]) -> dict[int, int]:
    """Each point's donor: the first point of its group (the points whose run-level stages read the same keys
    alike), whose extract-bim and plan it shares. A point whose config does not load gets its error in
    ``results`` and no donor."""
    groups: dict[str, int] = {}  # group -> donor point index
    donor_of: dict[int, int] = {}  # point index -> its group's donor
    for p in points:
        try:
            key = _group_key(load_config(config, overrides + p.overrides))
        except ViewselError as e:
            results[p.index] = {"error": str(e), "ran": [], "skipped": [], "ops": []}
            continue
        donor_of[p.index] = groups.setdefault(key, p.index)
    return donor_of


def _plan_donors(ex, progress, task, config: Path, overrides: list[str], points: list[Point],
                 donor_of: dict[int, int], run_dirs: dict[int, str]) -> tuple[dict[int, list[str]], dict[int, str]]:
    """extract-bim and plan of every donor on the executor; returns what each ran and the donors that failed
    (with their error, which every point of their group then reports)."""
    pc = progress.console
    donor_ran: dict[int, list[str]] = {}
    failed: dict[int, str] = {}

    def done(i: int, res: dict[str, Any]) -> None:
        progress.advance(task)
        donor_ran[i] = list(res["ran"])
        if res["error"] is not None:
            failed[i] = res["error"]
            pc.print(f"[red]{points[i].name}[/red]: extract-bim and plan failed: {res['error']}",
                     markup=True, highlight=False, soft_wrap=True)
        elif res["ran"]:
            pc.print(f"{points[i].name}: ran {', '.join(res['ran'])} ({res['seconds']:.1f} s)",
                     highlight=False, soft_wrap=True)

    for_each(ex, [(i, point_task, (str(config), overrides + points[i].overrides, run_dirs[i], None, list(RUN_LEVEL)))
                  for i in sorted(set(donor_of.values()))], done, key=lambda i: f"plan-{points[i].name}")
    return donor_ran, failed


def _run_points(ex, progress, task, config: Path, overrides: list[str], points: list[Point],
                donor_of: dict[int, int], run_dirs: dict[int, str], failed: dict[int, str],
                results: dict[int, dict[str, Any]]) -> None:
    """Every point's run on the executor, its planned files from its donor; each result into ``results``."""
    pc = progress.console

    def done(i: int, res: dict[str, Any]) -> None:
        results[i] = res
        progress.advance(task)
        p = points[i]
        if res["error"] is not None:
            pc.print(f"[red]{p.name}[/red]: {res['error']}", markup=True, highlight=False, soft_wrap=True)
        else:
            what = f"ran {len(res['ran'])} stage(s)" if res["ran"] else "up to date"
            pc.print(f"[green]{p.name}[/green]: {what} ({res['seconds']:.1f} s)", markup=True,
                     highlight=False, soft_wrap=True)

    todo = []
    for p in points:
        if p.index in results:
            continue
        d = donor_of[p.index]
        if d in failed:
            results[p.index] = {"error": failed[d], "ran": [], "skipped": [], "ops": []}
            progress.advance(task)
            continue
        todo.append((p.index, point_task, (str(config), overrides + p.overrides, run_dirs[p.index], run_dirs[d],
                                           None)))
    for_each(ex, todo, done, key=lambda i: f"point-{points[i].name}")


# --------------------------------------------------------------------------- the table and the pictures


def _columns(grid: list[tuple[str, list[Any]]], seeds: Optional[int]) -> list[str]:
    return (["point"] + [k for k, _ in grid] + (["seed"] if seeds is not None else [])
            + ["op", "kind", "target", *METRICS, "error"])


def csv_value(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict, bool)):
        return _text(v)
    return str(v)


def write_outputs(out: Path, grid, points: list[Point], rows: list[dict[str, Any]], seeds: Optional[int]) -> list[Path]:
    """sweep.csv, sweep.parquet, sweep.md, sweep.json and plots/, landing together; returns them."""

    cols = _columns(grid, seeds)
    with StagedOutputs(out, replaces=["plots/*"]) as st:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([csv_value(r.get(c)) for c in cols])
        atomic_write_bytes(st / "sweep.csv", buf.getvalue().encode("utf-8"))
        _parquet(st / "sweep.parquet", cols, rows)
        atomic_write_bytes(st / "sweep.md", markdown(grid, rows, seeds).encode("utf-8"))
        atomic_write_bytes(st / "sweep.json", (json.dumps(
            {"grid": [{"key": k, "values": v} for k, v in grid], "seeds": seeds,
             "points": [{"name": p.name, "values": p.values, "overrides": p.overrides} for p in points]},
            indent=1) + "\n").encode("utf-8"))
        pictures = plot_metrics(grid, rows, st / "plots")
    return [out / "sweep.csv", out / "sweep.parquet", out / "sweep.md", out / "sweep.json"] + \
        [out / "plots" / p.name for p in pictures]


def _parquet(path: Path, cols: list[str], rows: list[dict[str, Any]]) -> None:
    """The rows as a Parquet table: a column of numbers where every value is one, else of text."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            arrays[c] = pa.array(vals, type=pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            arrays[c] = pa.array(vals, type=pa.int64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[c] = pa.array([None if v is None else (v if isinstance(v, str) else _text(v)) for v in vals],
                                 type=pa.string())
    buf = io.BytesIO()
    pq.write_table(pa.table(arrays), buf)
    atomic_write_bytes(path, buf.getvalue())


def _stats(vals: list[float]) -> str:
    vals = [v for v in vals if v is not None]
    if not vals:
        return "-"
    m = sum(vals) / len(vals)
    if len(vals) == 1:
        return f"{m:.3f}"
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1))
    return f"{m:.3f} ± {sd:.3f}"


def markdown(grid, rows: list[dict[str, Any]], seeds: Optional[int]) -> str:
    """sweep.md: per swept values and op, each Table 3 metric's mean ± standard deviation over the seeds (n
    runs), and the failed points with their errors."""
    keys = [k for k, _ in grid]
    ok = [r for r in rows if r["error"] is None]
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault(tuple(_text(r.get(k)) for k in keys) + (r["op"],), []).append(r)
    shown = ("coverage", "d_envelope_v1", "d_envelope_v2", "d_object_v1", "d_object_v2", "avg_visibility")
    lines = ["# viewsel sweep", "",
             f"{len(rows)} row(s); mean ± standard deviation over {seeds} seed(s) (`selection_seed`)" if seeds
             else f"{len(rows)} row(s)", "",
             "| " + " | ".join(keys + ["op", "n"] + list(shown)) + " |",
             "|" + "---|" * (len(keys) + 2 + len(shown))]
    for g, rs in groups.items():
        lines.append("| " + " | ".join(list(g[:-1]) + [g[-1], str(len(rs))]
                                       + [_stats([r[m] for r in rs]) for m in shown]) + " |")
    failed = [r for r in rows if r["error"] is not None]
    if failed:
        lines += ["", "## Failed points", ""] + [f"- `{r['point']}`: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"


def _metric(r: dict[str, Any], m: str) -> Optional[float]:
    if m in ("d_envelope", "d_object"):
        vals = [r.get(f"{m}_v1"), r.get(f"{m}_v2")]
        vals = [v for v in vals if v is not None]
        return sum(vals) / len(vals) if vals else None
    return r.get(m)


def plot_metrics(grid, rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """plots/<metric>_vs_<key>.png (+ .svg): per swept key, the metric of every run as a dot (the other keys'
    values and the seeds spread them), the mean per op as a line; metrics no op has are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["error"] is None]
    ops = sorted({r["op"] for r in ok})
    written = []
    for key, values in grid:
        labels = [_text(v) for v in values]
        for m, axis in PLOTTED.items():
            if not any(_metric(r, m) is not None for r in ok):
                continue
            fig, ax = plt.subplots(figsize=(6.4, 4.0))
            for j, op in enumerate(ops):
                mine = [r for r in ok if r["op"] == op and _metric(r, m) is not None]
                if not mine:
                    continue
                offset = (j - (len(ops) - 1) / 2) * 0.06
                xs = [labels.index(_text(r[key])) + offset for r in mine]
                line = ax.plot([], [], "-o", label=op)[0]
                ax.scatter(xs, [_metric(r, m) for r in mine], s=14, alpha=0.5, color=line.get_color())
                mx, my = [], []
                for xi, lab in enumerate(labels):
                    at = [_metric(r, m) for r in mine if _text(r[key]) == lab]
                    if at:
                        mx.append(xi + offset)
                        my.append(float(np.mean(at)))
                line.set_data(mx, my)
            ax.set_xticks(range(len(labels)), labels)
            ax.set_xlabel(key)
            ax.set_ylabel(axis)
            ax.set_title(f"{axis} against {key}\n(dots: every run; lines: the mean per op)", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
            ax.relim()
            ax.autoscale_view()
            path = out_dir / f"{m}_vs_{re.sub(r'[^A-Za-z0-9._-]+', '-', key)}.png"
            save_figure(fig, path)
            plt.close(fig)
            written += [path, path.with_suffix(".svg")]
    return written
