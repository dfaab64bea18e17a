"""Fleets of several robot models: grouped combinations in exact and NSGA-II, their count, and the travel objective."""

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from viewsel.selection import bits, pareto, solvers
from viewsel.selection.problem import TRAVEL, ViewSelectionProblem, travel_objective


def _brute_non_dominated(F):
    n = len(F)
    return np.array([not any(np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in range(n)) for i in range(n)],
                    dtype=bool)


def _random_problem(M, P, seed, p_lo=0.15, p_hi=0.55):
    """Random coverage masks (each candidate its own density) and random distances."""
    rng = np.random.default_rng(seed)
    mask = rng.random((M, P)) < rng.uniform(p_lo, p_hi, (M, 1))
    dist = rng.uniform(1.0, 6.0, M)
    return mask, dist


def _arc_problem(M, P, seed):
    """Cameras that each see one arc of a ring of points; distance grows with the arc's width (objectives conflict)."""
    rng = np.random.default_rng(seed)
    start = rng.integers(0, P, M)
    width = rng.integers(P // 5, P // 2, M)
    mask = ((np.arange(P)[None, :] - start[:, None]) % P) < width[:, None]
    dist = 1.0 + 3.0 * width / P + rng.uniform(0, 0.5, M)
    return mask, dist


def _mixed_groups(M, n_second, seed):
    """(M,) model indices: n_second candidates of model 1 at random positions, the rest model 0."""
    groups = np.zeros(M, dtype=np.int64)
    groups[np.random.default_rng(seed).choice(M, n_second, replace=False)] = 1
    return groups


def _feasible_subsets(groups, group_sizes):
    """Every non-empty subset of the candidates with at most group_sizes[g] of model g, as sorted tuples."""
    M = len(groups)
    N = sum(group_sizes)
    out = []
    for n in range(1, N + 1):
        for c in itertools.combinations(range(M), n):
            counts = np.bincount(groups[list(c)], minlength=len(group_sizes))
            if np.all(counts <= group_sizes):
                out.append(c)
    return out


def _brute_front(mask, dist, combos, threshold, extra=None):
    """The threshold-filtered non-dominated combos and their F, from the definitions."""
    rows = []
    for c in combos:
        row = [-mask[list(c)].any(axis=0).mean(), dist[list(c)].mean()]
        if extra is not None:
            row.append(extra(c))
        rows.append(row)
    F = np.array(rows)
    ok = -F[:, 0] >= threshold - 1e-12
    F, combos = F[ok], [c for c, k in zip(combos, ok) if k]
    nd = _brute_non_dominated(F)
    return {c: f for c, f, k in zip(combos, F, nd) if k}


def _assert_front_equals(res, expected):
    assert {tuple(c.tolist()) for c in res.combos} == set(expected)
    for c, f in zip(res.combos, res.F):
        np.testing.assert_allclose(f, expected[tuple(c.tolist())], rtol=0, atol=1e-12)


def _brute_travel(cost, robot_groups, candidate_groups, combo):
    """Least total cost over every assignment of the combo's cameras to distinct robots of their own model."""
    best = math.inf
    for robots in itertools.permutations(range(len(robot_groups)), len(combo)):
        if any(robot_groups[r] != candidate_groups[m] for r, m in zip(robots, combo)):
            continue
        best = min(best, sum(cost[r, m] for r, m in zip(robots, combo)))
    return best


# --------------------------------------------------------------------------- exact


def test_grouped_exact_is_the_brute_force_front():
    M, P = 14, 60
    mask, dist = _random_problem(M, P, seed=5)
    groups = _mixed_groups(M, 5, seed=4)  # 9 ground, 5 drone, interleaved in index
    sizes = [2, 1]
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, 3, groups=groups, group_sizes=sizes)
    assert problem.grouped and problem.n_var == 3 and problem.segments == [(0, 0, 2), (1, 2, 3)]
    threshold = 0.6
    res = solvers.solve_exact(problem, threshold, chunk=7)
    subsets = _feasible_subsets(groups, sizes)
    expected = _brute_front(mask, dist, subsets, threshold)
    # the front mixes compositions: two ground and a drone, one of each, two ground alone
    assert len({tuple(np.bincount(groups[list(c)], minlength=2)) for c in expected}) >= 2
    _assert_front_equals(res, expected)
    assert res.n_evaluations == len(subsets) == solvers.count_combinations(M, 3, groups, sizes)
    # the best: the highest coverage among all feasible combinations, threshold or not
    best_cov = max(mask[list(c)].any(axis=0).mean() for c in subsets)
    assert -res.best_F[0] == pytest.approx(best_cov, abs=1e-12)


