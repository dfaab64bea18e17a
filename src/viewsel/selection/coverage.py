"""Coverage and distance of single cameras (paper §4.1, §4.3): Eq. 2, Eq. 3 for one view, Eq. 8, Eq. 9, Eq. 11, Eq. 12.

A camera covers an envelope point of G(s) (Eq. 1) when the point lies in its
view frustum (Eq. 2); its coverage masks are bit-packed (``selection.bits``).
The filters of Eq. 11 and Eq. 12 compare single-view coverage of G(s) and of
the element's box corners G(s, obj) with ``filter.c_single`` and
``filter.c_single_target``. The distance of a camera is Eq. 8 (to the
centroid of G(s)) for a pick and Eq. 9 (to the element's centroid, averaged
over the states) for a place; the spread of Eq. 9's per-state distances about
that mean (their variance over the states, the paper's §6) is
``object_distance_variance``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from viewsel.geometry.transforms import in_view
from viewsel.selection.bits import mask_words, pack_masks, set_fraction, union_counts

MAX_BATCH_ENTRIES = 1 << 21
"""Camera x envelope-point pairs per in-view batch (each costs about 50 bytes of temporaries)."""


def coverage_masks(points: np.ndarray, cam2world: np.ndarray, fov_h: float, fov_v: float, near: float,
                   far: float, columns: Optional[np.ndarray] = None) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """Eq. 2 for every camera and point: packed in-view masks, computed in bounded batches.

    points : (P, 3) world; cam2world : (M, 4, 4); fov_h, fov_v radians; near, far metres;
    columns : optional (Q,) int, a subset of the points whose mask is also returned.
    returns : (M, ceil(P / 8)) uint8 packed masks, and (M, ceil(Q / 8)) uint8 for ``columns`` (or None).
    """
    P = len(points)
    M = len(cam2world)
    packed = np.zeros((M, -(-P // 8)), dtype=np.uint8)
    sub = None if columns is None else np.zeros((M, -(-len(columns) // 8)), dtype=np.uint8)
    # boxes that stand still repeat their corners at every state: test each distinct point once
    unique, inverse = np.unique(np.asarray(points, dtype=np.float64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    batch = max(1, MAX_BATCH_ENTRIES // max(len(unique), 1))
    for s in range(0, M, batch):
        mask = in_view(unique, cam2world[s:s + batch], fov_h, fov_v, near, far)[:, inverse]
        packed[s:s + batch] = pack_masks(mask)
        if sub is not None:
            sub[s:s + batch] = pack_masks(mask[:, columns])
    return packed, sub


def single_view_coverage(packed: np.ndarray, n_points: int) -> np.ndarray:
    """C(v), Eq. 3 with one view (what Eq. 11 and Eq. 12 threshold): packed (M, B) uint8 -> (M,) float."""
    return set_fraction(packed, n_points)


def combination_coverage(packed: np.ndarray, combo, n_points: int) -> float:
    """C(V), Eq. 3: the share of the n_points covered by any camera of the combination.

    packed : (M, B) uint8 coverage masks of the candidates (or their target masks, for the target coverage of
    Eq. 12 over a combination); combo : the combination's candidate indices. ``ViewSelectionProblem.coverage``
    is the same count for blocks of equal-size combinations, with the points every candidate covers counted
    once (tested equal to this).
    """
    combo = np.asarray(combo, dtype=np.int64).reshape(1, -1)
    return float(union_counts(mask_words(packed), combo)[0] / n_points)


def object_corner_columns(K: int, L: int, object_index: int) -> np.ndarray:
    """(8K,) int: the positions in G(s) (state-major, then box, then corner) of the corners of box ``object_index``,
    that is G(s, obj) of Eq. 12."""
    return ((np.arange(K)[:, None] * L + object_index) * 8 + np.arange(8)[None, :]).reshape(-1)


def envelope_distance(cam_pos: np.ndarray, envelope_centroid: np.ndarray) -> np.ndarray:
    """Eq. 8 per camera: the distance (m) from each camera centre (M, 3) to the centroid (3,) of G(s): (M,)."""
    return np.linalg.norm(cam_pos - envelope_centroid, axis=1)


def object_distance(cam_pos: np.ndarray, object_centroids: np.ndarray) -> np.ndarray:
    """Eq. 9 per camera: the mean over the K states of the distance from each camera centre (M, 3) to the
    element's centroid at that state (K, 3): (M,), metres."""
    return np.linalg.norm(cam_pos[:, None, :] - object_centroids[None], axis=2).mean(axis=1)


def object_state_distances(cam_pos: np.ndarray, object_centroids: np.ndarray) -> np.ndarray:
    """Eq. 9's terms before its mean over the states: d_n,i = ||Centroid(P_obj, theta_i) - (x_n, y_n, z_n)||.

    cam_pos : (M, 3) camera centres, world, metres; object_centroids : (K, 3) the element's centroid at every
    state (``records.arrays.Trajectory.object_centroids``), world, metres.
    returns : (M, K) float64, metres; its mean over axis 1 is ``object_distance`` (Eq. 9 per camera).
    """
    cam_pos = np.asarray(cam_pos, dtype=np.float64).reshape(-1, 3)
    object_centroids = np.asarray(object_centroids, dtype=np.float64).reshape(-1, 3)
    return np.linalg.norm(cam_pos[:, None, :] - object_centroids[None], axis=2)


def object_distance_variance(cam_pos: np.ndarray, object_centroids: np.ndarray) -> np.ndarray:
    """The spread over the states of each camera's Eq. 9 distance (the paper's §6 "distance variance").

    For camera n with per-state distances d_n,i (``object_state_distances``, i = 1..K) and their mean
    dbar_n (Eq. 9 for camera n alone): Var_n = (1/K) sum_i (d_n,i - dbar_n)^2, the population variance
    (ddof 0: the K states are the whole trajectory, not a sample of it), so a camera whose distance to the
    element never changes has 0. Its square root is the standard deviation the boxplots of §6 show.
    cam_pos : (M, 3) camera centres, world, metres; object_centroids : (K, 3), world, metres.
    returns : (M,) float64, square metres. A combination's distance variance is the mean of its members'
    values (``selection.problem.distance_variance_objective``), so it is computed once per candidate here.
    """
    d = object_state_distances(cam_pos, object_centroids)
    return np.mean((d - d.mean(axis=1, keepdims=True)) ** 2, axis=1)
