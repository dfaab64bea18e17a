"""viewsel's command line: one thin command per stage, run-all, config-schema.

Each command parses its arguments, loads the config, calls one function of the
pipeline and prints what it returns. Stage modules (and their heavy imports:
open3d, pybullet, ompl, pymoo) are imported inside the commands, never at
start-up. Results go to stdout (a stage's line of what it wrote, Table 3, or
with ``--json`` one JSON document); progress and log lines to stderr
(``--quiet`` drops them). Bad input ends in one line on stderr and exit code 2;
``--verbose`` shows the traceback. ``-v``, ``-q`` and ``--json`` are accepted
before the command and after it.
"""

from __future__ import annotations

import functools
import inspect
import json
import signal
import sys
import traceback
import warnings
from pathlib import Path
from typing import Any, Callable, Optional

import typer
from typer._click import exceptions as usage  # typer's own Click: its parser raises these
from rich.console import Console

from viewsel.run.registry import OP_STAGES, stage

app = typer.Typer(
    add_completion=True,
    no_args_is_help=True,
    rich_markup_mode="rich",
    help="Plan where supervising robots' cameras should stand to watch a construction robot pick and place building elements.",
)

console = Console()
"""Results: stdout."""
err_console = Console(stderr=True)
"""Progress and log lines: stderr (quiet under --quiet)."""
_error_console = Console(stderr=True)
"""Errors: stderr, never quiet."""
_state = {"verbose": False, "quiet": False, "json": False}


def _consoles() -> None:
    """Make the consoles for this command: stdout and stderr not hard-wrapped when piped or redirected (a table
    as wide as it needs, up to 1000 columns, whatever $COLUMNS a terminal left behind), stderr quiet under
    --quiet."""
    global console, err_console, _error_console
    width = None if sys.stdout.isatty() else 1000
    console = Console(width=width)
    err_width = None if sys.stderr.isatty() else 1000  # a log file gets whole lines, not 80 columns
    err_console = Console(stderr=True, quiet=_state["quiet"], width=err_width)
    _error_console = Console(stderr=True, width=err_width)


def _stage_help(section: str) -> str:
    """The config keys of one section, for a command's --help (read from the pydantic models)."""
    from viewsel.config.schema import RunConfig

    model = RunConfig.model_fields[section].annotation
    lines = [f"[b]Config section `{section}`[/b] (see `viewsel config-schema`):", ""]
    for name, field in model.model_fields.items():
        default = field.get_default(call_default_factory=True)
        lines.append(f"[cyan]{section}.{name}[/cyan] = {default!r}: {field.description or ''}")
        lines.append("")
    return "\n".join(lines)


