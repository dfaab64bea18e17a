"""viewsel's command line: one thin command per stage, run-all, config-schema.

Each command parses its arguments, loads the config, calls one function of the
pipeline and prints what it returns. Stage modules (and their heavy imports:
open3d, pybullet, ompl, pymoo) are imported inside the commands, never at
start-up. Bad input ends in one line on stderr and exit code 2; ``--verbose``
shows the traceback.
"""

from __future__ import annotations

import functools
import json
import sys
import traceback
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console

from viewsel.pipeline.stages import OP_STAGES, stage

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode="rich",
    help="Plan where supervising robots' cameras should stand to watch a construction robot pick and place building elements.",
)

console = Console()
err_console = Console(stderr=True)
_state = {"verbose": False}

RUN_CONFIG_NAME = "run_config.yaml"


def _stage_help(section: str) -> str:
    """The config keys of one section, for a command's --help (read from the pydantic models)."""
    from viewsel.pipeline import config as cfgmod

    model = cfgmod.RunConfig.model_fields[section].annotation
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
        from viewsel.pipeline.errors import ViewselError

        try:
            return fn(*args, **kwargs)
        except ViewselError as e:
            if _state["verbose"]:
                err_console.print(traceback.format_exc(), markup=False, highlight=False)
            err_console.print(f"error: {e}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2)
        except KeyboardInterrupt as e:
            from viewsel.pipeline.errors import Terminated

            if isinstance(e, Terminated):
                import signal

                err_console.print(f"terminated by {signal.Signals(e.signum).name}: finished files are kept, nothing "
                                  "was left half-written", markup=False)
                raise typer.Exit(128 + e.signum)
            err_console.print("interrupted: finished files are kept, nothing was left half-written", markup=False)
            raise typer.Exit(130)
        except typer.Exit:
            raise
        except OSError as e:  # the file system said no: name the path and say what would fix it
            if _state["verbose"]:
                err_console.print(traceback.format_exc(), markup=False, highlight=False)
            err_console.print(f"error: {os_error_line(e)}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2)
        except Exception as e:  # a bug in viewsel, not bad input
            if _state["verbose"]:
                err_console.print(traceback.format_exc(), markup=False, highlight=False)
            err_console.print(f"internal error: {type(e).__name__}: {e} (run with --verbose for the traceback)",
                              markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(1)

    return wrapper


def os_error_line(e: OSError) -> str:
    """One line for an error of the file system: the path, what went wrong, the fix, and that nothing was
    changed (every stage stages its files and moves them in only when all are written)."""
    import errno

    path = e.filename if e.filename is not None else "a file"
    if isinstance(e, (FileExistsError, NotADirectoryError)):
        fix = "a run folder (--out) must be a folder, not a file or below one: choose another path"
    elif isinstance(e, IsADirectoryError):
        fix = "expected a file there, found a folder"
    elif isinstance(e, PermissionError) or e.errno == errno.EROFS:
        fix = "not writable: fix its permissions or write another run folder (--out)"
    elif e.errno == errno.ENOSPC:
        fix = "no space left on the device: free some and run again"
    else:
        fix = e.strerror or type(e).__name__
    return f"{path}: {e.strerror or type(e).__name__}; {fix}; nothing was changed"


def _load_config(config: Optional[Path], run_dir: Optional[Path] = None, overrides: Optional[list[str]] = None):
    """The config given, else the one the run folder was made with; ``--set`` overrides on top."""
    from viewsel.pipeline.config import load_config
    from viewsel.pipeline.errors import ViewselError

    if config is not None:
        return load_config(config, overrides or ())
    if run_dir is not None and (run_dir / RUN_CONFIG_NAME).exists():
        return load_config(run_dir / RUN_CONFIG_NAME, overrides or ())
    raise ViewselError("no config given; pass --config C (for example configs/case_study.yaml)")


def _print(result) -> None:
    if result is None:
        return
    if isinstance(result, str):
        console.print(result, markup=False, highlight=False, soft_wrap=True)
    else:
        console.print(result)


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Show the traceback when a command fails.")):
    _state["verbose"] = verbose


ConfigOpt = typer.Option(None, "--config", "-c", help="The run config (YAML). Default: the run folder's run_config.yaml.",
                         exists=False)  # a folder gets load_config's one line, not a usage box
SetOpt = typer.Option(None, "--set", "-s", metavar="KEY=VALUE",
                      help="Override one config key, the value read as YAML (e.g. visibility.epsilon=0.15); repeatable.")
NoWaitOpt = typer.Option(False, "--no-wait",
                         help="Stop with one line, instead of waiting, when another viewsel command is writing the "
                              "run folder.")


def _note(message: str) -> None:
    """A line for the user on stderr (waiting for a lock, leftovers removed)."""
    err_console.print(message, markup=False, highlight=False, soft_wrap=True)


def _run_lock(run_dir: Path, no_wait: bool):
    from viewsel.pipeline.runlock import run_lock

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
    from viewsel.pipeline.config import default_config, load_config

    sets = overrides or []
    if config is not None:
        # the BIM named on the command line wins over the config's `bim`
        cfg = load_config(config, sets).model_copy(update={"bim": bim_file.resolve()})
    else:
        cfg = default_config(bim_file, sets)
    with _run_lock(out, no_wait):
        _print(stage("extract-bim").run(out, cfg, console=err_console))


@app.command("plan", epilog=_stage_help("plan"))
@_guard
def plan_cmd(run_dir: Path = typer.Argument(..., help="The run folder (with bim/)."), config: Optional[Path] = ConfigOpt,
             overrides: Optional[list[str]] = SetOpt, no_wait: bool = NoWaitOpt):
    """Plan the construction robot's pick and place trajectories; writes ops/NN_kind_target/."""
    cfg = _load_config(config, run_dir, overrides)
    with _run_lock(run_dir, no_wait):
        _print(stage("plan").run(run_dir, cfg, console=err_console))


def _op_command(s) -> None:
    """One CLI command per op stage of the registry: ``viewsel <stage> OP_DIR [--config C] [--set K=V]``."""
    def cmd(op_dir: Path = typer.Argument(..., help="An op folder: RUN_DIR/ops/NN_kind_target."),
            config: Optional[Path] = ConfigOpt, overrides: Optional[list[str]] = SetOpt,
            no_wait: bool = NoWaitOpt):
        from viewsel.pipeline.artifacts import require_op_dir, run_dir_of_op
        from viewsel.pipeline.runlock import op_lock

        cfg = _load_config(config, run_dir_of_op(op_dir), overrides)
        require_op_dir(op_dir)
        with op_lock(op_dir, wait=not no_wait, on_wait=_note, on_clean=_note):
            _print(s.run(op_dir, cfg, console=err_console))

    cmd.__doc__ = s.summary
    cmd.__name__ = f"{s.module}_cmd"
    app.command(s.name, epilog=_stage_help(s.section))(_guard(cmd))


for _s in OP_STAGES:
    _op_command(_s)


@app.command("run-all")
@_guard
def run_all_cmd(
    config: Path = typer.Argument(..., help="The run config (YAML)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="The run folder; default runs/<config stem>."),
    force: bool = typer.Option(False, "--force", help="Re-run every stage even where inputs and config are unchanged."),
    overrides: Optional[list[str]] = SetOpt,
    no_wait: bool = NoWaitOpt,
):
    """Run every stage for every op in order, then write summary.json and summary.md (the paper's Table 3)."""
    from viewsel.pipeline.config import load_config

    cfg = load_config(config, overrides or [])
    from viewsel.pipeline import run_all

    _print(run_all.run(cfg, out, force=force, console=console, wait=not no_wait, notify=_note))


@app.command("summarize")
@_guard
def summarize_cmd(run_dir: Path = typer.Argument(..., help="The run folder (every op allocated)."),
                  config: Optional[Path] = ConfigOpt, overrides: Optional[list[str]] = SetOpt,
                  no_wait: bool = NoWaitOpt):
    """Write RUN_DIR/summary.json, summary.md and the report/ pictures from the ops' files; print the paper's Table 3."""
    cfg = _load_config(config, run_dir, overrides)
    with _run_lock(run_dir, no_wait):
        _print(stage("summarize").run(run_dir, cfg, console=console))


@app.command("config-schema")
@_guard
def config_schema_cmd():
    """Print the JSON schema of the run config, with every key's description."""
    from viewsel.pipeline.config import config_schema

    sys.stdout.write(json.dumps(config_schema(), indent=2) + "\n")


def _terminate(signum, frame) -> None:
    from viewsel.pipeline.errors import Terminated

    raise Terminated(signum)


def main() -> None:
    """Console-script entry point: SIGTERM and SIGHUP end a command as Ctrl-C does (``errors.Terminated``)."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminate)
    app()


if __name__ == "__main__":
    main()
