"""The viewpoint-selection problem (paper §4.4.1): the objectives of a combination of candidate cameras.

``ViewSelectionProblem`` holds C(V) (Eq. 2, 3: the popcount of the OR of the
members' coverage masks over the 8KL envelope points) and d(V) (the mean of the
members' distances, Eq. 8 for a pick, Eq. 9 for a place), and any number of
further objectives after them, in the order given: -AvgVis (Eq. 4,
``avg_visibility_objective``) and the distance variance of the paper's §6
(``distance_variance_objective``). It knows nothing of the solvers
(``selection.solvers``); as a pymoo ``Problem`` its decision vector is N
distinct candidate indices.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import numpy as np
from pymoo.core.problem import Problem

from .bits import mask_words, pack_masks, popcount, union_counts, unpack_masks


ExtraObjective = Callable[[np.ndarray], np.ndarray]
"""A per-solution objective to minimise: combos (C, n) int indices into the candidates -> (C,) float."""


class ViewSelectionProblem(Problem):
    """The objectives of §4.4.1 for combinations of candidate cameras; shared by `exact` and `nsga2`.

    coverage_mask : (M, B) uint8, each candidate's packed coverage of the n_points envelope points;
    camera_distance : (M,) float, each candidate's distance term (Eq. 8 per camera for a pick,
    Eq. 9 per camera for a place), metres; n_cameras : N, the number of supervising robots;
    extra_objectives : further objectives to minimise, (name, ``ExtraObjective``) pairs in column order, e.g.
    ("-avg_visibility", ``avg_visibility_objective(...)``), ("distance_variance",
    ``distance_variance_objective(...)``); extra_objective / extra_name : the same for a single one (kept
    for callers of the three-objective form; not together with extra_objectives).

    ``objectives(combos)`` gives (C, 2 + E) with columns (-C(V), d(V), extra_1, .., extra_E):
    C(V) the union coverage (Eq. 3) and d(V) the mean of the members' distances.
    As a pymoo problem its decision vector is N distinct candidate indices.
    Points that every candidate sees, or none does, are dropped from the masks
    once (they add the same count to every combination), which shortens the OR.
    """

    def __init__(self, coverage_mask: np.ndarray, n_points: int, camera_distance: np.ndarray, n_cameras: int,
                 extra_objective: Optional[ExtraObjective] = None, extra_name: str = "extra",
                 extra_objectives: Optional[Sequence[tuple[str, ExtraObjective]]] = None):
        coverage_mask = np.asarray(coverage_mask, dtype=np.uint8)
        self.n_candidates = int(coverage_mask.shape[0])
        if self.n_candidates < 1:
            raise ValueError("ViewSelectionProblem needs at least one candidate")
        self.n_points = int(n_points)
        self.n_cameras = int(n_cameras)
        self.camera_distance = np.asarray(camera_distance, dtype=np.float64).reshape(-1)
        if len(self.camera_distance) != self.n_candidates:
            raise ValueError("camera_distance must have one value per candidate")
        if extra_objective is not None and extra_objectives:
            raise ValueError("give extra_objective or extra_objectives, not both")
        extras = list(extra_objectives or ([(extra_name, extra_objective)] if extra_objective is not None else []))
        names = [str(name) for name, _ in extras]
        if len(set(names)) != len(names) or {"-coverage", "distance"} & set(names):
            raise ValueError(f"extra objective names must be distinct and new, got {names}")
        self.extras: list[tuple[str, ExtraObjective]] = [(str(n), f) for n, f in extras]
        full = unpack_masks(coverage_mask, self.n_points)
        seen_by = full.sum(axis=0)
        informative = (seen_by > 0) & (seen_by < self.n_candidates)
        self._always = int(np.count_nonzero(seen_by == self.n_candidates))
        self._words = mask_words(pack_masks(full[:, informative]))
        self.single_coverage = (popcount(self._words) + self._always) / self.n_points
        n_var = min(self.n_cameras, self.n_candidates)
        super().__init__(n_var=n_var, n_obj=2 + len(self.extras), xl=0, xu=self.n_candidates - 1, vtype=int)

    @property
    def objective_names(self) -> list[str]:
        """The minimised objectives in column order: "-coverage", "distance", then the extras' names."""
        return ["-coverage", "distance"] + [name for name, _ in self.extras]

    def coverage(self, combos: np.ndarray) -> np.ndarray:
        """C(V) (Eq. 3) of each combination: combos (C, n) int -> (C,) float."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        return (union_counts(self._words, combos) + self._always) / self.n_points

    def distance(self, combos: np.ndarray) -> np.ndarray:
        """d(V): the mean of the members' distances (Eq. 8 / Eq. 9), combos (C, n) int -> (C,) float, metres."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        return self.camera_distance[combos].mean(axis=1)

    def objectives(self, combos: np.ndarray, coverage: Optional[np.ndarray] = None) -> np.ndarray:
        """(C, 2 + E) objective rows (-C(V), d(V), extra_1, .., extra_E) of combinations (C, n) int;
        ``coverage`` (C,) if already known."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        cov = self.coverage(combos) if coverage is None else coverage
        cols = [-cov, self.distance(combos)]
        for _, objective in self.extras:
            cols.append(np.asarray(objective(combos), dtype=np.float64).reshape(-1))
        return np.column_stack(cols)

    def _evaluate(self, x, out, *args, **kwargs):
        out["F"] = self.objectives(np.asarray(x).astype(np.int64))


def avg_visibility_objective(visible: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """-AvgVis (Eq. 4) of combinations, an objective to minimise (one of ``ViewSelectionProblem``'s extra_objectives).

    visible : (M, K, P) bool, Vis(p_k, v_n) of every candidate (``visibility_model.visibility_masks`` on all candidates).
    returns : a function combos (S, n) int candidate indices -> (S,) float64, -AvgVis.
    Every state has the same P points, so AvgVis = (points visible at any state, summed) / (K P): one popcount
    of the OR of the members' K P bits.
    """
    visible = np.asarray(visible, dtype=bool)
    M, K, P = visible.shape
    total = K * P
    words = mask_words(pack_masks(visible.reshape(M, total)))

    def objective(combos: np.ndarray) -> np.ndarray:
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        out = np.empty(len(combos))
        if total == 0:
            out[:] = np.nan
            return out
        step = max(1, (1 << 22) // max(1, words.shape[1]))
        for s in range(0, len(combos), step):
            union = np.bitwise_or.reduce(words[combos[s:s + step]], axis=1)
            out[s:s + step] = -popcount(union) / total
        return out

    return objective


def distance_variance_objective(camera_variance: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The distance variance of combinations (the paper's §6), an objective to minimise (``extra_objectives``).

    camera_variance : (M,) float, square metres: each candidate's variance over the K states of its distance
    to the element's centroid (Eq. 9's per-state terms; ``selection.coverage.object_distance_variance``).
    returns : a function combos (S, n) int candidate indices -> (S,) float64, square metres: the mean of the
    members' variances, (1/|V|) sum_{n in V} (1/K) sum_i (d_n,i - dbar_n)^2 -- Eq. 9's averaging over the
    combination's own cameras, applied to the spread instead of the mean. A block of combinations costs one
    gather of the precomputed per-candidate values, as d(V) does.
    """
    camera_variance = np.asarray(camera_variance, dtype=np.float64).reshape(-1)

    def objective(combos: np.ndarray) -> np.ndarray:
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        return camera_variance[combos].mean(axis=1)

    return objective
