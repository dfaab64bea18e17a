"""The exact visibility model (`visibility.model: mesh`, Eq. 6 on the true geometry), on scenes whose answers are
known by hand, against brute-force per-ray references, and through the visibility stage."""

from pathlib import Path

import numpy as np
import pytest

from references import box_mesh, merge, moller_trumbore, visible_by_hand
from synthetic import look_at, make_synthetic_op, make_synthetic_poses, run_stage
from test_visibility import _cfg as visibility_cfg
from test_visibility import write_candidates_and_front
from viewsel.geometry import transforms
from viewsel.visibility import meshcast, model
from viewsel.io.files import read_json, read_npz
from viewsel.config.load import config_from_dict
from viewsel.io.errors import ViewselError
from viewsel.records.op import Op
from viewsel.selection.problem import avg_visibility_objective

FOV_H, FOV_V, NEAR, FAR = np.radians(87.0), np.radians(58.0), 0.28, 10.0
EPS = 0.10
NO_BOXES = (np.zeros((1, 0, 3)), np.zeros((1, 0, 3, 3)), np.zeros((0, 3)))
"""One state of a robot with no boxes: box_center, box_rotation, box_extent."""


# --------------------------------------------------------------------------- casting one state


def cast(points, cam, static=None, boxes=NO_BOXES, element=None, pose=None, eps=EPS) -> np.ndarray:
    """mesh_visibility_masks of world points (or element-frame points with ``pose``) from one camera, one state."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    scene = meshcast.TriangleScene(*(static if static is not None else (np.zeros((0, 3)), np.zeros((0, 3), int))))
    T = np.eye(4) if pose is None else pose
    vis = model.mesh_visibility_masks(
        scene, *boxes, T[None], points, np.asarray(cam)[None], FOV_H, FOV_V, NEAR, FAR, eps,
        element=None if element is None else meshcast.TriangleScene(*element))
    return vis[0, 0]


CAMERA = look_at(np.array([[0.0, -3.0, 0.0]]), np.array([0.0, 0.0, 0.0]))[0]
"""A camera 3 m in front of the origin, looking along world +y."""


# --------------------------------------------------------------------------- analytic scenes


def test_a_point_behind_a_thin_plate_is_hidden_and_a_point_beside_it_is_seen():
    plate = box_mesh([0.0, 0.0, 0.0], [1.0, 0.01, 1.0])  # 1 x 1 m, 1 cm thick, across the view
    points = [[0.0, 1.0, 0.0],     # 1 m behind the plate's centre
              [1.5, 1.0, 0.0],     # beside it, nothing between
              [0.0, -0.2, 0.0],    # in front of it
              [0.0, -0.005, 0.3],  # on its near face
              [0.2, 0.005, 0.2]]   # on its far face, 1 cm behind the near face: within epsilon
    vis = cast(points, CAMERA, static=plate)
    assert vis.tolist() == [False, True, True, True, True]
    # the same plate as a robot link box gives the same answer
    boxes = (np.zeros((1, 1, 3)), np.eye(3)[None, None], np.array([[1.0, 0.01, 1.0]]))
    assert cast(points, CAMERA, boxes=boxes).tolist() == [False, True, True, True, True]


def test_the_far_face_of_a_plate_thicker_than_epsilon_is_hidden_and_a_clear_segment_is_seen():
    slab = box_mesh([0.0, 0.0, 0.0], [1.0, 0.3, 1.0])
    assert cast([[0.0, 0.15, 0.0], [0.0, -0.15, 0.0]], CAMERA, static=slab).tolist() == [False, True]
    # epsilon larger than the slab: the near face is within it of the far face
    assert cast([[0.0, 0.15, 0.0]], CAMERA, static=slab, eps=0.35).tolist() == [True]
    # nothing at all on the segment: visible; outside the frustum: not
    assert cast([[0.0, 2.0, 0.0], [0.0, -4.0, 0.0]], CAMERA).tolist() == [True, False]


def grazing_segment(delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eye, point, cam2world) of a segment 6 m long along the line x + y = 1 (plus a z slope), which touches the
    unit box at the origin only at its corner (0.5, 0.5, 0.5), moved by delta along the corner's outward normal:
    outwards it misses, inwards it cuts a sliver off the corner. The camera at eye looks at point."""
    corner = np.array([0.5, 0.5, 0.5])
    u = np.array([1.0, -1.0, 0.3]) / np.linalg.norm([1.0, -1.0, 0.3])
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    eye, point = corner + delta * n - 3.0 * u, corner + delta * n + 3.0 * u
    return eye, point, look_at(eye[None], point)[0]


