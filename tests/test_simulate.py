"""simulate: the renderer agrees with viewsel's OpenCV camera model; rendered visibility follows Eq. 6; with
all_solutions every Pareto solution's rendered AvgVis is compared with its grid estimate."""

import io
import shutil
from collections import Counter

import numpy as np
import pytest

from viewsel.geometry import transforms
from viewsel.io import media
from viewsel.simulation import compare, render, scene as sim_scene
from viewsel.config.load import config_from_dict
from viewsel.robots.pybullet_render import Intrinsics, add_visual_mesh, render_view, set_color
from viewsel.robots.pybullet_world import World
from synthetic import run_stage

# OpenCV camera at (1, 2, 0.5) looking along world +x (camera x = world -y, camera y = world -z).
CAM = transforms.make_transform(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [1.0, 2.0, 0.5])
K = Intrinsics(640, 360, 318.0, 300.0, 300.0, 170.0)


def _box(world, name, extent, pose):
    import trimesh

    m = trimesh.creation.box(extents=extent)
    return add_visual_mesh(world, name, m.vertices, m.faces, pose, (1, 0, 0, 1))


def _cfg(**camera):
    return config_from_dict({"bim": "x.yaml", "camera": camera})


@pytest.mark.parametrize("p_cam", [(0.6, -0.3, 4.0), (0.0, 0.5, 3.0), (-0.5, -0.6, 2.0)])
def test_render_projects_like_the_pinhole_model(p_cam):
    p_cam = np.array(p_cam)
    with World() as w:
        body = _box(w, "ball", np.full(3, 0.08), transforms.make_transform(None, transforms.transform_points(CAM, p_cam)))
        set_color(w, body, (1, 0, 0, 1))
        r = render_view(w, CAM, K, 0.28, 10.0)
    v, u = np.nonzero(r.body == body)
    assert len(u) > 10
    assert abs(u.mean() - (K.fx * p_cam[0] / p_cam[2] + K.cx)) < 0.6
    assert abs(v.mean() - (K.fy * p_cam[1] / p_cam[2] + K.cy)) < 0.6
    assert r.depth[v, u].min() == pytest.approx(p_cam[2] - 0.04, abs=0.01)
    px = r.rgb[v, u].astype(int)
    assert np.all(px[:, 0] > px[:, 1] + 60), "the red body is drawn red (shaded by the light)"
    assert np.isinf(r.depth[r.body < 0]).all()


def test_backprojected_depth_lands_on_the_surface():
    with World() as w:
        _box(w, "wall", np.array([0.1, 4.0, 3.0]), transforms.make_transform(None, [4.05, 2.0, 0.5]))
        r = render_view(w, CAM, K, 0.28, 10.0)
    pts, _ = render.backproject(r.depth, r.rgb, CAM, K, far=10.0)
    assert len(pts) > 0.5 * K.width * K.height
    assert np.allclose(pts[:, 0], 4.0, atol=0.01), "every return lies on the wall's front face at x = 4"


def test_rendered_visibility_wall_hides_open_view_sees():
    cfg = _cfg(fov_h_deg=90.0, fov_v_deg=60.0)
    elem_pose = transforms.make_transform(transforms.frame_from_normal([-1, 0, 0]), [4.0, 2.0, 0.5])
    rng = np.random.default_rng(0)
    local = np.column_stack([rng.uniform(-0.5, 0.5, 300), np.full(300, -0.02), rng.uniform(-0.5, 0.5, 300)])
    pts = transforms.transform_points(elem_pose, local)
    for wall, expect in ((False, 0.95), (True, 0.0)):
        with World() as w:
            elem = _box(w, "element", np.array([1.1, 0.04, 1.1]), elem_pose)
            if wall:
                _box(w, "wall", np.array([0.05, 3.0, 3.0]), transforms.make_transform(None, [2.5, 2.0, 0.5]))
            r = render_view(w, CAM, K, 0.28, 10.0)
        vis = render.render_visibility(pts, CAM, r.depth, r.body, elem, K, cfg)
        assert (vis.mean() >= expect) if not wall else (vis.mean() == 0.0)