def _guard(fn: Callable) -> Callable:
    """Turn ViewselError into one line + exit 2, Ctrl-C into a short note + exit 130."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from viewsel.io.errors import ViewselError

        _consoles()
        try:
            result = fn(*args, **kwargs)
        except KeyboardInterrupt as e:
            from viewsel.io.errors import Terminated

            _signalled(e.signum if isinstance(e, Terminated) else _state.get("signal"))
            _fail("interrupted: finished files are kept, nothing was left half-written", traceback_too=False)
            raise typer.Exit(130)
        except typer.Exit:
            raise
        except Exception as e:
            # a signal that a library caught on its way (an import's `except BaseException`) and turned into
            # another error later: the signal is what ended the command
            _signalled(_state.get("signal"))
            if isinstance(e, ViewselError):
                _fail(f"error: {e}")
                raise typer.Exit(2)
            if isinstance(e, OSError):  # the file system said no: name the path and say what would fix it
                from viewsel.io.errors import os_error_line

                _fail(f"error: {os_error_line(e)}")
                raise typer.Exit(2)
            # a bug in viewsel, not bad input
            _fail(f"internal error: {type(e).__name__}: {e} (run with --verbose for the traceback)")
            raise typer.Exit(1)
        _signalled(_state.get("signal"))  # one a library swallowed whole: the work is done, the exit says so
        return result

    return _with_common_options(wrapper)


def _signalled(signum: Optional[int]) -> None:
    """With a signal number (SIGTERM, SIGHUP): its one line, and exit 128 + the number."""
    if not signum:
        return
    _fail(f"terminated by {signal.Signals(signum).name}: finished files are kept, nothing was left half-written",
          traceback_too=False)
    raise typer.Exit(128 + signum)


def _fail(line: str, traceback_too: bool = True) -> None:
    """The one line of a failed command on stderr (the traceback before it under --verbose), and under --json
    the same as a JSON document on stdout."""
    if traceback_too and _state["verbose"]:
        _error_console.print(traceback.format_exc(), markup=False, highlight=False)
    _error_console.print(line, markup=False, highlight=False, soft_wrap=True)
    if _state["json"]:
        sys.stdout.write(json.dumps({"ok": False, "error": line}) + "\n")


_COMMON = [
    inspect.Parameter("verbose_", inspect.Parameter.KEYWORD_ONLY, annotation=bool, default=typer.Option(
        False, "--verbose", "-v", help="Show the traceback when the command fails.")),
    inspect.Parameter("quiet_", inspect.Parameter.KEYWORD_ONLY, annotation=bool, default=typer.Option(
        False, "--quiet", "-q", help="No progress and no log lines on stderr (errors still).")),
    inspect.Parameter("json_", inspect.Parameter.KEYWORD_ONLY, annotation=bool, default=typer.Option(
        False, "--json", help="Print the command's result as one JSON document on stdout, nothing else there.")),
]
"""-v, -q and --json on every command (as well as before it)."""


def _with_common_options(fn: Callable) -> Callable:
    """``fn`` with the ``_COMMON`` options added to its signature; they set ``_state`` and are not passed on."""
    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, verbose_: bool = False, quiet_: bool = False, json_: bool = False, **kwargs):
        _state["verbose"] = _state["verbose"] or verbose_
        _state["quiet"] = _state["quiet"] or quiet_
        _state["json"] = _state["json"] or json_
        if _state["verbose"]:  # -v after the command: the warnings the callback silenced are shown again
            warnings.simplefilter("default")
        return fn(*args, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=[*sig.parameters.values(), *_COMMON])
    return wrapper


def _load_config(config: Optional[Path], run_dir: Optional[Path] = None, overrides: Optional[list[str]] = None):
    """The config given, else the one the run folder was made with (``folders.run_config_of``); ``--set``
    overrides on top."""
    from viewsel.config.load import load_config
    from viewsel.io.errors import ViewselError
    from viewsel.run.folders import run_config_of

    if config is None and run_dir is None:
        raise ViewselError("no config given; pass --config C (for example src/viewsel/examples/case_study.yaml)")
    return load_config(run_config_of(run_dir, config), overrides or ())


def _print(result, doc: Optional[dict[str, Any]] = None) -> None:
    """A command's result on stdout: its text, or under --json ``doc`` (``{"ok": true, ...}``) as one line."""
    if _state["json"]:
        sys.stdout.write(json.dumps({"ok": True, **(doc or {"message": str(result or "")})}, default=str) + "\n")
        return
    if result is None:
        return
    if isinstance(result, str):
        console.print(result, markup=False, highlight=False, soft_wrap=True)
    else:
        console.print(result)


def _run_stage(s, target: Path, cfg, console=None) -> str:
    """Stage ``s`` on ``target`` (``provenance.run_stage``: the manifest written, the run's config kept)."""
    from viewsel.io.errors import ViewselError, os_error_line
    from viewsel.run.provenance import run_stage

    try:
        return run_stage(s, target, cfg, console=console)
    except OSError as e:  # the file system said no: the stage and the user's file in one line
        raise ViewselError(f"{s.name}: {os_error_line(e)}") from e


def _stage_doc(s, target: Path, message: str) -> dict[str, Any]:
    """A stage's result as JSON data: the command, its target, its message and the files its manifest lists."""
    from viewsel.run.provenance import written

    return {"command": s.name, "target": str(Path(target).resolve()), "message": message,
            "outputs": [str(p) for p in written(s, target)]}


