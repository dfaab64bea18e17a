"""The drone's 3D flight grid, distance field and paths (src/viewsel/navigation/grid3d.py), on hand-made grids."""

import heapq
import itertools
import math

import numpy as np
import pytest

from viewsel.navigation import grid3d as n3
from viewsel.geometry import ogm

VS = 0.05
CELL = 0.2
RADIUS = 0.3
BAND = (0.5, 1.8)


def _grid(size=(4.0, 4.0, 2.0)) -> ogm.Grid:
    """An empty grid of VS voxels over [0, size], origin at 0."""
    return ogm.Grid(np.zeros(tuple(int(round(s / VS)) for s in size), dtype=bool), np.zeros(3), VS)


def _wall_grid(gap: bool) -> ogm.Grid:
    """A 4 x 4 x 2 m box with a full-height wall at x in [1.95, 2.05], optionally with a gap at y in [1.6, 2.4]."""
    g = _grid()
    g.occupied[39:41, :, :] = True  # voxels 39, 40 span x in [1.95, 2.05)
    if gap:
        g.occupied[39:41, 32:48, :] = False  # voxels 32 .. 47 span y in [1.6, 2.4)
    return g


def _samples(path: np.ndarray, step: float = 0.01) -> np.ndarray:
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(int(math.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(out)


def _dist_to_boxes(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n,) distance from each point (n, 3) to the nearest of the axis-aligned boxes lo, hi (B, 3)."""
    d = np.maximum(np.maximum(lo[None] - points[:, None], points[:, None] - hi[None]), 0.0)
    return np.linalg.norm(d, axis=2).min(axis=1)


# --------------------------------------------------------------------------- the grid


def test_default_cell_and_extent():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND)
    assert fg.cell == pytest.approx(0.2) and fg.shape == (20, 20, 10)
    # a voxel size that does not divide 0.2: the next multiple, and the grid rounded up to whole cells
    g = ogm.Grid(np.zeros((30, 31, 10), dtype=bool), np.array([1.0, -2.0, 0.5]), 0.07)
    fg = n3.build_flight_grid(g, 0.0, RADIUS, (-5.0, 5.0))
    assert fg.cell == pytest.approx(0.21) and fg.shape == (10, 11, 4)
    assert np.allclose(fg.origin, g.origin)
    assert n3.build_flight_grid(ogm.Grid(np.zeros((4, 4, 4), bool), np.zeros(3), 0.3), 0.0, 0.1,
                                (-1.0, 5.0)).cell == pytest.approx(0.3)


def test_cell_conversions_and_snap():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    ijk = fg.world_to_cell(np.array([[0.0, 0.19, 1.0], [-0.01, 3.99, 1.99]]))
    assert ijk.tolist() == [[0, 0, 5], [-1, 19, 9]]
    assert fg.inside(ijk).tolist() == [True, False]
    assert np.allclose(fg.cell_center(np.array([[0, 1, 2]])), [[0.1, 0.3, 0.5]])
    assert fg.is_free(np.array([[2.0, 2.0, 1.0], [2.0, 2.0, 0.3], [5.0, 2.0, 1.0]])).tolist() == [True, False, False]
    # a free point snaps to its own cell's centre; a blocked one to the nearest free centre within the radius
    assert np.allclose(fg.snap([2.01, 2.02, 1.03], 0.0), [2.1, 2.1, 1.1])
    assert np.allclose(fg.snap([2.1, 2.1, 0.5], 0.25), [2.1, 2.1, 0.7])
    assert fg.snap([2.1, 2.1, 0.5], 0.15) is None


def test_inflation_keeps_the_radius_from_occupied_voxels():
    g = _grid((4.0, 4.0, 4.0))
    g.occupied[41:43, 41:43, 41:43] = True  # a 0.1 m cube centred on the centre (2.1, 2.1, 2.1) of cell (10, 10, 10)
    fg = n3.build_flight_grid(g, 0.0, RADIUS, (-1.0, 10.0), cell=CELL)
    assert np.argwhere(fg.blocked_raw).tolist() == [[10, 10, 10]]
    centres = fg.cell_center(np.argwhere(np.ones(fg.shape, dtype=bool))).reshape(fg.shape + (3,))
    occ = g.occupied_centers()
    d = np.linalg.norm(centres[..., None, :] - occ, axis=-1).min(axis=-1)
    assert (d < RADIUS).sum() > 1 and not fg.free[d < RADIUS].any()
    assert fg.free[d > RADIUS + CELL].all()
    # hand-known cells: a face, edge and corner neighbour, and two cells away
    assert not fg.free[11, 10, 10] and not fg.free[11, 11, 10]  # centres 0.2, 0.283 m from the cell's
    assert fg.free[11, 11, 11] and fg.free[12, 10, 10]  # 0.346, 0.4 m
    assert fg.free.sum() == fg.free.size - 1 - 6 - 12
    # a centre exactly radius from a blocked cell's is not free (the distance must exceed the radius)
    fg = n3.build_flight_grid(g, 0.0, 2 * CELL, (-1.0, 10.0), cell=CELL)
    assert not fg.free[12, 10, 10] and fg.free[12, 11, 10]  # 0.4, 0.447 m


def test_partial_last_cells_are_blocked_by_their_voxels():
    g = ogm.Grid(np.zeros((81, 8, 8), dtype=bool), np.zeros(3), VS)  # 4.05 m along x: 20 whole cells and a part
    g.occupied[80, 3, 3] = True
    fg = n3.build_flight_grid(g, 0.0, 0.1, (-1.0, 10.0), cell=CELL)
    assert fg.shape == (21, 2, 2)
    assert np.argwhere(fg.blocked_raw).tolist() == [[20, 0, 0]]


def test_the_height_band():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    z = fg.origin[2] + (np.arange(fg.shape[2]) + 0.5) * CELL  # 0.1, 0.3, ..., 1.9
    out = (z < BAND[0] - 1e-9) | (z > BAND[1] + 1e-9)
    assert np.flatnonzero(out).tolist() == [0, 1, 9]
    assert fg.blocked_raw[:, :, out].all() and not fg.blocked_raw[:, :, ~out].any()
    assert not fg.free[:, :, out].any()
    # the band's limits are inflated by the radius: free centres at z in [0.7, 1.5] only, every column
    assert np.flatnonzero(fg.free.any(axis=(0, 1))).tolist() == [3, 4, 5, 6, 7]
    assert fg.free[:, :, 3:8].all()
    # a floor higher up moves the band with it
    fg2 = n3.build_flight_grid(_grid(), 0.4, RADIUS, BAND, cell=CELL)
    assert np.flatnonzero(fg2.free.any(axis=(0, 1))).tolist() == [5, 6, 7, 8, 9]


def test_a_goal_above_the_band_snaps_only_within_the_snap_radius():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    field = n3.distance_field(fg, (0.9, 0.9, 1.1))
    goal = np.array([2.1, 2.1, 1.9])  # the highest free centre below it is (2.1, 2.1, 1.5), 0.4 m away
    assert fg.snap(goal, 0.3) is None
    assert n3.field_cost(fg, field, goal[None], 0.3)[0] == np.inf
    assert n3.path_to(fg, field, goal, 0.3) is None
    assert np.allclose(fg.snap(goal, 0.5), [2.1, 2.1, 1.5])
    cost = n3.field_cost(fg, field, goal[None], 0.5)[0]
    assert cost == pytest.approx(field.dist[10, 10, 7] + 0.4)
    path = n3.path_to(fg, field, goal, 0.5)
    assert np.allclose(path[-1], goal) and np.allclose(path[-2], [2.1, 2.1, 1.5])
    assert n3.polyline_length(path) <= cost + 1e-9


def test_a_construction_robot_box_blocks_cells():
    c = np.array([[2.0, 2.0, 1.1]])
    a = math.radians(45.0)
    R = np.array([[[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]])
    e = np.array([[2.0, 0.4, 3.0]])
    fg0 = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL, boxes=(c, R, e))
    u, v = R[0][:, 0], R[0][:, 1]  # the box's long and short horizontal axes
    on_axis = c + 0.9 * u  # inside the box, near its end
    beside = c + 0.5 * v  # 0.3 m beyond its side: outside it even grown by half a cell
    ijk = fg.world_to_cell(np.vstack([c, on_axis, beside]))
    assert fg.blocked_raw[tuple(ijk.T)].tolist() == [True, True, False]
    assert not fg0.blocked_raw[tuple(ijk.T)].any()
    # exactly the in-band cells whose centre lies in the box grown by half a cell
    centres = fg.cell_center(np.argwhere(np.ones(fg.shape, dtype=bool))).reshape(fg.shape + (3,))
    local = (centres - c[0]) @ R[0]
    in_box = np.all(np.abs(local) <= e[0] / 2 + CELL / 2 + 1e-9, axis=-1)
    assert in_box.sum() > 50
    assert np.array_equal(fg.blocked_raw, fg0.blocked_raw | in_box)
    assert not fg.free[in_box].any() and fg0.free[in_box & fg0.free].any()
    # the drone flies around it
    field = n3.distance_field(fg, (1.0, 3.0, 1.1))
    goal = np.array([3.0, 1.0, 1.1])
    path = n3.path_to(fg, field, goal, 0.3)
    assert path is not None and n3.polyline_length(path) > np.linalg.norm(goal - [1.0, 3.0, 1.1]) + 0.1
    assert all(n3.segment_free3d(fg, p, q) for p, q in zip(path[:-1], path[1:]))
    assert n3.field_cost(fg, field, c, 0.1)[0] == np.inf


# --------------------------------------------------------------------------- the distance field and paths


def test_empty_box_distances_are_close_to_euclidean():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    start, goal = np.array([0.8, 0.8, 1.0]), np.array([3.2, 3.2, 1.2])
    field = n3.distance_field(fg, start)
    assert field.start_cell.tolist() == [4, 4, 5]
    straight = np.linalg.norm(goal - start)
    cost = n3.field_cost(fg, field, goal[None], 0.5)[0]
    assert straight - 1e-9 <= cost <= 1.08 * straight
    s0 = fg.cell_center(field.start_cell[None])[0]
    assert np.linalg.norm(s0 - start) + cost >= straight - 1e-9
    # over the whole (convex) free slab: never below the straight line between centres, and at most the
    # 26-neighbourhood's worst ratio above it (12.8 %, towards (1, 0.414, 0.318); 8.2 % within a plane)
    free = np.argwhere(fg.free)
    d = field.dist[tuple(free.T)]
    e = np.linalg.norm(fg.cell_center(free) - s0, axis=1)
    assert np.all(d >= e - 1e-9) and np.all(d <= 1.129 * e + 1e-9)
    flat = free[:, 2] == field.start_cell[2]
    assert np.all(d[flat] <= 1.083 * e[flat] + 1e-9) and np.any(d[flat] > 1.08 * e[flat])
    assert field.dist[~fg.free].tolist() == [np.inf] * int((~fg.free).sum())
    # the smoothed path is the straight line; the raw one runs start -> its centre -> ... -> goal
    path = n3.path_to(fg, field, goal, 0.5)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert n3.polyline_length(path) <= 1.01 * straight
    raw = n3.path_to(fg, field, goal, 0.5, smooth=False)
    assert np.allclose(raw[0], start) and np.allclose(raw[1], s0) and np.allclose(raw[-1], goal)
    assert n3.polyline_length(raw) == pytest.approx(np.linalg.norm(s0 - start) + cost)


def test_path_through_the_gap_of_a_wall():
    g = _wall_grid(gap=True)
    fg = n3.build_flight_grid(g, 0.0, RADIUS, BAND, cell=CELL)
    start, goal = np.array([1.0, 0.5, 1.1]), np.array([3.0, 0.5, 1.1])
    field = n3.distance_field(fg, start)
    path = n3.path_to(fg, field, goal, 0.3)
    assert path is not None and np.allclose(path[0], start) and np.allclose(path[-1], goal)
    # where it crosses the wall's plane x = 2 it is in the gap
    s = _samples(path)
    k = int(np.flatnonzero(np.diff(np.sign(s[:, 0] - 2.0)) != 0)[0])
    assert 1.6 <= s[k, 1] <= 2.4 and 1.6 <= s[k + 1, 1] <= 2.4
    assert s[np.abs(s[:, 0] - 2.0) <= 0.05 + 1e-9, 1].min() >= 1.6
    # longer than the straight line: at least via the gap's lower edge plus the radius
    length = n3.polyline_length(path)
    via = np.array([2.0, 1.6 + RADIUS, 1.1])
    assert length >= np.linalg.norm(via - start) + np.linalg.norm(goal - via) - 1e-6 > 2.0 + 1.0
    assert n3.field_cost(fg, field, goal[None], 0.3)[0] >= length - 1e-9
    assert all(n3.segment_free3d(fg, p, q) for p, q in zip(path[:-1], path[1:]))
    # every sample keeps the radius from the wall's voxels (as boxes)
    wall = np.argwhere(g.occupied)
    d = _dist_to_boxes(s, wall * VS, (wall + 1) * VS)
    assert d.min() >= RADIUS - 1e-6
    raw = n3.path_to(fg, field, goal, 0.3, smooth=False)
    assert all(n3.segment_free3d(fg, p, q) for p, q in zip(raw[:-1], raw[1:]))
    assert n3.polyline_length(raw) >= length - 1e-9


def test_a_wall_without_a_gap_is_unreachable():
    fg = n3.build_flight_grid(_wall_grid(gap=False), 0.0, RADIUS, BAND, cell=CELL)
    field = n3.distance_field(fg, (1.0, 0.5, 1.1))
    goal = np.array([3.0, 0.5, 1.1])
    assert fg.is_free(goal[None])[0]
    assert n3.field_cost(fg, field, goal[None], 0.3)[0] == np.inf
    assert n3.path_to(fg, field, goal, 0.3) is None
    assert np.isfinite(field.dist[:8]).any() and not np.isfinite(field.dist[12:]).any()


def test_a_start_that_cannot_be_snapped_gives_no_field():
    fg = n3.build_flight_grid(_grid(), 0.0, RADIUS, BAND, cell=CELL)
    field = n3.distance_field(fg, (2.0, 2.0, 0.1), snap_radius=0.3)  # the nearest free centre is 0.6 m above
    assert field.start_cell is None and np.isinf(field.dist).all()
    assert n3.path_to(fg, field, (2.0, 2.0, 1.0), 0.3) is None
    assert n3.field_cost(fg, field, np.array([[2.0, 2.0, 1.0]]), 0.3)[0] == np.inf
    assert n3.distance_field(fg, (2.05, 2.05, 0.1), snap_radius=0.7).start_cell.tolist() == [10, 10, 3]
    # on a corner of four columns: the tie goes to the lowest index
    assert n3.distance_field(fg, (2.0, 2.0, 0.1), snap_radius=0.7).start_cell.tolist() == [9, 9, 3]


def test_field_cost_is_the_field_at_free_centres_and_inf_where_unreachable():
    fg = n3.build_flight_grid(_wall_grid(gap=False), 0.0, RADIUS, BAND, cell=CELL)
    field = n3.distance_field(fg, (1.0, 0.5, 1.1))
    free = np.argwhere(fg.free)
    cost = n3.field_cost(fg, field, fg.cell_center(free), 0.3)
    assert np.array_equal(cost, field.dist[tuple(free.T)])
    assert np.isfinite(cost).any() and np.isinf(cost).any()  # the near side and the far side of the wall
    # off the centre: plus the straight distance to it
    p = np.array([[0.52, 0.47, 1.13]])
    c = fg.cell_center(fg.world_to_cell(p))
    assert n3.field_cost(fg, field, p, 0.3)[0] == pytest.approx(field.dist[2, 2, 5] + np.linalg.norm(p - c))
    assert n3.field_cost(fg, field, np.array([[9.0, 9.0, 9.0]]), 0.3)[0] == np.inf


def test_diagonal_moves_never_cut_blocked_corners():
    def fg_of(free):
        return n3.FlightGrid(free=free, blocked_raw=~free, origin=np.zeros(3), cell=CELL)

    free = np.ones((3, 3, 1), dtype=bool)
    free[1, 0, 0] = False
    field = n3.distance_field(fg_of(free), (0.1, 0.1, 0.1), snap_radius=0.0)
    assert field.dist[1, 1, 0] == pytest.approx(2 * CELL)  # not sqrt(2) cells past the blocked corner
    assert field.dist[0, 1, 0] == pytest.approx(CELL) and field.dist[1, 2, 0] == pytest.approx((1 + math.sqrt(2)) * CELL)
    free = np.ones((2, 2, 2), dtype=bool)
    field = n3.distance_field(fg_of(free), (0.1, 0.1, 0.1), snap_radius=0.0)
    assert field.dist[1, 1, 1] == pytest.approx(math.sqrt(3) * CELL)
    free[1, 0, 0] = False
    field = n3.distance_field(fg_of(free), (0.1, 0.1, 0.1), snap_radius=0.0)
    assert field.dist[1, 1, 1] == pytest.approx((1 + math.sqrt(2)) * CELL)


def _reference_dist(free: np.ndarray, start: tuple, cell: float) -> np.ndarray:
    """Dijkstra cell by cell: 26 neighbours, a move allowed when the whole unit cube it spans is free."""
    dist = np.full(free.shape, np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    shape = np.array(free.shape)
    while heap:
        d, a = heapq.heappop(heap)
        if d > dist[a]:
            continue
        for o in itertools.product((-1, 0, 1), repeat=3):
            if o == (0, 0, 0):
                continue
            b = tuple(np.add(a, o))
            if np.any(np.array(b) < 0) or np.any(np.array(b) >= shape):
                continue
            cube = [tuple(np.add(a, np.multiply(o, m))) for m in itertools.product((0, 1), repeat=3)]
            if not all(free[c] for c in cube):
                continue
            nd = d + cell * math.sqrt(sum(map(abs, o)))
            if nd < dist[b] - 1e-12:
                dist[b] = nd
                heapq.heappush(heap, (nd, b))
    return dist


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_graph_matches_a_cell_by_cell_dijkstra(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((6, 5, 4)) > 0.3
    free[0, 0, 0] = True
    fg = n3.FlightGrid(free=free, blocked_raw=~free, origin=np.array([1.0, -1.0, 0.5]), cell=CELL)
    field = n3.distance_field(fg, fg.cell_center(np.zeros((1, 3), int))[0], snap_radius=0.0)
    ref = _reference_dist(free, (0, 0, 0), CELL)
    assert np.allclose(np.where(np.isinf(ref), -1, ref), np.where(np.isinf(field.dist), -1, field.dist))
    # and the raw path to every reachable cell has the field's length and free segments
    for ijk in np.argwhere(np.isfinite(ref))[::5]:
        goal = fg.cell_center(ijk[None])[0]
        raw = n3.path_to(fg, field, goal, 0.0, smooth=False)
        assert n3.polyline_length(raw) == pytest.approx(ref[tuple(ijk)])
        assert all(n3.segment_free3d(fg, p, q) for p, q in zip(raw[:-1], raw[1:]))


def test_segment_free3d():
    free = np.ones((4, 4, 4), dtype=bool)
    free[1, 2, 1] = False
    fg = n3.FlightGrid(free=free, blocked_raw=~free, origin=np.zeros(3), cell=1.0)
    assert not n3.segment_free3d(fg, [0.5, 2.5, 1.5], [3.5, 2.5, 1.5])  # straight through the blocked cell
    assert n3.segment_free3d(fg, [0.5, 1.5, 1.5], [3.5, 1.5, 1.5])  # one row over
    assert not n3.segment_free3d(fg, [0.5, 3.5, 2.5], [2.5, 1.5, 0.5])  # diagonally through its centre
    assert not n3.segment_free3d(fg, [1.9, 2.1, 0.5], [1.9, 2.1, 3.5])  # vertically through its corner
    assert n3.segment_free3d(fg, [1.5, 3.5, 1.5], [2.5, 2.5, 1.5])  # only touches its edge x = 2, y = 3
    assert n3.segment_free3d(fg, [0.5, 0.5, 0.5], [3.5, 3.5, 3.0])  # passes it by
    assert not n3.segment_free3d(fg, [0.5, 0.5, 0.5], [4.5, 0.5, 0.5])  # leaves the grid
    assert n3.segment_free3d(fg, [0.5, 0.5, 0.5], [0.5, 0.5, 0.5])


def test_polyline_length():
    assert n3.polyline_length(np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 2.0]])) == pytest.approx(7.0)
    assert n3.polyline_length(np.zeros((1, 3))) == 0.0