def test_rendered_states_always_end_on_the_last_and_respect_the_cap():
    assert render.rendered_states(23, 5, 40).tolist() == [0, 5, 10, 15, 20, 22]
    s = render.rendered_states(1000, 1, 40)
    assert len(s) == 40 and s[0] == 0 and s[-1] == 999 and np.all(np.diff(s) > 0)


@pytest.mark.parametrize("camera, size", [({}, (640, 359)), ({"sensor": "depth"}, (427, 249)),
                                          ({"sensor": "depth", "fov_h_deg": 90.0, "fov_v_deg": 59.0, "width": 1000},
                                           (333, 188))])
def test_intrinsics_have_square_pixels_and_span_the_frustum(camera, size):
    cfg = _cfg(**camera)
    K2 = render.intrinsics_for(cfg)
    assert (K2.width, K2.height) == size
    assert K2.fx == K2.fy and (K2.cx, K2.cy) == (K2.width / 2, K2.height / 2)
    assert 2 * np.arctan(K2.width / 2 / K2.fx) == pytest.approx(cfg.camera.fov_h)
    # the frustum's four corners (at any depth) project to the image's corners: exactly across, within half a
    # pixel (the height's rounding) down
    tx, ty = np.tan(cfg.camera.fov_h / 2), np.tan(cfg.camera.fov_v / 2)
    for sx, sy in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
        u, v = K2.fx * sx * tx + K2.cx, K2.fy * sy * ty + K2.cy
        assert u == pytest.approx((sx + 1) / 2 * K2.width, abs=1e-9)
        assert abs(v - (sy + 1) / 2 * K2.height) <= 0.5


def test_rendered_image_corners_see_the_frustum_corners():
    """Small balls just inside the frustum's four corners show in the four corners of the rendered image."""
    cfg = _cfg()
    K2 = render.intrinsics_for(cfg)
    tx, ty = np.tan(cfg.camera.fov_h / 2), np.tan(cfg.camera.fov_v / 2)
    with World() as w:
        balls = {}
        for sx, sy in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
            p_cam = 3.0 * np.array([0.97 * sx * tx, 0.95 * sy * ty, 1.0])
            balls[(sx, sy)] = _box(w, f"ball{sx}{sy}", np.full(3, 0.06),
                                   transforms.make_transform(None, transforms.transform_points(CAM, p_cam)))
        r = render_view(w, CAM, K2, 0.28, 10.0)
    for (sx, sy), body in balls.items():
        v, u = np.nonzero(r.body == body)
        assert len(u) > 4
        corner_u, corner_v = (sx + 1) / 2 * K2.width, (sy + 1) / 2 * K2.height
        # the ball's centre lies 3 % of the half-width across and 5 % of the half-height down from the corner
        assert abs(u.mean() - (corner_u - sx * 0.03 * K2.width / 2)) < 1.0
        assert abs(v.mean() - (corner_v - sy * 0.05 * K2.fy * ty)) < 1.0


def test_projection_matrix_is_pybullets_fov_matrix_but_for_the_row_flip():
    """For square pixels the render's projection is PyBullet's computeProjectionMatrixFOV (vertical FOV, aspect)
    except P[1, 2] = 2 / H, the one-row offset of the tiny renderer's flip, without which a point on the optical
    axis would render one row above the principal point."""
    import pybullet

    from viewsel.robots.pybullet_render import _projection_matrix

    K2 = render.intrinsics_for(_cfg())
    fov_v = np.degrees(2 * np.arctan(K2.height / 2 / K2.fy))
    fov = np.array(pybullet.computeProjectionMatrixFOV(fov_v, K2.width / K2.height, 0.28, 10.0)).reshape(4, 4).T
    own = np.array(_projection_matrix(K2, 0.28, 10.0)).reshape(4, 4).T
    diff = np.argwhere(~np.isclose(own, fov, rtol=1e-6, atol=1e-9))
    assert diff.tolist() == [[1, 2]] and own[1, 2] == pytest.approx(2 / K2.height)
    with World() as w:
        body = _box(w, "ball", np.full(3, 0.05), transforms.make_transform(None, transforms.transform_points(CAM, [0, 0, 3])))
        r = render_view(w, CAM, K2, 0.28, 10.0)
    v, u = np.nonzero(r.body == body)
    assert abs(u.mean() - K2.cx) < 0.1 and abs(v.mean() - K2.cy) < 0.1


