"""`viewsel experiments [--out DIR] [--only NAMES] [--readme README.md]`: the paper's §6 from scratch.

Runs the case study and the ten scenarios (the shipped configs and BIMs, ``viewsel.examples``, copied to
``RUNS/configs/<name>/``) through the stages of ``run-all`` (one run folder each, ``RUNS/<name>/``, default
``OUT/runs/``; each run one piece of work on the executor, so ``--jobs 2`` runs two at once), then sets their results beside the paper's own, which ship as data
beside the configs (``src/viewsel/examples/paper_tables.yaml``, package ``viewsel.examples``):

- ``experiments.md``: Table 3 (the case study, per target) and Tables 4-6 (space constraints, material
  positioning, environmental complexity), each in the paper's columns, ours above the paper's, with the
  paper's own notes (its two orderings of Se-1 and Se-2);
- ``experiments.csv``: the same numbers, one row per run, target and source (``ours`` / ``paper``);
- the paper's figures as pictures (PNG and SVG): ``coverage.png`` (pick and place C(V) per run),
  ``distances.png`` (the pick and place distances to the envelope's centre, the paper's Fig. 17),
  ``object_distance_boxplot.png`` (each place camera's distance to the element at every state, its Fig. 18) and
  ``avg_visibility.png`` (AvgVis per run, with the rendered value where simulate ran).

``--readme PATH`` also rewrites the block between ``<!-- viewsel experiments: begin -->`` and ``<!-- viewsel
experiments: end -->`` in PATH with the tables and pictures (paths relative to PATH), so docs/results.md's tables are
this command's output; tests/test_experiments.py checks that its block is what the committed
``docs/experiments/experiments.csv`` renders to.
"""

from __future__ import annotations

import csv
import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from viewsel.config.load import load_config
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, read_json
from viewsel.io.staged import StagedOutputs
from viewsel.records.arrays import Trajectory
from viewsel.report.pictures import save_figure
from viewsel.run.executor import check_executor, for_each, make_executor
from viewsel.run.folders import op_dirs
from viewsel.selection.coverage import object_state_distances
from viewsel.tools.examples import copy_example, example_config, example_roots
from viewsel.tools.sweep import csv_value, point_task

BEGIN = "<!-- viewsel experiments: begin -->"
END = "<!-- viewsel experiments: end -->"
PICK = ("coverage", "d_envelope_v1", "d_envelope_v2")
PLACE = ("coverage", "d_envelope_v1", "d_envelope_v2", "d_object_v1", "d_object_v2", "avg_visibility")
COLUMNS = (["table", "run", "target", "source"] + [f"pick_{c}" for c in PICK] + [f"place_{c}" for c in PLACE]
           + ["rendered_avg_visibility"])
"""experiments.csv's columns."""
HEADER = ["Pick C(V)", "d(G(s),v1)", "d(G(s),v2)", "Place C(V)", "d(G(s),v1)", "d(G(s),v2)", "d(obj,v1)",
          "d(obj,v2)", "AvgVis(V)"]
PICTURES = ("coverage", "distances", "object_distance_boxplot", "avg_visibility")
OUTPUTS = ("experiments.md", "experiments.csv") + tuple(f"{p}.png" for p in PICTURES)
"""What `viewsel experiments` writes into its --out folder (each picture also as .svg), besides runs/."""


def paper_tables() -> list[dict[str, Any]]:
    """The paper's Tables 3-6 (``src/viewsel/examples/paper_tables.yaml``): each {number, title, note?, rows: [{run, target,
    pick: [3 values], place: [6 values]}]}."""
    path = example_roots()[0] / "paper_tables.yaml"
    if not path.is_file():
        raise ViewselError(f"{path}: the paper's tables are missing; reinstall viewsel")
    return yaml.safe_load(path.read_text(encoding="utf-8"))["tables"]


def experiment_names() -> list[str]:
    """The runs of the paper's tables, in their order (case_study, Sp-1, ..., L-2)."""
    names: list[str] = []
    for t in paper_tables():
        for r in t["rows"]:
            if r["run"] not in names:
                names.append(r["run"])
    return names