@pytest.mark.parametrize("delta, seen", [(1e-6, True), (-1e-6, False)])
def test_a_ray_grazing_a_box_corner_just_misses_or_just_hits(delta, seen):
    eye, point, cam = grazing_segment(delta)
    boxes = (np.zeros((1, 1, 3)), np.eye(3)[None, None], np.ones((1, 3)))
    assert cast([point], cam, boxes=boxes).tolist() == [seen]
    assert visible_by_hand(eye, point, EPS, boxes=[(np.zeros(3), np.eye(3), np.ones(3))]) == seen
    # the exact slab test itself: an entry at the corner's t (0.5 of the segment) or none
    t = meshcast.obb_entry(eye[None], (point - eye)[None], np.zeros((1, 3)), np.eye(3)[None], np.ones((1, 3)))
    assert (t[0, 0] == np.inf) == seen
    if not seen:
        assert t[0, 0] == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize("delta, seen", [(2e-4, True), (-2e-4, False)])
def test_a_ray_grazing_a_mesh_corner_in_the_static_scene(delta, seen):
    # the same graze against triangles in Open3D (float32: a tenth of a millimetre resolves it)
    _, point, cam = grazing_segment(delta)
    assert cast([point], cam, static=box_mesh(np.zeros(3), np.ones(3))).tolist() == [seen]


def hollow_frame() -> tuple[np.ndarray, np.ndarray]:
    """A wall frame's bay in its own frame (x along, y thickness, z up): two studs 38 x 89 mm, 2.4 m tall, 1.2 m
    apart outside to outside, and a 12 mm sheathing board behind them (y from 0.0445 to 0.0565)."""
    return merge(box_mesh([-0.581, 0.0, 0.0], [0.038, 0.089, 2.4]), box_mesh([0.581, 0.0, 0.0], [0.038, 0.089, 2.4]),
                 box_mesh([0.0, 0.0505, 0.0], [1.2, 0.012, 2.4]))


def test_the_far_face_of_a_hollow_frame_is_seen_through_the_bay_and_hidden_behind_a_stud():
    # the frame stands 3 m in front of the camera, turned and moved as a held element is (its own frame -> world)
    pose = transforms.make_transform(transforms.rot_z(np.radians(10.0)), [0.3, 0.0, 0.2])
    cam = look_at((pose[:3, 3] - 3.0 * pose[:3, 1])[None], pose[:3, 3])[0]  # 3 m in front of the frame's face
    points = [[0.0, 0.0445, 0.1],     # the board's front face, in the middle of the bay
              [-0.59, 0.0445, 0.1],   # the board's front face, right behind a stud (89 mm behind its front)
              [0.581, -0.0445, -0.3],  # a stud's front face
              [-0.562, -0.02, 0.0]]   # a stud's side face, inside the bay, seen at a slant
    vis = cast(points, cam, element=hollow_frame(), pose=pose, eps=0.05)
    assert vis.tolist() == [True, False, True, True]
    # epsilon 0.10 > 89 mm: what lies behind a stud counts as seen through its front face (docs/choices.md)
    assert cast(points, cam, element=hollow_frame(), pose=pose, eps=0.10).tolist() == [True, True, True, True]
    # and the reference agrees, point by point
    V, F = hollow_frame()
    world = transforms.transform_points(pose, np.array(points))
    Vw = transforms.transform_points(pose, V)
    assert [visible_by_hand(cam[:3, 3], p, 0.05, meshes=[(Vw, F)]) for p in world] == [True, False, True, True]