def test_render_view_without_rgb_and_links_gives_the_same_depth_and_bodies():
    with World() as w:
        body = _box(w, "wall", np.array([0.1, 2.0, 1.0]), transforms.make_transform(None, [4.05, 2.0, 0.5]))
        full = render_view(w, CAM, K, 0.28, 10.0)
        lean = render_view(w, CAM, K, 0.28, 10.0, rgb=False, link=False)
    assert lean.rgb is None and lean.link is None and full.rgb.shape == (K.height, K.width, 3)
    assert np.array_equal(full.depth, lean.depth) and np.array_equal(full.body, lean.body)
    assert set(np.unique(lean.body).tolist()) == {-1, body} and (full.link[full.body == body] == -1).all()


def test_closed_parts_out_of_the_near_plane_render_single_sided_with_the_same_images():
    """render_faces gives a closed part beyond every camera's near-plane region once, wound outward (whichever
    way its mesh winds), an open surface or a part the near plane cuts in both windings; the images are the
    same as with every face in both windings."""
    import trimesh

    from viewsel.robots.pybullet_render import near_clip_box, render_faces

    box = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    plane_v = np.array([[0.0, -1, -1], [0, 1, -1], [0, 1, 1], [0, -1, 1]])
    plane_f = np.array([[0, 1, 2], [0, 2, 3]])
    clip = near_clip_box(CAM, K, 0.28)[None]
    # the near-plane region: around the camera at (1, 2, 0.5), reaching 0.28 m along world +x
    assert clip[0, 0, 0] < 1.0 < 1.28 < clip[0, 1, 0]
    far_pose = transforms.make_transform(None, [4.0, 2.3, 0.6])
    V, F = render_faces(box.vertices, box.faces[:, ::-1], far_pose, clip)  # wound inward: turned outward
    assert len(F) == 12 and trimesh.Trimesh(V, F).volume > 0
    assert len(render_faces(plane_v, plane_f, far_pose, clip)[1]) == 4  # open: both windings
    cut_pose = transforms.make_transform(None, [1.35, 2.0, 0.5])  # its near face 0.05 m from the camera
    assert len(render_faces(box.vertices, box.faces, cut_pose, clip)[1]) == 24
    assert len(render_faces(box.vertices, box.faces, far_pose, None)[1]) == 24

    images = []
    for boxes in (None, clip):
        with World() as w:
            add_visual_mesh(w, "far", box.vertices, box.faces[:, ::-1], far_pose, (0.8, 0.3, 0.2, 1), clip_boxes=boxes)
            add_visual_mesh(w, "plane", plane_v, plane_f, transforms.make_transform(None, [5.0, 1.5, 0.5]),
                            (0.3, 0.8, 0.2, 1), clip_boxes=boxes)
            r1 = render_view(w, CAM, K, 0.28, 10.0)
            cut = add_visual_mesh(w, "cut", box.vertices, box.faces, cut_pose, (0.2, 0.3, 0.8, 1), clip_boxes=boxes)
            r2 = render_view(w, CAM, K, 0.28, 10.0)
        images.append((r1, r2))
    (a1, a2), (b1, b2) = images
    assert (a1.body >= 0).sum() > 1000
    for a, b in ((a1, b1), (a2, b2)):
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.body, b.body) and np.array_equal(a.rgb, b.rgb)
    # the box the near plane cuts still hides what is behind it: its inside fills the view, at most 0.65 m away
    assert (b2.body == cut).all() and b2.depth.max() <= 0.651


