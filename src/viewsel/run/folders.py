"""The run folder and its op folders: finding them, and the run's kept config."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from viewsel.io.errors import ViewselError


def op_dirs(run_dir: Path | str) -> list[Path]:
    """The op folders of a run, in order (``ops/NN_kind_target``)."""
    ops = Path(run_dir) / "ops"
    if not ops.is_dir():
        return []
    return sorted(p for p in ops.iterdir() if p.is_dir() and p.name[:2].isdigit())


def run_dir_of_op(op_dir: Path | str) -> Path:
    """The run folder an op folder belongs to (``RUN_DIR/ops/NN_kind_target`` -> ``RUN_DIR``)."""
    op_dir = Path(op_dir)
    return op_dir.parent.parent


def require_op_dir(op_dir: Path | str) -> Path:
    """Check an op folder exists and has an op.json; raise a clear error otherwise."""
    op_dir = Path(op_dir)
    if not (op_dir / "op.json").exists():
        raise ViewselError(f"{op_dir}: not an op folder (no op.json); pass RUN_DIR/ops/NN_kind_target after `viewsel plan`")
    return op_dir


RUN_CONFIG = "run_config.yaml"
"""The config of the last command that wrote a run folder, in the run folder (``provenance.keep_run_config``)."""


def run_config_of(run_dir: Path | str, given: Optional[Path | str] = None, how: str = "--config C") -> Path:
    """The config a command on ``run_dir`` uses: ``given``, else the run folder's ``run_config.yaml``; with
    neither, one line that says how to pass one (``how``: the CLI's ``--config C``, the API's ``config=``)."""
    if given is not None:
        return Path(given)
    kept = Path(run_dir) / RUN_CONFIG
    if kept.is_file():
        return kept
    raise ViewselError(f"{run_dir}: no {RUN_CONFIG}; pass {how} (for example "
                       "src/viewsel/examples/case_study.yaml)")


def default_run_dir(cfg) -> Path:
    """runs/<run name> (the config's `name`, else the config file's stem)."""
    return Path("runs") / cfg.run_name
