"""viewsel as a Python library: the whole run, or one stage, with the CLI's behaviour and a typed result.

>>> import viewsel
>>> result = viewsel.run_all("src/viewsel/examples/case_study.yaml", out="runs/api", overrides=["visibility.epsilon=0.15"])
>>> [(op.name, op.metrics["coverage"]) for op in result.ops]
>>> viewsel.run_stage("visibility", "runs/api/ops/02_place_T1", overrides=["visibility.epsilon=0.2"]).outputs

Both take the run folder's lock as the CLI does (one writer per run folder), raise ``viewsel.ViewselError`` (one
line naming the file, key or object and the fix) on bad input, and print nothing unless ``progress=True``.
Importing viewsel imports none of its heavy dependencies; it makes libusb loadable, so ``import open3d`` works
after it on a machine without the system library.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence, TYPE_CHECKING, Union

from rich.console import Console

from viewsel.io.errors import ViewselError
from viewsel.io.open3d_lib import preload_libusb
from viewsel.version import __version__

if TYPE_CHECKING:
    from viewsel.config.schema import RunConfig
    from viewsel.stages.run_all import OpResult, RunResult

preload_libusb()

__all__ = ["__version__", "ViewselError", "load_config", "run_all", "run_stage", "sweep", "experiments",
           "StageResult", "RunResult", "OpResult", "stage_names"]

ConfigLike = Union[str, Path, "RunConfig", dict]
"""A config: a YAML file's path, a ``RunConfig``, or its content as a dict (relative paths from the cwd)."""


def load_config(config: ConfigLike, overrides: Sequence[str] = ()) -> "RunConfig":
    """The validated run config of ``config`` with ``KEY=VALUE`` overrides on top (as ``--set``)."""
    from viewsel.config.schema import RunConfig
    from viewsel.config.load import apply_overrides, config_from_dict
    from viewsel.config.load import load_config as _load

    if isinstance(config, RunConfig):
        if not overrides:
            return config
        return config_from_dict(apply_overrides(config.model_dump(mode="json"), overrides),
                                base_dir=config.base_dir, label="--set " + " ".join(overrides))
    if isinstance(config, dict):
        return config_from_dict(apply_overrides(config, overrides), base_dir=Path.cwd(), label="the config given")
    return _load(Path(config), overrides)


def _console(progress: bool) -> Console:
    return Console(stderr=True, quiet=not progress)


def run_all(config: ConfigLike, out: Optional[Union[str, Path]] = None, overrides: Sequence[str] = (),
            force: bool = False, progress: bool = False, wait: bool = True, jobs: Optional[int] = 1,
            executor: str = "local", scheduler: Any = None) -> "RunResult":
    """Every stage for every op, then the summary, as `viewsel run-all`: stages whose inputs and config did not
    change are skipped (unless ``force``). The ops' stages run here one after another (``jobs=1``, the default
    here), on a pool of ``jobs`` processes (None: the cores), or with ``executor="dask"`` on the cluster at
    ``scheduler`` (an address or a ``distributed`` cluster object). Returns the ``RunResult`` (per op: metrics
    and artifact paths)."""
    from viewsel.stages import run_all as _run_all

    cfg = load_config(config, overrides)
    return _run_all.run(cfg, Path(out) if out is not None else None, force=force, console=_console(progress),
                        wait=wait, jobs=None if executor == "dask" else jobs, executor=executor,
                        scheduler=scheduler)


def sweep(config: Union[str, Path], grid: Sequence[str], seeds: Optional[int] = None,
          out: Optional[Union[str, Path]] = None, overrides: Sequence[str] = (), progress: bool = False,
          jobs: Optional[int] = None, executor: str = "local", scheduler: Any = None):
    """`viewsel sweep`: ``grid`` as the CLI's ``--grid`` strings (``["visibility.epsilon=0.05,0.1"]``); returns
    the ``SweepResult`` (``rows``: sweep.csv's rows as dicts, ``points``, ``files``)."""
    from viewsel.tools import sweep as _sweep

    return _sweep.run(config, grid, seeds, Path(out) if out is not None else None, overrides, executor=executor,
                      jobs=jobs, scheduler=scheduler, console=_console(progress))


def experiments(out: Optional[Union[str, Path]] = None, only: Optional[Sequence[str]] = None,
                overrides: Sequence[str] = (), progress: bool = False, jobs: Optional[int] = None,
                executor: str = "local", scheduler: Any = None):
    """`viewsel experiments`: the case study and the scenarios (or ``only`` some) beside the paper's Tables 3-6;
    returns the ``ExperimentsResult`` (``rows``: experiments.csv's rows as dicts, ``files``)."""
    from viewsel.tools import experiments as _experiments

    return _experiments.run(Path(out) if out is not None else None, None, only, overrides, executor=executor,
                            jobs=jobs, scheduler=scheduler, console=_console(progress))


@dataclass
class StageResult:
    """What one stage did: its name, the folder it ran on, its summary line(s) and the files it wrote."""

    stage: str
    target: Path
    message: str
    outputs: list[Path] = field(default_factory=list)

    def __str__(self) -> str:
        return self.message


def stage_names() -> list[str]:
    """The stages' names in pipeline order (the CLI's commands). (``viewsel.stages`` is the package of the stage
    modules, so the list has this name.)"""
    from viewsel.run.registry import STAGES

    return [s.name for s in STAGES]


def run_stage(name: str, target: Union[str, Path], config: Optional[ConfigLike] = None,
              overrides: Sequence[str] = (), progress: bool = False, wait: bool = True) -> StageResult:
    """One stage on its folder, as `viewsel <name> TARGET`: the run folder for extract-bim, plan and summarize
    (extract-bim reads the config's `bim`), an op folder (RUN_DIR/ops/NN_kind_target) for the others; with no
    ``config``, the run folder's run_config.yaml."""
    from viewsel.run.folders import require_op_dir, run_config_of, run_dir_of_op
    from viewsel.run.lock import op_lock, run_lock
    from viewsel.run.provenance import run_stage, written
    from viewsel.run.registry import BY_NAME as by_name

    if name not in by_name:
        raise ViewselError(f"no stage {name!r}; the stages are {', '.join(by_name)}")
    s, target = by_name[name], Path(target)
    if s.scope == "op":
        require_op_dir(target)
    run_dir = target if s.scope == "run" else run_dir_of_op(target)
    if config is None:
        config = run_config_of(run_dir, how="config=")
    cfg = load_config(config, overrides)
    lock = run_lock(target, wait=wait) if s.scope == "run" else op_lock(target, wait=wait)
    with lock:
        message = run_stage(s, target, cfg, console=_console(progress))
    return StageResult(name, target, message, written(s, target))


def __getattr__(name: str) -> Any:
    if name in ("RunResult", "OpResult"):
        from viewsel.stages import run_all as _run_all

        return getattr(_run_all, name)
    raise AttributeError(f"module 'viewsel' has no attribute {name!r}")