def test_png_writer_round_trips_rgb_and_16_bit_depth():
    from PIL import Image

    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    depth = np.full((37, 53), np.inf)
    depth[5:30, 10:50] = rng.uniform(0.28, 10.0, (25, 40))
    for data, expect, mode in ((media.png(rgb), rgb, "RGB"),
                               (media.depth_png(depth), np.where(np.isfinite(depth), depth * 1000, 0).astype(np.uint16), "I;16")):
        img = Image.open(io.BytesIO(data))
        assert img.mode == mode and np.array_equal(np.asarray(img), expect)


# --------------------------------------------------------------------------- every Pareto solution rendered


def test_spearman_against_hand_made_rankings():
    # ranks 3 1 2 against 2 1 3: d = 1 0 -1, rho = 1 - 6 * 2 / (3 * 8)
    assert compare.spearman([0.5, 0.3, 0.4], [0.6, 0.2, 0.7]) == pytest.approx(0.5)
    # a tie: ranks 2.5 2.5 1 against 3 2 1, Pearson of the ranks: 1.5 / sqrt(1.5 * 2)
    assert compare.spearman([0.5, 0.5, 0.1], [0.9, 0.3, 0.1]) == pytest.approx(1.5 / np.sqrt(3.0))
    assert compare.spearman([0.1, 0.2, 0.3, 0.4], [0.4, 0.3, 0.2, 0.1]) == pytest.approx(-1.0)
    assert compare.spearman([0.4], [0.7]) is None  # one solution: no ranking to compare
    assert compare.spearman([0.4, 0.4], [0.1, 0.7]) is None  # the grid cannot tell them apart


def test_front_cameras_reuse_only_the_assigned_solution():
    def cam(c):
        return {"candidate": c, "cam2world": transforms.make_transform(None, [float(c), 0.0, 1.0]).tolist(),
                "base": [float(c), 0.0, 0.0], "arm": [0.0] * 4}

    combos = [[5, 9], [7, 5], [9, 11], [7]]
    front = compare.front_cameras(combos, [[cam(c) for c in combo] for combo in combos], [cam(5), cam(7)])
    # [7, 5] is the assigned pair (in another order): the assigned columns; every other solution its own,
    # camera 5 and 9 again where they stand beside other robots
    assert front.columns == [[2, 3], [1, 0], [4, 5], [6]]
    assert [[c["candidate"] for c in g] for g in front.groups] == [[5, 9], [9, 11], [7]]
    assert [T[0, 3] for T in front.extra] == [5.0, 9.0, 9.0, 11.0, 7.0]
    # a camera at another pose than the assigned one of the same candidate is not the assigned solution
    moved = cam(5)
    moved["cam2world"] = transforms.make_transform(None, [5.0, 1.0, 1.0]).tolist()
    front = compare.front_cameras([[5, 7]], [[moved, cam(7)]], [cam(5), cam(7)])
    assert front.columns == [[2, 3]]


def test_compare_solutions_by_hand():
    # 2 rendered states, 4 points, columns: 0 assigned (sees points 0, 1), 1 extra (point 2), 2 extra (all at s 1)
    vis = np.zeros((2, 4, 3), dtype=bool)
    vis[:, [0, 1], 0] = True
    vis[:, 2, 1] = True
    vis[1, :, 2] = True
    front = compare.FrontCameras([[4], [4, 6], [8]], [[0], [0, 1], [2]], [])
    grid = np.array([[0.9, 0.5, 0.5], [0.2, 0.6, 0.6], [0.3, 0.4, 0.0]])  # (J, K) over K = 3 states
    out = compare.compare_solutions(front, vis, grid, np.array([0, 2]), ranking=[0, 2, 1], chosen=0)
    assert [r["rendered_avg"] for r in out["rows"]] == [0.5, 0.75, 0.5]
    assert [r["grid_avg"] for r in out["rows"]] == [0.7, 0.4, 0.15]
    assert [r["grid_avg_all_states"] for r in out["rows"]] == pytest.approx([1.9 / 3, 1.4 / 3, 0.7 / 3], abs=1e-6)
    assert out["spearman_rho_all_states"] == pytest.approx(out["spearman_rho"])  # the same order here
    assert [r["difference"] for r in out["rows"]] == [-0.2, 0.35, 0.35]
    assert out["spearman_rho"] == pytest.approx(compare.spearman([0.7, 0.4, 0.15], [0.5, 0.75, 0.5]))
    assert (out["grid_choice"], out["render_best"], out["gap"]) == (0, 1, 0.25)
    assert out["grid_choice_rendered_avg"] == 0.5 and out["render_best_rendered_avg"] == 0.75
    # a tie for the best goes to the solution ranked first: here the chosen one
    vis[:, 2, 1] = False
    out = compare.compare_solutions(front, vis, grid, np.array([0, 2]), ranking=[0, 2, 1], chosen=0)
    assert (out["render_best"], out["gap"]) == (0, 0.0)


