"""Tests for `allocate`: the 2D grid, shortest paths, the Hungarian assignment, fall-back and robot hand-over."""

import itertools
import math

import numpy as np
import pytest

from viewsel.navigation import fleet, grid2d
from viewsel.geometry import ogm
from viewsel.io.files import read_json, write_json, write_npz
from viewsel.config.load import config_from_dict
from viewsel.io.errors import ViewselError
from viewsel.geometry.ogm import empty_grid, save_grid
from synthetic import run_stage

VS = 0.05


def _cfg(tmp_path, fleet=None, **allocate_kw):
    d = {"bim": "scene.yaml", "allocate": {"picture": False, **allocate_kw}}
    if fleet is not None:
        d["robots"] = {"supervising": {"fleet": fleet}}
    return config_from_dict(d, base_dir=tmp_path)


def _grid(walls=()):
    """A grid over [-4, 4] x [-4, 4] x [-0.1, 1.0] with the floor's top (z = 0) and vertical walls.

    walls : ((x0, y0), (x1, y1)) axis-aligned boxes, 0 to 1 m high.
    """
    g = empty_grid(np.array([-4.0, -4.0, -0.1]), np.array([4.0, 4.0, 1.0]), VS)
    xs = np.arange(-4.0, 4.0, VS / 2)
    fx, fy = np.meshgrid(xs, xs, indexing="ij")
    g.mark_points(np.column_stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)]))
    for (x0, y0), (x1, y1) in walls:
        wx, wy, wz = np.meshgrid(np.arange(x0, x1 + 1e-9, VS / 2), np.arange(y0, y1 + 1e-9, VS / 2),
                                 np.arange(0.0, 1.0, VS / 2), indexing="ij")
        g.mark_points(np.column_stack([wx.ravel(), wy.ravel(), wz.ravel()]))
    return g


def _camera(x, y, yaw=0.0, candidate=0):
    c2w = np.eye(4)
    c2w[:3, 3] = (x, y, 0.4)
    return {"cam2world": c2w.tolist(), "base": [x, y, yaw], "arm": [0.0, 0.0, 0.0, 0.0], "candidate": candidate,
            "d_envelope": 2.0}


def _run_dir(tmp_path, floor=((-3.5, -3.5), (3.5, -3.5), (3.5, 3.5), (-3.5, 3.5))):
    run = tmp_path / "run"
    write_json(run / "bim" / "scene.json", "scene",
               {"source": {}, "objects": [], "floor_polygons": [{"exterior": [list(p) for p in floor], "holes": []}]})
    return run


def _op(run, name, cameras, walls=(), ranking=None, pareto_cameras=None):
    """An op folder with op.json, env_ogm.npz and selection.json (and pareto/candidates/poses for fall-backs)."""
    op = run / "ops" / name
    kind = name.split("_")[1]
    write_json(op / "op.json", "op", {"kind": kind, "target": "T1", "material": "M1", "order": 1, "K": 2, "L": 1})
    save_grid(op / "env_ogm.npz", _grid(walls))
    sel = {"cameras": cameras, "metrics": {"coverage": 1.0, "distance": 2.0}, "solution": 0,
           "ranking": ranking if ranking is not None else [0]}
    write_json(op / "selection.json", "selection", sel)
    if pareto_cameras is not None:
        # one candidate per camera of every solution, in order; solution j uses its own candidates
        flat = [c for sol in pareto_cameras for c in sol]
        sols, k = [], 0
        for sol in pareto_cameras:
            sols.append({"candidates": list(range(k, k + len(sol))), "coverage": 0.99, "distance": 2.5})
            k += len(sol)
        write_json(op / "pareto.json", "pareto", {"method": "exact", "solutions": sols})
        write_npz(op / "poses.npz", "poses", cam2world=np.array([c["cam2world"] for c in flat]),
                  base=np.array([c["base"] for c in flat]), arm=np.array([c["arm"] for c in flat]),
                  n_drawn=np.int64(len(flat)), joint_names=np.array(["j1", "j2", "j3", "j4"]),
                  floor_z=np.float64(0.0))
        write_npz(op / "candidates.npz", "candidates", pose_index=np.arange(len(flat)),
                  cam2world=np.array([c["cam2world"] for c in flat]), coverage_mask=np.zeros((len(flat), 2), np.uint8),
                  coverage=np.ones(len(flat)), d_envelope=np.full(len(flat), 2.5),
                  funnel_names=np.array(["sampled"]), funnel_counts=np.array([len(flat)]))
    return op