def _select(only: Optional[Sequence[str]]) -> list[str]:
    names = experiment_names()
    if not only:
        return names
    wanted = [n.strip() for o in only for n in o.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise ViewselError(f"--only {unknown[0]}: no such experiment; choose from {', '.join(names)}")
    return [n for n in names if n in wanted]


@dataclass
class ExperimentsResult:
    """What `viewsel experiments` did: the tables' rows (experiments.csv's), each run's folder and stages run,
    the files written."""

    out: Path
    rows: list[dict[str, Any]]
    runs: dict[str, Path]
    ran: dict[str, list[str]]
    errors: dict[str, str]
    elapsed_s: float
    files: list[Path] = field(default_factory=list)

    def message(self) -> str:
        n = sum(len(v) for v in self.ran.values())
        failed = "".join(f"\n{name} failed: {e}" for name, e in self.errors.items())
        return (f"experiments {self.out}: {len(self.runs)} run(s), ran {n} stage(s) in {self.elapsed_s:.1f} s; "
                f"wrote {self.out / 'experiments.md'}, {self.out / 'experiments.csv'} and "
                f"{len(self.files) - 2} picture(s){failed}")

    def to_json(self) -> dict[str, Any]:
        return {"command": "experiments", "out": str(self.out), "runs": {k: str(v) for k, v in self.runs.items()},
                "ran": self.ran, "errors": self.errors, "rows": self.rows, "files": [str(p) for p in self.files],
                "elapsed_s": round(self.elapsed_s, 3)}


def run(out: Optional[Path] = None, runs: Optional[Path] = None, only: Optional[Sequence[str]] = None,
        overrides: Sequence[str] = (), readme: Optional[Path] = None, executor: str = "local",
        jobs: Optional[int] = None, scheduler: Any = None, console=None) -> ExperimentsResult:
    """The experiments (module docstring); ``console`` gets the progress and a line per finished run."""

    names = _select(only)
    check_executor(executor, jobs, scheduler)
    out = Path(out if out is not None else Path("runs") / "experiments").resolve()
    runs_dir = Path(runs).resolve() if runs is not None else out / "runs"
    if readme is not None:
        _readme_block(Path(readme).read_text(encoding="utf-8") if Path(readme).is_file() else None, readme)
    for n in names:
        load_config(example_config(n), overrides)  # a bad --set stops here, before any run
    # each run from a copy of its shipped config and BIM (RUNS/configs/<name>/): the configs' `bim:` paths hold
    # in the repository and in an installed wheel alike
    configs = {n: copy_example(n, runs_dir / "configs" / n, overwrite=True) for n in names}
    console = console or Console(stderr=True)
    t0 = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    columns = (SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("runs"), TimeElapsedColumn())
    with Progress(*columns, console=console) as progress, \
            make_executor(executor, jobs, scheduler, n_tasks=len(names)) as ex:
        pc = progress.console
        if ex.name != "inline":
            pc.print(f"[dim]runs on a {ex.describe()}[/dim]")
        task = progress.add_task("experiments", total=len(names))

        def done(name: str, res: dict[str, Any]) -> None:
            results[name] = res
            progress.advance(task)
            if res["error"] is not None:
                pc.print(f"[red]{name}[/red]: {res['error']}", markup=True, highlight=False, soft_wrap=True)
            else:
                what = f"ran {len(res['ran'])} stage(s)" if res["ran"] else "up to date"
                pc.print(f"[green]{name}[/green]: {what} ({res['seconds']:.1f} s)", markup=True, highlight=False,
                         soft_wrap=True)

        for_each(ex, [(n, point_task, (str(configs[n]), list(overrides), str(runs_dir / n), None, None))
                      for n in names], done, key=lambda n: f"experiment-{n}")
    rows = table_rows({n: r["ops"] for n, r in results.items() if r["error"] is None}, names)
    boxes = {n: object_distances(runs_dir / n) for n in names if results[n]["error"] is None}
    files = write_outputs(out, rows, boxes)
    if readme is not None:
        update_readme(Path(readme), rows, out)
    return ExperimentsResult(out, rows, {n: runs_dir / n for n in names},
                             {n: list(results[n]["ran"]) for n in names},
                             {n: results[n]["error"] for n in names if results[n]["error"] is not None},
                             time.perf_counter() - t0, files)


# --------------------------------------------------------------------------- rows


def _vals(op: Optional[dict[str, Any]], cols: Sequence[str]) -> list[Optional[float]]:
    if op is None:
        return [None] * len(cols)
    de = list(op.get("d_envelope") or []) + [None, None]
    do = list(op.get("d_object") or []) + [None, None]
    by = {"coverage": op.get("coverage"), "d_envelope_v1": de[0], "d_envelope_v2": de[1], "d_object_v1": do[0],
          "d_object_v2": do[1], "avg_visibility": op.get("avg_visibility")}
    return [by[c] for c in cols]


def table_rows(summaries: dict[str, list[dict[str, Any]]], names: Sequence[str]) -> list[dict[str, Any]]:
    """experiments.csv's rows: per table of the paper, per run and target among ``names``, ours (from the run's
    summary.json op rows, ``summaries[run]``; none where the run failed) then the paper's."""
    rows = []
    for t in paper_tables():
        mine = [r for r in t["rows"] if r["run"] in names]
        for source in ("ours", "paper"):
            for r in mine:
                row: dict[str, Any] = {"table": t["number"], "run": r["run"], "target": r["target"], "source": source}
                if source == "paper":
                    pick, place, rendered = list(r["pick"]), list(r["place"]), None
                else:
                    ops = summaries.get(r["run"])
                    if ops is None:
                        continue
                    by_kind = {o["kind"]: o for o in ops if o.get("target") == r["target"]}
                    pick, place = _vals(by_kind.get("pick"), PICK), _vals(by_kind.get("place"), PLACE)
                    rendered = (by_kind.get("place") or {}).get("rendered_avg_visibility")
                row.update({f"pick_{c}": v for c, v in zip(PICK, pick)})
                row.update({f"place_{c}": v for c, v in zip(PLACE, place)})
                row["rendered_avg_visibility"] = rendered
                rows.append(row)
    return rows


def read_csv(path: Path | str) -> list[dict[str, Any]]:
    """experiments.csv back into rows (numbers as floats, the table as an int, empty cells as None)."""
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in ("run", "target", "source"):
                    row[k] = v
                elif k == "table":
                    row[k] = int(v)
                else:
                    row[k] = float(v) if v != "" else None
            out.append(row)
    return out


def object_distances(run_dir: Path) -> dict[str, list[list[float]]]:
    """Per place op of a run (by target): each final camera's distance to the element's centroid at every state
    (Eq. 9 before its mean; ``selection.coverage.object_state_distances``), from trajectory.npz and
    assignment.json."""

    out = {}
    for op in op_dirs(run_dir):
        if "_place_" not in op.name or not (op / "assignment.json").exists():
            continue
        cams = np.array([v["cam2world"] for v in read_json(op / "assignment.json", "assignment")["viewpoints"]],
                        dtype=np.float64).reshape(-1, 4, 4)
        tr = Trajectory.load(op / "trajectory.npz")
        d = object_state_distances(cams[:, :3, 3], tr.object_centroids)
        out[op.name.split("_place_", 1)[1]] = d.tolist()
    return out


# --------------------------------------------------------------------------- tables


def _fmt(v: Optional[float], coverage: bool) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if coverage else f"{v:.2f}"


def markdown(rows: list[dict[str, Any]], pictures: Optional[str] = None) -> str:
    """The tables in the paper's shapes (ours above the paper's, with its notes), then, with ``pictures`` (the
    path prefix of the pictures, "" for beside), the pictures."""
    notes = {t["number"]: (t["title"], t.get("note")) for t in paper_tables()}
    parts = []
    for number in sorted({r["table"] for r in rows}):
        title, note = notes[number]
        mine = [r for r in rows if r["table"] == number]
        parts += [f"**Table {number}: {title}** (ours, then the paper's; distances in metres)", "",
                  "| " + ("Target" if number == 3 else "Scenario") + " | " + " | ".join(HEADER) + " |",
                  "|" + "---|" * (len(HEADER) + 1)]
        for r in mine:
            label = r["target"] if number == 3 else r["run"]
            label = f"paper {label}" if r["source"] == "paper" else label
            vals = [r[f"pick_{c}"] for c in PICK] + [r[f"place_{c}"] for c in PLACE]
            cells = [_fmt(v, i in (0, 3)) for i, v in enumerate(vals)]
            parts.append(f"| {label} | " + " | ".join(cells) + " |")
        if note:
            parts += ["", f"*{note.strip()}*"]
        parts.append("")
    if pictures is not None:
        captions = {"coverage": "coverage C(V) per run, pick and place, ours and the paper's",
                    "distances": "the cameras' distances to the motion envelope's centre (Eq. 8), pick and place: "
                                 "the bar the mean of v1 and v2, the whisker from one to the other",
                    "object_distance_boxplot": "each place camera's distance to the element at every state",
                    "avg_visibility": "AvgVis(V) per run: ours (the grid estimate, and the render's where simulate "
                                      "ran) and the paper's"}
        for p in PICTURES:
            parts += [f"![{captions[p]}]({pictures}{p}.png)", "", f"*{captions[p]}*", ""]
    return "\n".join(parts).rstrip() + "\n"


def readme_block(rows: list[dict[str, Any]], pictures: str) -> str:
    """What `--readme` puts between the markers."""
    return f"{BEGIN}\n\n{markdown(rows, pictures)}\n{END}"


def _readme_block(text: Optional[str], path) -> tuple[int, int]:
    """Where the block lies in a README's ``text``; one clear line when the markers are missing."""
    if text is None:
        raise ViewselError(f"--readme {path}: file not found; pass the README to update")
    a, b = text.find(BEGIN), text.find(END)
    if a < 0 or b < a:
        raise ViewselError(f"--readme {path}: no '{BEGIN}' ... '{END}' block; add the two lines where the tables "
                           "should go")
    return a, b + len(END)


def update_readme(path: Path, rows: list[dict[str, Any]], out: Path) -> None:
    """Rewrite the README's block (atomically) with the tables and the pictures in ``out``."""
    text = path.read_text(encoding="utf-8")
    a, b = _readme_block(text, path)
    prefix = os.path.relpath(out, path.resolve().parent).replace(os.sep, "/") + "/"
    atomic_write_bytes(path, (text[:a] + readme_block(rows, prefix) + text[b:]).encode("utf-8"))


def write_outputs(out: Path, rows: list[dict[str, Any]], boxes: dict[str, dict[str, list[list[float]]]]) -> list[Path]:
    """experiments.md, experiments.csv and the pictures, landing together; returns them."""
    with StagedOutputs(out) as st:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([csv_value(r.get(c)) for c in COLUMNS])
        atomic_write_bytes(st / "experiments.csv", buf.getvalue().encode("utf-8"))
        atomic_write_bytes(st / "experiments.md", ("# viewsel experiments: the paper's Tables 3-6\n\n"
                                                   + markdown(rows, "")).encode("utf-8"))
        pictures = plot_all(rows, boxes, st)
    return [out / "experiments.md", out / "experiments.csv"] + [out / p.name for p in pictures]


# --------------------------------------------------------------------------- pictures


def _label(r: dict[str, Any]) -> str:
    return f"{r['run']} {r['target']}" if r["table"] == 3 else r["run"]


def plot_all(rows: list[dict[str, Any]], boxes, out_dir: Path) -> list[Path]:
    """The four pictures (module docstring) into ``out_dir``; returns the PNGs and SVGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ours = [r for r in rows if r["source"] == "ours"]
    paper = {(r["run"], r["target"]): r for r in rows if r["source"] == "paper"}
    labels = [_label(r) for r in ours]
    x = np.arange(len(ours))
    written: list[Path] = []

    def val(r, k):
        v = r.get(k) if r is not None else None
        return np.nan if v is None else float(v)

    def save(fig, name):
        p = save_figure(fig, out_dir / f"{name}.png")
        plt.close(fig)
        written.extend([p, p.with_suffix(".svg")])

    def theirs(r):
        return paper.get((r["run"], r["target"]))

    def per_run(fig, ax, ylabel, title, name):
        """The runs along x, the legend beside the axes, then saved."""
        ax.set_xticks(x, labels, rotation=30, ha="right")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1))
        ax.grid(axis="y", alpha=0.3)
        save(fig, name)

    # coverage per run
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(ours) + 2), 3.8))
    w = 0.2
    for j, (kind, src, colour) in enumerate((("pick", "ours", "#1f77b4"), ("pick", "paper", "#aec7e8"),
                                             ("place", "ours", "#d62728"), ("place", "paper", "#ff9896"))):
        ys = [val(r if src == "ours" else theirs(r), f"{kind}_coverage") for r in ours]
        ax.bar(x + (j - 1.5) * w, ys, w, label=f"{kind}, {src}", color=colour)
    lo = np.nanmin([val(r, k) for r in rows for k in ("pick_coverage", "place_coverage")] + [1.0])
    ax.set_ylim(min(0.95, lo - 0.005), 1.002)
    per_run(fig, ax, "C(V)", "Coverage of the motion envelope per run", "coverage")

    # pick and place distances to the envelope's centre
    fig, axes = plt.subplots(1, 2, figsize=(max(8.0, 1.0 * len(ours) + 3), 3.8), sharey=True)
    for ax, kind in zip(axes, ("pick", "place")):
        for j, (src, colour) in enumerate((("ours", "#1f77b4"), ("paper", "#ff7f0e"))):
            rs = [r if src == "ours" else theirs(r) for r in ours]
            v1 = np.array([val(r, f"{kind}_d_envelope_v1") for r in rs])
            v2 = np.array([val(r, f"{kind}_d_envelope_v2") for r in rs])
            mean = (v1 + v2) / 2
            err = np.vstack([mean - np.fmin(v1, v2), np.fmax(v1, v2) - mean])
            ax.bar(x + (j - 0.5) * 0.38, mean, 0.38, yerr=err, capsize=3, color=colour, label=src, alpha=0.85)
        ax.set_xticks(x, labels, rotation=30, ha="right")
        ax.set_title(f"{kind}: d(G(s), v1) and d(G(s), v2)")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("distance to the envelope's centre (m)")
    axes[0].legend(fontsize=8)
    save(fig, "distances")

    # per-state distance to the element, each place camera
    data, names = [], []
    for r in ours:
        for n, d in enumerate(boxes.get(r["run"], {}).get(r["target"], [])):
            data.append(d)
            names.append(f"{_label(r)} v{n + 1}")
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(data) + 2), 3.8))
    if data:
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(np.arange(1, len(data) + 1), names, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel("d(obj, v) at each state (m)")
    ax.set_title("Distance from each place camera to the element over the op")
    ax.grid(axis="y", alpha=0.3)
    save(fig, "object_distance_boxplot")

    # AvgVis per run
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(ours) + 2), 3.8))
    ax.bar(x - 0.2, [val(r, "place_avg_visibility") for r in ours], 0.4, label="ours (grid estimate)",
           color="#2ca02c")
    ax.bar(x + 0.2, [val(theirs(r), "place_avg_visibility") for r in ours], 0.4, label="paper", color="#ff7f0e")
    rendered = [val(r, "rendered_avg_visibility") for r in ours]
    if not all(np.isnan(rendered)):
        ax.plot(x - 0.2, rendered, "kD", ms=5, label="ours, rendered (simulate)")
    ax.set_ylim(0, 1)
    per_run(fig, ax, "AvgVis(V)", "Visibility of the element over the place (Eq. 4)", "avg_visibility")
    return written
