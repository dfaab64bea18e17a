"""Tests for the `filter` stage (Eq. 11, 12, collision) and the per-state grid functions it uses (ogm, Eq. 5)."""

import json

import numpy as np
import pytest
from synthetic import COLUMN, make_synthetic_op, make_synthetic_poses, write_config, look_at, run_stage

from viewsel.selection import bits
from viewsel.stages import filter
from viewsel.geometry import transforms, ogm
from viewsel.io.files import read_npz, write_npz
from viewsel.config.load import load_config
from viewsel.visibility import model
from viewsel.selection.coverage import object_corner_columns


# --------------------------------------------------------------------------- ogm: OBB surface voxels, M(theta_i)


def test_obb_surface_voxels_of_an_axis_aligned_box():
    grid = ogm.empty_grid([0, 0, 0], [2, 2, 2], 0.05)
    # a 0.5 m cube from 0.775 to 1.275 (voxel 15 to 25 on every axis): the shell of an 11^3 block
    idx = ogm.obb_surface_voxel_indices(grid, np.array([1.025, 1.025, 1.025]), np.eye(3), np.array([0.5, 0.5, 0.5]))
    assert idx.dtype == np.int64 and idx.shape == (11**3 - 9**3, 3)
    assert len(np.unique(idx, axis=0)) == len(idx)
    on_shell = np.any((idx == 15) | (idx == 25), axis=1)
    assert on_shell.all() and idx.min() == 15 and idx.max() == 25


def test_obb_surface_voxels_of_a_rotated_box_lie_on_its_surface_and_are_clipped():
    grid = ogm.empty_grid([0, 0, 0], [1, 1, 1], 0.05)
    R = transforms.rpy_to_matrix((0.3, -0.5, 0.8))
    center, extent = np.array([0.9, 0.5, 0.5]), np.array([0.6, 0.3, 0.4])
    idx = ogm.obb_surface_voxel_indices(grid, center, R, extent)
    assert grid.inside(idx).all() and idx[:, 0].max() == grid.shape[0] - 1  # the part past x = 1 is cut off
    local = (grid.index_to_center(idx) - center) @ R
    # every voxel centre is within half a voxel diagonal of the box surface, none deep inside
    half_diag = np.sqrt(3) * grid.voxel_size / 2
    depth = np.min(extent / 2 - np.abs(local), axis=1)
    assert np.all(np.abs(depth) <= half_diag + 1e-9)


def test_state_grid_adds_box_surfaces_to_the_environment():
    env = ogm.empty_grid([0, 0, 0], [2, 2, 2], 0.1)
    env.occupied[0, 0, 0] = True
    centers = np.array([[0.55, 0.55, 0.55], [1.45, 1.45, 1.45]])
    grid = model.state_grid(env, centers, np.stack([np.eye(3)] * 2), np.array([[0.3, 0.3, 0.3], [0.2, 0.2, 0.2]]))
    assert env.occupied.sum() == 1  # the environment is not changed
    assert grid.occupied[0, 0, 0]
    assert grid.occupied[tuple(grid.world_to_index(np.array([[0.41, 0.55, 0.55]]))[0])]
    assert not grid.occupied[tuple(grid.world_to_index(np.array([[0.55, 0.55, 0.55]]))[0])]  # hollow
    expected = env.occupied.sum()
    for c, e in zip(centers, (0.3, 0.2)):
        expected += len(ogm.obb_surface_voxel_indices(env, c, np.eye(3), np.full(3, e)))
    assert grid.occupied.sum() == expected


# --------------------------------------------------------------------------- the stage


@pytest.fixture
def place_op(tmp_path):
    op = make_synthetic_op(tmp_path, kind="place", K=20)
    make_synthetic_poses(op, n=300)
    return op


def _cfg(op, overrides=None):
    return load_config(write_config(op.parent.parent, overrides))


