"""The viewpoint-selection problem (paper §4.4.1): the objectives of a combination of candidate cameras.

``ViewSelectionProblem`` holds C(V) (Eq. 2, 3: the popcount of the OR of the
members' coverage masks over the 8KL envelope points) and d(V) (the mean of the
members' distances, Eq. 8 for a pick, Eq. 9 for a place), and any number of
further objectives after them, in the order given: -AvgVis (Eq. 4,
``avg_visibility_objective``) and the distance variance of the paper's §6
(``distance_variance_objective``). It knows nothing of the solvers
(``selection.solvers``); as a pymoo ``Problem`` its decision vector is N
distinct candidate indices.

A fleet may mix robot models (``groups``, ``group_sizes``): each candidate belongs to one model, and a
combination takes at most n_g candidates of model g. ``travel_objective`` is the fleet's travel to a
combination's viewpoints (each camera given a distinct robot of its own model, the optimal assignment),
another objective to minimise.
"""

from __future__ import annotations

import itertools
from typing import Callable, Optional, Sequence

import numpy as np
from pymoo.core.problem import Problem

from viewsel.selection.bits import mask_words, pack_masks, popcount, union_counts, unpack_masks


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

    groups : (M,) int, the robot model of each candidate (0 .. G - 1), and group_sizes : (G,) int, the robots
    of each model (n_g >= 0, summing to n_cameras); both or neither. A combination then takes at most n_g
    candidates of model g (and at least one in all). Neither (the default) is one model of N robots: every
    candidate in group 0 with ``group_sizes`` (N,), and ``grouped`` False, so the solvers take their
    one-model code paths.

    ``objectives(combos)`` gives (C, 2 + E) with columns (-C(V), d(V), extra_1, .., extra_E):
    C(V) the union coverage (Eq. 3) and d(V) the mean of the members' distances; it does not depend on the
    order of a row's indices.
    As a pymoo problem its decision vector is N distinct candidate indices (n_var = min(N, M)); with groups it
    is the concatenation of the ``segments``, segment g holding min(n_g, M_g) distinct candidates of model g
    (n_var the sum of those; M_g the candidates of model g).
    Points that every candidate sees, or none does, are dropped from the masks
    once (they add the same count to every combination), which shortens the OR.
    """

    def __init__(self, coverage_mask: np.ndarray, n_points: int, camera_distance: np.ndarray, n_cameras: int,
                 extra_objective: Optional[ExtraObjective] = None, extra_name: str = "extra",
                 extra_objectives: Optional[Sequence[tuple[str, ExtraObjective]]] = None,
                 groups: Optional[np.ndarray] = None, group_sizes: Optional[Sequence[int]] = None):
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
        self._set_groups(groups, group_sizes)
        n_var = min(self.n_cameras, self.n_candidates) if not self.grouped else sum(self.segment_sizes)
        super().__init__(n_var=n_var, n_obj=2 + len(self.extras), xl=0, xu=self.n_candidates - 1, vtype=int)

    def _set_groups(self, groups: Optional[np.ndarray], group_sizes: Optional[Sequence[int]]) -> None:
        """``groups``, ``group_sizes``, ``group_members``, ``segment_sizes`` and ``segments`` (see the class)."""
        M = self.n_candidates
        self.grouped = groups is not None or group_sizes is not None
        if not self.grouped:
            groups, group_sizes = np.zeros(M, dtype=np.int64), [self.n_cameras]
        elif groups is None or group_sizes is None:
            raise ValueError("give groups and group_sizes together")
        raw = np.asarray(groups).reshape(-1)
        if raw.shape != (M,) or (raw.size and not np.all(raw == np.round(raw))):
            raise ValueError(f"groups must be one integer model index per candidate ({M}), got shape {raw.shape}")
        groups = raw.astype(np.int64)
        sizes = [int(n) for n in group_sizes]
        G = len(sizes)
        if G < 1 or min(sizes) < 0:
            raise ValueError(f"group_sizes must be one robot count >= 0 per model, got {sizes}")
        if sum(sizes) != self.n_cameras:
            raise ValueError(f"group_sizes must sum to n_cameras = {self.n_cameras}, got {sizes}")
        if M and (groups.min() < 0 or groups.max() >= G):
            raise ValueError(f"groups must lie in 0 .. {G - 1} (one per entry of group_sizes), got "
                             f"{groups.min()} .. {groups.max()}")
        self.groups: np.ndarray = groups
        """(M,) int64: each candidate's robot model"""
        self.group_sizes: tuple[int, ...] = tuple(sizes)
        """(G,): the robots of each model, n_g"""
        self.group_members: list[np.ndarray] = [np.flatnonzero(groups == g).astype(np.int64) for g in range(G)]
        """per model, its candidates' indices, ascending"""
        self.segment_sizes: tuple[int, ...] = tuple(min(n, len(m)) for n, m in zip(sizes, self.group_members))
        """per model, min(n_g, M_g): the most of its candidates a combination can take"""
        segments, start = [], 0
        for g, width in enumerate(self.segment_sizes):
            if width:
                segments.append((g, start, start + width))
                start += width
        self.segments: list[tuple[int, int, int]] = segments
        """(model, start, stop) of each chromosome segment, in order; models without candidates or robots have none"""
        if self.grouped and not segments:
            raise ValueError("no model has both robots and candidates: no combination is possible")

    def group_counts(self, combos: np.ndarray) -> np.ndarray:
        """How many candidates of each model each combination holds: combos (C, n) int -> (C, G) int64."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        G = len(self.group_sizes)
        g = self.groups[combos]
        return np.stack([(g == k).sum(axis=1) for k in range(G)], axis=1).astype(np.int64)

    def feasible(self, combos: np.ndarray) -> np.ndarray:
        """Which combinations the fleet can take: at most n_g candidates of model g, distinct: (C, n) -> (C,) bool."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        s = np.sort(combos, axis=1)
        distinct = np.all(s[:, 1:] != s[:, :-1], axis=1)
        return distinct & np.all(self.group_counts(combos) <= np.asarray(self.group_sizes)[None, :], axis=1)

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

    visible : (M, K, P) bool, Vis(p_k, v_n) of every candidate (``visibility.model.visibility_masks`` on all candidates).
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