@pytest.fixture(scope="module")
def all_solutions_run(small_run, tmp_path_factory):
    """A copy of the small run, simulated again with ``simulate.all_solutions``, counting the render calls."""
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config
    from viewsel.robots import pybullet_render

    run_dir = tmp_path_factory.mktemp("all_solutions") / "run"
    shutil.copytree(small_run.run_dir, run_dir)
    cfg = load_config(small_run.run_dir / "run_config.yaml")
    # one render process, so every render call is counted here
    cfg = cfg.model_copy(update={"simulate": cfg.simulate.model_copy(update={"all_solutions": True, "workers": 1})})
    calls: dict[str, list] = {}
    real = pybullet_render.render_view
    mp = pytest.MonkeyPatch()
    current = [""]

    def counting(world, cam2world, K, near, far, rgb=True, link=True):
        # the camera, whether it renders colour, and where the supervising robots stand (x, y, sorted)
        bases = sorted(tuple(np.round(world.body_pose(world.body(n))[:2, 3], 6))
                       for n in world.names if n.startswith("supervisor_"))
        calls[current[0]].append((tuple(np.round(np.asarray(cam2world), 9).reshape(-1)), rgb, bases))
        return real(world, cam2world, K, near, far, rgb=rgb, link=link)

    mp.setattr(pybullet_render, "render_view", counting)
    try:
        for op in op_dirs(run_dir):
            current[0] = op.name
            calls[op.name] = []
            run_stage("simulate", op, cfg)
    finally:
        mp.undo()
    return run_dir, cfg, calls


def _sim_files(sim_dir) -> dict:
    return {str(p.relative_to(sim_dir)): p.read_bytes() for p in sorted(sim_dir.rglob("*")) if p.is_file()}


def test_render_workers_write_the_same_files_as_one_process(small_run, tmp_path, monkeypatch):
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config

    run_dir = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run_dir)
    cfg = load_config(small_run.run_dir / "run_config.yaml")
    place = [op for op in op_dirs(run_dir) if "place" in op.name][0]
    got = {}
    for workers in (1, 2):
        c = cfg.model_copy(update={"simulate": cfg.simulate.model_copy(update={"workers": workers, "max_frames": 3})})
        run_stage("simulate", place, c)
        got[workers] = _sim_files(place / "sim")
    assert render.render_workers(c, 3) == min(2, len(__import__("os").sched_getaffinity(0)))
    assert len([f for f in got[1] if f.startswith("frames/")]) >= 6
    assert got[1] == got[2]
    # a worker that dies without a word leaves its states to the parent: the same files again
    import os

    monkeypatch.setattr(render, "render_child", lambda *a: os._exit(3))
    run_stage("simulate", place, c)
    assert _sim_files(place / "sim") == got[1]


def test_default_simulation_json_has_no_solutions_key(small_run):
    from viewsel.run.folders import op_dirs
    from viewsel.io.files import read_json

    for op in op_dirs(small_run.run_dir):
        assert "solutions" not in read_json(op / "sim" / "simulation.json", "simulation")


