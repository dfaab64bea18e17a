"""`run-all`: every stage of the registry for every op, in-process and in order, then the summary (paper §5, §6).

The run-level stages (extract-bim, plan) run once; then, for each op folder in
order, the per-op stages of ``pipeline.stages.STAGES`` (those a config key leaves
out, such as ``simulate.enabled: false``, are skipped). Each stage is its module's
``run(target, cfg, console)``, so run-all writes exactly the files the single
stage commands write. A stage whose manifest says its config section, inputs and
outputs are unchanged is skipped, unless ``force``. The first stage error stops
the run with one line naming the op and the stage; finished ops stay as they
are, and the summary (and the report/ pictures) are written only when every op
has finished, the summary's two files atomically together.

``run_stages`` is that loop without the display and the summary, for scripts,
the tests and the benchmarks.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Optional

from .artifacts import manifest_is_fresh, op_dirs, read_json
from .config import RunConfig
from .errors import ViewselError
from .stages import OP_STAGES, RUN_STAGES, STAGES, SUMMARIZE, Stage, keep_run_config, run_recorded


def default_run_dir(cfg: RunConfig) -> Path:
    """runs/<run name> (the config's `name`, else the config file's stem)."""
    return Path("runs") / cfg.run_name


def _module(stage: Stage):
    """The module that implements ``stage`` (the one seam where tests put stand-ins)."""
    return stage.load()


class Runner:
    """Runs (or skips, when its manifest is fresh) one stage at a time and counts what it did.

    ``report(label, seconds, first_line)`` and ``skip(label)`` tell the caller; ``label`` is
    "<op>: <stage>" for per-op stages.
    """

    def __init__(self, cfg: RunConfig, force: bool = False, console=None,
                 report: Optional[Callable[[str, float, str], None]] = None,
                 skip: Optional[Callable[[str], None]] = None, before: Optional[Callable[[str], None]] = None):
        self.cfg, self.force, self.console = cfg, force, console
        self._report, self._skip, self._before = report, skip, before
        self.ran: list[str] = []
        self.skipped: list[str] = []

    def stage(self, stage: Stage, target: Path, where: str = "") -> None:
        label = f"{where}: {stage.name}" if where else stage.name
        if self._before is not None:
            self._before(label)
        if not self.force and manifest_is_fresh(stage.manifest_path(target), self.cfg.section(stage.name),
                                                cfg=self.cfg):
            self.skipped.append(label)
            keep_run_config(stage, target, self.cfg)
            if self._skip is not None:
                self._skip(label)
            return
        t0 = time.perf_counter()
        try:
            msg = run_recorded(stage, _module(stage), target, self.cfg, self.console)
        except ViewselError as e:
            raise ViewselError(f"{label}: {e}") from e
        self.ran.append(label)
        if self._report is not None:
            first = (msg or "").strip().splitlines()[0] if msg else ""
            self._report(label, time.perf_counter() - t0, first)


def run_stages(cfg: RunConfig, run_dir: Path | str, names: Optional[Iterable[str]] = None,
               runner: Optional[Runner] = None, on_op: Optional[Callable[[int, int], None]] = None) -> Runner:
    """Run the registry's stages on ``run_dir`` in order: the run-level ones once, then each op's.

    names : only these stages (CLI names; default: every stage the config enables), e.g.
    ``("extract-bim", "plan", "sample-poses", "filter")``. ``on_op(done, n)`` tells how many of the n ops are
    done, before each op and after the last.
    returns : the runner, with the stages it ran and skipped.
    """
    run_dir = Path(run_dir)
    wanted = set(names) if names is not None else {s.name for s in STAGES if s.enabled(cfg)}
    runner = runner or Runner(cfg)
    for s in RUN_STAGES:
        if s.name in wanted:
            runner.stage(s, run_dir)
    op_stages = [s for s in OP_STAGES if s.name in wanted]
    if not op_stages:
        return runner
    ops = op_dirs(run_dir)
    if not ops:
        raise ViewselError(f"plan: {run_dir / 'ops'} holds no op folders; check the BIM's targets and materials")
    for i, op_dir in enumerate(ops):
        if on_op is not None:
            on_op(i, len(ops))
        for s in op_stages:
            runner.stage(s, op_dir, where=op_dir.name)
    if on_op is not None:
        on_op(len(ops), len(ops))
    return runner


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
        notify: Optional[Callable[[str], None]] = None, table_console=None) -> RunResult:
    """`viewsel run-all C [--out RUN_DIR] [--force] [--no-wait]`: the whole run, with progress on ``console``
    and Table 3 on ``table_console`` (none: not printed), the run folder held alone (``runlock.run_lock``:
    waiting, or with ``wait`` False stopping, while another command writes it; ``notify`` gets the lines about
    that); returns the ``RunResult``."""
    from .runlock import run_lock

    run_dir = Path(out) if out is not None else default_run_dir(cfg)
    with run_lock(run_dir, wait=wait, on_wait=notify, on_clean=notify):
        return _run(cfg, run_dir, force, console, table_console)


def _said_once(label: str, first: str) -> str:
    """A stage's first line without the "<stage> <op>:" the label in front of it says already."""
    stage_name = label.split(": ")[-1]
    return re.sub(rf"^{re.escape(stage_name)}(?: \S+)?: ", "", first)


def _run(cfg: RunConfig, run_dir: Path, force: bool, console, table_console=None) -> RunResult:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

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

        runner = Runner(cfg, force, out_console, report=report, skip=skipped, before=before)
        run_stages(cfg, run_dir, runner=runner, on_op=advanced)
        progress.update(task, description="summary")
    written = _module(SUMMARIZE).run(run_dir, cfg, console=table_console)
    elapsed = time.perf_counter() - t0
    message = (f"run-all {run_dir}: {len(op_dirs(run_dir))} ops; ran {len(runner.ran)} stage(s), "
               f"{len(runner.skipped)} up to date ({elapsed:.1f} s)\n{written}")
    return result_of(run_dir, runner.ran, runner.skipped, elapsed, message)
