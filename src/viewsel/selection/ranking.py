"""The final choice among the Pareto solutions (paper §4.4.2): rank by AvgVis (Eq. 4) where there is an element."""

from __future__ import annotations

import numpy as np


def rank_solutions(is_place: bool, coverage: np.ndarray, distance: np.ndarray, avg_vis: np.ndarray,
                   solutions: list[list[int]]) -> list[int]:
    """Solution indices, best first.

    For a place the highest AvgVis (Eq. 4) wins; a pick has no element to see and the highest coverage C(V)
    wins. Ties go to higher coverage, then the smaller distance d(V), then the smaller candidate indices.
    coverage, distance, avg_vis : (S,) float per solution; solutions : S lists of candidate indices.
    """
    def key(j):
        head = (-avg_vis[j],) if is_place else ()
        return head + (-coverage[j], distance[j], tuple(sorted(solutions[j])))

    return sorted(range(len(solutions)), key=key)