def _version(value: bool) -> None:
    if value:
        from viewsel.version import __version__

        sys.stdout.write(f"viewsel {__version__}\n")
        raise typer.Exit()


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Show the traceback when a command fails."),
          quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no log lines on stderr."),
          json_out: bool = typer.Option(False, "--json", help="Print the command's result as one JSON document."),
          version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print viewsel's version and stop.")):
    _state.update(verbose=verbose, quiet=quiet, json=json_out)
    if not verbose:  # a library's warnings are for --verbose: the user gets viewsel's one line, or the result
        warnings.simplefilter("ignore")


ConfigOpt = typer.Option(None, "--config", "-c", help="The run config (YAML). Default: the run folder's run_config.yaml.",
                         exists=False)  # a folder gets load_config's one line, not a usage box
SetOpt = typer.Option(None, "--set", "-s", metavar="KEY=VALUE",
                      help="Override one config key, the value read as YAML (e.g. visibility.epsilon=0.15); repeatable.")
NoWaitOpt = typer.Option(False, "--no-wait",
                         help="Stop with one line, instead of waiting, when another viewsel command is writing the "
                              "run folder.")
JobsOpt = typer.Option(None, "--jobs", "-j", metavar="N",
                       help="Processes for --executor local (default: $VIEWSEL_JOBS, else the cores; 1: one "
                            "after another in this process).")
ExecutorOpt = typer.Option("local", "--executor", metavar="local|dask",
                           help="Where the independent work runs: local (a process pool) or dask (a running "
                                "Dask distributed cluster, --scheduler).")
SchedulerOpt = typer.Option(None, "--scheduler", metavar="ADDRESS",
                            help="The Dask scheduler for --executor dask, e.g. tcp://127.0.0.1:8786 (workers need "
                                 "viewsel installed and the run folder on a shared filesystem).")


def _note(message: str) -> None:
    """A line for the user on stderr (waiting for a lock, leftovers removed)."""
    err_console.print(message, markup=False, highlight=False, soft_wrap=True)


def _run_lock(run_dir: Path, no_wait: bool):
    from viewsel.run.lock import run_lock

    return run_lock(run_dir, wait=not no_wait, on_wait=_note, on_clean=_note)


@app.command("extract-bim", epilog=_stage_help("extract_bim"))
@_guard
def extract_bim_cmd(
    bim_file: Path = typer.Argument(..., help="The BIM: Rhino .3dm, IFC .ifc or viewsel .yaml scene."),
    out: Path = typer.Option(..., "--out", "-o", help="The run folder; writes OUT/bim/."),
    config: Optional[Path] = typer.Option(None, "--config", "-c",
                                          help="The run config (YAML); default: the defaults of every key."),
    overrides: Optional[list[str]] = SetOpt,
    no_wait: bool = NoWaitOpt,
):
    """Extract the BIM's as-built, materials and targets into bim/scene.json, bim/meshes/ and the grid M(E)."""
    from viewsel.config.load import default_config, load_config

    sets = overrides or []
    if config is not None:
        # the BIM named on the command line wins over the config's `bim`
        cfg = load_config(config, sets).model_copy(update={"bim": bim_file.resolve()})
    else:
        cfg = default_config(bim_file, sets)
    with _run_lock(out, no_wait):
        msg = _run_stage(stage("extract-bim"), out, cfg, console=err_console)
    _print(msg, _stage_doc(stage("extract-bim"), out, msg))


@app.command("plan", epilog=_stage_help("plan"))
@_guard
def plan_cmd(run_dir: Path = typer.Argument(..., help="The run folder (with bim/)."), config: Optional[Path] = ConfigOpt,
             overrides: Optional[list[str]] = SetOpt, no_wait: bool = NoWaitOpt):
    """Plan the construction robot's pick and place trajectories; writes ops/NN_kind_target/."""
    cfg = _load_config(config, run_dir, overrides)
    with _run_lock(run_dir, no_wait):
        msg = _run_stage(stage("plan"), run_dir, cfg, console=err_console)
    _print(msg, _stage_doc(stage("plan"), run_dir, msg))