def test_a_box_rotated_30_degrees_hides_exactly_its_true_outline():
    R = transforms.rot_z(np.radians(30.0)) @ transforms.rot_x(np.radians(12.0))
    center, extent = np.array([0.1, 0.0, 0.05]), np.array([0.8, 0.3, 0.5])
    V, F = box_mesh(center, extent, R)
    # a wall of points 1.5 m behind the box, densely over and around its shadow
    xs, zs = np.meshgrid(np.linspace(-1.2, 1.2, 61), np.linspace(-0.9, 0.9, 47))
    points = np.column_stack([xs.ravel(), np.full(xs.size, 1.5), zs.ravel()])
    eye = CAMERA[:3, 3]
    truth = np.array([np.isinf(moller_trumbore(eye, p - eye, V, F)) for p in points])
    assert 0.1 < truth.mean() < 0.9  # the outline runs through the wall of points
    as_box = cast(points, CAMERA, boxes=(center[None, None], R[None, None], extent[None]))
    assert np.array_equal(as_box, truth)
    # the mesh in the static scene (float32): the same, except for rays within 0.1 mm of the outline
    as_mesh = cast(points, CAMERA, static=(V, F))
    grown = box_mesh(center, extent + 2e-4, R)
    shrunk = box_mesh(center, extent - 2e-4, R)
    robust = np.array([np.isinf(moller_trumbore(eye, p - eye, *grown)) == np.isinf(moller_trumbore(eye, p - eye, *shrunk))
                       for p in points])
    assert robust.mean() > 0.95
    assert np.array_equal(as_mesh[robust], truth[robust])


def test_the_compiled_pairs_test_is_the_dense_slab_test():
    # random box sets near, around and behind random cameras, some straddling the image plane, one holding a
    # camera; targets in front of and behind the cameras; every (camera, set) pair against numpy's slab test
    from viewsel.visibility import fancast

    rng = np.random.default_rng(3)
    K, C, P = 3, 5, 300
    sizes = [70, 5, 0, 12]  # more than 64 boxes: two coverage words; an empty set hides nothing
    cams = look_at(rng.uniform(-2, 2, (C, 3)), rng.uniform(-0.3, 0.3, 3))
    points = rng.uniform(-2.5, 2.5, (K, P, 3))
    sets = []
    for L in sizes:
        center = rng.uniform(-2, 2, (L, 3))
        rotation = np.array([transforms.rpy_to_matrix(r) for r in rng.uniform(-np.pi, np.pi, (L, 3))]).reshape(L, 3, 3)
        sets.append((center, rotation, rng.uniform(0.02, 0.6, (L, 3))))
    sets[0][0][0] = cams[0, :3, 3]
    origin, Rc = cams[:, :3, 3].copy(), cams[:, :3, :3].copy()
    visible = rng.random((C, K, P)) < 0.8
    visible[1, 0, :5] = True
    points[0, :5] = origin[1] + rng.uniform(-0.05, 0.05, (5, 3))  # no longer than epsilon: never hidden
    pairs = [(c, b) for c in range(C) for b in range(len(sets))]
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    got = fancast.pairs_occluded(origin, Rc, points, visible, EPS, np.array([c for c, _ in pairs]),
                                 np.array([b for _, b in pairs]), start, *(np.concatenate([s[i] for s in sets])
                                                                           for i in range(2)),
                                 np.concatenate([s[2] for s in sets]) / 2.0)
    behind = np.zeros_like(got)
    for q, (c, b) in enumerate(pairs):
        for k in range(K):
            d = points[k] - origin[c]
            length = np.linalg.norm(d, axis=1)
            want = visible[c, k] & (length > EPS)
            if sizes[b]:
                t = meshcast.obb_entry(np.repeat(origin[c][None], P, 0), d, *sets[b])
                want &= (t <= (1.0 - EPS / length)[:, None]).any(axis=1)
            else:
                want[:] = False
            assert np.array_equal(got[q, k], want), (c, b, k)
            behind[q, k] = d @ Rc[c][:, 2] < 0
    assert got.any() and not got.all() and (got & behind).any()
    assert not got[[q for q, (c, b) in enumerate(pairs) if c == 1], 0, :5].any()