def test_all_solutions_renders_each_solution_with_its_robots_at_its_viewpoints(all_solutions_run):
    from viewsel.io.files import read_json
    from viewsel.records.op import Op
    from viewsel.records.arrays import camera_entries

    run_dir, cfg, calls = all_solutions_run
    pick, place = sorted(calls)
    for name in (pick, place):
        op = Op(run_dir / "ops" / name)
        sim = read_json(op.dir / "sim" / "simulation.json", "simulation")
        S, assigned = len(sim["states"]), [tuple(np.round(np.asarray(c["cam2world"]), 9).reshape(-1))
                                           for c in op.assignment.viewpoints]
        if name == pick:  # a pick holds no element: only its own cameras, and no comparison
            assert "solutions" not in sim and len(calls[name]) == S * len(assigned)
            continue
        combos = op.pareto.combos
        entries = [camera_entries(op.candidates, op.poses, combo) for combo in combos]
        others = [e for e in entries if sorted(c["candidate"] for c in e) !=
                  sorted(v["candidate"] for v in op.assignment.viewpoints)]
        assert len(others) == len(combos) - 1 >= 1
        # every render of another solution's camera saw the robots standing at that solution's viewpoints
        expected = Counter(assigned)
        for e in others:
            for c in e:
                expected[tuple(np.round(np.asarray(c["cam2world"]), 9).reshape(-1))] += 1
        count = Counter(pose for pose, _, _ in calls[name])
        assert count == Counter({k: v * S for k, v in expected.items()})
        stands_of = {}
        for e in others:
            bases = sorted(tuple(np.round(c["base"][:2], 6)) for c in e)
            for c in e:
                stands_of.setdefault(tuple(np.round(np.asarray(c["cam2world"]), 9).reshape(-1)), []).append(bases)
        assigned_bases = sorted(tuple(np.round(v["base"][:2], 6)) for v in op.assignment.viewpoints)
        for pose, rgb, bases in calls[name]:
            if rgb:  # the assigned cameras, with the frames: the robots at the assigned viewpoints
                assert pose in assigned and bases == assigned_bases
            else:
                assert bases in stands_of[pose]
        assert sim["solutions"]["n_cameras"] == sum(expected.values())
        frames = sorted(p.name for p in (op.dir / "sim" / "frames").iterdir())
        assert len(frames) == 2 * S * len(assigned) and len(list((op.dir / "sim").glob("*.gif"))) == len(assigned)


def test_all_solutions_gives_one_row_per_pareto_solution(all_solutions_run):
    from scipy.stats import spearmanr

    from viewsel.io.files import read_json
    from viewsel.records.op import Op

    run_dir, cfg, calls = all_solutions_run
    op = Op(run_dir / "ops" / sorted(calls)[1])
    sim = read_json(op.dir / "sim" / "simulation.json", "simulation")
    sol, states = sim["solutions"], np.array(sim["states"])
    assert [r["solution"] for r in sol["rows"]] == list(range(len(op.pareto.combos)))
    assert [r["candidates"] for r in sol["rows"]] == op.pareto.combos
    g = op.visibility.solution_vis_per_state[:, states].mean(axis=1)
    assert [r["grid_avg"] for r in sol["rows"]] == pytest.approx(g, abs=1e-6)
    assert [r["grid_avg_all_states"] for r in sol["rows"]] == pytest.approx(op.visibility.solution_avg_visibility,
                                                                            abs=1e-6)
    for r in sol["rows"]:
        assert r["difference"] == pytest.approx(r["rendered_avg"] - r["grid_avg"], abs=2e-6)
    # the assigned solution's row is the assigned cameras' rendered and grid visibility
    mine = sol["rows"][sim["solution"]]
    assert mine["rendered_avg"] == pytest.approx(sim["visibility"]["rendered_avg"], abs=1e-6)
    assert mine["grid_avg"] == pytest.approx(sim["visibility"]["grid_avg_at_rendered_states"], abs=1e-6)
    grid, rendered = [r["grid_avg"] for r in sol["rows"]], [r["rendered_avg"] for r in sol["rows"]]
    if len(grid) < 2 or len(set(grid)) < 2 or len(set(rendered)) < 2:
        assert sol["spearman_rho"] is None
    else:
        assert sol["spearman_rho"] == pytest.approx(spearmanr(grid, rendered).statistic, abs=1e-6)
    assert sol["grid_choice"] == op.selection["solution"]
    assert sol["render_best_rendered_avg"] == max(rendered)
    assert sol["gap"] == pytest.approx(max(rendered) - rendered[sol["grid_choice"]], abs=1e-6)
    inputs = {e["path"] for e in read_json(op.dir / "simulate.manifest.json", "manifest")["inputs"]}
    assert {"pareto.json", "candidates.npz", "poses.npz", "selection.json", "visibility.npz"} <= inputs