TRAVEL = "travel"
"""The column name of ``travel_objective`` (minimised, metres)."""


def travel_objective(cost: np.ndarray, robot_groups: np.ndarray, candidate_groups: np.ndarray,
                     max_elements: int = 1 << 22) -> Callable[[np.ndarray], np.ndarray]:
    """The fleet's travel to a combination's viewpoints, an objective to minimise (extra_objectives, "travel").

    cost : (R, M) float, metres: the path length from robot r's current position to candidate m's viewpoint,
    np.inf where unreachable (entries where robot r's model differs from candidate m's are never used);
    robot_groups : (R,) int, each robot's model; candidate_groups : (M,) int, each candidate's model (the
    problem's ``groups``).
    returns : a function combos (S, n) int candidate indices -> (S,) float64, metres: the least total cost of
    giving every camera of the combination a distinct robot of its own model (the optimal assignment; robots
    left over stay where they are and cost nothing), np.inf where no assignment reaches every viewpoint
    (more cameras of a model than robots of it, or unreachable entries). The order of a row's indices does
    not matter.
    Per model g with k cameras in the combination, every injective map of them to the model's n_g robots
    (n_g! / (n_g - k)! of them, 720 at most for n_g = 6) is scored at once and the least kept; rows with the
    same number of cameras of each model are scored together, in sub-blocks of at most ``max_elements``
    gathered costs.
    """
    cost = np.asarray(cost, dtype=np.float64)
    robot_groups = np.asarray(robot_groups, dtype=np.int64).reshape(-1)
    candidate_groups = np.asarray(candidate_groups, dtype=np.int64).reshape(-1)
    if cost.ndim != 2 or cost.shape != (len(robot_groups), len(candidate_groups)):
        raise ValueError(f"cost must be (R, M) = ({len(robot_groups)}, {len(candidate_groups)}), got {cost.shape}")
    if np.isnan(cost).any():
        raise ValueError("cost must not hold NaN (use np.inf for unreachable)")
    G = int(max(robot_groups.max(initial=-1), candidate_groups.max(initial=-1))) + 1
    robots = [np.flatnonzero(robot_groups == g) for g in range(G)]
    maps: dict[tuple[int, int], np.ndarray] = {}

    def injective(g: int, k: int) -> np.ndarray:
        """(p, k) flat indices into a (n_g, k) cost block: entry (i, j) = robot perm[i, j] of model g for
        camera j, for every injective map perm of k cameras to the model's n_g robots."""
        if (g, k) not in maps:
            perms = np.array(list(itertools.permutations(range(len(robots[g])), k)), dtype=np.int64)
            maps[(g, k)] = perms.reshape(-1, k) * k + np.arange(k)[None, :]
        return maps[(g, k)]

    def objective(combos: np.ndarray) -> np.ndarray:
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        S, n = combos.shape
        out = np.zeros(S)
        if S == 0 or n == 0:
            return out
        cg = candidate_groups[combos]
        # each row's cameras ordered by model, so model g's cameras are one run of columns
        order = np.argsort(cg, axis=1, kind="stable")
        cams = np.take_along_axis(combos, order, axis=1)
        counts = np.stack([(cg == g).sum(axis=1) for g in range(G)], axis=1)
        comps, inverse = np.unique(counts, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        for c, comp in enumerate(comps):
            rows = np.flatnonzero(inverse == c)
            if np.any(comp > np.array([len(r) for r in robots])):
                out[rows] = np.inf
                continue
            start = 0
            for g, k in enumerate(comp):
                k = int(k)
                if k == 0:
                    continue
                flat = injective(g, k)  # (p, k)
                step = max(1, max_elements // max(1, flat.size))
                own = cost[robots[g]]  # (n_g, M): the model's robots
                for s in range(0, len(rows), step):
                    r = rows[s:s + step]
                    block = own[:, cams[r, start:start + k]].transpose(1, 0, 2).reshape(len(r), -1)  # (s, n_g k)
                    total = block[:, flat[:, 0]]  # (s, p), summed camera by camera
                    for j in range(1, k):
                        total += block[:, flat[:, j]]
                    out[r] += total.min(axis=1)
                start += k
        return out

    return objective


def bounded_travel_objective(cost: np.ndarray, robot_groups: np.ndarray,
                             candidate_groups: np.ndarray) -> tuple[Callable[[np.ndarray], np.ndarray], float]:
    """``travel_objective`` with a finite value for every combination, and its hypervolume reference: (the
    objective, ref metres). ref is the sum over the robots of their longest finite way to a candidate, plus a
    metre; a combination no assignment reaches counts as twice ref, beyond it, so it adds no hypervolume.
    cost : (R, M) metres, inf where a robot cannot reach a candidate (``fleet.TravelFields.cost``)."""
    finite = np.where(np.isfinite(cost), cost, 0.0)
    ref = float(finite.max(axis=1).sum()) + 1.0 if finite.size else 1.0
    exact = travel_objective(cost, robot_groups, candidate_groups)

    def objective(combos: np.ndarray) -> np.ndarray:
        v = exact(combos)
        return np.where(np.isfinite(v), v, 2.0 * ref)

    return objective, ref
