"""The op's mask cache, ``adapt_masks.npz``: every candidate's Vis(p_k, v_n) (Eq. 6) at every state, cast once.

A re-selection needs the masks of any candidate it may choose, not only of the
cameras on the op's Pareto front that ``visibility.npz`` holds. They are cast
once per op with the op's visibility model (``visibility.model.op_visibility``,
no intrusions, no supervising robots), bit-packed over the target points, and
kept beside the op's other files. Their coverage masks (Eq. 2) need no cache:
``candidates.npz`` holds them.

``adapt_masks.npz`` (docs/formats.md, "The mask cache"):

- ``visible`` (M, K, ceil(P / 8)) uint8: candidate m sees target point p at state k, ``np.packbits`` along
  the last axis (big bit order); (M, K, 0) for a pick;
- ``n_points`` () int64: P;
- ``key`` () str: the SHA-256 of what the masks depend on (candidates.npz, trajectory.npz, env_ogm.npz,
  bim/scene.json, the meshes the model read and the camera and visibility settings). A cache whose key
  differs from the op's is cast again, so it never answers for another site or camera.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from viewsel.config.schema import RunConfig
from viewsel.io.files import read_npz, sha256_file, write_npz
from viewsel.records.op import Op
from viewsel.visibility.model import op_visibility

CACHE = "adapt_masks.npz"
"""The cache's file name in the op folder."""


def cache_key(op: Op, cfg: RunConfig) -> str:
    """The SHA-256 of the op's files and settings the masks depend on (the mesh model's meshes included)."""
    h = hashlib.sha256()
    names = ["candidates.npz", "trajectory.npz", "env_ogm.npz"]
    files = [op.path(n) for n in names] + [op.scene_path]
    meshes = op.scene_path.parent / "meshes"
    if cfg.visibility.model == "mesh" and meshes.is_dir():
        files += sorted(meshes.glob("*.ply"))
    for f in files:
        h.update(f.name.encode() + b"\0" + sha256_file(f).encode() + b"\n")
    settings = {"camera": cfg.camera.model_dump(mode="json"), "visibility": cfg.visibility.model_dump(mode="json")}
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


class MaskCache:
    """Every candidate's visibility masks of one op, (M, K, P) bool, from ``adapt_masks.npz`` or cast now."""

    def __init__(self, visible: np.ndarray, built_s: Optional[float], path: Path):
        self.visible = visible
        self.built_s = built_s
        """seconds spent casting them now; None when they were read from the file"""
        self.path = path

    @property
    def size_mb(self) -> float:
        """The packed masks' size, megabytes (10^6 bytes)."""
        M, K, P = self.visible.shape
        return M * K * (-(-P // 8)) / 1e6


def load_or_build(op: Op, cfg: RunConfig, on_state: Optional[Callable[[int], None]] = None) -> MaskCache:
    """The op's mask cache: read where its key matches the op, else cast every candidate (``on_state(i)`` after
    each state) and write it."""
    path = op.path(CACHE)
    key = cache_key(op, cfg)
    tr = op.trajectory
    M, K, P = op.candidates.M, tr.K, tr.P if tr.holds_element else 0
    if path.is_file():
        d = read_npz(path, "adapt_masks", ("visible", "n_points", "key"))
        if str(d["key"]) == key and d["visible"].shape == (M, K, -(-P // 8)) and int(d["n_points"]) == P:
            visible = np.unpackbits(d["visible"], axis=2, count=P).astype(bool) if P else np.zeros((M, K, 0), bool)
            return MaskCache(visible, None, path)
    t0 = time.perf_counter()
    if P:
        visible, _ = op_visibility(op, cfg, op.candidates.cam2world, on_state)
    else:
        visible = np.zeros((M, K, 0), dtype=bool)
    built = time.perf_counter() - t0
    write_npz(path, "adapt_masks", visible=np.packbits(visible, axis=2), n_points=np.int64(P), key=np.array(key))
    return MaskCache(visible, built, path)
