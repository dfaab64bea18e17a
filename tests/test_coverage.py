"""Tests for the camera view (geometry.in_view), packed-mask coverage, Pareto utilities, exact and NSGA-II."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viewsel.selection import bits
from viewsel.selection.coverage import (combination_coverage, object_distance, object_distance_variance,
                                                 object_state_distances)
from viewsel.selection import pareto
from viewsel.selection.problem import (ViewSelectionProblem, avg_visibility_objective,
                                                distance_variance_objective)
from viewsel.selection import solvers
from viewsel.geometry import transforms

FOV_H, FOV_V, NEAR, FAR = math.radians(87.0), math.radians(58.0), 0.28, 10.0


def _camera_at_origin_looking_x() -> np.ndarray:
    """OpenCV camera at the origin: optical axis (+z) along world +x, image right (+x) along -y, down (+y) along -z."""
    R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return transforms.make_transform(R, [0.0, 0.0, 0.0])


# --------------------------------------------------------------------------- in_view


def test_point_on_axis_inside_near_far_is_in_view():
    cam = _camera_at_origin_looking_x()
    pts = np.array([[NEAR, 0, 0], [1.0, 0, 0], [5.0, 0, 0], [FAR, 0, 0]])
    assert transforms.in_view(pts, cam, FOV_H, FOV_V, NEAR, FAR).all()


def test_point_before_near_or_past_far_is_not_in_view():
    cam = _camera_at_origin_looking_x()
    pts = np.array([[NEAR - 1e-3, 0, 0], [FAR + 1e-3, 0, 0], [-1.0, 0, 0]])
    assert not transforms.in_view(pts, cam, FOV_H, FOV_V, NEAR, FAR).any()


def test_half_fov_edges_horizontal_and_vertical():
    cam = _camera_at_origin_looking_x()
    d = 4.0
    h = d * math.tan(FOV_H / 2)
    v = d * math.tan(FOV_V / 2)
    inside = np.array([[d, h - 1e-3, 0], [d, -(h - 1e-3), 0], [d, 0, v - 1e-3], [d, 0, -(v - 1e-3)],
                       [d, h - 1e-3, v - 1e-3]])
    outside = np.array([[d, h + 1e-3, 0], [d, -(h + 1e-3), 0], [d, 0, v + 1e-3], [d, 0, -(v + 1e-3)],
                        # within the horizontal half-FOV but past the vertical one: the view is a pyramid, not a cone
                        [d, 0.5 * h, v + 1e-3]])
    assert transforms.in_view(inside, cam, FOV_H, FOV_V, NEAR, FAR).all()
    assert not transforms.in_view(outside, cam, FOV_H, FOV_V, NEAR, FAR).any()


def test_box_in_front_is_covered_and_behind_is_not():
    cam = _camera_at_origin_looking_x()
    box = transforms.obb_corners(np.array([3.0, 0.0, 0.0]), np.eye(3), np.array([0.5, 0.8, 1.0]))
    behind = transforms.obb_corners(np.array([-3.0, 0.0, 0.0]), np.eye(3), np.array([0.5, 0.8, 1.0]))
    assert transforms.in_view(box, cam, FOV_H, FOV_V, NEAR, FAR).all()
    assert not transforms.in_view(behind, cam, FOV_H, FOV_V, NEAR, FAR).any()


def test_in_view_is_vectorised_over_cameras_and_follows_the_pose():
    base = _camera_at_origin_looking_x()
    turned = transforms.make_transform(transforms.rot_z(np.pi) @ base[:3, :3], [0.0, 0.0, 0.0])  # looks along -x
    lifted = transforms.make_transform(base[:3, :3], [0.0, 0.0, 20.0])
    pts = np.array([[2.0, 0, 0], [-2.0, 0, 0]])
    mask = transforms.in_view(pts, np.stack([base, turned, lifted]), FOV_H, FOV_V, NEAR, FAR)
    assert mask.shape == (3, 2)
    assert mask.tolist() == [[True, False], [False, True], [False, False]]


@settings(max_examples=40, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.integers(0, 2**31 - 1))
def test_in_view_matches_the_camera_frame_definition(roll, pitch, yaw, seed):
    rng = np.random.default_rng(seed)
    cam = transforms.make_transform(transforms.rpy_to_matrix((roll, pitch, yaw)), rng.normal(0, 2, 3))
    pts = rng.normal(0, 5, (200, 3))
    local = transforms.transform_points(transforms.invert_transform(cam), pts)
    x, y, z = local.T
    expected = ((z >= NEAR) & (z <= FAR) & (np.abs(x) <= z * math.tan(FOV_H / 2))
                & (np.abs(y) <= z * math.tan(FOV_V / 2)))
    np.testing.assert_array_equal(transforms.in_view(pts, cam, FOV_H, FOV_V, NEAR, FAR), expected)


# --------------------------------------------------------------------------- packed masks


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.integers(1, 300), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_or_combination_coverage_equals_pointwise_union(M, P, n, seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((M, P)) < rng.random()
    n = min(n, M)
    combos = np.array([np.sort(rng.choice(M, n, replace=False)) for _ in range(20)])
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, rng.random(M), n)
    expected = np.array([np.mean([mask[list(c), p].any() for p in range(P)]) for c in combos])
    np.testing.assert_allclose(problem.coverage(combos), expected, atol=1e-12)
    words = bits.mask_words(bits.pack_masks(mask))
    np.testing.assert_array_equal(bits.union_counts(words, combos, chunk=7), np.round(expected * P).astype(int))
    # Eq. 3's one-combination form (visibility, allocate) gives the problem's fast path bit for bit
    assert [combination_coverage(bits.pack_masks(mask), c, P) for c in combos] == problem.coverage(combos).tolist()


def test_pack_unpack_round_trip_and_single_coverage():
    rng = np.random.default_rng(3)
    mask = rng.random((5, 77)) < 0.4
    packed = bits.pack_masks(mask)
    assert packed.shape == (5, 10) and packed.dtype == np.uint8
    np.testing.assert_array_equal(bits.unpack_masks(packed, 77), mask)
    problem = ViewSelectionProblem(packed, 77, np.ones(5), 2)
    np.testing.assert_allclose(problem.single_coverage, mask.mean(axis=1))


def test_distance_is_the_mean_of_the_members():
    mask = np.eye(4, dtype=bool)
    problem = ViewSelectionProblem(bits.pack_masks(mask), 4, np.array([1.0, 2.0, 4.0, 8.0]), 3)
    np.testing.assert_allclose(problem.distance(np.array([[0, 1, 3], [2, 3, 1]])), [11 / 3, 14 / 3])
    F = problem.objectives(np.array([[0, 1]]))
    np.testing.assert_allclose(F, [[-0.5, 1.5]])


def test_extra_objective_hook_adds_a_column():
    mask = np.eye(3, dtype=bool)
    problem = ViewSelectionProblem(bits.pack_masks(mask), 3, np.ones(3), 2,
                                      extra_objective=lambda c: -c.sum(axis=1).astype(float), extra_name="neg_vis")
    assert problem.n_obj == 3 and problem.objective_names == ["-coverage", "distance", "neg_vis"]
    np.testing.assert_allclose(problem.objectives(np.array([[0, 2]]))[0], [-2 / 3, 1.0, -2.0])


def test_extra_objectives_are_columns_in_the_given_order():
    mask = np.eye(3, dtype=bool)
    var = np.array([0.5, 1.0, 4.0])
    extras = [("distance_variance", distance_variance_objective(var)), ("neg", lambda c: -c.sum(axis=1) * 1.0)]
    problem = ViewSelectionProblem(bits.pack_masks(mask), 3, np.ones(3), 2, extra_objectives=extras)
    assert problem.n_obj == 4 and problem.objective_names == ["-coverage", "distance", "distance_variance", "neg"]
    np.testing.assert_allclose(problem.objectives(np.array([[0, 2], [1, 2]])),
                               [[-2 / 3, 1.0, 2.25, -2.0], [-2 / 3, 1.0, 2.5, -3.0]])
    with pytest.raises(ValueError, match="not both"):
        ViewSelectionProblem(bits.pack_masks(mask), 3, np.ones(3), 2, extra_objective=extras[1][1],
                             extra_objectives=extras)
    with pytest.raises(ValueError, match="distinct"):
        ViewSelectionProblem(bits.pack_masks(mask), 3, np.ones(3), 2, extra_objectives=[extras[0], extras[0]])


# --------------------------------------------------------------------------- distance variance (§6)


def test_distance_variance_of_one_camera_by_hand():
    # the element's centroid at 1 m and at 3 m from the camera, then back at 1 m and at 3 m: mean 2, variance 1
    cam = np.zeros((1, 3))
    centroids = np.array([[1.0, 0, 0], [0, 3.0, 0], [0, 0, -1.0], [3.0, 0, 0]])
    np.testing.assert_allclose(object_state_distances(cam, centroids), [[1.0, 3.0, 1.0, 3.0]])
    assert object_distance(cam, centroids)[0] == pytest.approx(2.0)
    assert object_distance_variance(cam, centroids)[0] == pytest.approx(1.0)
    # a camera on the axis the element turns about keeps its distance: no spread at all
    ring = np.column_stack([np.cos(np.linspace(0, 3, 9)), np.sin(np.linspace(0, 3, 9)), np.zeros(9)])
    assert object_distance_variance(np.array([[0.0, 0.0, 2.0]]), ring)[0] == pytest.approx(0.0, abs=1e-12)


def test_distance_variance_objective_is_the_mean_of_the_members_variances():
    rng = np.random.default_rng(2)
    cams, centroids = rng.normal(0, 3, (9, 3)), rng.normal(0, 1, (25, 3))
    objective = distance_variance_objective(object_distance_variance(cams, centroids))
    combos = np.array(list(itertools.combinations(range(9), 3)))
    expected = []
    for combo in combos:  # per state, per camera, from the definition
        per_cam = []
        for n in combo:
            d = [math.dist(cams[n], c) for c in centroids]
            mean = sum(d) / len(d)
            per_cam.append(sum((x - mean) ** 2 for x in d) / len(d))
        expected.append(sum(per_cam) / len(per_cam))
    np.testing.assert_allclose(objective(combos), expected, rtol=1e-10)


def test_hv_reference_has_a_coordinate_per_extra_objective():
    assert pareto.hv_reference(0.97, 10.0) == [-0.97, 10.0]
    assert pareto.hv_reference(0.97, 10.0, visibility=True) == [-0.97, 10.0, 0.0]
    assert pareto.hv_reference(0.97, 10.0, extra=["distance_variance", "-avg_visibility"]) == [-0.97, 10.0, 100.0, 0.0]
    with pytest.raises(ValueError, match="no hypervolume reference"):
        pareto.hv_reference(0.97, 10.0, extra=["speed"])


# --------------------------------------------------------------------------- combinations and Pareto utilities


@pytest.mark.parametrize("M,n", [(1, 1), (5, 1), (5, 2), (6, 3), (7, 4), (4, 4), (3, 5)])
def test_iter_combinations_is_lexicographic_and_complete(M, n):
    got = [tuple(r) for block in solvers.iter_combinations(M, n, chunk=4) for r in block]
    assert got == list(itertools.combinations(range(M), n))
    assert solvers.count_combinations(M, n) == sum(math.comb(M, k) for k in range(1, min(n, M) + 1))


def _brute_non_dominated(F):
    n = len(F)
    return np.array([not any(np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in range(n)) for i in range(n)])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 60), st.sampled_from([2, 3, 4]), st.integers(0, 2**31 - 1))
def test_non_dominated_matches_brute_force(n, m, seed):
    rng = np.random.default_rng(seed)
    F = rng.integers(0, 6, (n, m)).astype(float)  # many ties on purpose
    np.testing.assert_array_equal(pareto.non_dominated(F), _brute_non_dominated(F))


@settings(max_examples=15, deadline=None)
@given(st.integers(100, 700), st.sampled_from([3, 4]), st.integers(2, 12), st.integers(0, 2**31 - 1))
def test_non_dominated_in_blocks_matches_brute_force(n, m, levels, seed):
    # many rows, so the sort runs block by block, the blocks growing with the front
    rng = np.random.default_rng(seed)
    F = rng.integers(0, levels, (n, m)).astype(float)
    S = F[np.lexsort(F.T[::-1])]
    expected = _brute_non_dominated(S)
    np.testing.assert_array_equal(pareto._nd_sorted_general(S, max_chunk=64, min_chunk=8), expected)
    np.testing.assert_array_equal(pareto._nd_sorted_general(S), expected)


def test_hypervolume_two_points_by_hand_and_against_pymoo():
    F = np.array([[-1.0, 3.0], [-0.98, 2.0], [-0.96, 1.0]])  # the last is not better than the reference in -C
    ref = np.array([-0.97, 10.0])
    # rectangles: (-0.98 - -1.0) * (10 - 3) + (-0.97 - -0.98) * (10 - 2)
    assert pareto.hypervolume(F, ref) == pytest.approx(0.02 * 7 + 0.01 * 8)
    from pymoo.indicators.hv import HV

    rng = np.random.default_rng(0)
    G = rng.random((30, 2))
    assert pareto.hypervolume(G, np.array([1.1, 1.1])) == pytest.approx(float(HV(ref_point=np.array([1.1, 1.1]))(G)))
    assert pareto.hypervolume(np.zeros((0, 2)), ref) == 0.0


# --------------------------------------------------------------------------- solvers


def _arc_masks(M, P, seed):
    """Cameras that each see one arc of a ring of points; distance grows with the arc's width (objectives conflict)."""
    rng = np.random.default_rng(seed)
    start = rng.integers(0, P, M)
    width = rng.integers(P // 4, P - P // 20, M)
    mask = ((np.arange(P)[None, :] - start[:, None]) % P) < width[:, None]
    dist = 1.0 + 3.0 * width / P + rng.uniform(0, 0.5, M)
    return mask, dist


def _brute_front(mask, dist, N, threshold):
    combos = [c for n in range(1, N + 1) for c in itertools.combinations(range(len(mask)), n)]
    F = np.array([[-mask[list(c)].any(axis=0).mean(), dist[list(c)].mean()] for c in combos])
    ok = -F[:, 0] >= threshold
    F, combos = F[ok], [c for c, k in zip(combos, ok) if k]
    nd = _brute_non_dominated(F)
    return {tuple(c) for c, k in zip(combos, nd) if k}, F[nd]


@pytest.mark.parametrize("N", [1, 2, 3])
def test_exact_is_the_true_front(N):
    mask, dist = _arc_masks(24, 240, seed=N)
    problem = ViewSelectionProblem(bits.pack_masks(mask), 240, dist, N)
    res = solvers.solve_exact(problem, 0.8, chunk=50)
    expected, _ = _brute_front(mask, dist, N, 0.8)
    assert {tuple(c) for c in res.combos} == expected
    assert not pareto.non_dominated(res.F).size or pareto.non_dominated(res.F).all()
    assert res.n_evaluations == solvers.count_combinations(24, N)
    cov = -res.F[:, 0]
    assert np.all(np.diff(cov) <= 0)  # coverage descending
    assert np.all(cov >= 0.8)


def test_nsga2_never_dominates_exact_and_is_seeded():
    mask, dist = _arc_masks(150, 600, seed=11)
    problem = ViewSelectionProblem(bits.pack_masks(mask), 600, dist, 2)
    ex = solvers.solve_exact(problem, 0.9)
    a = solvers.solve_nsga2(problem, 0.9, population=60, generations=25, seed=5)
    b = solvers.solve_nsga2(problem, 0.9, population=60, generations=25, seed=5)
    assert len(ex.combos) > 1 and len(a.combos) >= 1
    assert not pareto.dominates_any(a.F, ex.F).any()
    assert [c.tolist() for c in a.combos] == [c.tolist() for c in b.combos]
    for c in a.combos:
        assert len(set(c.tolist())) == len(c)
    ref = np.array([-0.9, 10.0])
    assert pareto.hypervolume(a.F, ref) <= pareto.hypervolume(ex.F, ref) + 1e-12


def _many_objective_problem(M, P, N, seed, n_extra):
    """Arc cameras with a distance variance from random cameras and element centroids, and -AvgVis from random
    visibility bits: 2 + n_extra objectives (n_extra 1: distance variance; 2: that and -AvgVis)."""
    rng = np.random.default_rng(seed)
    mask, dist = _arc_masks(M, P, seed)
    var = object_distance_variance(rng.normal(0, 3, (M, 3)), rng.normal(0, 1, (20, 3)))
    visible = rng.random((M, 6, 30)) < rng.uniform(0.05, 0.6, (M, 1, 1))
    extras = [("distance_variance", distance_variance_objective(var)),
              ("-avg_visibility", avg_visibility_objective(visible))][:n_extra]
    return mask, dist, var, visible, ViewSelectionProblem(bits.pack_masks(mask), P, dist, N, extra_objectives=extras)


@pytest.mark.parametrize("N", [2, 3])
def test_exact_with_the_distance_variance_is_the_true_three_objective_front(N):
    mask, dist, var, _, problem = _many_objective_problem(18, 160, N, seed=N + 20, n_extra=1)
    res = solvers.solve_exact(problem, 0.8, chunk=40)
    # brute force: every combination, its three objectives from the definitions, then non-dominated filtering
    combos = [c for n in range(1, N + 1) for c in itertools.combinations(range(18), n)]
    F = np.array([[-mask[list(c)].any(axis=0).mean(), dist[list(c)].mean(), var[list(c)].mean()] for c in combos])
    ok = -F[:, 0] >= 0.8
    F, combos = F[ok], [c for c, k in zip(combos, ok) if k]
    nd = _brute_non_dominated(F)
    assert {tuple(c) for c in res.combos} == {c for c, k in zip(combos, nd) if k}
    assert len(res.combos) > 3 and res.F.shape[1] == 3
    by_combo = {c: f for c, f in zip(combos, F)}
    for c, f in zip(res.combos, res.F):
        np.testing.assert_allclose(f, by_combo[tuple(c)], atol=1e-12)


@pytest.mark.parametrize("algorithm", ["nsga2", "nsga3"])
def test_nsga_with_four_objectives_is_seeded_and_never_dominates_exact(algorithm):
    _, _, _, _, problem = _many_objective_problem(120, 400, 2, seed=7, n_extra=2)
    assert problem.n_obj == 4
    ex = solvers.solve_exact(problem, 0.85)
    a = solvers.solve_nsga2(problem, 0.85, population=60, generations=20, seed=3, algorithm=algorithm)
    b = solvers.solve_nsga2(problem, 0.85, population=60, generations=20, seed=3, algorithm=algorithm)
    assert len(ex.combos) > 5 and len(a.combos) >= 1 and a.F.shape[1] == 4
    assert [c.tolist() for c in a.combos] == [c.tolist() for c in b.combos]
    np.testing.assert_array_equal(a.F, b.F)
    assert not pareto.dominates_any(a.F, ex.F).any()
    assert a.info["algorithm"] == algorithm and ("ref_dirs" in a.info) == (algorithm == "nsga3")
    ref = np.array(pareto.hv_reference(0.85, 10.0, extra=problem.objective_names[2:]))
    assert 0 < pareto.hypervolume(a.F, ref) <= pareto.hypervolume(ex.F, ref) + 1e-12
    if algorithm == "nsga3":
        # the Das-Dennis directions fit in the population: C(p + 3, 3) <= 60 < C(p + 4, 3)
        p = a.info["ref_dirs"]["n_partitions"]
        assert math.comb(p + 3, 3) == a.info["ref_dirs"]["n"] <= 60 < math.comb(p + 4, 3)


def test_nsga2_keeps_good_single_views_aside():
    # candidate 0 sees everything and is the closest: alone it dominates every pair, which a chromosome of
    # two distinct indices cannot express, so only the kept-aside single views bring it back
    P = 64
    mask = np.zeros((30, P), dtype=bool)
    mask[0] = True
    mask[1:, :10] = True
    dist = np.r_[0.5, np.full(29, 1.0)]
    problem = ViewSelectionProblem(bits.pack_masks(mask), P, dist, 2)
    res = solvers.solve_nsga2(problem, 0.97, population=20, generations=5, seed=1)
    assert [c.tolist() for c in res.combos] == [[0]]
    assert [c.tolist() for c in solvers.solve_exact(problem, 0.97).combos] == [[0]]


def test_no_solution_above_threshold_reports_the_best():
    mask = np.zeros((4, 16), dtype=bool)
    mask[0, :6] = True
    mask[1, 6:10] = True
    mask[2, :3] = True
    problem = ViewSelectionProblem(bits.pack_masks(mask), 16, np.array([1.0, 2.0, 3.0, 4.0]), 2)
    res = solvers.solve_exact(problem, 0.97)
    assert res.combos == []
    assert res.best_combo.tolist() == [0, 1] and -res.best_F[0] == pytest.approx(10 / 16)