CascadeOpt = typer.Option(False, "--cascade",
                          help="Where the config gives other values to keys the op's earlier stages read, run "
                               "those stages again first (as make would) instead of refusing.")


def _upstream(s, op_dir: Path, cfg, cascade: bool) -> None:
    """Refuse (or with ``cascade`` re-run first) a single op stage whose earlier stages read config keys that
    ``cfg`` now gives other values (``provenance.stale_upstream``): one run describes one camera."""
    from viewsel.io.errors import ViewselError
    from viewsel.run.provenance import stale_upstream

    stale = stale_upstream(s, op_dir, cfg)
    if not stale:
        return
    said = "; ".join(f"{name} read {', '.join(keys)}" for name, keys in stale)
    run_level = [name for name, _ in stale if stage(name).scope == "run"]
    if run_level or not cascade:
        fix = (f"{' and '.join(run_level)} must run again for the whole run: `viewsel run-all` with this config"
               if run_level else "pass --cascade to run them again first, or `viewsel run-all` with this config")
        raise ViewselError(f"{s.name} {op_dir}: the config changes keys the op's earlier stages used ({said}); "
                           f"running {s.name} alone would mix two configs; {fix}")
    names = [t.name for t in OP_STAGES]
    first = min(names.index(name) for name, _ in stale)
    for t in OP_STAGES[first:names.index(s.name)]:
        if t.enabled(cfg):
            _note(_run_stage(t, op_dir, cfg, console=err_console).splitlines()[0])


def _op_command(s) -> None:
    """One CLI command per op stage of the registry: ``viewsel <stage> OP_DIR [--config C] [--set K=V]
    [--cascade]``."""
    def cmd(op_dir: Path = typer.Argument(..., help="An op folder: RUN_DIR/ops/NN_kind_target."),
            config: Optional[Path] = ConfigOpt, overrides: Optional[list[str]] = SetOpt,
            no_wait: bool = NoWaitOpt, cascade: bool = CascadeOpt):
        from viewsel.run.folders import require_op_dir, run_dir_of_op
        from viewsel.run.lock import op_lock

        require_op_dir(op_dir)  # a missing op folder names itself, before any word about configs
        cfg = _load_config(config, run_dir_of_op(op_dir), overrides)
        with op_lock(op_dir, wait=not no_wait, on_wait=_note, on_clean=_note):
            _upstream(s, op_dir, cfg, cascade)
            msg = _run_stage(s, op_dir, cfg, console=err_console)
        _print(msg, _stage_doc(s, op_dir, msg))

    cmd.__doc__ = s.summary
    cmd.__name__ = f"{s.module}_cmd"
    app.command(s.name, epilog=_stage_help(s.section))(_guard(cmd))


for _s in OP_STAGES:
    if _s.name != "adapt":  # its own command below: it also takes intrusions from a file or standard input
        _op_command(_s)


