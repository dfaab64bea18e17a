"""Coverage of camera combinations from bit-packed masks; the selection problem and its exact and NSGA-II solvers.

A candidate camera's coverage mask says which envelope points of G(s) (Eq. 1)
lie in its view; it is stored bit-packed (``np.packbits`` along axis 1, DESIGN
§4). The coverage of a combination V (Eq. 2, 3) is the popcount of the OR of
its members' masks over 8KL. ``ViewSelectionProblem`` holds the objectives of
§4.4.1, (-C(V), d(V)) with d the mean of the members' distances (Eq. 8 for a
pick, Eq. 9 for a place), and optionally a third objective supplied by the
caller; ``solve_exact`` enumerates every combination of up to N candidates,
``solve_nsga2`` runs pymoo's NSGA-II on chromosomes of N distinct candidate
indices. Both return the non-dominated solutions that reach the coverage
threshold, and the best solution found in case none does.

This is a shared module (no stage imports another): `optimize` uses it, and
`visibility` may re-solve with its AvgVis as the extra objective.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional

import numpy as np
from pymoo.core.problem import Problem

EXACT_CHUNK = 1 << 16
"""Combinations scored per vectorised block in ``solve_exact`` (bounds memory at about CHUNK x W x 8 bytes)."""


# --------------------------------------------------------------------------- packed masks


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
    """Number of set bits per row: (..., W) uint64 -> (...,) int64."""
    return np.bitwise_count(words).sum(axis=-1, dtype=np.int64)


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


# --------------------------------------------------------------------------- Pareto utilities (minimisation)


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


def _nd_sorted_general(S: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """Non-dominated mask for lexicographically sorted rows, any number of objectives.

    In lexicographic order no row is dominated by a later one, so each block is
    checked only against the survivors before it and against itself.
    """
    keep = np.zeros(len(S), dtype=bool)
    front = np.zeros((0, S.shape[1]))
    for s in range(0, len(S), chunk):
        B = S[s:s + chunk]
        ok = ~_dominated_by(B, front)
        le = np.all(B[None, :, :] <= B[:, None, :], axis=2)  # le[a, b]: B[b] <= B[a]
        lt = np.any(B[None, :, :] < B[:, None, :], axis=2)
        ok &= ~np.any(le & lt, axis=1)
        keep[s:s + chunk] = ok
        front = np.vstack([front, B[ok]])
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


# --------------------------------------------------------------------------- combinations


def count_combinations(n_candidates: int, n_cameras: int) -> int:
    """Sum over n = 1..min(N, M) of C(M, n): how many combinations `exact` scores."""
    return sum(math.comb(n_candidates, n) for n in range(1, min(n_cameras, n_candidates) + 1))


def _lex_combinations(M: int, k: int) -> np.ndarray:
    """All k-subsets of range(M) as sorted rows, in lexicographic order: (C(M, k), k) int64."""
    combos = np.arange(M, dtype=np.int64)[:, None]
    for _ in range(k - 1):
        first = combos[:, 0]
        # start[i]: first row of `combos` whose leading index exceeds i
        start = np.searchsorted(first, np.arange(M), side="right")
        counts = len(combos) - start
        lead = np.repeat(np.arange(M, dtype=np.int64), counts)
        rows = np.concatenate([np.arange(s, len(combos)) for s in start]) if len(combos) else np.zeros(0, np.int64)
        combos = np.column_stack([lead, combos[rows]])
    return combos


def iter_combinations(M: int, n: int, chunk: int = EXACT_CHUNK) -> Iterator[np.ndarray]:
    """Every n-subset of range(M), in lexicographic order, as blocks of about ``chunk`` rows (c, n) int64."""
    if n < 1 or n > M:
        return
    if n == 1:
        for s in range(0, M, chunk):
            yield np.arange(s, min(M, s + chunk), dtype=np.int64)[:, None]
        return
    tails = _lex_combinations(M, n - 1)
    start = np.searchsorted(tails[:, 0], np.arange(M), side="right")
    block: list[np.ndarray] = []
    size = 0
    for i in range(M):
        tail = tails[start[i]:]
        if len(tail) == 0:
            break
        block.append(np.column_stack([np.full(len(tail), i, dtype=np.int64), tail]))
        size += len(tail)
        if size >= chunk:
            yield np.concatenate(block)
            block, size = [], 0
    if block:
        yield np.concatenate(block)


# --------------------------------------------------------------------------- the problem


ExtraObjective = Callable[[np.ndarray], np.ndarray]
"""A per-solution objective to minimise: combos (C, n) int indices into the candidates -> (C,) float."""


class ViewSelectionProblem(Problem):
    """The objectives of §4.4.1 for combinations of candidate cameras; shared by `exact` and `nsga2`.

    coverage_mask : (M, B) uint8, each candidate's packed coverage of the n_points envelope points;
    camera_distance : (M,) float, each candidate's distance term (Eq. 8 per camera for a pick,
    Eq. 9 per camera for a place), metres; n_cameras : N, the number of supervising robots;
    extra_objective : optional third objective (see ``ExtraObjective``), e.g. -AvgVis, minimised.

    ``objectives(combos)`` gives (C, m) with columns (-C(V), d(V)[, extra]):
    C(V) the union coverage (Eq. 3) and d(V) the mean of the members' distances.
    As a pymoo problem its decision vector is N distinct candidate indices.
    Points that every candidate sees, or none does, are dropped from the masks
    once (they add the same count to every combination), which shortens the OR.
    """

    def __init__(self, coverage_mask: np.ndarray, n_points: int, camera_distance: np.ndarray, n_cameras: int,
                 extra_objective: Optional[ExtraObjective] = None, extra_name: str = "extra"):
        coverage_mask = np.asarray(coverage_mask, dtype=np.uint8)
        self.n_candidates = int(coverage_mask.shape[0])
        if self.n_candidates < 1:
            raise ValueError("ViewSelectionProblem needs at least one candidate")
        self.n_points = int(n_points)
        self.n_cameras = int(n_cameras)
        self.camera_distance = np.asarray(camera_distance, dtype=np.float64).reshape(-1)
        if len(self.camera_distance) != self.n_candidates:
            raise ValueError("camera_distance must have one value per candidate")
        self.extra_objective = extra_objective
        self.extra_name = extra_name
        full = unpack_masks(coverage_mask, self.n_points)
        seen_by = full.sum(axis=0)
        informative = (seen_by > 0) & (seen_by < self.n_candidates)
        self._always = int(np.count_nonzero(seen_by == self.n_candidates))
        self._words = mask_words(pack_masks(full[:, informative]))
        self.single_coverage = (popcount(self._words) + self._always) / self.n_points
        n_var = min(self.n_cameras, self.n_candidates)
        super().__init__(n_var=n_var, n_obj=3 if extra_objective is not None else 2, xl=0,
                         xu=self.n_candidates - 1, vtype=int)

    @property
    def objective_names(self) -> list[str]:
        return ["-coverage", "distance"] + ([self.extra_name] if self.extra_objective is not None else [])

    def coverage(self, combos: np.ndarray) -> np.ndarray:
        """C(V) (Eq. 3) of each combination: combos (C, n) int -> (C,) float."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        return (union_counts(self._words, combos) + self._always) / self.n_points

    def distance(self, combos: np.ndarray) -> np.ndarray:
        """d(V): the mean of the members' distances (Eq. 8 / Eq. 9), combos (C, n) int -> (C,) float, metres."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        return self.camera_distance[combos].mean(axis=1)

    def objectives(self, combos: np.ndarray, coverage: Optional[np.ndarray] = None) -> np.ndarray:
        """(C, m) objective rows (-C(V), d(V)[, extra]) of combinations (C, n) int; ``coverage`` if already known."""
        combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
        cov = self.coverage(combos) if coverage is None else coverage
        cols = [-cov, self.distance(combos)]
        if self.extra_objective is not None:
            cols.append(np.asarray(self.extra_objective(combos), dtype=np.float64).reshape(-1))
        return np.column_stack(cols)

    def _evaluate(self, x, out, *args, **kwargs):
        out["F"] = self.objectives(np.asarray(x).astype(np.int64))


# --------------------------------------------------------------------------- results


@dataclass
class SolveResult:
    """What a solver found: the non-dominated combinations reaching the threshold, and the best overall."""

    method: str
    combos: list[np.ndarray]
    """each a sorted (n,) int array of candidate indices"""
    F: np.ndarray
    """(S, m) objective rows of ``combos``"""
    best_combo: np.ndarray
    """the combination with the highest coverage found (ties: the smallest distance), threshold or not"""
    best_F: np.ndarray
    """(m,) its objectives"""
    n_evaluations: int
    wall_s: float
    info: dict = field(default_factory=dict)

    @property
    def coverage(self) -> np.ndarray:
        return -self.F[:, 0] if len(self.F) else np.zeros(0)

    @property
    def distance(self) -> np.ndarray:
        return self.F[:, 1] if len(self.F) else np.zeros(0)


def _order_solutions(combos: list[np.ndarray], F: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Sort by coverage descending, then distance ascending, then the indices (so the order is deterministic)."""
    if not combos:
        return [], F
    width = max(len(c) for c in combos)
    padded = np.array([list(c) + [-1] * (width - len(c)) for c in combos], dtype=np.int64)
    keys = [padded[:, j] for j in range(width - 1, -1, -1)] + [F[:, j] for j in range(F.shape[1] - 1, -1, -1)]
    order = np.lexsort(keys)
    return [combos[i] for i in order], F[order]