def _brute_collision(op, base_xy, cfg):
    """Per pose: does its cylinder hold a voxel centre that is occupied in M(E) or in some M(theta_i)?"""
    tr = read_npz(op / "trajectory.npz", "trajectory")
    env = ogm.load_grid(op / "env_ogm.npz")
    sup = cfg.robots.supervising
    grids = [env] + [model.state_grid(env, tr["box_center"][k], tr["box_rotation"][k], tr["box_extent"])
                     for k in range(len(tr["box_center"]))]
    hit = np.zeros(len(base_xy), dtype=bool)
    for g in grids:
        c = g.occupied_centers()
        c = c[(c[:, 2] >= sup.floor_clearance) & (c[:, 2] <= sup.height)]
        d = np.linalg.norm(c[None, :, :2] - base_xy[:, None, :], axis=2)
        hit |= (d <= sup.radius).any(axis=1)
    return hit


def test_filter_place_keeps_exactly_the_poses_that_pass_every_test(place_op):
    op = place_op
    poses = read_npz(op / "poses.npz", "poses")
    # add poses whose base stands in the column, beside it, on the robot's base and under the held element,
    # each with the camera of a distant pose that sees the whole envelope (filter reads the two separately)
    tr = read_npz(op / "trajectory.npz", "trajectory")
    G = transforms.envelope_points(tr["box_center"], tr["box_rotation"], tr["box_extent"])
    centroid = G.mean(axis=0)
    extra_xy = np.array([COLUMN[0][:2], [COLUMN[0][0] + 0.5, COLUMN[0][1]], [0.3, 0.0], [1.9, 0.2]])
    extra_cam = look_at(np.tile([-3.5, -0.5, 0.5], (4, 1)), centroid)
    cam2world = np.concatenate([poses["cam2world"], extra_cam])
    base = np.concatenate([poses["base"], np.column_stack([extra_xy, np.zeros(4)])])
    write_npz(op / "poses.npz", "poses", cam2world=cam2world, base=base, arm=np.zeros((len(base), 4)),
              n_drawn=np.int64(5000), joint_names=poses["joint_names"], floor_z=poses["floor_z"])
    cfg = _cfg(op)
    msg = run_stage("filter", op, cfg)
    assert "collision-free" in msg

    c = read_npz(op / "candidates.npz", "candidates")
    cam = cfg.camera
    mask = transforms.in_view(G, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far)
    cov = mask.mean(axis=1)
    K, L = tr["box_center"].shape[:2]
    cols = object_corner_columns(K, L, int(tr["object_index"]))
    tcov = mask[:, cols].mean(axis=1)
    assert len(cols) == 8 * K
    ok = (cov >= cfg.filter.c_single) & (tcov >= cfg.filter.c_single_target)
    collide = _brute_collision(op, base[:, :2], cfg)
    expected = np.flatnonzero(ok & ~collide)
    np.testing.assert_array_equal(c["pose_index"], expected)
    assert collide[ok].any() and (ok & ~collide).any()  # both outcomes occur
    np.testing.assert_array_equal(bits.unpack_masks(c["coverage_mask"], len(G)), mask[expected])
    np.testing.assert_array_equal(bits.unpack_masks(c["target_mask"], len(cols)), mask[expected][:, cols])
    np.testing.assert_allclose(c["coverage"], cov[expected])
    np.testing.assert_allclose(c["target_coverage"], tcov[expected])
    np.testing.assert_allclose(c["cam2world"], cam2world[expected])
    # Eq. 8 and Eq. 9 per camera
    pos = cam2world[expected, :3, 3]
    np.testing.assert_allclose(c["d_envelope"], np.linalg.norm(pos - centroid, axis=1))
    obj_c = np.einsum("kij,j->ki", tr["object2world"][:, :3, :3], tr["object_points_local"].mean(axis=0)) \
        + tr["object2world"][:, :3, 3]
    d_obj = np.array([np.mean([np.linalg.norm(p - q) for q in obj_c]) for p in pos])
    np.testing.assert_allclose(c["d_object"], d_obj)
    # the funnel: sampled -> pre-filtered -> coverage -> target coverage -> collision-free
    assert c["funnel_names"].tolist() == list(filter.FUNNEL_NAMES)
    assert c["funnel_counts"].tolist() == [5000, len(base), int((cov >= 0.5).sum()), int(ok.sum()), len(expected)]
    # the crafted poses see the envelope; the column and the robot's own boxes knock them out
    assert ok[-4:].all() and collide[-4:].all()
    assert not set(expected) & set(range(len(base) - 4, len(base)))
    manifest = json.loads((op / "filter.manifest.json").read_text())
    assert manifest["stage"] == "filter" and manifest["wall_s"] > 0
    assert [e["path"] for e in manifest["outputs"]] == ["candidates.npz"]