def test_classify_is_the_view_test_then_the_dense_slab_tests():
    # the robot's boxes hide; of the rest, the element's box (in its own frame at each state) and the static
    # parts' boxes say which scenes must be cast; a segment with neither is visible
    from viewsel.visibility import fancast

    rng = np.random.default_rng(4)
    S, C, P, L, M = 4, 6, 400, 9, 70  # more static boxes than one coverage word
    cams = look_at(rng.uniform(-3, 3, (C, 3)), np.zeros(3))
    center = rng.uniform(-1.5, 1.5, (S, L, 3))
    rotation = np.stack([[transforms.rpy_to_matrix(r) for r in rng.uniform(-np.pi, np.pi, (L, 3))] for _ in range(S)])
    extent = rng.uniform(0.05, 0.7, (L, 3))
    to_element = np.stack([np.linalg.inv(transforms.make_transform(transforms.rpy_to_matrix(r), t))
                           for r, t in zip(rng.uniform(-np.pi, np.pi, (S, 3)), rng.uniform(-0.5, 0.5, (S, 3)))])
    local = rng.uniform(-1.0, 1.0, (P, 3))  # the targets in the element's frame
    points = np.stack([transforms.transform_points(np.linalg.inv(T), local) for T in to_element])
    e_lo, e_hi = np.array([-0.4, -0.1, -0.5]), np.array([0.3, 0.05, 0.6])
    s_lo = rng.uniform(-2.0, 2.0, (M, 3))
    s_hi = s_lo + rng.uniform(0.01, 0.4, (M, 3))
    code = fancast.classify(points, cams[:, :3, 3].copy(), cams[:, :3, :3].copy(), np.tan(FOV_H / 2),
                            np.tan(FOV_V / 2), NEAR, FAR, EPS, center, rotation, extent / 2.0, to_element, local,
                            e_lo, e_hi, True, (s_lo + s_hi) / 2, np.tile(np.eye(3), (M, 1, 1)), (s_hi - s_lo) / 2)
    for s in range(S):
        view = transforms.in_view(points[s], cams, FOV_H, FOV_V, NEAR, FAR)  # (C, P)
        for c in range(C):
            o = np.repeat(cams[c, :3, 3][None], P, 0)
            d, clear = meshcast.segment_rays(o, points[s], EPS)
            boxed = (meshcast.obb_entry(o, d, center[s], rotation[s], extent) <= 1.0).any(1)
            e = transforms.transform_points(to_element[s], o)
            de, _ = meshcast.segment_rays(e, local, EPS)
            elem = meshcast.obb_entry(e, de, ((e_lo + e_hi) / 2)[None], np.eye(3)[None], (e_hi - e_lo)[None])[:, 0] <= 1
            stat = (meshcast.obb_entry(o, d, (s_lo + s_hi) / 2, np.tile(np.eye(3), (M, 1, 1)), s_hi - s_lo) <= 1).any(1)
            flags = np.where(elem, fancast.TO_ELEMENT, 0) | np.where(stat, fancast.TO_STATIC, 0)
            want = np.where(~view[c], fancast.OUT_OF_VIEW, np.where(clear, fancast.CLEAR, np.where(
                boxed, fancast.HIDDEN, np.where(flags == 0, fancast.CLEAR, flags))))
            assert np.array_equal(code[c, s], want), (s, c)
    assert set(np.unique(code)) == {fancast.OUT_OF_VIEW, fancast.CLEAR, fancast.HIDDEN, fancast.TO_ELEMENT,
                                    fancast.TO_STATIC, fancast.TO_ELEMENT | fancast.TO_STATIC}


def test_segment_rays_turn_eq6_into_an_occlusion_query():
    o = np.zeros((3, 3))
    p = np.array([[0.0, 0.0, 1.0], [0.0, 2.0, 0.0], [0.05, 0.0, 0.0]])
    d, clear = meshcast.segment_rays(o, p, 0.1)
    assert np.allclose(np.linalg.norm(d, axis=1), [0.9, 1.9, 0.0]) and clear.tolist() == [False, False, True]
    plate = meshcast.TriangleScene(*box_mesh([0.0, 0.0, 0.95], [1.0, 1.0, 0.01]))
    # the plate 5 cm before the first point: within epsilon, not an occluder; its first hit is at 0.945 m
    assert plate.occluded(o[:1], d[:1]).tolist() == [False]
    assert plate.first_hits(o[:1], p[:1])[0] == pytest.approx(0.945, abs=1e-5)


# --------------------------------------------------------------------------- a real op against a per-ray reference


@pytest.fixture
def place_op(tmp_path):
    op = make_synthetic_op(tmp_path, kind="place", K=10, n_object_points=120)
    make_synthetic_poses(op, n=200)
    write_candidates_and_front(op)
    return op


def _cfg(op_dir, **vis):
    """The mesh model on the synthetic ops (test_visibility's config of them)."""
    return visibility_cfg(op_dir, **{"model": "mesh", **vis})