def _segment_cells_free(nav, path):
    """Every point along every segment of the path lies in a free cell."""
    pts = np.asarray(path)
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.linalg.norm(b - a) / (nav.cell / 10)), 2)
        t = np.linspace(0, 1, n)[:, None]
        if not nav.is_free(a + t * (b - a)).all():
            return False
    return True


# --------------------------------------------------------------------------- assignment


def test_hungarian_3x3_known_optimum():
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])
    pairs = grid2d.assign(cost)
    assert pairs == [(0, 1), (1, 0), (2, 2)]
    best = min(sum(cost[r, c] for r, c in enumerate(p)) for p in itertools.permutations(range(3)))
    assert sum(cost[r, c] for r, c in pairs) == best == 5.0


def test_hungarian_forbidden_pairs_and_infeasible():
    cost = np.array([[1.0, np.inf], [np.inf, 7.0], [2.0, 3.0]])
    assert grid2d.assign(cost) == [(0, 0), (2, 1)]
    assert grid2d.assign(np.array([[1.0, 2.0], [np.inf, np.inf]])) is None


# --------------------------------------------------------------------------- grid and paths


def test_floor_voxels_do_not_block_but_walls_do():
    g = _grid(walls=[((-0.05, -1.0), (0.05, 1.0))])
    nav = grid2d.build_nav_grid(g, None, 0.0, (0.02, 0.65), 0.21)
    assert nav.is_free(np.array([[-2.0, 0.0], [2.0, 2.5]])).all()
    assert not nav.is_free(np.array([[0.0, 0.0], [0.2, 0.0]])).any()  # the wall and its inflation
    assert nav.is_free(np.array([[0.4, 0.0]])).all()


def test_path_around_a_wall_is_longer_and_never_crosses_a_blocked_cell():
    g = _grid(walls=[((-0.05, -2.0), (0.05, 2.0))])
    nav = grid2d.build_nav_grid(g, None, 0.0, (0.02, 0.65), 0.21)
    start, goal = np.array([[-1.5, 0.0]]), np.array([[1.5, 0.0]])
    table = grid2d.shortest_paths(nav, start, goal, connectivity=8)
    path, length = table.paths[0][0], table.cost[0, 0]
    assert np.allclose(path[0], start[0]) and np.allclose(path[-1], goal[0])
    # the detour goes past a wall end (y = ±2 plus inflation): at least the straight lines via that point
    via = np.array([0.0, 2.0 + 0.21])
    assert length > 3.0
    assert length >= np.linalg.norm(via - start[0]) + np.linalg.norm(goal[0] - via) - 1e-9
    assert math.isclose(length, grid2d.polyline_length(path))
    assert _segment_cells_free(nav, path)
    # simplified to its turning points: no three consecutive collinear points
    for a, b, c in zip(path[:-2], path[1:-1], path[2:]):
        u, v = b - a, c - b
        assert abs(u[0] * v[1] - u[1] * v[0]) > 1e-12


def test_four_connected_path_is_longer_than_eight_connected():
    nav = grid2d.build_nav_grid(_grid(), None, 0.0, (0.02, 0.65), 0.21)
    s, g = np.array([[-2.0, -2.0]]), np.array([[2.0, 1.0]])
    d8 = grid2d.shortest_paths(nav, s, g, connectivity=8).cost[0, 0]
    d4 = grid2d.shortest_paths(nav, s, g, connectivity=4).cost[0, 0]
    # Manhattan length 7 plus the two short connectors from the points to their cells' centres
    assert d4 == pytest.approx(7.0 + 2 * VS / math.sqrt(2), abs=1e-9)
    assert 5.0 - 1e-9 <= d8 < d4


def test_segment_free_is_exact_at_cell_boundaries():
    nav = grid2d.build_nav_grid(_grid(), None, 0.0, (0.02, 0.65), 0.21)
    nav.free[:] = True
    blocked = nav.world_to_cell(np.array([[0.01, 0.01]]))[0]
    nav.free[blocked[0], blocked[1]] = False
    lo = nav.cell_center(blocked[None])[0] - VS / 2  # the blocked cell's min corner
    assert not grid2d.segment_free(nav, lo + [-1.0, VS / 2], lo + [1.0, VS / 2])  # straight through it
    assert not grid2d.segment_free(nav, lo + [-1.0, -0.999 * VS], lo + [VS * 0.01, VS * 0.001])  # clips its corner
    assert grid2d.segment_free(nav, lo + [-1.0, -1e-6], lo + [1.0, -1e-6])  # runs just below it
    assert grid2d.segment_free(nav, lo - [1.0, 1.0], lo)  # ends on its corner
    assert grid2d.segment_free(nav, lo + [VS * 1.5, 0.0], lo + [VS * 1.5, 0.0])  # a point
    assert not grid2d.segment_free(nav, np.array([0.0, 0.0]) + 100, np.array([1.0, 1.0]) + 100)  # off the grid


