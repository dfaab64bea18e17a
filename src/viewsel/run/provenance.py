"""Provenance: the manifest the runner writes after each stage, and the freshness check that reads it.

A manifest (``<stage>.manifest.json``, docs/formats.md) records the stage, its
config section and hash, the config keys the stage read with their values, the
seed, every input and output with its sha256, the package and code versions and
the wall time. A stage is fresh while all of that still holds.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Iterable, Optional, Sequence

from viewsel.config.load import config_yaml
from viewsel.config.reads import ConfigReads, read_key
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, json_default, read_json, sha256_file, write_json
from viewsel.run.folders import RUN_CONFIG, run_dir_of_op
from viewsel.run.registry import OP_STAGES, RUN_STAGES
from viewsel.version import __version__


def config_hash(section: dict) -> str:
    """Stable sha256 of a config section (as written in a manifest)."""
    return hashlib.sha256(json.dumps(section, sort_keys=True, default=json_default).encode()).hexdigest()


_CODE: dict[str, str] = {}


def code_version() -> str:
    """sha256 of viewsel's own code and the data it ships with it (every .py, .urdf and .yaml file under
    src/viewsel/ but the examples, by path and content), computed once per process: a manifest written by other
    code is stale, whatever its package version says."""
    if "sha" not in _CODE:
        h = hashlib.sha256()
        base = Path(__file__).resolve().parent.parent
        for p in sorted(base.rglob("*")):
            rel = p.relative_to(base)
            if p.suffix in (".py", ".urdf", ".yaml") and "__pycache__" not in rel.parts \
                    and rel.parts[0] != "examples" and p.is_file():
                h.update(f"{rel.as_posix()}\0".encode())
                h.update(p.read_bytes())
        _CODE["sha"] = h.hexdigest()
    return _CODE["sha"]


def write_manifest(path: Path | str, stage: str, config_section: dict, inputs: Iterable[Path | str],
                   outputs: Iterable[Path | str], wall_s: float, root: Optional[Path] = None,
                   extra: Optional[dict] = None, reads: Optional[ConfigReads] = None) -> Path:
    """Write ``<stage>.manifest.json``: stage, config section and its hash, the config keys the stage read (``reads``,
    a ``ConfigReads``), seed, inputs and outputs with sha256, the package and code versions, wall_s.

    Paths inside the run folder (``run_folder_of(root)``) are written relative to ``root`` (default: the
    manifest's folder), so the run folder can move; paths outside it absolute.
    """
    path = Path(path)
    root = Path(root) if root is not None else path.parent
    run = run_folder_of(root)

    def entry(p):
        p = Path(p)
        try:
            rel = os.path.relpath(p, root)
        except ValueError:
            rel = str(p)
        if rel.startswith("..") and not _inside(p, run):  # the BIM, a URDF: where it is, so a moved run finds it
            rel = str(p.resolve())
        return {"path": Path(rel).as_posix(), "sha256": sha256_file(p) if p.exists() else None}

    data = {
        "stage": stage,
        "package_version": __version__,
        "code_sha256": code_version(),
        "seed": config_section.get("seed"),
        "config": config_section,
        "config_sha256": config_hash(config_section),
    }
    if reads is not None:
        data["reads"] = reads.fingerprint()
    data.update({
        "inputs": [entry(p) for p in inputs],
        "outputs": [entry(p) for p in outputs],
        "wall_s": round(float(wall_s), 6),
    })
    if extra:
        data.update(extra)
    return write_json(path, "manifest", data)


def run_folder_of(folder: Path) -> Path:
    """The run folder a manifest's folder belongs to: RUN_DIR for ``RUN_DIR/bim``, ``RUN_DIR/ops`` and an op folder
    ``RUN_DIR/ops/NN_kind_target``; the folder itself otherwise."""
    folder = Path(folder)
    if folder.name in ("bim", "ops"):
        return folder.parent
    if folder.parent.name == "ops":
        return folder.parent.parent
    return folder


def _inside(p: Path, folder: Path) -> bool:
    try:
        Path(os.path.abspath(p)).relative_to(os.path.abspath(folder))
        return True
    except ValueError:
        return False


def read_manifest(path: Path | str) -> Optional[dict]:
    """A manifest, or None if there is none or it cannot be read (so the stage counts as stale)."""
    try:
        return read_json(path, "manifest", required=("stage", "inputs", "outputs", "config_sha256"))
    except ViewselError:
        return None


def manifest_is_fresh(path: Path | str, config_section: dict, root: Optional[Path] = None, cfg=None) -> bool:
    """True when the manifest was written by this code (``code_version``), its config still holds (with ``cfg``
    and a manifest that lists the keys its stage read: each of them has the value it had; otherwise the
    config section's hash) and its inputs and outputs all still match the files on disk."""
    m = read_manifest(path)
    if m is None or m.get("code_sha256") != code_version():
        return False
    if cfg is not None and isinstance(m.get("reads"), dict):
        if any(read_key(cfg, k) != v for k, v in m["reads"].items()):
            return False
    elif m.get("config_sha256") != config_hash(config_section):
        return False
    root = Path(root) if root is not None else Path(path).parent
    for e in list(m["inputs"]) + list(m["outputs"]):
        p = root / e["path"]
        if not p.exists() or e.get("sha256") is None or sha256_file(p) != e["sha256"]:
            return False
    return True


@dataclass
class Outcome:
    """What a stage's ``run(target, cfg, console)`` returns: its line for the user (further lines are details),
    the files it read and wrote, and fields for its manifest beyond the usual ones (timings, counts). The runner
    (``run_recorded``) writes the manifest from it; no stage writes one itself."""

    message: str
    inputs: Sequence[Path] = ()
    outputs: Sequence[Path] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        return self.message


def run_recorded(stage, module: ModuleType, target: Path | str, cfg, console=None) -> str:
    """Run ``stage`` (a ``registry.Stage``; ``module`` implements it) on ``target``: ``module.run(target, cfg,
    console)`` with the config's reads recorded (``ConfigReads``: the keys it read, and only they, decide later
    whether it is fresh), then its manifest (``stage.manifest``, when it has one) from the ``Outcome`` it returns
    and the time it took, then the run's ``run_config.yaml`` (``keep_run_config``). Returns its message."""
    reads = ConfigReads(cfg.unwrap() if isinstance(cfg, ConfigReads) else cfg)
    t0 = time.perf_counter()
    outcome = module.run(Path(target), reads, console=console)
    wall = time.perf_counter() - t0
    if not isinstance(outcome, Outcome):
        raise TypeError(f"stage {stage.name}: {module.__name__}.run returned {type(outcome).__name__}, not an "
                        "Outcome (the runner writes the manifest from it)")
    if stage.manifest:
        write_manifest(stage.manifest_path(target), stage.name, reads.unwrap().section(stage.name), outcome.inputs,
                       outcome.outputs, wall, extra=outcome.extra, reads=reads)
    keep_run_config(stage, target, reads.unwrap())
    return outcome.message


def is_fresh(stage, target: Path | str, cfg) -> bool:
    """Whether ``stage`` on ``target`` is up to date under ``cfg``: its manifest was written by this code, every
    config key it read still has its value, and its inputs and outputs are the files on disk
    (``manifest_is_fresh``). A stage without a manifest (summarize) is never fresh."""
    return bool(stage.manifest) and manifest_is_fresh(stage.manifest_path(target), cfg.section(stage.name), cfg=cfg)


def keep_run_config(stage, target: Path | str, cfg) -> None:
    """Write ``RUN_DIR/run_config.yaml`` (``config.load.config_yaml``) when it does not already hold ``cfg``:
    after every stage that ran or was found up to date, so a later command without ``--config`` uses the config
    of the last command that wrote the run (a single stage's ``--set`` included)."""
    path = (Path(target) if stage.scope == "run" else run_dir_of_op(target)) / RUN_CONFIG
    if not path.parent.is_dir():
        return
    text = config_yaml(cfg, path).encode("utf-8")
    try:
        if path.read_bytes() == text:
            return
    except OSError:
        pass
    atomic_write_bytes(path, text)


def stale_upstream(stage, target: Path | str, cfg) -> list[tuple[str, list[str]]]:
    """The earlier stages of an op stage whose manifests record a config key that ``cfg`` now gives another
    value: [(stage name, [the keys])], in pipeline order (the run-level stages, then the op's). A stage run on
    their files under ``cfg`` would mix two configs (the coverage of one camera ranked by the visibility of
    another); the command refuses it, or with ``--cascade`` runs them first."""
    if stage.scope != "op":
        return []
    target = Path(target)
    run_dir = run_dir_of_op(target)
    earlier = [(s, run_dir) for s in RUN_STAGES] + \
        [(s, target) for s in OP_STAGES[:[t.name for t in OP_STAGES].index(stage.name)] if s.enabled(cfg)]
    out = []
    for s, where in earlier:
        m = read_manifest(s.manifest_path(where))
        reads = (m or {}).get("reads")
        if not isinstance(reads, dict):
            continue
        # a BIM no longer where the config says (a run folder moved) tells nothing: only another BIM counts
        changed = sorted(k for k, v in reads.items()
                         if read_key(cfg, k) != v and not (k == "bim" and read_key(cfg, k) is None))
        if changed:
            out.append((s.name, changed))
    return out


def run_stage(stage, target: Path | str, cfg, console=None) -> str:
    """``stage`` (a ``registry.Stage``) on ``target``, as every command runs one: its module loaded, then
    ``run_recorded``; returns its message."""
    return run_recorded(stage, stage.load(), target, cfg, console)


def written(stage, target: Path | str) -> list[Path]:
    """The files the manifest of ``stage`` on ``target`` lists as outputs, absolute (none without one)."""
    if not stage.manifest:
        return []
    path = stage.manifest_path(target)
    return [(path.parent / e["path"]).resolve() for e in (read_manifest(path) or {}).get("outputs", [])]