def test_the_mesh_model_matches_a_plain_per_ray_reference_on_a_real_op(place_op):
    op = Op(place_op)
    tr = op.trajectory
    cams = op.candidates.cam2world[:6]
    vis, files = model.op_visibility(op, _cfg(place_op), cams)
    assert vis.shape == (6, tr.K, tr.P) and 0.05 < vis.mean() < 0.95
    assert any(str(f).endswith("M1.ply") for f in files) and any(str(f).endswith("column.ply") for f in files)
    # the reference: the as-built meshes (floor and column; the held M1 is not static, T1 is not built), the arm's
    # four boxes and M1's own mesh at the element's pose, every one tested on every ray
    scene = op.scene
    static = [scene.by_name(n).mesh_world() for n in ("floor", "column")]
    eV, eF = scene.by_name("M1").mesh_local()
    centre, rotation, extent = tr.boxes(without_element=True)
    assert extent.shape[0] == 4
    checked = hidden = 0
    for i in (0, 4, 9):
        pts = tr.object_points(i)
        element = (transforms.transform_points(tr.object2world[i], eV), eF)
        boxes = list(zip(centre[i], rotation[i], extent))
        for n, T in enumerate(cams):
            view = transforms.in_view(pts, T, FOV_H, FOV_V, NEAR, FAR)
            for k in np.flatnonzero(view)[::3]:
                want = visible_by_hand(T[:3, 3], pts[k], EPS, meshes=static + [element], boxes=boxes)
                assert vis[n, i, k] == want, (i, n, k)
                checked += 1
                hidden += not want
            assert not vis[n, i, ~view].any()
    assert checked > 200 and 0 < hidden < checked


def test_points_visible_exact_is_the_same_test_for_one_state(place_op):
    op = Op(place_op)
    tr = op.trajectory
    cams = op.candidates.cam2world[:4]
    vis, _ = model.op_visibility(op, _cfg(place_op), cams)
    sV, sF, parts, _ = model.op_static_mesh(op)
    eV, eF, _ = model.op_element_mesh(op)
    static, element = meshcast.TriangleScene(sV, sF, parts), meshcast.TriangleScene(eV, eF)
    centre, rotation, extent = tr.boxes(without_element=True)
    i = 5
    pts = tr.object_points(i)
    for n, T in enumerate(cams):
        view = transforms.in_view(pts, T, FOV_H, FOV_V, NEAR, FAR)
        got = model.points_visible_exact(static, np.repeat(T[None, :3, 3], len(pts), 0), pts, EPS,
                                                    centre[i], rotation[i], extent, element, tr.object2world[i])
        assert np.array_equal(got & view, vis[n, i])


# --------------------------------------------------------------------------- the stage and the config


def test_the_stage_with_the_mesh_model_records_it_and_the_objective_agrees(place_op):
    cfg = _cfg(place_op, occluding_robots=False)  # the cameras alone, as the visibility objective scores them
    run_stage("visibility", place_op, cfg)
    sel = read_json(place_op / "selection.json", "selection")
    assert sel["visibility"]["model"] == "mesh" and "occluding_robots" not in sel["visibility"]
    manifest = read_json(place_op / "visibility.manifest.json", "manifest")
    assert manifest["config"]["visibility"]["model"] == "mesh"
    assert any(i["path"].endswith("meshes/M1.ply") for i in manifest["inputs"])
    npz = read_npz(place_op / "visibility.npz", "visibility")
    cand = read_npz(place_op / "candidates.npz", "candidates")
    masks, _ = model.op_visibility(Op(place_op), cfg, cand["cam2world"][npz["camera_candidates"]])
    assert np.array_equal(masks, npz["visible"])
    combos = npz["solution_cameras"][:, :2].copy()
    single = combos[:, 1] < 0
    combos[single, 1] = combos[single, 0]
    assert avg_visibility_objective(masks)(combos) == pytest.approx(-npz["solution_avg_visibility"], abs=1e-12)
    # the voxel model writes neither key
    run_stage("visibility", place_op, config_from_dict({"bim": "scene.yaml", "seed": 7, "visibility": {"model": "voxel"}},
                                              base_dir=place_op.parent.parent))
    assert "model" not in read_json(place_op / "selection.json", "selection")["visibility"]
    assert "model" not in read_json(place_op / "visibility.manifest.json", "manifest")["config"]["visibility"]