def test_grouped_exact_with_a_model_without_robots_and_one_without_candidates():
    M, P = 10, 50
    mask, dist = _random_problem(M, P, seed=8)
    groups = np.array([0, 1, 0, 2, 1, 0, 2, 0, 1, 0])
    mask[1], dist[1] = True, 0.1  # alone the best of all, but model 1 has no robot
    sizes = [2, 0, 1, 1]  # model 1 has no robot (its candidates are never taken), model 3 no candidate
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, 4, groups=groups, group_sizes=sizes)
    assert problem.n_var == 3 and [g for g, _, _ in problem.segments] == [0, 2]
    res = solvers.solve_exact(problem, 0.6)
    subsets = _feasible_subsets(groups, sizes)
    _assert_front_equals(res, _brute_front(mask, dist, subsets, 0.6))
    assert res.n_evaluations == len(subsets) == solvers.count_combinations(M, 4, groups, sizes)
    ga = solvers.solve_nsga2(problem, 0.6, population=10, generations=10, seed=0)
    for r in (res, ga):
        assert not set(r.best_combo.tolist()) & {1, 4, 8}
        assert not any(set(c.tolist()) & {1, 4, 8} for c in r.combos) and r.combos


# --------------------------------------------------------------------------- NSGA-II


class _RecordingProblem(ViewSelectionProblem):
    """Keeps every chromosome pymoo evaluates."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seen = []

    def _evaluate(self, x, out, *args, **kwargs):
        self.seen.append(np.asarray(x).astype(np.int64).copy())
        super()._evaluate(x, out, *args, **kwargs)


def _assert_within_sizes(problem, combos):
    for c in combos:
        assert len(set(c.tolist())) == len(c) >= 1
        assert np.all(np.diff(c) > 0)  # sorted by candidate index
        assert np.all(np.bincount(problem.groups[c], minlength=len(problem.group_sizes)) <= problem.group_sizes)


@pytest.mark.parametrize("algorithm", ["nsga2", "nsga3"])
def test_nsga_chromosomes_respect_the_segments(algorithm):
    M, P = 60, 300
    mask, dist = _arc_problem(M, P, seed=5)
    groups = np.zeros(M, dtype=np.int64)
    rng = np.random.default_rng(6)
    perm = rng.permutation(M)
    groups[perm[:19]] = 1
    groups[perm[19]] = 2  # one candidate for two robots of model 2: a segment of one fixed gene
    sizes = [2, 1, 2]
    problem = _RecordingProblem(bits.pack_masks(mask), P, dist, 5, groups=groups, group_sizes=sizes)
    assert problem.segments == [(0, 0, 2), (1, 2, 3), (2, 3, 4)] and problem.n_var == 4
    res = solvers.solve_nsga2(problem, 0.85, population=40, generations=15, seed=2, algorithm=algorithm)
    assert "enumerated" not in res.info  # C(40, 2) * 19 * 1 chromosomes, more than 40 x 15
    seen = np.concatenate(problem.seen)
    assert len(seen) == res.n_evaluations - int(np.sum(problem.single_coverage >= 0.85 - 1e-12))
    for g, start, stop in problem.segments:
        seg = seen[:, start:stop]
        assert np.all(groups[seg] == g)
        assert np.all(np.diff(seg, axis=1) > 0)  # distinct and sorted within the segment
    # mutation and crossover did their work: many distinct chromosomes, every ground candidate pair possible
    assert len(np.unique(seen, axis=0)) > 200
    assert len(res.combos) >= 1
    _assert_within_sizes(problem, res.combos)
    ex = solvers.solve_exact(problem, 0.85)
    _assert_within_sizes(problem, ex.combos)
    assert not pareto.dominates_any(res.F, ex.F).any()
    again = solvers.solve_nsga2(problem, 0.85, population=40, generations=15, seed=2, algorithm=algorithm)
    assert [c.tolist() for c in again.combos] == [c.tolist() for c in res.combos]


def test_nsga_operators_keep_the_segments():
    M = 30
    groups = _mixed_groups(M, 8, seed=1)
    problem = ViewSelectionProblem(bits.pack_masks(np.ones((M, 8), bool)), 8, np.ones(M), 4, groups=groups,
                                   group_sizes=[3, 1])
    sampling, crossover, mutation = solvers._make_operators()
    rs = np.random.default_rng(0)
    X = sampling._do(problem, 200, random_state=rs)
    children = crossover._do(problem, np.stack([X[:100], X[100:]]), random_state=rs)
    mutated = mutation._do(problem, np.concatenate([X, children[0], children[1]]), random_state=rs)
    for Y in (X, children[0], children[1], mutated):
        assert Y.shape[1] == 4
        assert np.all(groups[Y[:, :3]] == 0) and np.all(groups[Y[:, 3]] == 1)
        assert np.all(np.diff(Y[:, :3], axis=1) > 0)
    # a child's segment comes from its parents' segments
    for a, b, c in zip(X[:100], X[100:], children[0]):
        assert set(c[:3]) <= set(a[:3]) | set(b[:3]) and c[3] in (a[3], b[3])
    assert not np.array_equal(mutated[:200], X)


def test_grouped_nsga_reaches_most_of_the_exact_hypervolume():
    M, P = 40, 200
    mask, dist = _arc_problem(M, P, seed=2)
    groups = (np.arange(M) % 3 == 2).astype(np.int64)  # 27 ground, 13 drone
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, 3, groups=groups, group_sizes=[2, 1])
    ex = solvers.solve_exact(problem, 0.8)
    ga = solvers.solve_nsga2(problem, 0.8, population=40, generations=30, seed=4)
    assert "enumerated" not in ga.info and len(ex.combos) >= 5  # C(27, 2) * 13 chromosomes, more than 40 x 30
    ref = np.array(pareto.hv_reference(0.8, 10.0))
    hv_ex, hv_ga = pareto.hypervolume(ex.F, ref), pareto.hypervolume(ga.F, ref)
    assert hv_ex > 0 and 0.9 * hv_ex <= hv_ga <= hv_ex + 1e-12
    _assert_within_sizes(problem, ga.combos)


def test_grouped_nsga_enumerates_a_small_space_and_keeps_good_singles():
    P = 64
    mask = np.zeros((12, P), dtype=bool)
    mask[0] = True  # sees everything and is the closest: alone it dominates every chromosome
    mask[1:, :10] = True
    dist = np.r_[0.5, np.full(11, 1.0)]
    groups = np.array([1, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1])
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, 3, groups=groups, group_sizes=[2, 1])
    res = solvers.solve_nsga2(problem, 0.97, population=20, generations=20, seed=1)
    assert res.info["enumerated"] and res.n_evaluations == math.comb(7, 2) * 5 + 1
    assert [c.tolist() for c in res.combos] == [[0]]
    # a lower threshold: the enumerated chromosomes pass it too, and [0] still dominates them
    res = solvers.solve_nsga2(problem, 0.15, population=20, generations=20, seed=1)
    assert res.info["enumerated"] and [c.tolist() for c in res.combos] == [[0]]


# --------------------------------------------------------------------------- travel


def _lsa_travel(cost, robot_groups, candidate_groups, combo):
    """The optimal assignment by scipy on the (R, k) submatrix, other models' entries and np.inf made large."""
    sub = cost[:, list(combo)].copy()
    sub[robot_groups[:, None] != candidate_groups[list(combo)][None, :]] = np.inf
    if len(combo) > len(robot_groups):
        return math.inf
    big = 1e6
    finite = np.where(np.isinf(sub), big, sub)
    rows, cols = linear_sum_assignment(finite)
    if np.isinf(sub[rows, cols]).any():
        return math.inf
    return float(sub[rows, cols].sum())