def test_all_solutions_refuses_a_visibility_npz_of_another_front(all_solutions_run, tmp_path):
    from viewsel.io.files import read_json, write_json
    from viewsel.io.errors import ViewselError

    run_dir, cfg, calls = all_solutions_run
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    op = copy / "ops" / sorted(calls)[1]
    pareto = read_json(op / "pareto.json", "pareto")
    pareto["solutions"].append(pareto["solutions"][0])  # a front visibility.npz was not made from
    write_json(op / "pareto.json", "pareto", pareto)
    with pytest.raises(ViewselError, match="re-run `viewsel visibility"):
        run_stage("simulate", op, cfg)


def test_summary_shows_the_comparison_where_all_solutions_ran(all_solutions_run):
    from viewsel.stages import summarize
    from viewsel.io.files import read_json

    run_dir, cfg, calls = all_solutions_run
    data = summarize.build_summary(run_dir, cfg)
    pick, place = data["ops"]
    sim = read_json(run_dir / "ops" / place["op"] / "sim" / "simulation.json", "simulation")
    sol, vis = sim["solutions"], sim["visibility"]
    assert place["grid_avg_visibility_at_rendered_states"] == vis["grid_avg_at_rendered_states"]
    assert place["rendered_visibility_abs_difference"] == pytest.approx(
        abs(vis["rendered_avg"] - vis["grid_avg_at_rendered_states"]), abs=1e-6)
    assert place["solutions_spearman_rho"] == sol["spearman_rho"] and place["render_best_gap"] == sol["gap"]
    assert place["chosen_is_render_best"] == (sol["gap"] <= summarize.CHOSEN_TOLERANCE)
    assert pick["solutions_spearman_rho"] is None and pick["chosen_is_render_best"] is None
    header, rows = summarize.simulation_rows(data)
    assert header[-2:] == ["Spearman rho (solutions)", "chosen = render's best"] and len(rows) == 1
    assert rows[0][:5] == [place["op"], f"{place['avg_visibility']:.2f}", f"{vis['rendered_avg']:.2f}",
                           f"{vis['grid_avg_at_rendered_states']:.2f}",
                           f"{place['rendered_visibility_abs_difference']:.2f}"]
    assert rows[0][6] == "yes" if sol["gap"] == 0 else rows[0][6].startswith(("within 0.02 (best: solution", "no ("))
    assert "`simulate.all_solutions` ran" in summarize.markdown(data)


def test_the_site_before_an_op_follows_the_earlier_ops_op_json(tmp_path):
    """A pick takes its material off the rack, a place installs it at its target; simulate reads the ops' records
    from the op folders ahead of its own, plan follows the same records as it plans them."""
    from types import SimpleNamespace

    from viewsel.io.files import write_json
    from viewsel.planning.site import op_records, site_before, site_during

    objs = {n: SimpleNamespace(name=n) for n in ("M1", "M2", "T1", "T2")}
    scene = SimpleNamespace(materials=[objs["M1"], objs["M2"]], by_name=objs.__getitem__)
    ops = [("pick", "T1", "M2"), ("place", "T1", "M2"), ("pick", "T2", "M1"), ("place", "T2", "M1")]

    def names(site):
        return [m.name for m in site.remaining], [(t.name, m.name) for t, m in site.installed]

    assert names(site_before(scene, ops, 0)) == (["M1", "M2"], [])
    assert names(site_before(scene, ops, 1)) == (["M1"], [])
    assert names(site_before(scene, ops, 2)) == (["M1"], [("T1", "M2")])
    assert names(site_before(scene, ops, 4)) == ([], [("T1", "M2"), ("T2", "M1")])
    for k, (kind, target, material) in enumerate(ops):
        op_dir = tmp_path / "ops" / f"{k + 1:02d}_{kind}_{target}"
        op_dir.mkdir(parents=True)
        write_json(op_dir / "op.json", "op", {"kind": kind, "target": target, "material": material, "K": 2, "L": 1})
    assert op_records(tmp_path) == ops
    assert op_records(tmp_path, before="03_pick_T2") == ops[:2]
    assert names(site_during(scene, tmp_path, "03_pick_T2")) == names(site_before(scene, ops, 2))


