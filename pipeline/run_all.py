"""`run-all`: every stage for every op, in-process and in order, then the summary (DESIGN §2.9).

extract-bim and plan run once for the run; then, for each op folder in order,
sample-poses, filter, optimize, visibility, allocate and (where ``simulate.enabled``)
simulate. Each stage is its own
module's ``run``, so run-all writes exactly the files the single stage commands
write. A stage whose manifest says its config section, inputs and outputs are
unchanged is skipped, unless ``force``. The first stage error stops the run with
one line naming the op and the stage; finished ops stay as they are, and the
summary (and the report/ pictures) are written only when every op has
finished, the summary's two files atomically together.
"""

from __future__ import annotations

import importlib
import inspect
import time
from pathlib import Path
from typing import Callable, Optional

from .artifacts import manifest_is_fresh, op_dirs
from .config import RunConfig
from .errors import ViewselError
from .summary import OP_STAGE_MODULES, RUN_MANIFESTS

def default_run_dir(cfg: RunConfig) -> Path:
    """runs/<run name> (the config's `name`, else the config file's stem)."""
    return Path("runs") / cfg.run_name


def _module(name: str):
    return importlib.import_module(f"{__package__}.{name}")


def _call(module: str, *args, console=None) -> str:
    """A stage module's ``run(*args)``, handing it run-all's console where it takes one (its progress bar nests)."""
    fn = _module(module).run
    if console is not None and "console" in inspect.signature(fn).parameters:
        return fn(*args, console=console)
    return fn(*args)


class _Runner:
    """Runs (or skips) one stage at a time under the progress display and counts what it did."""

    def __init__(self, cfg: RunConfig, force: bool, progress, task):
        self.cfg, self.force, self.progress, self.task = cfg, force, progress, task
        self.ran: list[str] = []
        self.skipped: list[str] = []

    def stage(self, where: str, stage: str, manifest: Path, call: Callable[[], str]) -> None:
        label = f"{where}: {stage}" if where else stage
        self.progress.update(self.task, description=label)
        if not self.force and manifest_is_fresh(manifest, self.cfg.section(stage)):
            self.skipped.append(label)
            self.progress.console.print(f"[dim]{label}: up to date, skipped[/dim]")
            return
        t0 = time.perf_counter()
        try:
            msg = call()
        except ViewselError as e:
            raise ViewselError(f"{label}: {e}") from e
        self.ran.append(label)
        first = (msg or "").strip().splitlines()[0] if msg else ""
        self.progress.console.print(f"[green]{label}[/green] ({time.perf_counter() - t0:.1f} s) {first}",
                                    markup=True, highlight=False)


def run(cfg: RunConfig, out: Optional[Path] = None, force: bool = False, console=None) -> str:
    """`viewsel run-all C [--out RUN_DIR] [--force]`: the whole run, with progress and Table 3; returns a last line."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from . import summary as summary_mod

    console = console or Console()
    run_dir = Path(out) if out is not None else default_run_dir(cfg)
    t0 = time.perf_counter()
    columns = (SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("ops"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("extract-bim", total=None)
        runner = _Runner(cfg, force, progress, task)
        runner.stage("", "extract-bim", run_dir / RUN_MANIFESTS["extract-bim"],
                     lambda: _call("extract_bim", cfg.bim_path, run_dir, cfg, console=progress.console))
        runner.stage("", "plan", run_dir / RUN_MANIFESTS["plan"],
                     lambda: _call("plan", run_dir, cfg, console=progress.console))
        ops = op_dirs(run_dir)
        if not ops:
            raise ViewselError(f"plan: {run_dir / 'ops'} holds no op folders; check the BIM's targets and materials")
        progress.update(task, total=len(ops), completed=0)
        for op_dir in ops:
            for stage, module in OP_STAGE_MODULES.items():
                if stage == "simulate" and not cfg.simulate.enabled:
                    continue
                runner.stage(op_dir.name, stage, op_dir / f"{stage}.manifest.json",
                             lambda m=module, d=op_dir: _call(m, d, cfg, console=progress.console))
            progress.advance(task)
        progress.update(task, description="summary")
    summary = summary_mod.write_summary(run_dir, cfg)
    pictures = summary_mod.write_report(run_dir, cfg)
    console.print(summary_mod.rich_table(summary, console.width))
    return (f"run-all {run_dir}: {len(ops)} ops; ran {len(runner.ran)} stage(s), {len(runner.skipped)} up to date "
            f"({time.perf_counter() - t0:.1f} s)\n{summary_mod.stage_times_line(summary)}\n"
            f"wrote {run_dir / 'summary.json'}, {run_dir / 'summary.md'} and {len(pictures)} picture(s) in "
            f"{run_dir / 'report'}")
