"""Seeds: a stage's random generator from the run's seed, and the seed of the selection stages."""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from viewsel.config.schema import RunConfig


def rng_for(seed: int, stage: str, *extra: str) -> np.random.Generator:
    """The numpy Generator of one stage (and optionally one op), from the run's seed and the stage name."""
    words = [int(seed) & 0xFFFFFFFF, zlib.crc32(stage.encode())] + [zlib.crc32(e.encode()) for e in extra]
    return np.random.default_rng(np.random.SeedSequence(words))


def selection_seed(cfg: "RunConfig") -> int:
    """The seed sample-poses and optimize draw from: `selection_seed`, else `seed` (read through ``cfg``, so a
    stage's ``ConfigReads`` records the one it used)."""
    return cfg.seed if cfg.selection_seed is None else cfg.selection_seed