def _random_cost(rng, R, M, robot_groups, candidate_groups, p_inf):
    cost = rng.uniform(0.5, 30.0, (R, M))
    cost[rng.random((R, M)) < p_inf] = np.inf
    cost[robot_groups[:, None] != candidate_groups[None, :]] = np.inf
    return cost


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_travel_is_the_optimal_assignment_two_models(seed):
    rng = np.random.default_rng(seed)
    robot_groups = np.array([0, 0, 1])
    candidate_groups = rng.integers(0, 2, 10)
    candidate_groups[:2] = [0, 1]
    cost = _random_cost(rng, 3, 10, robot_groups, candidate_groups, p_inf=0.2)
    f = travel_objective(cost, robot_groups, candidate_groups)
    combos = [c for n in range(1, 4) for c in itertools.combinations(range(10), n)]
    n_inf = 0
    for n in range(1, 4):
        block = [c for c in combos if len(c) == n]
        got = f(np.array(block))
        # the order of a row's indices does not matter
        np.testing.assert_array_equal(got, f(np.array(block)[:, ::-1]))
        for c, v in zip(block, got):
            want = _lsa_travel(cost, robot_groups, candidate_groups, c)
            assert (math.isinf(v) and math.isinf(want)) or abs(v - want) <= 1e-12, (c, v, want)
            assert (math.isinf(v) and math.isinf(_brute_travel(cost, robot_groups, candidate_groups, c))) or \
                abs(v - _brute_travel(cost, robot_groups, candidate_groups, c)) <= 1e-12
            n_inf += math.isinf(v)
    assert 0 < n_inf < len(combos)