def test_robots_at_the_other_viewpoints_hide_what_is_behind_them():
    # camera a looks at a plate of points; the robot of camera b stands halfway between as one box
    cams = look_at(np.array([[0.0, -3.0, 0.0], [2.0, -3.0, 0.0]]), np.zeros(3))
    local = np.column_stack([np.linspace(-0.4, 0.4, 9), np.zeros(9), np.zeros(9)])
    T = np.eye(4)[None]
    visible = np.ones((2, 1, 9), dtype=bool)
    robot_b = (np.array([[0.0, -1.5, 0.0]]), np.eye(3)[None], np.array([[0.3, 0.3, 0.3]]))
    robot_a = (np.array([[0.0, -3.0, -0.5]]), np.eye(3)[None], np.array([[0.4, 0.4, 0.4]]))  # under camera a
    hidden = model.robots_hidden(visible, cams, T, local, EPS, [robot_a, robot_b], [(0, 1)])[0]
    # the box 0.3 m wide halfway along hides the points within 0.3 m of the centre line (|x| <= 0.3 at the plate)
    assert hidden[0].tolist() == [abs(x) <= 0.3 + 1e-9 for x in local[:, 0]]
    vis = model.combination_visibility_with_robots(
        np.array([[[True] * 9], [[False] * 9]]), np.array([[0, 1], [0, -1]]), cams, T, local, EPS, [robot_a, robot_b])
    # with b's robot in the pair, a sees the outermost point on each side; alone (b not placed) it sees all 9
    assert vis[:, 0].tolist() == pytest.approx([2 / 9, 1.0])


def test_occluding_robots_through_the_stage(place_op):
    run_stage("visibility", place_op, _cfg(place_op, occluding_robots=False))
    alone = read_npz(place_op / "visibility.npz", "visibility")
    run_stage("visibility", place_op, _cfg(place_op, occluding_robots=True))
    npz = read_npz(place_op / "visibility.npz", "visibility")
    sel = read_json(place_op / "selection.json", "selection")
    assert sel["visibility"]["occluding_robots"] is True
    assert np.array_equal(alone["visible"], npz["visible"])  # each camera's own masks are unchanged
    # other robots can only hide points: no solution sees more than with its cameras alone
    assert np.all(npz["solution_vis_per_state"] <= alone["solution_vis_per_state"] + 1e-12)
    manifest = read_json(place_op / "visibility.manifest.json", "manifest")
    assert any(i["path"].endswith(".urdf") for i in manifest["inputs"])


def test_config_errors_name_the_key_and_the_fix(place_op):
    with pytest.raises(ViewselError, match=r"visibility.*occluding_robots needs model: mesh"):
        config_from_dict({"bim": "x.yaml", "visibility": {"model": "voxel", "occluding_robots": True}},
                         base_dir=place_op)
    # left at its default, occluding_robots follows the model: off with the voxel model
    assert not config_from_dict({"bim": "x.yaml", "visibility": {"model": "voxel"}},
                                base_dir=place_op).visibility.occluding_robots
    with pytest.raises(ViewselError, match=r"visibility.model"):
        config_from_dict({"bim": "x.yaml", "visibility": {"model": "triangles"}}, base_dir=place_op)
    # a place whose op.json names no material cannot find the element's mesh
    from viewsel.io.files import write_json

    op = read_json(place_op / "op.json", "op")
    op["material"] = ""
    write_json(place_op / "op.json", "op", op)
    with pytest.raises(ViewselError, match="visibility.model"):
        run_stage("visibility", place_op, _cfg(place_op))


def test_the_voxel_config_dumps_without_the_new_keys_and_the_default_with_them():
    # a config of the voxel model dumps as one made before the keys existed (its runs stay fresh) ...
    cfg = config_from_dict({"bim": "x.yaml", "visibility": {"model": "voxel"}}, base_dir=Path("."))
    assert "model" not in cfg.section("visibility")["visibility"]
    assert "occluding_robots" not in cfg.model_dump(mode="json")["visibility"]
    assert config_from_dict(cfg.model_dump(mode="json"), base_dir=Path(".")).visibility.model == "mesh", \
        "a dump without the key is read with today's default"
    # ... and the default (mesh, robots hiding points) writes both, so a run made under the old default is stale
    mesh = config_from_dict({"bim": "x.yaml"}, base_dir=Path("."))
    assert mesh.model_dump(mode="json")["visibility"]["model"] == "mesh"
    assert mesh.model_dump(mode="json")["visibility"]["occluding_robots"] is True
    again = config_from_dict(mesh.model_dump(mode="json"), base_dir=Path("."))
    assert again.visibility.model == "mesh" and again.visibility.occluding_robots