@app.command("adapt", epilog=_stage_help("adapt"))
@_guard
def adapt_cmd(
    op_dir: Path = typer.Argument(..., help="An op folder: RUN_DIR/ops/NN_kind_target (allocated)."),
    intrusions: Optional[str] = typer.Option(
        None, "--intrusions", "-i", metavar="FILE|-",
        help="The intrusions (YAML, or JSON lines with {\"leave\": ID} lines), '-' for standard input; each an "
             "event answered in order. Default: the run config's adapt.intrusions of this op."),
    follow: bool = typer.Option(False, "--follow", "-f",
                                help="Read standard input line by line and answer each line at once with one JSON "
                                     "line on standard output (for a ROS node or a script)."),
    config: Optional[Path] = ConfigOpt, overrides: Optional[list[str]] = SetOpt, no_wait: bool = NoWaitOpt,
    cascade: bool = CascadeOpt,
):
    """Re-select the op's viewpoints as intrusions (workers, boxes, point clouds) enter and leave; writes adapt/."""
    from viewsel.io.errors import ViewselError
    from viewsel.run.folders import require_op_dir, run_dir_of_op
    from viewsel.run.lock import op_lock

    require_op_dir(op_dir)
    if follow and intrusions not in (None, "-"):
        raise ViewselError(f"--follow reads standard input, not {intrusions}; drop --follow to answer the file's "
                           "events, or pipe the file in")
    cfg = _load_config(config, run_dir_of_op(op_dir), overrides)
    with op_lock(op_dir, wait=not no_wait, on_wait=_note, on_clean=_note):
        _upstream(stage("adapt"), op_dir, cfg, cascade)
        if intrusions is None and not follow:
            msg = _run_stage(stage("adapt"), op_dir, cfg, console=err_console)
            _print(msg, _stage_doc(stage("adapt"), op_dir, msg))
            return
        from viewsel.stages import adapt as adapt_stage

        if follow:
            def emit(doc: dict) -> None:
                sys.stdout.write(json.dumps(doc, default=str) + "\n")
                sys.stdout.flush()

            adapt_stage.follow(op_dir, cfg, sys.stdin, emit, Path.cwd(), console=err_console)
            return
        from viewsel.adapt.intrusions import events_of_lines, load_events

        if intrusions == "-":
            events = events_of_lines(sys.stdin.read().splitlines(), "stdin", Path.cwd())
            where = "stdin"
        else:
            events, where = load_events(Path(intrusions)), intrusions
        msg, summary = adapt_stage.adapt_events(op_dir, cfg, events, where, console=err_console)
    _print(msg, {"command": "adapt", "target": str(Path(op_dir).resolve()), "message": msg, "summary": summary})