def test_travel_one_model_of_six_robots_in_sub_blocks():
    rng = np.random.default_rng(11)
    R, M = 6, 9
    robot_groups, candidate_groups = np.zeros(R, np.int64), np.zeros(M, np.int64)
    cost = _random_cost(rng, R, M, robot_groups, candidate_groups, p_inf=0.08)
    combos = [c for n in range(1, 7) for c in itertools.combinations(range(M), n)]
    for max_elements in (1 << 22, 5000):  # 5000: one or a few rows per sub-block of the 720 maps of six cameras
        f = travel_objective(cost, robot_groups, candidate_groups, max_elements=max_elements)
        for n in range(1, 7):
            block = [c for c in combos if len(c) == n]
            got = f(np.array(block))
            want = np.array([_lsa_travel(cost, robot_groups, candidate_groups, c) for c in block])
            both_inf = np.isinf(got) & np.isinf(want)
            assert np.all(both_inf | (np.abs(got - want) <= 1e-12))


def test_travel_mixed_compositions_in_one_block_and_too_many_of_a_model():
    robot_groups = np.array([0, 1, 1])
    candidate_groups = np.array([0, 0, 1, 1, 1])
    cost = np.array([[1.0, 2.0, np.inf, np.inf, np.inf],
                     [np.inf, np.inf, 4.0, 8.0, 16.0],
                     [np.inf, np.inf, 32.0, 64.0, 128.0]])
    f = travel_objective(cost, robot_groups, candidate_groups)
    got = f(np.array([[0, 2, 3], [0, 1, 2], [2, 3, 4], [1, 3, 4], [0, 0, 0]]))
    # [0, 2, 3]: 1 + min(4 + 64, 8 + 32); [0, 1, 2] and [2, 3, 4]: more cameras of a model than its robots;
    # [1, 3, 4]: 2 + min(8 + 128, 16 + 64); [0, 0, 0]: three cameras of model 0 for its one robot
    np.testing.assert_array_equal(got, [41.0, np.inf, np.inf, 82.0, np.inf])
    np.testing.assert_array_equal(f(np.array([[2], [4], [1]])), [4.0, 16.0, 2.0])