def test_supervising_robots_stand_on_the_floor_at_its_height():
    from viewsel.robots import load_supervising_robot
    from viewsel.robots.pybullet_world import World

    cfg = _cfg()
    with World() as world:
        handle = world.add_robot(load_supervising_robot(cfg), sim_scene.on_floor(1.0, 2.0, 0.5, 0.3), name="sr")
        assert np.allclose(handle.base2world[:3, 3], [1.0, 2.0, 0.3])
        arm = np.zeros(handle.model.n_joints)
        sim_scene.stand_robots([handle], [{"base": [-1.0, 0.5, 0.0], "arm": arm.tolist()}], floor_z=0.75)
        assert np.allclose(world.body_pose(world.body("sr"))[:3, 3], [-1.0, 0.5, 0.75])


def test_simulate_is_stale_after_a_key_it_reads_changes_and_only_then(small_run):
    # simulate judges the rendered views with visibility.epsilon: a run with another epsilon is not up to date
    from viewsel.run.provenance import manifest_is_fresh
    from viewsel.run.folders import op_dirs
    from viewsel.io.files import read_json
    from viewsel.config.load import load_config

    cfg = load_config(small_run.run_dir / "run_config.yaml")
    op = op_dirs(small_run.run_dir)[-1]
    manifest = op / "simulate.manifest.json"
    assert read_json(manifest, "manifest")["reads"]["visibility.epsilon"] == cfg.visibility.epsilon
    assert manifest_is_fresh(manifest, cfg.section("simulate"), cfg=cfg)

    def changed(section, **update):
        return cfg.model_copy(update={section: getattr(cfg, section).model_copy(update=update)})

    eps = changed("visibility", epsilon=cfg.visibility.epsilon + 0.05)
    assert not manifest_is_fresh(manifest, eps.section("simulate"), cfg=eps)
    other = changed("visibility", raycaster="voxel")  # the voxel model's caster: not simulate's business
    assert manifest_is_fresh(manifest, other.section("simulate"), cfg=other)


def test_a_shorter_replay_leaves_no_frame_of_the_longer_one(small_run, tmp_path):
    # sim/ is replaced as a whole: after a replay of two states only their frames are there
    import re

    from viewsel.run.folders import op_dirs
    from viewsel.io.files import read_json
    from viewsel.config.load import load_config

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = op_dirs(run)[-1]
    before = {re.sub(r"_\d{3}", "", p.name) for p in (op / "sim" / "frames").iterdir()}
    assert len(list((op / "sim" / "frames").iterdir())) > 2 * len(before)  # more than two states rendered
    cfg = load_config(run / "run_config.yaml")
    short = cfg.model_copy(update={"simulate": cfg.simulate.model_copy(update={"max_frames": 2})})
    run_stage("simulate", op, short)
    states = read_json(op / "sim" / "simulation.json", "simulation")["states"]
    assert len(states) == 2
    frames = sorted(p.name for p in (op / "sim" / "frames").iterdir())
    assert {int(m.group(1)) for m in (re.search(r"_(\d{3})", f) for f in frames)} == set(states)
    assert {re.sub(r"_\d{3}", "", f) for f in frames} == before
    assert not [p for p in op.rglob("*") if p.name.startswith(".")]
