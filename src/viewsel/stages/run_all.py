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

from viewsel.run.provenance import manifest_is_fresh
from viewsel.run.folders import op_dirs, run_dir_of_op
from viewsel.io.files import read_json
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.run.executor import Executor, InlineExecutor, check_executor, make_executor
from viewsel.run.registry import BY_NAME, OP_STAGES, RUN_STAGES, STAGES, SUMMARIZE, Stage, keep_run_config, run_recorded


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
            keep_run_config(stage, target, self.cfg)
            self.record("skipped", label)
            return
        t0 = time.perf_counter()
        try:
            msg = run_recorded(stage, _module(stage), target, self.cfg, self.console)
        except ViewselError as e:
            raise ViewselError(f"{label}: {e}") from e
        first = (msg or "").strip().splitlines()[0] if msg else ""
        self.record("ran", label, time.perf_counter() - t0, first)

    def record(self, kind: str, label: str, seconds: float = 0.0, first: str = "") -> None:
        """Count (and tell the caller) a stage that ran (``kind`` "ran") or was up to date ("skipped"), here
        or on a worker."""
        if kind == "skipped":
            self.skipped.append(label)
            if self._skip is not None:
                self._skip(label)
            return
        self.ran.append(label)
        if self._report is not None:
            self._report(label, seconds, first)

    def started(self, what: str) -> None:
        """Tell the caller that ``what`` went to a worker."""
        if self._before is not None:
            self._before(what)


def run_stages(cfg: RunConfig, run_dir: Path | str, names: Optional[Iterable[str]] = None,
               runner: Optional[Runner] = None, on_op: Optional[Callable[[int, int], None]] = None,
               executor: Optional[Callable[[int], Executor]] = None) -> Runner:
    """Run the registry's stages on ``run_dir``: the run-level ones once, here, then each op's (``run_ops``).

    names : only these stages (CLI names; default: every stage the config enables), e.g.
    ``("extract-bim", "plan", "sample-poses", "filter")``. ``on_op(done, n)`` tells how many of the n ops are
    done, before the first and after each. ``executor(n_ops)`` makes where the ops' stages run (default: here).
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
    run_ops(cfg, ops, op_stages, runner, executor or (lambda n: InlineExecutor()), on_op)
    return runner


def reads_previous_op(s: Stage, cfg: Optional[RunConfig] = None) -> bool:
    """Whether a stage reads the previous op's files: allocate (the robots start where the previous op left them),
    and optimize with the `travel` objective (its ways start there too)."""
    return any(i.startswith("prev:") for i in s.inputs_for(cfg))


def _groups(op_stages: list[Stage], cfg: Optional[RunConfig] = None) -> list[tuple[list[Stage], bool]]:
    """The op stages cut before and after each stage that reads the previous op's files (``reads_previous_op``);
    each group with whether it waits for the previous op's (a waiting group waits for the previous op's last
    waiting group, so optimize with `travel` waits for the previous op's allocate)."""
    groups: list[tuple[list[Stage], bool]] = []
    current: list[Stage] = []
    for s in op_stages:
        if reads_previous_op(s, cfg):
            if current:
                groups.append((current, False))
            groups.append(([s], True))
            current = []
        else:
            current.append(s)
    if current:
        groups.append((current, False))
    return groups


def _run_group(runner: Runner, op_dir: Path, names: list[str]) -> None:
    for n in names:
        runner.stage(BY_NAME[n], op_dir, where=op_dir.name)


def op_task(cfg: RunConfig, op_dir: str, names: list[str], force: bool) -> dict[str, Any]:
    """One piece of work on a worker: the stages ``names`` of one op, in order (those whose manifests are fresh
    skipped). Returns what happened, as run-all prints it: ``events`` (``("ran", label, seconds, first line)``
    or ``("skipped", label, 0, "")``) and ``error``, the first stage error's line (the stages after it not run)."""
    from rich.console import Console

    events: list[tuple[str, str, float, str]] = []
    runner = Runner(cfg, force, Console(stderr=True, quiet=True),
                    report=lambda label, secs, first: events.append(("ran", label, secs, first)),
                    skip=lambda label: events.append(("skipped", label, 0.0, "")))
    try:
        _run_group(runner, Path(op_dir), names)
    except ViewselError as e:
        return {"events": events, "error": str(e)}
    return {"events": events, "error": None}