def test_filter_pick_has_no_target_arrays_and_same_target_count(tmp_path):
    op = make_synthetic_op(tmp_path, kind="pick", K=15)
    make_synthetic_poses(op, n=200)
    run_stage("filter", op, _cfg(op))
    c = read_npz(op / "candidates.npz", "candidates")
    assert "target_mask" not in c and "d_object" not in c
    counts = c["funnel_counts"]
    assert counts[3] == counts[2] and np.all(np.diff(counts) <= 0)


def test_env_collision_uses_the_cylinder_not_its_square():
    env = ogm.empty_grid([-1, -1, 0], [1, 1, 1], 0.1)
    env.occupied[tuple(env.world_to_index(np.array([[0.35, 0.35, 0.3]]))[0])] = True  # centre (0.35, 0.35, 0.35)
    bases = np.array([[0.0, 0.0], [0.05, 0.05], [0.35, -0.1]])
    # the voxel centre is 0.495 m from the first base: inside its 0.5 m square, outside the 0.45 m cylinder
    hit = filter.env_collision(bases, env, radius=0.45, z0=0.05, z1=0.65)
    assert hit.tolist() == [False, True, True]
    assert not filter.env_collision(bases, env, radius=0.45, z0=0.4, z1=0.65).any()  # above the voxel


def test_same_inputs_give_byte_identical_candidates(place_op):
    cfg = _cfg(place_op)
    run_stage("filter", place_op, cfg)
    first = (place_op / "candidates.npz").read_bytes()
    run_stage("filter", place_op, cfg)
    assert (place_op / "candidates.npz").read_bytes() == first


def test_no_candidate_is_exit_2_with_the_funnel(place_op, cli_runner, cli_app):
    cfg = write_config(place_op.parent.parent, {"camera": {"fov_h_deg": 5.0, "fov_v_deg": 5.0}})
    res = cli_runner.invoke(cli_app, ["filter", str(place_op), "--config", str(cfg)])
    assert res.exit_code == 2, res.output
    assert "no candidate survives" in res.output and "filter.c_single" in res.output
    assert "pre-filtered 300 -> coverage 0" in res.output and "Traceback" not in res.output
    assert not (place_op / "candidates.npz").exists()


def test_target_threshold_error_names_its_key(place_op, cli_runner, cli_app):
    cfg = write_config(place_op.parent.parent, {"filter": {"c_single": 0.0, "c_single_target": 1.0},
                                                "camera": {"fov_h_deg": 20.0, "fov_v_deg": 15.0}})
    res = cli_runner.invoke(cli_app, ["filter", str(place_op), "--config", str(cfg)])
    assert res.exit_code == 2, res.output
    assert "filter.c_single_target" in res.output


def test_missing_poses_is_exit_2(tmp_path, cli_runner, cli_app):
    op = make_synthetic_op(tmp_path, kind="pick", K=5)
    cfg = write_config(op.parent.parent)
    res = cli_runner.invoke(cli_app, ["filter", str(op), "--config", str(cfg)])
    assert res.exit_code == 2 and "sample-poses" in res.output
