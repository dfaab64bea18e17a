"""Provenance: the manifest the runner writes after each stage, and the freshness check that reads it.

A manifest (``<stage>.manifest.json``, docs/formats.md) records the stage, its
config section and hash, the config keys the stage read with their values, the
seed, every input and output with its sha256, the package and code versions and
the wall time. A stage is fresh while all of that still holds.
"""

from __future__ import annotations
import contextlib
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional
from viewsel.version import __version__
from viewsel.io.errors import ViewselError
from viewsel.io.files import json_default, read_json, sha256_file, write_json


def config_hash(section: dict) -> str:
    """Stable sha256 of a config section (as written in a manifest)."""
    return hashlib.sha256(json.dumps(section, sort_keys=True, default=json_default).encode()).hexdigest()


class StageTimer:
    """Measure a stage's own wall time (start-up excluded) and write its manifest."""

    def __init__(self, stage: str):
        self.stage = stage
        self.t0 = time.perf_counter()
        self.extra: dict[str, Any] = {}

    @property
    def wall_s(self) -> float:
        return time.perf_counter() - self.t0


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


_RECORDING: list = []
"""The config-reads recorders of the stages running now, innermost last (``recording``)."""


@contextlib.contextmanager
def recording(reads) -> Iterator[None]:
    """While a stage runs: ``write_manifest`` writes ``reads.fingerprint()`` (the config keys the stage read, with
    their values: ``config.ConfigReads``) as the manifest's ``reads``."""
    _RECORDING.append(reads)
    try:
        yield
    finally:
        _RECORDING.remove(reads)


def write_manifest(path: Path | str, stage: str, config_section: dict, inputs: Iterable[Path | str],
                   outputs: Iterable[Path | str], wall_s: float, root: Optional[Path] = None,
                   extra: Optional[dict] = None) -> Path:
    """Write ``<stage>.manifest.json``: stage, config section and its hash, the config keys the stage read (while
    ``recording``), seed, inputs and outputs with sha256, the package and code versions, wall_s.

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
    if _RECORDING:
        data["reads"] = _RECORDING[-1].fingerprint()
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
        from viewsel.config.reads import read_key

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