def run_ops(cfg: RunConfig, ops: list[Path], op_stages: list[Stage], runner: Runner,
            make_executor: Callable[[int], Executor], on_op: Optional[Callable[[int, int], None]] = None) -> None:
    """Every op's ``op_stages``, as many at once as the executor has slots: an op's stages in order, allocate
    after the previous op's allocate, the earliest op first. Groups of stages whose manifests are all fresh are
    skipped here without a worker; the executor (``make_executor(n_ops)``) is made when the first group has to run.
    The first stage error stops the submitting; what runs finishes, then the error is raised. An interrupt
    stops the executor at once and clears the staging its workers left (the caller holds the run's lock)."""
    groups = _groups(op_stages, cfg)
    G = len(groups)
    last_wait = max((g for g, (_, waits) in enumerate(groups) if waits), default=0)
    ops = [Path(o).resolve() for o in ops]
    todo = [(i, g) for i in range(len(ops)) for g in range(G)]
    done: set[tuple[int, int]] = set()
    running: dict[Any, tuple[int, int]] = {}
    executor: Optional[Executor] = None
    error: Optional[str] = None
    n_done = 0
    if on_op is not None:
        on_op(0, len(ops))

    def ready(t: tuple[int, int]) -> bool:
        i, g = t
        return (g == 0 or (i, g - 1) in done) and (not groups[g][1] or i == 0 or (i - 1, last_wait) in done)

    def finished(t: tuple[int, int]) -> None:
        nonlocal n_done
        done.add(t)
        if t[1] == G - 1:
            n_done += 1
            if on_op is not None:
                on_op(n_done, len(ops))

    def fresh(i: int, g: int) -> bool:
        return not runner.force and all(
            manifest_is_fresh(s.manifest_path(ops[i]), cfg.section(s.name), cfg=cfg) for s in groups[g][0])

    try:
        while todo or running:
            while error is None and todo and (executor is None or len(running) < executor.slots):
                t = next((t for t in todo if ready(t)), None)
                if t is None:
                    break
                todo.remove(t)
                i, g = t
                names = [s.name for s in groups[g][0]]
                if fresh(i, g):
                    _run_group(runner, ops[i], names)  # each says "up to date, skipped"
                    finished(t)
                    continue
                if executor is None:
                    executor = make_executor(len(ops))
                if executor.name == "inline":  # here, with the caller's runner: its lines as each stage ends
                    _run_group(runner, ops[i], names)
                    finished(t)
                    continue
                runner.started(f"{ops[i].name}: {', '.join(names)}")
                running[executor.submit(op_task, _portable(cfg), str(ops[i]), names, runner.force,
                                        key=f"{ops[i].name}-{names[0]}")] = t
            if not running:
                break
            over, _ = executor.wait_any(list(running))
            for fut in sorted(over, key=lambda f: running[f]):
                t = running.pop(fut)
                res = fut.result()
                for kind, label, secs, first in res["events"]:
                    runner.record(kind, label, secs, first)
                if res["error"] is not None:
                    error = error or res["error"]
                else:
                    finished(t)
    except BaseException:
        if executor is not None and executor.name != "inline":
            from viewsel.run.lock import remove_leftovers

            executor.stop()
            remove_leftovers(run_dir_of_op(ops[0]))
        raise
    finally:
        if executor is not None:
            executor.close()
    if error is not None:
        raise ViewselError(error)


def _portable(cfg: RunConfig) -> RunConfig:
    """``cfg`` with its folder absolute, so a worker started elsewhere (a Dask worker) resolves its paths."""
    if cfg.base_dir.is_absolute():
        return cfg
    out = cfg.model_copy()
    out._base_dir = cfg.base_dir.resolve()
    out._source = cfg.source.resolve() if cfg.source is not None else None
    return out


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
    the run folder held alone (``runlock.run_lock``: waiting, or with ``wait`` False stopping, while another
    command writes it; ``notify`` gets the lines about that), the ops' stages after plan on the executor
    (``executor.make_executor``; ``jobs`` 1: here, one after another); returns the ``RunResult``."""
    from viewsel.run.lock import run_lock

    run_dir = Path(out) if out is not None else default_run_dir(cfg)
    check_executor(executor, jobs, scheduler)  # bad flags fail before any work
    if executor == "dask":
        make_executor(executor, jobs, scheduler).close()  # and an address that answers nothing
    with run_lock(run_dir, wait=wait, on_wait=notify, on_clean=notify):
        return _run(cfg, run_dir, force, console, table_console, (executor, jobs, scheduler))


def _said_once(label: str, first: str) -> str:
    """A stage's first line without the "<stage> <op>:" the label in front of it says already."""
    stage_name = label.split(": ")[-1]
    return re.sub(rf"^{re.escape(stage_name)}(?: \S+)?: ", "", first)


def _run(cfg: RunConfig, run_dir: Path, force: bool, console, table_console=None,
         where: tuple = ("local", None, None)) -> RunResult:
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

        def executor(n_ops: int) -> Executor:
            ex = make_executor(*where, n_tasks=n_ops)
            if ex.name != "inline":
                out_console.print(f"[dim]ops on a {ex.describe()}[/dim]")
            return ex

        runner = Runner(cfg, force, out_console, report=report, skip=skipped, before=before)
        run_stages(cfg, run_dir, runner=runner, on_op=advanced, executor=executor)
        progress.update(task, description="summary")
    written = _module(SUMMARIZE).run(run_dir, cfg, console=table_console)
    elapsed = time.perf_counter() - t0
    message = (f"run-all {run_dir}: {len(op_dirs(run_dir))} ops; ran {len(runner.ran)} stage(s), "
               f"{len(runner.skipped)} up to date ({elapsed:.1f} s)\n{written}")
    return result_of(run_dir, runner.ran, runner.skipped, elapsed, message)
