"""`run-all`: every stage for every op (``run.runner``), with progress, then the summary (paper §5, §6).

Finished ops stay as they are when a stage fails, and the summary (and the
report/ pictures) are written only when every op has finished, the summary's two
files atomically together. ``run`` returns a ``RunResult`` (per op: metrics and
artifact paths), which the API hands on.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from viewsel.config.schema import RunConfig
from viewsel.io.bounded import regular_file
from viewsel.robots import check_robots
from viewsel.io.files import read_json
from viewsel.run.executor import Executor, check_executor, make_executor
from viewsel.run.folders import default_run_dir, op_dirs
from viewsel.run.lock import run_lock
from viewsel.run.registry import SUMMARIZE
from viewsel.run.runner import Runner, run_stages


@dataclass
class OpResult:
    """One op of a finished run: its folder, kind and target, the metrics of the cameras it finally uses
    (summary.json's row) and the paths of its artifacts."""

    name: str
    kind: str
    target: str
    dir: Path
    metrics: dict[str, Any]
    files: dict[str, Path]


@dataclass
class RunResult:
    """What `run-all` did: the run folder, the stages it ran and found up to date, its time, the summary
    (summary.json's content) and one ``OpResult`` per op; ``message`` is what the CLI prints under Table 3."""

    run_dir: Path
    ran: list[str]
    skipped: list[str]
    elapsed_s: float
    message: str
    summary: dict[str, Any] = field(repr=False)
    ops: list[OpResult] = field(default_factory=list)

    def __str__(self) -> str:
        return self.message

    def to_json(self) -> dict[str, Any]:
        """The result as JSON data (`viewsel run-all --json`)."""
        return {"command": "run-all", "run_dir": str(self.run_dir), "ran": self.ran, "skipped": self.skipped,
                "elapsed_s": round(self.elapsed_s, 3),
                "ops": [{"name": o.name, "kind": o.kind, "target": o.target, "dir": str(o.dir), "metrics": o.metrics,
                         "files": {k: str(v) for k, v in o.files.items()}} for o in self.ops],
                "summary": self.summary}


def result_of(run_dir: Path, ran: list[str], skipped: list[str], elapsed_s: float, message: str) -> RunResult:
    """The ``RunResult`` of a run folder whose summary is written."""
    run_dir = Path(run_dir)
    summary = read_json(run_dir / "summary.json", "summary")
    ops = []
    for row in summary.get("ops", []):
        d = run_dir / "ops" / row["op"]
        files = {p.name: p for p in sorted(d.iterdir()) if p.is_file() and not p.name.startswith(".")}
        if (d / "sim").is_dir():
            files["sim"] = d / "sim"
        ops.append(OpResult(row["op"], row.get("kind", ""), row.get("target", ""), d,
                            {k: v for k, v in row.items() if k not in ("op", "kind", "target")}, files))
    return RunResult(run_dir, list(ran), list(skipped), elapsed_s, message, summary, ops)


def run(cfg: RunConfig, out: Optional[Path] = None, force: bool = False, console=None, wait: bool = True,
        notify: Optional[Callable[[str], None]] = None, table_console=None, jobs: Optional[int] = None,
        executor: str = "local", scheduler: Any = None) -> RunResult:
    """`viewsel run-all C [--out RUN_DIR] [--force] [--no-wait] [--jobs N] [--executor local|dask --scheduler
    ADDRESS]`: the whole run, with progress on ``console`` and Table 3 on ``table_console`` (none: not printed),
    the run folder held alone (``lock.run_lock``: waiting, or with ``wait`` False stopping, while another
    command writes it; ``notify`` gets the lines about that), the ops' stages after plan on the executor
    (``executor.make_executor``; ``jobs`` 1: here, one after another); returns the ``RunResult``."""
    run_dir = Path(out) if out is not None else default_run_dir(cfg)
    check_executor(executor, jobs, scheduler)  # bad flags fail before any work
    preflight(cfg)  # and what the config names but does not hold, before extract-bim
    if executor == "dask":
        make_executor(executor, jobs, scheduler).close()  # and an address that answers nothing
    with run_lock(run_dir, wait=wait, on_wait=notify, on_clean=notify):
        return _run(cfg, run_dir, force, console, table_console, (executor, jobs, scheduler))


def preflight(cfg: RunConfig) -> None:
    """What run-all can know is wrong before it starts (one line naming the key): the BIM file is a readable
    file, every robot resolves (``robots.check_robots``), every point-cloud intrusion's file is there."""
    regular_file(cfg.bim_path, "BIM file", "give `bim` an existing .3dm, .ifc or .yaml file, relative to the config")
    check_robots(cfg)
    for n, spec in enumerate(cfg.adapt.intrusions):
        if spec.kind == "points":
            regular_file(cfg.resolve(spec.file), f"adapt.intrusions[{n}].file",
                         "give a .npy or .ply of (n, 3) points, relative to the config file")


def _said_once(label: str, first: str) -> str:
    """A stage's first line without the "<stage> <op>:" the label in front of it says already."""
    stage_name = label.split(": ")[-1]
    return re.sub(rf"^{re.escape(stage_name)}(?: \S+)?: ", "", first)


def _run(cfg: RunConfig, run_dir: Path, force: bool, console, table_console=None,
         where: tuple = ("local", None, None)) -> RunResult:
    console = console or Console(stderr=True)
    t0 = time.perf_counter()
    columns = (SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("ops"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("extract-bim", total=None)
        out_console = progress.console

        def before(label: str) -> None:
            progress.update(task, description=label)

        def skipped(label: str) -> None:
            out_console.print(f"[dim]{label}: up to date, skipped[/dim]")

        def report(label: str, seconds: float, first: str) -> None:
            out_console.print(f"[green]{label}[/green] ({seconds:.1f} s) ", end="", markup=True, highlight=False)
            out_console.print(_said_once(label, first), markup=False, highlight=False, soft_wrap=True)

        def advanced(done: int, n: int) -> None:
            progress.update(task, total=n, completed=done)

        def executor(n_ops: int) -> Executor:
            ex = make_executor(*where, n_tasks=n_ops)
            if ex.name != "inline":
                out_console.print(f"[dim]ops on a {ex.describe()}[/dim]")
            return ex

        runner = Runner(cfg, force, out_console, report=report, skip=skipped, before=before)
        run_stages(cfg, run_dir, runner=runner, on_op=advanced, executor=executor)
        progress.update(task, description="summary")
    written = runner.module(SUMMARIZE).run(run_dir, cfg, console=table_console).message
    elapsed = time.perf_counter() - t0
    message = (f"run-all {run_dir}: {len(op_dirs(run_dir))} ops; ran {len(runner.ran)} stage(s), "
               f"{len(runner.skipped)} up to date ({elapsed:.1f} s)\n{written}")
    return result_of(run_dir, runner.ran, runner.skipped, elapsed, message)