@app.command("run-all")
@_guard
def run_all_cmd(
    config: Path = typer.Argument(..., help="The run config (YAML)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="The run folder; default runs/<config stem>."),
    force: bool = typer.Option(False, "--force", help="Re-run every stage even where inputs and config are unchanged."),
    overrides: Optional[list[str]] = SetOpt,
    no_wait: bool = NoWaitOpt,
    jobs: Optional[int] = JobsOpt,
    executor: str = ExecutorOpt,
    scheduler: Optional[str] = SchedulerOpt,
):
    """Run every stage for every op, then write summary.json and summary.md (the paper's Table 3).

    extract-bim and plan run first, here; then the ops' stages run side by side on the executor (an op's
    stages in order, allocate after the previous op's: the robots start where it left them). The files are
    the same for any --jobs and executor."""
    from viewsel.config.load import load_config

    cfg = load_config(config, overrides or [])
    from viewsel.stages import run_all

    result = run_all.run(cfg, out, force=force, console=err_console, wait=not no_wait, notify=_note,
                         table_console=None if _state["json"] else console, jobs=jobs, executor=executor,
                         scheduler=scheduler)
    _print(result.message, result.to_json())


@app.command("sweep")
@_guard
def sweep_cmd(
    config: Path = typer.Argument(..., help="The run config (YAML) every point starts from."),
    grid: Optional[list[str]] = typer.Option(None, "--grid", "-g", metavar="KEY=V1,V2,...",
                                             help="A config key and its values (each read as YAML); repeatable: "
                                                  "the points are the cartesian product."),
    seeds: Optional[int] = typer.Option(None, "--seeds", metavar="N",
                                        help="Run each point with selection_seed 0 .. N-1 (the planned motion "
                                             "stays the same)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="The sweep folder; default runs/<name>-sweep."),
    overrides: Optional[list[str]] = SetOpt,
    no_wait: bool = NoWaitOpt,
    jobs: Optional[int] = JobsOpt,
    executor: str = ExecutorOpt,
    scheduler: Optional[str] = SchedulerOpt,
):
    """Run CONFIG at every point of a parameter grid, one run folder per point (OUT/points/), and write
    sweep.csv, sweep.parquet, sweep.md and plots/ (each metric against each key).

    extract-bim and plan run once per distinct setting they read; a failed point is a row with its error and
    the sweep goes on; running it again runs only what is missing. Points run side by side on the executor."""
    from viewsel.tools import sweep

    result = sweep.run(config, grid or [], seeds, out, overrides or [], executor=executor, jobs=jobs,
                       scheduler=scheduler, console=err_console, wait=not no_wait, notify=_note)
    _print(result.message(), result.to_json())


@app.command("experiments")
@_guard
def experiments_cmd(
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Where the tables and pictures go; default "
                                                                 "runs/experiments."),
    runs: Optional[Path] = typer.Option(None, "--runs", help="Where the run folders go; default OUT/runs."),
    only: Optional[list[str]] = typer.Option(None, "--only", metavar="NAME[,NAME...]",
                                             help="Only these runs (case_study, Sp-1, ..., L-2); repeatable."),
    readme: Optional[Path] = typer.Option(None, "--readme", help="Also rewrite this file's block between "
                                                                 "'<!-- viewsel experiments: begin -->' and "
                                                                 "'<!-- viewsel experiments: end -->'."),
    overrides: Optional[list[str]] = SetOpt,
    jobs: Optional[int] = JobsOpt,
    executor: str = ExecutorOpt,
    scheduler: Optional[str] = SchedulerOpt,
):
    """Run the case study and the paper's ten scenarios and set them beside the paper's Tables 3-6:
    experiments.md, experiments.csv and the paper's figures as pictures (coverage, distances, the per-state
    distance boxplots, AvgVis). Runs go side by side on the executor; runs already done are read, not re-run."""
    from viewsel.tools import experiments

    result = experiments.run(out, runs, only, overrides or [], readme, executor=executor, jobs=jobs,
                             scheduler=scheduler, console=err_console)
    _print(result.message(), result.to_json())


@app.command("view")
@_guard
def view_cmd(
    run_dir: Path = typer.Argument(..., help="The run folder (after plan; allocate adds the cameras and paths)."),
    op: Optional[str] = typer.Option(None, "--op", help="The op shown first (NN_kind_target); default the first."),
    host: str = typer.Option("127.0.0.1", "--host", help="The address to serve on (0.0.0.0: every interface)."),
    port: int = typer.Option(8080, "--port", help="The port to serve on."),
    config: Optional[Path] = ConfigOpt,
):
    """Show a run in an interactive 3D viewer in the browser (viser): the site, the robot's motion over the
    states (a slider, and play), the element's path, G(s), the cameras' frusta and the robots' paths."""
    from viewsel.tools import viewer

    cfg = _load_config(config, run_dir, None) if config is not None else None
    viewer.serve(run_dir, op, host, port, cfg, say=lambda line: console.print(line, markup=False, highlight=False,
                                                                                soft_wrap=True))


@app.command("inspect")
@_guard
def inspect_cmd(
    bim: Path = typer.Argument(..., help="The model (.ifc or .3dm), as the architect gave it."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="A run config: what its site section's "
                                          "selectors match is shown too."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Folder for the plan views (default: "
                                       "<model>.inspect/ beside the current folder's files)."),
    no_pictures: bool = typer.Option(False, "--no-pictures", help="Leave out the plan views."),
):
    """What a model holds: unit, box, storeys, classes or layers, floor slabs, every element; with --config what
    each selector of its site section matches; a plan view per storey with the elements' names."""
    from viewsel.tools.inspect import format_report, inspect

    cfg = _load_config(config) if config is not None else None
    report = inspect(bim, cfg, out or Path(f"{bim.stem}.inspect"), pictures=not no_pictures)
    _print(format_report(report), {"command": "inspect", **report})


@app.command("summarize")
@_guard
def summarize_cmd(run_dir: Path = typer.Argument(..., help="The run folder (every op allocated)."),
                  config: Optional[Path] = ConfigOpt, overrides: Optional[list[str]] = SetOpt,
                  no_wait: bool = NoWaitOpt):
    """Write RUN_DIR/summary.json, summary.md and the report/ pictures from the ops' files; print the paper's Table 3."""
    cfg = _load_config(config, run_dir, overrides)
    with _run_lock(run_dir, no_wait):
        msg = _run_stage(stage("summarize"), run_dir, cfg, console=None if _state["json"] else console)
    from viewsel.io.files import read_json

    _print(msg, {"command": "summarize", "run_dir": str(run_dir.resolve()), "message": msg,
                 "summary": read_json(run_dir / "summary.json", "summary")})


@app.command("config-schema")
@_guard
def config_schema_cmd():
    """Print the JSON schema of the run config, with every key's description."""
    from viewsel.config.load import config_schema

    sys.stdout.write(json.dumps(config_schema(), indent=2) + "\n")


@app.command("export")
@_guard
def export_cmd(run_dir: Path = typer.Argument(..., help="The run folder (every op allocated)."),
               fmt: str = typer.Option(..., "--format", "-f", help="csv, json (compas frames), ros (PoseStamped "
                                       "YAML per robot), rhino (.3dm) or gltf (.glb per op)."),
               out: Path = typer.Option(..., "--out", "-o", help="The file (csv, json, rhino) or folder (ros, "
                                        "gltf) to write.")):
    """Export the chosen viewpoints per op and robot for Rhino, compas, ROS, a spreadsheet or a 3D viewer."""
    from viewsel.tools.export import export

    written = export(run_dir, fmt, out)
    _print(f"wrote {len(written)} file(s): " + ", ".join(str(p) for p in written),
           {"command": "export", "format": fmt, "files": [str(p.resolve()) for p in written]})


@app.command("example")
@_guard
def example_cmd(name: Optional[str] = typer.Argument(None, help="case_study, or a scenario of the paper's §6 "
                                                                 "(Sp-1 .. Se-2); none: list them."),
                out: Optional[Path] = typer.Argument(None, help="The folder to copy it into (made if need be)."),
                overwrite: bool = typer.Option(False, "--overwrite", help="Replace files already there.")):
    """Copy a shipped example (its config and BIM) into a folder, ready for `viewsel run-all OUT/NAME.yaml`."""
    from viewsel.tools.examples import copy_example, example_names

    if name is None:
        _print("\n".join(example_names()), {"examples": example_names()})
        return
    if out is None:
        from viewsel.io.errors import ViewselError

        raise ViewselError(f"give the folder to copy {name} into: viewsel example {name} DIR")
    config = copy_example(name, out, overwrite=overwrite)
    _print(f"wrote {config} and its BIM; run it with: viewsel run-all {config}",
           {"command": "example", "name": name, "config": str(config.resolve())})


def _terminate(signum, frame) -> None:
    from viewsel.io.errors import Terminated

    _state["signal"] = signum  # kept, should a library swallow the exception (see _guard)
    raise Terminated(signum)


def main() -> None:
    """Console-script entry point: SIGTERM and SIGHUP end a command as Ctrl-C does (``errors.Terminated``); a
    usage error (an unknown option, a value of the wrong type) is one line naming the option and what it takes,
    exit 2."""
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminate)
    try:
        code = app(standalone_mode=False)
    except usage.NoArgsIsHelpError as e:  # `viewsel` alone: the help, as before
        Console(stderr=True).print(e.ctx.get_help() if e.ctx is not None else "", markup=False, highlight=False)
        sys.exit(2)
    except usage.UsageError as e:
        where = f"; see `{e.ctx.command_path} --help`" if e.ctx is not None else ""
        message = " ".join(e.format_message().split()).rstrip(".")
        Console(stderr=True).print(f"error: {message}{where}", markup=False, highlight=False, soft_wrap=True)
        sys.exit(2)
    except usage.ClickException as e:
        Console(stderr=True).print(f"error: {' '.join(e.format_message().split())}", markup=False,
                                   highlight=False, soft_wrap=True)
        sys.exit(e.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
