"""Pareto utilities (all objectives minimised): non-dominated sorting and the hypervolume of a front."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Which rows of F are not dominated by another row (all objectives minimised).

    F : (n, m) float  ->  (n,) bool. Row a dominates row b when a <= b everywhere and a < b somewhere;
    identical rows do not dominate each other, so both are kept.
    """
    F = np.asarray(F, dtype=np.float64)
    n = len(F)
    if n == 0:
        return np.zeros(0, dtype=bool)
    order = np.lexsort(F.T[::-1])
    S = F[order]
    keep_sorted = _nd_sorted_2d(S) if F.shape[1] == 2 else _nd_sorted_general(S)
    keep = np.zeros(n, dtype=bool)
    keep[order[keep_sorted]] = True
    return keep


def _nd_sorted_2d(S: np.ndarray) -> np.ndarray:
    """Non-dominated mask for lexicographically sorted 2-objective rows, by one sweep."""
    f1, f2 = S[:, 0], S[:, 1]
    start = np.searchsorted(f1, f1, side="left")  # first row of each row's equal-f1 group
    cummin = np.minimum.accumulate(f2)
    best_before = np.where(start > 0, cummin[np.maximum(start - 1, 0)], np.inf)
    return (f2 == f2[start]) & (f2 < best_before)


def _nd_sorted_general(S: np.ndarray, max_chunk: int = 1024, min_chunk: int = 64) -> np.ndarray:
    """Non-dominated mask for lexicographically sorted rows, any number of objectives.

    S : (n, m) float, sorted by ``np.lexsort(S.T[::-1])``  ->  (n,) bool. In lexicographic order no row is
    dominated by a later one, so each block is checked only against the survivors before it and against
    itself. A row costs about (block + survivors) comparisons, so the block grows with the survivors (from
    ``min_chunk`` to ``max_chunk`` rows): small while the front is small, as it is for fronts of a few
    objectives over many combinations.
    """
    keep = np.zeros(len(S), dtype=bool)
    front = np.zeros((0, S.shape[1]))
    s = 0
    while s < len(S):
        chunk = int(min(max_chunk, max(min_chunk, len(front))))
        B = S[s:s + chunk]
        ok = ~_dominated_by(B, front)
        if ok.any():
            C = B[ok]
            le = np.all(C[None, :, :] <= C[:, None, :], axis=2)  # le[a, b]: C[b] <= C[a]
            lt = np.any(C[None, :, :] < C[:, None, :], axis=2)
            idx = np.flatnonzero(ok)
            ok[idx[np.any(le & lt, axis=1)]] = False
        keep[s:s + chunk] = ok
        front = np.vstack([front, B[ok]])
        s += chunk
    return keep


def _dominated_by(B: np.ndarray, front: np.ndarray) -> np.ndarray:
    """(b,) bool: which rows of B (b, m) some row of front (f, m) dominates."""
    if len(front) == 0:
        return np.zeros(len(B), dtype=bool)
    le = np.all(front[None, :, :] <= B[:, None, :], axis=2)
    lt = np.any(front[None, :, :] < B[:, None, :], axis=2)
    return np.any(le & lt, axis=1)


def dominates_any(F_a: np.ndarray, F_b: np.ndarray) -> np.ndarray:
    """(len(F_b),) bool: which rows of F_b some row of F_a dominates (minimisation)."""
    return _dominated_by(np.asarray(F_b, dtype=np.float64), np.asarray(F_a, dtype=np.float64))


def hypervolume(F: np.ndarray, reference: np.ndarray) -> float:
    """Hypervolume dominated by the rows of F (minimised) and bounded by ``reference``.

    F : (n, m) float; reference : (m,) float. Rows not strictly better than the
    reference in every objective add nothing. Two objectives by an exact sweep,
    more with pymoo's indicator.
    """
    F = np.asarray(F, dtype=np.float64).reshape(-1, len(reference))
    ref = np.asarray(reference, dtype=np.float64)
    F = F[np.all(F < ref, axis=1)]
    if len(F) == 0:
        return 0.0
    F = F[non_dominated(F)]
    if F.shape[1] != 2:
        from pymoo.indicators.hv import HV

        return float(HV(ref_point=ref)(F))
    F = F[np.lexsort((F[:, 1], F[:, 0]))]
    next_f1 = np.append(F[1:, 0], ref[0])
    return float(np.sum((next_f1 - F[:, 0]) * (ref[1] - F[:, 1])))


def hv_reference(coverage_threshold: float, far: float, visibility: bool = False,
                 extra: Sequence[str] = (), travel: Optional[float] = None) -> list[float]:
    """The hypervolume reference point: (-coverage_threshold, far) in the (-C, d) plane, then one coordinate per
    extra objective, in the front's column order (``extra``: pareto.json's objective names after the first two;
    ``visibility`` alone stands for ``extra=["-avg_visibility"]``).

    It is the corner "just meets the threshold, at the camera's far distance", so the
    hypervolume grows with every gain in coverage above the threshold and every metre saved. The extras:
    -AvgVis (Eq. 4) at 0, "sees nothing"; the distance variance (§6, m^2) at far^2: distances that stay within
    [0, 2 far] have a variance of at most far^2 (Popoviciu's inequality), and a candidate sees corners of the
    element within far (Eq. 12) while the element's centroid moves within the construction robot's reach
    (about 2 m for the KR60-3), so its distances stay far inside that range and no solution lies beyond the
    reference. Travel (metres) at ``travel``: the caller's bound on any assignment's total path length (the
    sum over the robots of their longest finite way to a candidate).
    """
    names = list(extra) if extra else (["-avg_visibility"] if visibility else [])
    ref = [-float(coverage_threshold), float(far)]
    for name in names:
        if name == "-avg_visibility":
            ref.append(0.0)
        elif name == "distance_variance":
            ref.append(float(far) ** 2)
        elif name == "travel" and travel is not None:
            ref.append(float(travel))
        else:
            raise ValueError(f"no hypervolume reference for objective {name!r}; known: -avg_visibility, "
                             "distance_variance")
    return ref
