"""Visibility with intrusions: the op's Vis(p_k, v_n) masks (Eq. 6), less what each intrusion hides.

An intrusion adds a solid to the site at some states. A target point p_k seen
from camera n stays seen unless an active intrusion meets the segment from the
camera centre to p_k more than ``visibility.epsilon`` before p_k, the same
rule ``visibility.model`` applies to the BIM's geometry (``meshcast.segment_rays``:
the segment shortened by epsilon, a segment no longer than epsilon seen whatever
it meets). So only the rays an intrusion can block are cast again, against its
one shape, and what the op already computed stands for the rest.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from viewsel.adapt.intrusions import Intrusion
from viewsel.visibility.meshcast import segment_rays


def hidden_by(intrusions: Sequence[Intrusion], cam2world: np.ndarray, points: np.ndarray, t: np.ndarray,
              epsilon: float, floor_z: float = 0.0) -> np.ndarray:
    """(C, K, P) bool: target point p of state k hidden from camera c by some intrusion active at k.

    cam2world : (C, 4, 4); points : (K, P, 3) the target points in world at every state; t : (K,) the
    trajectory's times (the intrusions' windows); epsilon : metres; floor_z : where people stand.
    """
    cam2world = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)
    points = np.asarray(points, dtype=np.float64)
    C, (K, P) = len(cam2world), points.shape[:2]
    out = np.zeros((C, K, P), dtype=bool)
    if not C or not P:
        return out
    centres = cam2world[:, :3, 3]
    origins = np.repeat(centres, P, axis=0)                                  # (C * P, 3), camera-major
    if not intrusions:
        return out
    for k in np.flatnonzero(np.any([i.active(t) for i in intrusions], axis=0)):
        targets = np.tile(points[k], (C, 1))
        dirs, clear = segment_rays(origins, targets, epsilon)
        ends = origins + dirs
        hit = np.zeros(C * P, dtype=bool)
        for intrusion in intrusions:
            hit |= intrusion.blocks(origins, ends, int(k), t, floor_z)
        out[:, k, :] = (hit & ~clear).reshape(C, P)
    return out


def visible_with(visible: np.ndarray, intrusions: Sequence[Intrusion], cam2world: np.ndarray, points: np.ndarray,
                 t: np.ndarray, epsilon: float, floor_z: float = 0.0) -> np.ndarray:
    """The op's masks ``visible`` (C, K, P) with what the intrusions hide taken away (``hidden_by``)."""
    return np.asarray(visible, dtype=bool) & ~hidden_by(intrusions, cam2world, points, t, epsilon, floor_z)
