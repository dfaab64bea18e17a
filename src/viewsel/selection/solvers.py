"""Solvers of the viewpoint-selection problem: the exact front by enumeration, and the paper's NSGA-II (pymoo).

Both take a ``ViewSelectionProblem`` and return the non-dominated combinations
that reach the coverage threshold, and the best combination found in case none does.
With robot models (the problem's ``groups``) a combination takes at most n_g candidates of model g:
`exact` enumerates every per-model size vector, NSGA-II's chromosome is one segment of genes per model.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Iterator, Optional, Sequence

import numpy as np

from viewsel.io.errors import ViewselError
from viewsel.selection.bits import EXACT_CHUNK
from viewsel.selection.pareto import non_dominated
from viewsel.selection.problem import ViewSelectionProblem


def count_combinations(n_candidates: int, n_cameras: int, groups: Optional[np.ndarray] = None,
                       group_sizes: Optional[Sequence[int]] = None) -> int:
    """Sum over n = 1..min(N, M) of C(M, n): how many combinations `exact` scores.

    With ``groups`` ((M,) int, each candidate's model) and ``group_sizes`` (n_g robots per model):
    ``count_grouped_combinations`` of the models' candidate counts.
    """
    if groups is None and group_sizes is None:
        return sum(math.comb(n_candidates, n) for n in range(1, min(n_cameras, n_candidates) + 1))
    if groups is None or group_sizes is None:
        raise ValueError("give groups and group_sizes together")
    groups = np.asarray(groups, dtype=np.int64).reshape(-1)
    if len(groups) != n_candidates:
        raise ValueError(f"groups must have one entry per candidate ({n_candidates}), got {len(groups)}")
    counts = np.bincount(groups, minlength=len(group_sizes)) if len(groups) else np.zeros(len(group_sizes), int)
    return count_grouped_combinations(counts.tolist(), group_sizes)


def count_grouped_combinations(group_counts: Sequence[int], group_sizes: Sequence[int]) -> int:
    """prod_g sum_{k = 0..n_g} C(M_g, k) - 1: the combinations of at most n_g of the M_g candidates of each
    model g, at least one in all (how many `exact` scores with groups)."""
    if len(group_counts) != len(group_sizes):
        raise ValueError(f"one candidate count per model: {len(group_counts)} counts, {len(group_sizes)} sizes")
    total = 1
    for m, n in zip(group_counts, group_sizes):
        total *= sum(math.comb(int(m), k) for k in range(0, min(int(n), int(m)) + 1))
    return total - 1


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


def iter_grouped_combinations(members: Sequence[np.ndarray], sizes: Sequence[int],
                              chunk: int = EXACT_CHUNK) -> Iterator[np.ndarray]:
    """Every combination of sizes[g] distinct candidates out of members[g] for every model g, as blocks of
    about ``chunk`` rows (c, sum(sizes)) int64, each row sorted ascending.

    members : per model, its candidates' indices (ascending); sizes : per model, how many to take (0: none).
    The model with the most combinations is walked by ``iter_combinations``; each of its blocks is crossed
    with the Cartesian product of the other models' combinations (those held whole), ``chunk`` rows at a time.
    With one model taking any candidates the blocks are ``iter_combinations``'s own.
    """
    active = [(np.asarray(m, dtype=np.int64), int(k)) for m, k in zip(members, sizes) if int(k) > 0]
    if not active or any(k > len(m) for m, k in active):
        return
    counts = [math.comb(len(m), k) for m, k in active]
    lead = int(np.argmax(counts))
    lead_members, lead_k = active[lead]
    rest = [m[_lex_combinations(len(m), k)] for i, (m, k) in enumerate(active) if i != lead]
    rest_sizes = tuple(len(r) for r in rest)
    R = math.prod(rest_sizes)
    for block in iter_combinations(len(lead_members), lead_k, max(1, chunk // R)):
        block = lead_members[block]
        if not rest:
            yield block
            continue
        total = len(block) * R
        for s in range(0, total, chunk):
            idx = np.arange(s, min(total, s + chunk), dtype=np.int64)
            parts = [block[idx // R]]
            parts += [r[i] for r, i in zip(rest, np.unravel_index(idx % R, rest_sizes))]
            yield np.sort(np.concatenate(parts, axis=1), axis=1)


def _size_vectors(segment_sizes: Sequence[int], n: int) -> list[tuple[int, ...]]:
    """Every (k_g) with 0 <= k_g <= segment_sizes[g] and sum k_g = n, in lexicographic order."""
    return [ks for ks in itertools.product(*(range(w + 1) for w in segment_sizes)) if sum(ks) == n]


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
    With groups: every combination of k_g candidates of each model g (0 <= k_g <= min(n_g, M_g), not all
    0; ``iter_grouped_combinations`` per size vector), the size vectors of one total size sharing a front.
    """
    t0 = time.perf_counter()
    best = None
    fronts: list[tuple[np.ndarray, np.ndarray]] = []
    n_eval = 0
    for n in range(1, problem.n_var + 1):
        front_c = np.zeros((0, n), dtype=np.int64)
        front_F = np.zeros((0, problem.n_obj))
        if problem.grouped:
            blocks = itertools.chain.from_iterable(
                iter_grouped_combinations(problem.group_members, ks, chunk)
                for ks in _size_vectors(problem.segment_sizes, n))
        else:
            blocks = iter_combinations(problem.n_candidates, n, chunk)
        for combos in blocks:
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


def _segment_local(members: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Candidate indices of one model as positions in its ``members`` (ascending)."""
    return np.searchsorted(members, X)


def _union_children(random_state: np.random.Generator, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Two children per mating, each len(A[0]) distinct genes drawn at random from the union of A's and B's
    rows (n_matings, w): (2, n_matings, w) int64, rows sorted."""
    n_matings, w = A.shape
    pool = np.concatenate([A, B], axis=1).astype(np.int64)  # (n_matings, 2w)
    # mark the second copy of a gene both parents carry, so it cannot be drawn twice
    order = np.argsort(pool, axis=1, kind="stable")
    srt = np.take_along_axis(pool, order, axis=1)
    repeated = np.zeros(pool.shape, dtype=bool)
    rep_sorted = np.zeros(pool.shape, dtype=bool)
    rep_sorted[:, 1:] = srt[:, 1:] == srt[:, :-1]
    np.put_along_axis(repeated, order, rep_sorted, axis=1)
    out = np.empty((2, n_matings, w), dtype=np.int64)
    for child in range(2):
        keys = random_state.random(pool.shape) + repeated * 2.0
        pick = np.argsort(keys, axis=1)[:, :w]
        out[child] = np.sort(np.take_along_axis(pool, pick, axis=1), axis=1)
    return out


def _make_operators():
    """pymoo sampling, crossover and mutation that keep a chromosome's N candidate indices distinct.

    With groups (``problem.grouped``) each operator works segment by segment: segment g holds min(n_g, M_g)
    distinct candidates of model g, sorted; sampling draws them from the model's candidates, crossover takes
    a child's segment from the union of its parents' segments, mutation replaces a gene by another candidate
    of the segment's model. Without, the operators are those of one model, as they always were.
    """
    from pymoo.core.crossover import Crossover
    from pymoo.core.mutation import Mutation
    from pymoo.core.sampling import Sampling

    class DistinctSampling(Sampling):
        """Random chromosomes of N distinct candidate indices."""

        def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
            if problem.grouped:
                return np.concatenate([problem.group_members[g][_distinct_rows(random_state, n_samples, stop - start,
                                                                                len(problem.group_members[g]))]
                                       for g, start, stop in problem.segments], axis=1)
            return _distinct_rows(random_state, n_samples, problem.n_var, problem.n_candidates)

    class UnionCrossover(Crossover):
        """Each child takes N distinct genes at random from the union of its two parents' genes."""

        def __init__(self, prob: float = 0.9):
            super().__init__(n_parents=2, n_offsprings=2, prob=prob)

        def _do(self, problem, X, *args, random_state=None, **kwargs):
            if problem.grouped:
                X = np.asarray(X, dtype=np.int64)
                return np.concatenate([_union_children(random_state, X[0][:, start:stop], X[1][:, start:stop])
                                       for _, start, stop in problem.segments], axis=2)
            return _union_children(random_state, X[0], X[1])

    class ReplaceMutation(Mutation):
        """Each gene, with probability 1/N, is replaced by a random candidate not already in the chromosome."""

        def _do(self, problem, X, *args, random_state=None, **kwargs):
            X = np.asarray(X, dtype=np.int64).copy()
            if problem.grouped:
                p = self.get_prob_var(problem, size=len(X))
                hit = random_state.random(X.shape) < np.reshape(p, (-1, 1))
                for g, start, stop in problem.segments:
                    members = problem.group_members[g]
                    h = hit[:, start:stop]
                    if len(members) <= stop - start or not h.any():
                        continue
                    local = _segment_local(members, X[:, start:stop])
                    local[h] = random_state.integers(0, len(members), size=int(h.sum()))
                    X[:, start:stop] = members[_repair(random_state, local, len(members))]
                return X
            M = problem.n_candidates
            if M <= problem.n_var:
                return X
            p = self.get_prob_var(problem, size=len(X))
            hit = random_state.random(X.shape) < np.reshape(p, (-1, 1))
            X[hit] = random_state.integers(0, M, size=int(hit.sum()))
            return _repair(random_state, X, M)

    return DistinctSampling(), UnionCrossover(), ReplaceMutation()


def nsga3_partitions(n_obj: int, population: int) -> int:
    """The most Das-Dennis partitions p whose C(p + m - 1, m - 1) reference directions fit in ``population``
    (NSGA-III wants at least one member per direction); at least 1."""
    p = 1
    while math.comb(p + 1 + n_obj - 1, n_obj - 1) <= population:
        p += 1
    return p


def solve_nsga2(problem: ViewSelectionProblem, coverage_threshold: float, population: int, generations: int,
                seed: int, algorithm: str = "nsga2") -> SolveResult:
    """The paper's NSGA-II (§4.4.1) with pymoo: population x generations, chromosomes of N distinct indices.

    ``algorithm`` "nsga3" runs pymoo's NSGA-III instead (Deb and Jain 2014: the same non-dominated sorting,
    with the crowding distance replaced by niching around Das-Dennis reference directions, ``nsga3_partitions``
    of them fitting in the population), on the same chromosomes and operators; the stage uses it where
    ``optimize.algorithm`` asks (``nsga3``, or ``auto`` from four objectives). Single candidates whose own coverage reaches the threshold are kept aside and
    merged with the final population before the last non-dominated sort; the result is then filtered by the
    threshold. Where there are no more distinct chromosomes than NSGA-II would evaluate (population x
    generations), every chromosome is scored instead and ``info['enumerated']`` says so: that is cheaper and
    exact, and NSGA-II's duplicate elimination would spend most of its time failing to fill a population
    from so small a space. ``info['algorithm']`` names the algorithm where the problem has more than two
    objectives (with two it is always NSGA-II, as before), with ``info['ref_dirs']`` for NSGA-III.
    With groups the chromosome is the problem's segments (min(n_g, M_g) distinct candidates of each model g;
    ``_make_operators``), the full chromosomes number prod_g C(M_g, min(n_g, M_g)), and the single candidates
    kept aside are those of models with at least one robot; rows come back sorted by candidate index.
    """
    from pymoo.optimize import minimize

    if algorithm not in ("nsga2", "nsga3"):
        raise ValueError(f"algorithm must be nsga2 or nsga3, got {algorithm!r}")
    t0 = time.perf_counter()
    n_var, M = problem.n_var, problem.n_candidates
    info: dict = {"population": int(population), "generations": int(generations), "seed": int(seed)}
    if problem.n_obj > 2:
        info["algorithm"] = algorithm
    if problem.grouped:
        widths = [stop - start for _, start, stop in problem.segments]
        n_full = math.prod(math.comb(len(problem.group_members[g]), w)
                           for (g, _, _), w in zip(problem.segments, widths))
    else:
        n_full = math.comb(M, n_var)
    if n_full <= population * generations:
        if problem.grouped:
            X = np.concatenate(list(iter_grouped_combinations(problem.group_members, problem.segment_sizes)))
        else:
            X = np.concatenate(list(iter_combinations(M, n_var)))
        info["enumerated"] = True
        n_eval = len(X)
    else:
        sampling, crossover, mutation = _make_operators()
        if algorithm == "nsga3":
            from pymoo.algorithms.moo.nsga3 import NSGA3
            from pymoo.util.ref_dirs import get_reference_directions

            partitions = nsga3_partitions(problem.n_obj, population)
            ref_dirs = get_reference_directions("das-dennis", problem.n_obj, n_partitions=partitions)
            info["ref_dirs"] = {"method": "das-dennis", "n_partitions": int(partitions), "n": int(len(ref_dirs))}
            solver = NSGA3(ref_dirs=ref_dirs, pop_size=population, sampling=sampling, crossover=crossover,
                           mutation=mutation, eliminate_duplicates=True)
        else:
            from pymoo.algorithms.moo.nsga2 import NSGA2

            solver = NSGA2(pop_size=population, sampling=sampling, crossover=crossover, mutation=mutation,
                           eliminate_duplicates=True)
        res = minimize(problem, solver, ("n_gen", generations), seed=seed, verbose=False)
        # the whole final population, not only res.opt: its non-dominated rows are res.opt, and the
        # threshold filter below must see the same rows whichever way they are taken
        X = np.asarray(res.pop.get("X"), dtype=np.int64)
        n_eval = int(res.algorithm.evaluator.n_eval)
    X = np.unique(np.sort(X, axis=1), axis=0)
    F = problem.objectives(X)
    best = _better_best(None, X, F[:, :2])
    if problem.grouped:
        usable = np.asarray(problem.group_sizes)[problem.groups] >= 1  # a model without robots takes no candidate
    else:
        usable = np.ones(M, dtype=bool)
    all_singles = np.flatnonzero(usable).astype(np.int64)[:, None]
    best = _better_best(best, all_singles, np.column_stack([-problem.single_coverage[usable],
                                                            problem.camera_distance[usable]]))
    singles = np.flatnonzero(usable & (problem.single_coverage >= coverage_threshold - 1e-12))[:, None]
    fronts = [_threshold_front(X, F, coverage_threshold)]
    if len(singles):
        Fs = problem.objectives(singles)
        n_eval += len(singles)
        fronts.append(_threshold_front(singles, Fs, coverage_threshold))
    combos, Fm = _merge_fronts(fronts, problem.n_obj)
    best_combo = best[0]
    return SolveResult("nsga2", combos, Fm, best_combo, problem.objectives(best_combo[None])[0], n_eval,
                       time.perf_counter() - t0, info)


def solve_configured(problem: ViewSelectionProblem, oc, n_comb: int, seed: int, where: str) -> tuple[str, dict]:
    """Run the method ``oc`` (an ``OptimizeConfig``) asks for, and exact beside NSGA-II where asked and affordable:
    (the method, its ``SolveResult`` by name). ``n_comb``: the combinations exact would score; ``seed``: NSGA-II's;
    ``where`` names the op in an error."""
    exact_ok = n_comb <= oc.max_exact_combinations
    method = oc.method if oc.method != "auto" else ("exact" if exact_ok else "nsga2")
    if method == "exact" and not exact_ok:
        raise ViewselError(f"{where}: exact would score {n_comb:,} combinations of {problem.n_candidates} candidates "
                           f"(N = {problem.n_cameras}), more than optimize.max_exact_combinations = "
                           f"{oc.max_exact_combinations:,}; raise it, or set optimize.method to nsga2 or auto")
    runs: dict[str, SolveResult] = {}
    if method == "nsga2":
        many = problem.n_obj >= 4 if oc.algorithm == "auto" else problem.n_obj > 2
        algorithm = "nsga3" if oc.algorithm != "nsga2" and many else "nsga2"
        runs["nsga2"] = solve_nsga2(problem, oc.coverage_threshold, oc.population, oc.generations, seed,
                                    algorithm=algorithm)
        if oc.compare_with_exact and exact_ok:
            runs["exact"] = solve_exact(problem, oc.coverage_threshold)
    else:
        runs["exact"] = solve_exact(problem, oc.coverage_threshold)
    return method, runs