def test_smoothed_paths_are_shorter_straight_in_the_open_and_stay_free():
    nav = grid2d.build_nav_grid(_grid(), None, 0.0, (0.02, 0.65), 0.21)
    s, g = np.array([[-2.0, -2.0]]), np.array([[2.0, 1.0]])
    table = grid2d.shortest_paths(nav, s, g, smooth=True)
    assert len(table.paths[0][0]) == 2 and table.cost[0, 0] == pytest.approx(5.0)  # open floor: one straight line
    nav = grid2d.build_nav_grid(_grid(walls=[((-0.05, -2.0), (0.05, 2.0))]), None, 0.0, (0.02, 0.65), 0.21)
    start, goal = np.array([[-1.5, 0.3]]), np.array([[1.5, -0.2]])
    grid_path = grid2d.shortest_paths(nav, start, goal)
    pulled = grid2d.shortest_paths(nav, start, goal, smooth=True)
    path, length = pulled.paths[0][0], pulled.cost[0, 0]
    assert np.allclose(path[0], start[0]) and np.allclose(path[-1], goal[0])
    assert _segment_cells_free(nav, path) and math.isclose(length, grid2d.polyline_length(path))
    via = np.array([0.0, 2.0 + 0.21])  # still round the wall's end, and no longer than the grid path
    assert np.linalg.norm(via - start[0]) + np.linalg.norm(goal[0] - via) - 1e-9 <= length < grid_path.cost[0, 0]
    assert len(path) < len(grid_path.paths[0][0])  # fewer turns than the staircase