def _better_best(best: Optional[tuple[np.ndarray, np.ndarray]], combos: np.ndarray, F: np.ndarray):
    """Keep the row with the highest coverage (lowest -C), then the smallest distance."""
    top = np.flatnonzero(F[:, 0] == F[:, 0].min())
    i = int(top[np.argmin(F[top, 1])])
    if best is None or (F[i, 0], F[i, 1]) < (best[1][0], best[1][1]):
        return combos[i].copy(), F[i].copy()
    return best


def _threshold_front(combos: np.ndarray, F: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """The non-dominated rows among those whose coverage reaches the threshold."""
    ok = -F[:, 0] >= threshold - 1e-12
    combos, F = combos[ok], F[ok]
    nd = non_dominated(F)
    return combos[nd], F[nd]


def solve_exact(problem: ViewSelectionProblem, coverage_threshold: float, chunk: int = EXACT_CHUNK) -> SolveResult:
    """The true Pareto front: every combination of 1..N distinct candidates, scored block by block.

    Coverage comes from OR + popcount on the packed masks. Only combinations that
    reach ``coverage_threshold`` enter the front (and only those are given to an
    extra objective); a running front per combination size keeps memory bounded.
    """
    t0 = time.perf_counter()
    best = None
    fronts: list[tuple[np.ndarray, np.ndarray]] = []
    n_eval = 0
    for n in range(1, problem.n_var + 1):
        front_c = np.zeros((0, n), dtype=np.int64)
        front_F = np.zeros((0, problem.n_obj))
        for combos in iter_combinations(problem.n_candidates, n, chunk):
            cov = problem.coverage(combos)
            dist = problem.distance(combos)
            n_eval += len(combos)
            best = _better_best(best, combos, np.column_stack([-cov, dist]))
            ok = cov >= coverage_threshold - 1e-12
            if not ok.any():
                continue
            F = problem.objectives(combos[ok], coverage=cov[ok])
            front_c, front_F = _threshold_front(np.vstack([front_c, combos[ok]]), np.vstack([front_F, F]),
                                                coverage_threshold)
        fronts.append((front_c, front_F))
    combos, F = _merge_fronts(fronts, problem.n_obj)
    best_combo = best[0]
    return SolveResult("exact", combos, F, best_combo, problem.objectives(best_combo[None])[0], n_eval,
                       time.perf_counter() - t0)


def _merge_fronts(fronts: list[tuple[np.ndarray, np.ndarray]], n_obj: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Non-dominated union of fronts whose combinations may differ in size, ordered for output."""
    combos = [c for fc, _ in fronts for c in fc]
    F = np.vstack([fF for _, fF in fronts]) if fronts else np.zeros((0, n_obj))
    if len(F) == 0:
        return [], F
    nd = non_dominated(F)
    return _order_solutions([np.sort(c) for c, k in zip(combos, nd) if k], F[nd])


# --------------------------------------------------------------------------- NSGA-II (pymoo)


def _distinct_rows(random_state: np.random.Generator, n_rows: int, n_var: int, M: int) -> np.ndarray:
    """(n_rows, n_var) int: each row n_var distinct indices of range(M), sorted."""
    if M <= 4 * n_var:
        keys = random_state.random((n_rows, M))
        return np.sort(np.argsort(keys, axis=1)[:, :n_var], axis=1)
    X = random_state.integers(0, M, size=(n_rows, n_var))
    return _repair(random_state, X, M)


def _repair(random_state: np.random.Generator, X: np.ndarray, M: int) -> np.ndarray:
    """Redraw repeated indices within a row until every row holds distinct indices; rows come back sorted."""
    X = np.sort(X, axis=1)
    while True:
        dup = np.zeros(X.shape, dtype=bool)
        dup[:, 1:] = X[:, 1:] == X[:, :-1]
        if not dup.any():
            return X
        X[dup] = random_state.integers(0, M, size=int(dup.sum()))
        X = np.sort(X, axis=1)


def _make_operators():
    """pymoo sampling, crossover and mutation that keep a chromosome's N candidate indices distinct."""
    from pymoo.core.crossover import Crossover
    from pymoo.core.mutation import Mutation
    from pymoo.core.sampling import Sampling

    class DistinctSampling(Sampling):
        """Random chromosomes of N distinct candidate indices."""

        def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
            return _distinct_rows(random_state, n_samples, problem.n_var, problem.n_candidates)

    class UnionCrossover(Crossover):
        """Each child takes N distinct genes at random from the union of its two parents' genes."""

        def __init__(self, prob: float = 0.9):
            super().__init__(n_parents=2, n_offsprings=2, prob=prob)

        def _do(self, problem, X, *args, random_state=None, **kwargs):
            _, n_matings, n_var = X.shape
            pool = np.concatenate([X[0], X[1]], axis=1).astype(np.int64)  # (n_matings, 2N)
            # mark the second copy of a gene both parents carry, so it cannot be drawn twice
            order = np.argsort(pool, axis=1, kind="stable")
            srt = np.take_along_axis(pool, order, axis=1)
            repeated = np.zeros(pool.shape, dtype=bool)
            rep_sorted = np.zeros(pool.shape, dtype=bool)
            rep_sorted[:, 1:] = srt[:, 1:] == srt[:, :-1]
            np.put_along_axis(repeated, order, rep_sorted, axis=1)
            out = np.empty((2, n_matings, n_var), dtype=np.int64)
            for child in range(2):
                keys = random_state.random(pool.shape) + repeated * 2.0
                pick = np.argsort(keys, axis=1)[:, :n_var]
                out[child] = np.sort(np.take_along_axis(pool, pick, axis=1), axis=1)
            return out

    class ReplaceMutation(Mutation):
        """Each gene, with probability 1/N, is replaced by a random candidate not already in the chromosome."""

        def _do(self, problem, X, *args, random_state=None, **kwargs):
            X = np.asarray(X, dtype=np.int64).copy()
            M = problem.n_candidates
            if M <= problem.n_var:
                return X
            p = self.get_prob_var(problem, size=len(X))
            hit = random_state.random(X.shape) < np.reshape(p, (-1, 1))
            X[hit] = random_state.integers(0, M, size=int(hit.sum()))
            return _repair(random_state, X, M)

    return DistinctSampling(), UnionCrossover(), ReplaceMutation()


def solve_nsga2(problem: ViewSelectionProblem, coverage_threshold: float, population: int, generations: int,
                seed: int) -> SolveResult:
    """The paper's NSGA-II (§4.4.1) with pymoo: population x generations, chromosomes of N distinct indices.

    Single candidates whose own coverage reaches the threshold are kept aside and
    merged with NSGA-II's final non-dominated set before the last non-dominated
    sort; the result is then filtered by the threshold. Where there are no more
    distinct chromosomes than NSGA-II would evaluate (population x generations),
    every chromosome is scored instead and ``info['enumerated']`` says so: that
    is cheaper and exact, and NSGA-II's duplicate elimination would spend most of
    its time failing to fill a population from so small a space.
    """
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    t0 = time.perf_counter()
    n_var, M = problem.n_var, problem.n_candidates
    info: dict = {"population": int(population), "generations": int(generations), "seed": int(seed)}
    if math.comb(M, n_var) <= population * generations:
        X = np.concatenate(list(iter_combinations(M, n_var)))
        info["enumerated"] = True
        n_eval = len(X)
    else:
        sampling, crossover, mutation = _make_operators()
        algorithm = NSGA2(pop_size=population, sampling=sampling, crossover=crossover, mutation=mutation,
                          eliminate_duplicates=True)
        res = minimize(problem, algorithm, ("n_gen", generations), seed=seed, verbose=False)
        # the whole final population, not only res.opt: its non-dominated rows are res.opt, and the
        # threshold filter below must see the same rows whichever way they are taken
        X = np.asarray(res.pop.get("X"), dtype=np.int64)
        n_eval = int(res.algorithm.evaluator.n_eval)
    X = np.unique(np.sort(X, axis=1), axis=0)
    F = problem.objectives(X)
    best = _better_best(None, X, F[:, :2])
    all_singles = np.arange(M, dtype=np.int64)[:, None]
    best = _better_best(best, all_singles, np.column_stack([-problem.single_coverage, problem.camera_distance]))
    singles = np.flatnonzero(problem.single_coverage >= coverage_threshold - 1e-12)[:, None]
    fronts = [_threshold_front(X, F, coverage_threshold)]
    if len(singles):
        Fs = problem.objectives(singles)
        n_eval += len(singles)
        fronts.append(_threshold_front(singles, Fs, coverage_threshold))
    combos, Fm = _merge_fronts(fronts, problem.n_obj)
    best_combo = best[0]
    return SolveResult("nsga2", combos, Fm, best_combo, problem.objectives(best_combo[None])[0], n_eval,
                       time.perf_counter() - t0, info)