def _travel_problem(M, P, seed, groups, sizes, robot_groups):
    rng = np.random.default_rng(seed + 100)
    mask, dist = _random_problem(M, P, seed)
    cost = _random_cost(rng, len(robot_groups), M, robot_groups, groups, p_inf=0.1)
    travel = travel_objective(cost, robot_groups, groups)
    kw = {} if sizes is None else {"groups": groups, "group_sizes": sizes}
    N = len(robot_groups)
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, N, extra_objectives=[(TRAVEL, travel)], **kw)
    return mask, dist, cost, problem


@pytest.mark.parametrize("grouped", [False, True])
def test_exact_with_travel_is_the_brute_force_three_objective_front(grouped):
    M, P = 12, 60
    if grouped:
        groups, sizes, robot_groups = _mixed_groups(M, 4, seed=2), [2, 1], np.array([0, 0, 1])
    else:
        groups, sizes, robot_groups = np.zeros(M, np.int64), None, np.array([0, 0])
    mask, dist, cost, problem = _travel_problem(M, P, 7, groups, sizes, robot_groups)
    assert problem.objective_names == ["-coverage", "distance", "travel"]
    threshold = 0.6
    res = solvers.solve_exact(problem, threshold, chunk=11)
    subsets = _feasible_subsets(groups, sizes if sizes is not None else [2])
    expected = _brute_front(mask, dist, subsets, threshold,
                            extra=lambda c: _brute_travel(cost, robot_groups, groups, c))
    assert len(expected) >= 4 and res.F.shape[1] == 3
    _assert_front_equals(res, expected)


# --------------------------------------------------------------------------- counts and the one-model path


@pytest.mark.parametrize("group_counts, group_sizes", [([9, 5], [2, 1]), ([4, 0, 3], [1, 2, 3]), ([6], [3]),
                                                       ([2, 3], [4, 1]), ([3, 3, 2], [0, 2, 1])])
def test_count_of_combinations_is_the_enumeration(group_counts, group_sizes):
    groups = np.repeat(np.arange(len(group_counts)), group_counts)
    groups = groups[np.random.default_rng(0).permutation(len(groups))]
    n = len(_feasible_subsets(groups, group_sizes))
    assert solvers.count_grouped_combinations(group_counts, group_sizes) == n
    assert solvers.count_combinations(len(groups), sum(group_sizes), groups, group_sizes) == n
    members = [np.flatnonzero(groups == g) for g in range(len(group_counts))]
    widths = [min(a, b) for a, b in zip(group_counts, group_sizes)]
    seen = set()
    for total in range(1, sum(widths) + 1):
        for ks in solvers._size_vectors(widths, total):
            for block in solvers.iter_grouped_combinations(members, ks, chunk=4):
                assert len(block) <= 4 or sum(k > 0 for k in ks) == 1
                assert np.all(np.diff(block, axis=1) > 0)
                seen |= {tuple(r) for r in block.tolist()}
    assert seen == set(_feasible_subsets(groups, group_sizes)) and len(seen) == n


def test_count_of_one_model_is_the_ungrouped_count():
    for M, N in [(10, 3), (5, 7), (1, 1)]:
        assert solvers.count_combinations(M, N) == solvers.count_combinations(M, N, np.zeros(M, int), [N])