def test_cells_outside_the_floor_are_blocked(tmp_path):
    import shapely

    floor = shapely.Polygon([(-3, -3), (3, -3), (3, 3), (-3, 3)], [[(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    nav = grid2d.build_nav_grid(_grid(), floor, 0.0, (0.02, 0.65), 0.21)
    assert not nav.is_free(np.array([[0.0, 0.0], [3.5, 0.0], [-2.9, 0.0]])).any()
    assert nav.is_free(np.array([[2.0, 0.0], [-2.0, -2.0]])).all()
    table = grid2d.shortest_paths(nav, np.array([[-2.0, 0.0]]), np.array([[2.0, 0.0]]))
    assert table.cost[0, 0] > 4.0 and _segment_cells_free(nav, table.paths[0][0])


def test_construction_robot_box_blocks_the_grid():
    boxes = grid2d.box_footprints(np.array([[0.0, 0.0, 0.3]]), np.eye(3)[None], np.array([[1.0, 0.6, 0.6]]),
                                    0.02, 0.65)
    assert len(boxes) == 1 and boxes[0].area == pytest.approx(0.6, rel=1e-6)
    high = grid2d.box_footprints(np.array([[0.0, 0.0, 1.5]]), np.eye(3)[None], np.array([[1.0, 0.6, 0.6]]),
                                   0.02, 0.65)
    assert high == []
    nav = grid2d.build_nav_grid(_grid(), None, 0.0, (0.02, 0.65), 0.21, boxes)
    assert not nav.is_free(np.array([[0.0, 0.0], [0.6, 0.0]])).any()
    assert nav.is_free(np.array([[0.0, 0.8]])).all()


# --------------------------------------------------------------------------- the stage


def test_run_writes_assignment_and_manifest(tmp_path):
    run = _run_dir(tmp_path)
    op = _op(run, "01_pick_T1", [_camera(2.0, -2.0, 0.5), _camera(-2.0, 2.0, -1.0)],
             walls=[((-0.05, -1.0), (0.05, 1.0))])
    cfg = _cfg(tmp_path, fleet=[{"id": "a", "start": [-2.0, 1.5]}, {"id": "b", "start": [2.0, -1.5], "yaw_deg": 90}])
    msg = run_stage("allocate", op, cfg)
    out = read_json(op / "assignment.json", "assignment")
    cams = {e["robot"]: e["camera"] for e in out["assignments"]}
    assert cams == {"a": 1, "b": 0}  # each goes to the viewpoint next to it
    assert out["total_cost"] == pytest.approx(sum(e["path_length"] for e in out["assignments"]))
    e = out["assignments"][1]
    assert e["start"] == [2.0, -1.5] and e["goal"] == [2.0, -2.0, 0.5] and e["path"][-1] == [2.0, -2.0]
    assert out["fallback_from"] is None and out["solution"] == 0
    assert (op / "allocate.manifest.json").exists()
    m = read_json(op / "allocate.manifest.json", "manifest")
    assert m["stage"] == "allocate" and "wall_s" in m
    assert "a -> viewpoint 1" in msg


def test_picture_is_written(tmp_path):
    run = _run_dir(tmp_path)
    op = _op(run, "01_pick_T1", [_camera(2.0, -2.0)])
    cfg = config_from_dict({"bim": "scene.yaml"}, base_dir=tmp_path)
    run_stage("allocate", op, cfg)
    assert (op / "allocation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_more_robots_than_viewpoints_the_nearest_goes(tmp_path):
    run = _run_dir(tmp_path)
    op = _op(run, "01_pick_T1", [_camera(2.5, 2.5)])
    fleet = [{"id": "far", "start": [-3.0, -3.0]}, {"id": "near", "start": [1.5, 2.0]},
             {"id": "mid", "start": [0.0, 0.0]}]
    run_stage("allocate", op, _cfg(tmp_path, fleet=fleet))
    out = read_json(op / "assignment.json", "assignment")
    by = {e["robot"]: e for e in out["assignments"]}
    assert by["near"]["camera"] == 0
    for rid in ("far", "mid"):
        assert by[rid]["camera"] is None and by[rid]["path_length"] == 0.0
        assert by[rid]["goal"][:2] == by[rid]["start"]
    assert out["total_cost"] == pytest.approx(by["near"]["path_length"])


def test_more_viewpoints_than_robots_is_rejected(tmp_path):
    run = _run_dir(tmp_path)
    op = _op(run, "01_pick_T1", [_camera(1.0, 1.0), _camera(2.0, 2.0), _camera(-2.0, 2.0)])
    with pytest.raises(ViewselError, match="3 viewpoints but only 2 supervising robots"):
        run_stage("allocate", op, _cfg(tmp_path))


# a closed ring of walls around (2.5, 2.5): a viewpoint inside cannot be reached
RING = [((1.8, 1.8), (3.2, 1.85)), ((1.8, 3.15), (3.2, 3.2)), ((1.8, 1.8), (1.85, 3.2)), ((3.15, 1.8), (3.2, 3.2))]


def test_unreachable_viewpoint_falls_back_to_next_solution(tmp_path):
    run = _run_dir(tmp_path)
    sol0 = [_camera(-2.0, -2.0, candidate=0), _camera(2.5, 2.5, candidate=1)]
    sol1 = [_camera(-2.0, -2.5, candidate=2), _camera(1.0, -2.0, 0.3, candidate=3)]
    op = _op(run, "01_pick_T1", sol0, walls=RING, ranking=[0, 1], pareto_cameras=[sol0, sol1])
    msg = run_stage("allocate", op, _cfg(tmp_path, fallback_to_next_solution=True))
    out = read_json(op / "assignment.json", "assignment")
    assert out["fallback_from"] == 0 and out["solution"] == 1
    assert "viewpoint 1 at base (2.50, 2.50)" in out["fallback_reason"]
    assert [v["candidate"] for v in out["viewpoints"]] == [2, 3]
    goals = sorted(tuple(e["goal"]) for e in out["assignments"])
    assert goals == sorted([(-2.0, -2.5, 0.0), (1.0, -2.0, 0.3)])
    assert "Fell back from Pareto solution 0 to solution 1" in msg
    manifest = read_json(op / "allocate.manifest.json", "manifest")
    assert any(e["path"] == "pareto.json" for e in manifest["inputs"])


def test_unreachable_viewpoint_is_an_error_without_fallback(tmp_path):
    run = _run_dir(tmp_path)
    sol0 = [_camera(-2.0, -2.0), _camera(2.5, 2.5)]
    op = _op(run, "01_pick_T1", sol0, walls=RING, ranking=[0, 1], pareto_cameras=[sol0, [_camera(1, 1)]])
    with pytest.raises(ViewselError, match=r"viewpoint 1 at base \(2\.50, 2\.50\) cannot be reached"):
        run_stage("allocate", op, _cfg(tmp_path, fallback_to_next_solution=False))
    assert not (op / "assignment.json").exists()


def test_unreachable_everywhere_is_an_error_even_with_fallback(tmp_path):
    run = _run_dir(tmp_path)
    op = _op(run, "01_pick_T1", [_camera(2.5, 2.5)], walls=RING, ranking=[0])
    with pytest.raises(ViewselError, match="viewpoint 0 at base"):
        run_stage("allocate", op, _cfg(tmp_path, fallback_to_next_solution=True))


def test_robots_carry_their_positions_from_op_to_op(tmp_path):
    run = _run_dir(tmp_path)
    op1 = _op(run, "01_pick_T1", [_camera(1.0, -1.0, 0.7)])
    op2 = _op(run, "02_place_T1", [_camera(-1.0, 2.0), _camera(2.0, 2.0)])
    fleet = [{"id": "a", "start": [0.0, -2.0], "yaw_deg": 45}, {"id": "b", "start": [-2.0, 2.5]}]
    cfg = _cfg(tmp_path, fleet=fleet)
    with pytest.raises(ViewselError, match="01_pick_T1"):
        run_stage("allocate", op2, cfg)  # the previous op has no assignment yet
    run_stage("allocate", op1, cfg)
    first = {e["robot"]: e for e in read_json(op1 / "assignment.json", "assignment")["assignments"]}
    assert first["a"]["camera"] == 0 and first["b"]["camera"] is None
    run_stage("allocate", op2, cfg)
    second = {e["robot"]: e for e in read_json(op2 / "assignment.json", "assignment")["assignments"]}
    assert second["a"]["start"] == [1.0, -1.0]  # where op 1 put it
    assert second["b"]["start"] == [-2.0, 2.5]  # it stayed
    assert (op2 / "allocate.manifest.json").exists()
    m = read_json(op2 / "allocate.manifest.json", "manifest")
    assert any(e["path"].endswith("01_pick_T1/assignment.json") for e in m["inputs"])


def test_robot_in_an_inflated_cell_snaps_to_a_free_one(tmp_path):
    nav = grid2d.build_nav_grid(_grid(walls=[((-0.05, -1.0), (0.05, 1.0))]), None, 0.0, (0.02, 0.65), 0.21)
    start = np.array([[0.15, 0.0]])  # inside the inflation, 0.1 m from the wall
    assert not nav.is_free(start).any()
    table = grid2d.shortest_paths(nav, start, np.array([[2.0, 0.0]]), snap_radius=0.3)
    assert table.start_ok[0] and np.isfinite(table.cost[0, 0])
    assert _segment_cells_free(nav, table.paths[0][0][1:])
    none = grid2d.shortest_paths(nav, start, np.array([[2.0, 0.0]]), snap_radius=0.05)
    assert not none.start_ok[0] and np.isinf(none.cost[0, 0])


def test_floor_height_comes_from_the_floor_mesh_and_shifts_the_band(tmp_path):
    from viewsel.io.files import write_ply
    from viewsel.bim.scene import load_scene

    run = tmp_path / "run"
    v = np.array([[x, y, z] for x in (-3.0, 3.0) for y in (-3.0, 3.0) for z in (-0.2, 0.3)])
    write_ply(run / "bim" / "meshes" / "slab.ply", v, np.array([[0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]))
    write_json(run / "bim" / "scene.json", "scene", {
        "source": {}, "floor_polygons": [{"exterior": [[-3, -3], [3, -3], [3, 3], [-3, 3]], "holes": []}],
        "objects": [{"name": "slab", "layer": "as_built", "type": "", "role": "floor", "mesh": "meshes/slab.ply",
                     "object2world": np.eye(4).tolist()}]})
    floor, floor_z = fleet.floor_of_scene(load_scene(run))
    assert floor_z == pytest.approx(0.3) and floor.area == pytest.approx(36.0)
    # something 0.55 m above a floor at 0.3 blocks; with the floor taken at 0 it would be above the band
    g = _grid()
    g.mark_points(np.array([[1.0, 1.0, 0.85]]))
    assert not grid2d.build_nav_grid(g, floor, floor_z, (0.02, 0.65), 0.21).is_free(np.array([[1.0, 1.0]]))[0]
    assert grid2d.build_nav_grid(g, floor, 0.0, (0.02, 0.65), 0.21).is_free(np.array([[1.0, 1.0]]))[0]
    assert ogm.band_layers(g, floor_z, (0.02, 0.65)).start == ogm.band_layers(g, 0.0, (0.32, 0.95)).start
