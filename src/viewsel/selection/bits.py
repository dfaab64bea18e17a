"""Bit-packed point masks and their one popcount: OR and count 64 bits at a time.

A mask says which of n points a camera covers or sees. It is stored
``np.packbits`` along axis 1 (big bit order): (M, ceil(n / 8)) uint8. Coverage
(Eq. 3) and visibility (Eq. 7, Eq. 4) of a combination of cameras are the
popcount of the OR of its members' masks, so every such count in viewsel goes
through ``popcount``.
"""

from __future__ import annotations

import numpy as np

EXACT_CHUNK = 1 << 16
"""Combinations ORed per vectorised block (bounds memory at about CHUNK x W x 8 bytes)."""


def pack_masks(mask: np.ndarray) -> np.ndarray:
    """Bit-pack boolean masks along the point axis.

    mask : (M, P) bool  ->  (M, ceil(P / 8)) uint8 (``np.packbits`` along axis 1, big bit order).
    """
    return np.packbits(np.asarray(mask, dtype=bool), axis=1)


def unpack_masks(packed: np.ndarray, n_points: int) -> np.ndarray:
    """Inverse of ``pack_masks``: (M, B) uint8 -> (M, n_points) bool."""
    return np.unpackbits(np.asarray(packed, dtype=np.uint8), axis=1, count=n_points).astype(bool)


def mask_words(packed: np.ndarray) -> np.ndarray:
    """Packed masks (M, B) uint8 as (M, ceil(B / 8)) uint64 words, zero-padded: OR and popcount 64 bits at a time."""
    packed = np.ascontiguousarray(packed, dtype=np.uint8)
    M, B = packed.shape
    W = max(1, -(-B // 8))
    padded = np.zeros((M, W * 8), dtype=np.uint8)
    padded[:, :B] = packed
    return padded.view(np.uint64)


def popcount(words: np.ndarray) -> np.ndarray:
    """Number of set bits along the last axis: (..., W) unsigned integers (uint8 or uint64 words) -> (...,) int64."""
    return np.bitwise_count(words).sum(axis=-1, dtype=np.int64)


def set_fraction(packed: np.ndarray, n_points: int) -> np.ndarray:
    """Share of the n_points bits set per row: packed (..., B) uint8 -> (...,) float64."""
    return popcount(packed) / max(int(n_points), 1)


def union_counts(words: np.ndarray, combos: np.ndarray, chunk: int = EXACT_CHUNK) -> np.ndarray:
    """How many points the union of each combination's masks covers.

    words : (M, W) uint64 (``mask_words``); combos : (C, n) int indices into words, n >= 1.
    returns : (C,) int64.
    """
    combos = np.asarray(combos, dtype=np.int64)
    out = np.empty(len(combos), dtype=np.int64)
    for s in range(0, len(combos), chunk):
        c = combos[s:s + chunk]
        acc = words[c[:, 0]]  # fancy indexing copies, so OR in place is safe
        for j in range(1, c.shape[1]):
            acc |= words[c[:, j]]
        out[s:s + chunk] = popcount(acc)
    return out