@pytest.mark.parametrize("N", [1, 2, 3])
def test_one_model_through_the_grouped_path_is_the_default_front(N):
    M, P = 20, 120
    mask, dist = _arc_problem(M, P, seed=N)
    default = ViewSelectionProblem(bits.pack_masks(mask), P, dist, N)
    one = ViewSelectionProblem(bits.pack_masks(mask), P, dist, N, groups=np.zeros(M, int), group_sizes=[N])
    assert not default.grouped and one.grouped and default.n_var == one.n_var
    assert default.group_sizes == one.group_sizes == (N,) and np.array_equal(default.groups, one.groups)
    threshold = {1: 0.4, 2: 0.7, 3: 0.8}[N]
    a, b = solvers.solve_exact(default, threshold, chunk=37), solvers.solve_exact(one, threshold, chunk=37)
    assert len(a.combos) >= 2
    assert [c.tolist() for c in a.combos] == [c.tolist() for c in b.combos]
    np.testing.assert_array_equal(a.F, b.F)
    np.testing.assert_array_equal(a.best_combo, b.best_combo)
    assert a.n_evaluations == b.n_evaluations
    # NSGA-II over one model: the same fronts whether grouped or not when every chromosome is enumerated
    ga, gb = (solvers.solve_nsga2(p, threshold, population=40, generations=40, seed=0) for p in (default, one))
    assert ga.info.get("enumerated") and gb.info.get("enumerated")
    assert [c.tolist() for c in ga.combos] == [c.tolist() for c in gb.combos]


def test_bad_groups_are_refused():
    mask = bits.pack_masks(np.ones((4, 8), bool))
    with pytest.raises(ValueError, match="sum to n_cameras"):
        ViewSelectionProblem(mask, 8, np.ones(4), 3, groups=[0, 0, 1, 1], group_sizes=[1, 1])
    with pytest.raises(ValueError, match="together"):
        ViewSelectionProblem(mask, 8, np.ones(4), 2, groups=[0, 0, 1, 1])
    with pytest.raises(ValueError, match="lie in"):
        ViewSelectionProblem(mask, 8, np.ones(4), 2, groups=[0, 0, 2, 1], group_sizes=[1, 1])
    with pytest.raises(ValueError, match="one integer"):
        ViewSelectionProblem(mask, 8, np.ones(4), 2, groups=[0, 0, 1], group_sizes=[1, 1])
    with pytest.raises(ValueError, match="no model"):
        ViewSelectionProblem(mask, 8, np.ones(4), 2, groups=[0, 0, 0, 0], group_sizes=[0, 2])


# --------------------------------------------------------------------------- travel costs against path searches


def test_travel_fields_equal_path_searches_and_brute_force_assignment(small_run):
    """On the small scene: a ground robot's distance-field lookup equals the 2D grid's Dijkstra path to the same
    viewpoint (unsmoothed), and the travel objective of every pair equals the best assignment found by
    enumerating the robots for them."""
    from viewsel.config.load import load_config
    from viewsel.navigation.fleet import TravelFields, current_robots, op_nav_grid
    from viewsel.navigation.grid2d import shortest_paths
    from viewsel.records.op import Op
    from viewsel.selection.problem import travel_objective

    cfg = load_config(small_run.config)
    op = Op(sorted((small_run.run_dir / "ops").iterdir())[1])
    robots, _ = current_robots(op, cfg)
    fields = TravelFields(op, cfg, robots)
    cand, poses = op.candidates, op.poses
    pick = np.arange(0, cand.M, max(1, cand.M // 12))
    base = poses.base[cand.pose_index[pick]]
    cost = fields.cost(base, poses.arm[cand.pose_index[pick]], np.zeros(len(pick), dtype=np.int64))
    nav = op_nav_grid(op, cfg)[0]
    table = shortest_paths(nav, np.array([[r.x, r.y] for r in robots]), base[:, :2], cfg.allocate.connectivity,
                           cfg.allocate.snap_radius, smooth=False)
    assert np.isfinite(cost).any()
    np.testing.assert_allclose(cost, table.cost, rtol=1e-9, atol=1e-9)
    objective = travel_objective(cost, np.zeros(len(robots), dtype=np.int64), np.zeros(len(pick), dtype=np.int64))
    combos = np.array(list(itertools.combinations(range(len(pick)), 2)))
    brute = [min(cost[r0, a] + cost[r1, b] for r0, r1 in itertools.permutations(range(len(robots)), 2))
             for a, b in combos]
    np.testing.assert_allclose(objective(combos), brute, rtol=1e-12)
