"""The runner: every stage of the registry on a run folder, each run or skipped as its manifest says.

The run-level stages (extract-bim, plan) run once; then, for each op folder in
order, the per-op stages of ``registry.STAGES`` (those a config key leaves out,
such as ``simulate.enabled: false``, are skipped). A stage whose manifest is
fresh (``provenance.is_fresh``) is skipped unless ``force``; one that runs goes
through ``provenance.run_recorded``, which writes its manifest. The ops' stages
run here, or on a process pool or a Dask cluster (``run.executor``), an op's
stages in order and allocate after the previous op's allocate. The first stage
error stops the run with one line naming the op and the stage.

``run_stages`` is the loop without display and summary, for `run-all`, sweeps,
scripts, the tests and the benchmarks.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Iterable, Optional

from rich.console import Console

from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError, os_error_line
from viewsel.run.executor import Executor, InlineExecutor
from viewsel.run.folders import op_dirs, run_dir_of_op
from viewsel.run.lock import remove_leftovers
from viewsel.run.provenance import is_fresh, keep_run_config, run_recorded
from viewsel.run.registry import BY_NAME, OP_STAGES, RUN_STAGES, STAGES, Stage


def stage_module(stage: Stage):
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
        if not self.force and is_fresh(stage, target, self.cfg):
            keep_run_config(stage, target, self.cfg)
            self.record("skipped", label)
            return
        t0 = time.perf_counter()
        try:
            msg = run_recorded(stage, self.module(stage), target, self.cfg, self.console)
        except ViewselError as e:
            raise ViewselError(f"{label}: {e}") from e
        except OSError as e:  # the file system said no: the stage and the user's file in one line
            raise ViewselError(f"{label}: {os_error_line(e)}") from e
        first = (msg or "").strip().splitlines()[0] if msg else ""
        self.record("ran", label, time.perf_counter() - t0, first)

    def module(self, stage: Stage):
        """The module that implements ``stage`` (``stage_module``, the one seam where tests put stand-ins)."""
        return stage_module(stage)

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
            is_fresh(s, ops[i], cfg) for s in groups[g][0])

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
