"""Tests for the `sample-poses` stage: base grid in the floor polygons, FK camera poses, Eq. 10 pre-filter, errors."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import FLOOR_HALF, HOLE, make_synthetic_op, write_config, run_stage

from viewsel.geometry import transforms
from viewsel import robots
from viewsel.stages import sample_poses
from viewsel.io.files import read_npz
from viewsel.config.load import load_config


def _in_hole(xy):
    (x0, y0), (x1, y1) = HOLE
    return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)


# --------------------------------------------------------------------------- base grid


def test_base_grid_lies_inside_the_floor_and_outside_its_hole():
    ext = [[-FLOOR_HALF, -FLOOR_HALF], [FLOOR_HALF, -FLOOR_HALF], [FLOOR_HALF, FLOOR_HALF], [-FLOOR_HALF, FLOOR_HALF]]
    (x0, y0), (x1, y1) = HOLE
    area = sample_poses.floor_geometry([{"exterior": ext, "holes": [[[x0, y0], [x0, y1], [x1, y1], [x1, y0]]]}],
                                       None, "scene.json")
    grid = sample_poses.base_grid(area, 0.25)
    assert len(grid) > 1000
    assert np.all(np.abs(grid) < FLOOR_HALF) and not _in_hole(grid).any()
    xs = np.unique(grid[:, 0])
    np.testing.assert_allclose(np.diff(xs), 0.25)
    # every grid point of the full lattice that is inside and not in the hole is there
    lattice = np.stack(np.meshgrid(xs, xs, indexing="ij"), axis=-1).reshape(-1, 2)
    expected = lattice[(np.abs(lattice) < FLOOR_HALF).all(axis=1) & ~_in_hole(lattice)]
    assert len(grid) == len(expected)


def test_operable_area_overrides_the_floor():
    area = sample_poses.floor_geometry([{"exterior": [[0, 0], [9, 0], [9, 9]], "holes": []}],
                                       [[[1, 1], [2, 1], [2, 2], [1, 2]]], "scene.json")
    grid = sample_poses.base_grid(area, 0.2)
    assert len(grid) == 16 and np.all((grid > 1) & (grid < 2))


def test_missing_floor_polygons_is_a_clear_error():
    from viewsel.io.errors import ViewselError

    with pytest.raises(ViewselError, match="operable_area"):
        sample_poses.floor_geometry([], None, "bim/scene.json")
    with pytest.raises(ViewselError, match="at least 3 points"):
        sample_poses.floor_geometry(None, [[[0, 0], [1, 1]]], "bim/scene.json")


# --------------------------------------------------------------------------- pre-filter and self-collision


def test_angle_to_target_eq10():
    cam = np.stack([transforms.make_transform(np.eye(3), [0, 0, 0])] * 3)  # optical axis along world +z
    targets = [np.array([0, 0, 5.0]), np.array([5.0, 0, 0]), np.array([0, 0, -5.0])]
    for t, expected in zip(targets, (0.0, 90.0, 180.0)):
        assert math.degrees(transforms.angle_to_target(cam, t)[0]) == pytest.approx(expected)
    tilted = np.array([3.0, 0, 3.0])
    assert math.degrees(transforms.angle_to_target(cam, tilted)[0]) == pytest.approx(45.0)


def _points_in_box(c, R, e, n, rng):
    return c + ((rng.random((n, 3)) - 0.5) * e) @ R.T


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_obb_overlap_agrees_with_point_sampling(seed):
    rng = np.random.default_rng(seed)
    e1, e2 = rng.uniform(0.1, 1.0, 3), rng.uniform(0.1, 1.0, 3)
    R1 = transforms.rpy_to_matrix(rng.uniform(-3, 3, 3))
    R2 = transforms.rpy_to_matrix(rng.uniform(-3, 3, 3))
    c1, c2 = np.zeros(3), rng.uniform(-1.0, 1.0, 3)
    overlap = bool(sample_poses.obb_overlap(c1, R1, e1, c2, R2, e2))
    # points inside box 2 found inside box 1 prove an overlap; SAT must then say so
    p = _points_in_box(c2, R2, e2, 4000, rng)
    inside = np.all(np.abs((p - c1) @ R1) <= e1 / 2, axis=1)
    if inside.any():
        assert overlap
    # boxes whose bounding spheres are apart cannot overlap
    if np.linalg.norm(c2 - c1) > (np.linalg.norm(e1) + np.linalg.norm(e2)) / 2:
        assert not overlap


def test_zero_pose_passes_and_a_folded_arm_fails(tmp_path):
    cfg = load_config(write_config(tmp_path))
    robot = robots.load_supervising_robot(cfg)
    frame = cfg.robots.supervising.camera_frame
    q = np.zeros((3, robot.n_joints))
    # shoulder forward to its limit and wrist down: the camera looks at the floor beside the base
    q[1, 1], q[1, 3] = robot.upper[1], robot.upper[3]
    # shoulder back to its limit, elbow and wrist folded: the forearm comes down onto the base
    q[2, 1], q[2, 2], q[2, 3] = robot.lower[1], robot.upper[2], robot.upper[3]
    below, self_hit = sample_poses.arm_box_checks(robot, q)
    assert not below[0] and not self_hit[0]
    assert below[1] or self_hit[1]
    assert below[2] or self_hit[2]
    base2world = robots.planar_base2world([1.0] * 3, [2.0] * 3, [0.5] * 3)
    cam = robot.frame_pose(frame, q[:1])[0]
    # aim the centroid straight down the zero pose's optical axis, so Eq. 10 passes for it
    centroid = (base2world[0] @ cam)[:3, 3] + 3.0 * (base2world[0] @ cam)[:3, 2]
    cam2world, fails = sample_poses.check_draws(robot, frame, base2world, q, centroid, 0.12, np.radians(40))
    np.testing.assert_allclose(cam2world, base2world @ robot.frame_pose(frame, q))
    assert not (fails["too_low"][0] or fails["angle"][0] or fails["self"][0])
    assert all(int(fails["too_low"][i]) + int(fails["angle"][i]) + int(fails["self"][i]) == 1 for i in (1, 2))


# --------------------------------------------------------------------------- the stage


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    op = make_synthetic_op(tmp_path_factory.mktemp("sp"), kind="place", K=12)
    cfg = load_config(write_config(op.parent.parent, {"sample_poses": {"n_poses": 300, "batch_size": 2048}}))
    msg = run_stage("sample-poses", op, cfg)
    return op, cfg, msg


def test_poses_come_from_fk_and_pass_every_check(sampled):
    op, cfg, msg = sampled
    assert "300 poses passed" in msg
    p = read_npz(op / "poses.npz", "poses")
    robot = robots.load_supervising_robot(cfg)
    M = 300
    assert p["cam2world"].shape == (M, 4, 4) and p["base"].shape == (M, 3) and p["arm"].shape == (M, robot.n_joints)
    assert p["joint_names"].tolist() == list(robot.joint_names)
    assert int(p["n_drawn"]) >= M
    xy, yaw = p["base"][:, :2], p["base"][:, 2]
    assert np.all(np.abs(xy) < FLOOR_HALF) and not _in_hole(xy).any()
    assert np.all((yaw >= -np.pi) & (yaw <= np.pi))
    assert robot.within_limits(p["arm"]).all()
    base2world = robots.planar_base2world(xy[:, 0], xy[:, 1], yaw)
    fk = robot.frame_pose(cfg.robots.supervising.camera_frame, p["arm"], base2world)
    np.testing.assert_allclose(p["cam2world"], fk, atol=1e-12)
    assert np.all(p["cam2world"][:, 2, 3] >= cfg.sample_poses.min_camera_height)
    tr = read_npz(op / "trajectory.npz", "trajectory")
    centroid = transforms.envelope_points(tr["box_center"], tr["box_rotation"], tr["box_extent"]).mean(axis=0)
    alpha = transforms.angle_to_target(p["cam2world"], centroid)
    assert np.all(alpha <= math.radians(cfg.sample_poses.alpha_threshold_deg))
    # the draws spread over the floor: both halves of it get bases, and many distinct ones
    assert (xy[:, 0] < 0).any() and (xy[:, 0] > 0).any() and len(np.unique(xy, axis=0)) > 200
    manifest = json.loads((op / "sample-poses.manifest.json").read_text())
    assert manifest["stage"] == "sample-poses" and manifest["n_drawn"] == int(p["n_drawn"])
    assert sum(manifest["rejected"].values()) == int(p["n_drawn"]) - M


def test_same_seed_gives_byte_identical_poses(sampled):
    op, cfg, _ = sampled
    first = (op / "poses.npz").read_bytes()
    run_stage("sample-poses", op, cfg)
    assert (op / "poses.npz").read_bytes() == first
    other = load_config(write_config(op.parent.parent,
                                     {"seed": 8, "sample_poses": {"n_poses": 300, "batch_size": 2048}}))
    run_stage("sample-poses", op, other)
    assert (op / "poses.npz").read_bytes() != first
    run_stage("sample-poses", op, cfg)  # leave the module's op as the fixture made it


def test_budget_too_small_gives_what_passed_or_exit_2(tmp_path, cli_runner, cli_app):
    op = make_synthetic_op(tmp_path, kind="pick", K=6)
    cfg = write_config(op.parent.parent, {"sample_poses": {"n_poses": 480, "max_draws": 500, "batch_size": 128}})
    res = cli_runner.invoke(cli_app, ["sample-poses", str(op), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    assert "only" in res.output and "sample_poses.max_draws" in res.output
    p = read_npz(op / "poses.npz", "poses")
    assert 0 < len(p["cam2world"]) < 480 and int(p["n_drawn"]) == 500
    # a budget below n_poses could never reach it: refused before anything is drawn
    cfg = write_config(op.parent.parent, {"sample_poses": {"n_poses": 800, "max_draws": 500}})
    res = cli_runner.invoke(cli_app, ["sample-poses", str(op), "--config", str(cfg)])
    assert res.exit_code == 2 and "can never pass within max_draws = 500" in res.output, res.output

    cfg = write_config(op.parent.parent, {"sample_poses": {"alpha_threshold_deg": 1e-4, "n_poses": 300,
                                                           "max_draws": 300}})
    res = cli_runner.invoke(cli_app, ["sample-poses", str(op), "--config", str(cfg)])
    assert res.exit_code == 2, res.output
    assert "300 drawn" in res.output and "sample_poses.max_draws" in res.output
    assert "sample_poses.alpha_threshold_deg" in res.output and "Traceback" not in res.output


def test_base_spacing_larger_than_the_area_is_exit_2(tmp_path, cli_runner, cli_app):
    op = make_synthetic_op(tmp_path, kind="pick", K=6)
    # one grid point at the centre of the triangle's bounding box, on its boundary, so none inside
    cfg = write_config(op.parent.parent, {"sample_poses": {"operable_area": [[[0, 0], [1, 0], [0, 1]]],
                                                           "base_spacing": 2.0}})
    res = cli_runner.invoke(cli_app, ["sample-poses", str(op), "--config", str(cfg)])
    assert res.exit_code == 2 and "sample_poses.base_spacing" in res.output


def test_floor_height_is_the_top_of_the_floor_mesh(tmp_path):
    from viewsel.io.files import read_ply, read_ply_vertices, write_ply

    v = transforms.CORNER_SIGNS * [2.0, 2.0, 0.1]
    f = np.array([[0, 1, 3], [0, 3, 2]])
    write_ply(tmp_path / "floor.ply", v, f)
    write_ply(tmp_path / "coloured.ply", v, f, colors=np.full((8, 3), 200, dtype=np.uint8))
    for name in ("floor.ply", "coloured.ply"):
        np.testing.assert_allclose(read_ply_vertices(tmp_path / name), read_ply(tmp_path / name)[0])
    lifted = transforms.make_transform(None, [0.0, 0.0, 0.25])
    from viewsel.bim.scene import Scene, SceneObject

    objects = [{"name": "slab", "layer": "as_built", "role": "floor", "mesh": "floor.ply", "object2world": lifted.tolist()},
               {"name": "wall", "layer": "as_built", "role": "", "mesh": "floor.ply", "object2world": np.eye(4).tolist()}]
    scene = Scene([SceneObject.from_json(d, tmp_path) for d in objects], [], {}, bim_dir=tmp_path)
    assert scene.floor_height == pytest.approx(0.35)
    assert Scene([SceneObject.from_json(objects[1], tmp_path)], [], {}, bim_dir=tmp_path).floor_height == 0.0
