"""The supervising drone `quadrotor_d435`: its URDF against docs/robots.md (joints, limits, frame sizes), the
camera's forward kinematics worked out by hand, the gimbal's sign, the camera clear of the airframe at every
altitude and pitch, and PyBullet's forward kinematics."""

import math

import numpy as np
import pytest

from viewsel.robots import BUILTIN_ROBOTS, URDF_DIR, load_robot, planar_base2world
from viewsel.robots.kinematics import obb_overlap
from viewsel.stages.sample_poses import _arm_and_body_boxes, arm_box_checks

# docs/robots.md, quadrotor_d435
ALTITUDE = (0.3, 8.0)
PITCH_UP, PITCH_DOWN = -math.radians(30), math.radians(90)
"""gimbal_pitch limits: positive pitch tilts the optical axis down."""
PITCH_AXIS = np.array([0.10, 0.0, -0.16])
"""the pitch axis in the body frame (mount 0.10 forward, 0.045 down; axis 0.115 under the mount)"""
CAMERA_ARM = 0.02
"""camera_link (and camera_optical_frame) this far in front of the pitch axis along the gimbal's +x"""
BODY_BOX = np.array([0.55, 0.55, 0.20])
D435_BOX = np.array([0.025, 0.09, 0.025])


@pytest.fixture(scope="module")
def drone():
    return load_robot("quadrotor_d435")


def _camera_by_hand(h, pitch):
    """(position (3,), optical axis (3,)) in base_footprint at q = [h, pitch]."""
    forward = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    return np.array([0.0, 0.0, h]) + PITCH_AXIS + CAMERA_ARM * forward, forward


def test_builtin_name_links_and_joints(drone):
    assert BUILTIN_ROBOTS["quadrotor_d435"] == "quadrotor_d435.urdf"
    assert drone.urdf_path == (URDF_DIR / "quadrotor_d435.urdf").resolve()
    assert drone.name == "quadrotor_d435"
    assert drone.root_link == "base_footprint"
    assert drone.joint_names == ("altitude", "gimbal_pitch")
    assert drone.joint_types == ("prismatic", "revolute")
    for link in ("body", "gimbal_mount", "gimbal_link", "camera_link", "camera_optical_frame"):
        assert drone.has_frame(link), link
    assert drone.parent_link("body") == "base_footprint"
    assert "base_footprint" not in drone.box_names  # the floor frame has no collision geometry
    assert drone.chain_joints("camera_optical_frame") == ["altitude", "gimbal_pitch"]


def test_limits_and_speeds(drone):
    np.testing.assert_allclose(drone.lower, [ALTITUDE[0], PITCH_UP], atol=1e-12)
    np.testing.assert_allclose(drone.upper, [ALTITUDE[1], PITCH_DOWN], atol=1e-12)
    np.testing.assert_allclose(drone.max_velocity, [2.0, 3.0])
    assert drone.within_limits([1.0, math.radians(89)]) and not drone.within_limits([1.0, math.radians(-31)])
    assert not drone.within_limits([0.2, 0.0]) and not drone.within_limits([8.1, 0.0])


def test_collision_boxes(drone):
    boxes = dict(zip(drone.box_names, range(len(drone.box_names))))
    np.testing.assert_allclose(drone.box_extent[boxes["body"]], BODY_BOX)
    np.testing.assert_allclose(drone.box_local_center[boxes["body"]], 0.0)
    np.testing.assert_allclose(drone.box_extent[boxes["camera_link"]], D435_BOX)
    # the body origin is the altitude: the body's box is centred h above the floor
    _, c, _, _ = drone.collision_boxes([2.5, 0.0])
    np.testing.assert_allclose(c[0, boxes["body"]], [0, 0, 2.5], atol=1e-12)


@pytest.mark.parametrize("h", [0.3, 1.0, 2.75, 8.0])
def test_level_camera_looks_forward(drone, h):
    T = drone.frame_pose("camera_optical_frame", [h, 0.0])[0]
    np.testing.assert_allclose(T[:3, 3], [0.12, 0.0, h - 0.16], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)   # optical axis: the base's +x
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # image right: the base's right (-y)
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image down: down
    np.testing.assert_allclose(drone.frame_pose("camera_link", [h, 0.0])[0][:3, 3], T[:3, 3], atol=1e-12)


def test_pitch_down_limit_looks_at_the_floor(drone):
    T = drone.frame_pose("camera_optical_frame", [2.0, drone.upper[1]])[0]
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(T[:3, 3], [0.10, 0.0, 2.0 - 0.18], atol=1e-9)
    # the image's right stays the base's right, its "down" (+y) is now the base's backward direction
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(T[:3, 1], [-1, 0, 0], atol=1e-9)


def test_positive_pitch_tilts_down_negative_up(drone):
    for pitch in np.linspace(drone.lower[1], drone.upper[1], 13):
        T = drone.frame_pose("camera_optical_frame", [1.5, pitch])[0]
        p, axis = _camera_by_hand(1.5, pitch)
        np.testing.assert_allclose(T[:3, 3], p, atol=1e-12)
        np.testing.assert_allclose(T[:3, 2], axis, atol=1e-12)
        assert T[1, 2] == pytest.approx(0.0, abs=1e-12)  # pitch never turns the view sideways
    down = drone.frame_pose("camera_optical_frame", [1.5, math.radians(20)])[0]
    up = drone.frame_pose("camera_optical_frame", [1.5, math.radians(-20)])[0]
    assert down[2, 2] == pytest.approx(-math.sin(math.radians(20)))
    assert up[2, 2] == pytest.approx(math.sin(math.radians(20)))
    top = drone.frame_pose("camera_optical_frame", [1.5, drone.lower[1]])[0]
    assert math.degrees(math.asin(top[2, 2])) == pytest.approx(30.0)


def test_base_pose_carries_the_camera(drone):
    B = planar_base2world(3.0, -1.0, math.radians(90))[0]
    T = drone.frame_pose("camera_optical_frame", [2.0, 0.0], B)[0]
    np.testing.assert_allclose(T[:3, 3], [3.0, -1.0 + 0.12, 2.0 - 0.16], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0], atol=1e-12)  # yaw 90 deg: looking along world +y


def _grid(drone, altitudes):
    pitches = np.linspace(drone.lower[1], drone.upper[1], 61)
    H, P = np.meshgrid(altitudes, pitches, indexing="ij")
    return np.column_stack([H.ravel(), P.ravel()])


def test_no_pose_rejected_as_self_collision_or_below_floor(drone):
    arm, body = _arm_and_body_boxes(drone)
    names = [drone.box_names[i] for i in arm]
    assert names == ["gimbal_link", "camera_link"]  # the boxes behind gimbal_pitch are the sampler's "arm"
    Q = _grid(drone, np.concatenate([[drone.lower[0]], np.linspace(0.5, 8.0, 16)]))
    below, self_hit = arm_box_checks(drone, Q)
    assert not below.any(), Q[below]
    assert not self_hit.any(), Q[self_hit]
    assert drone.self_collision_pairs() == []


def test_camera_clear_of_the_airframe_at_every_pitch(drone):
    """The sampler compares no box with the body (it moves on the altitude joint), so check the geometry itself:
    the camera and its cradle never touch the body's box or the mount's, with a 3 cm gap to the body."""
    idx = {n: i for i, n in enumerate(drone.box_names)}
    Q = _grid(drone, [0.3, 1.0, 6.0])
    _, c, R, e = drone.collision_boxes(Q)
    for moving in ("camera_link", "gimbal_link"):
        for fixed in ("body", "gimbal_mount"):
            i, k = idx[moving], idx[fixed]
            hit = [obb_overlap(c[m, i], R[m, i], e[i], c[m, k], R[m, k], e[k]) for m in range(len(Q))]
            assert not any(hit), (moving, fixed, Q[np.array(hit)])
    i = idx["camera_link"]
    corners = c[:, i, None, :] + np.einsum("mij,kj->mki", R[:, i], np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * e[i] / 2)
    body_bottom = Q[:, 0] - BODY_BOX[2] / 2
    gap = body_bottom - corners[..., 2].max(axis=1)
    assert gap.min() > 0.03
    # the pitch axis is fixed: the camera centre stays CAMERA_ARM from it
    axis_world = Q[:, 0, None] * np.array([0, 0, 1.0]) + PITCH_AXIS
    np.testing.assert_allclose(np.linalg.norm(c[:, i] - axis_world, axis=1), CAMERA_ARM, atol=1e-12)


def test_reach_bound_covers_the_camera(drone):
    first, bound = drone.reach("camera_optical_frame")
    assert first == "altitude"
    for q in _grid(drone, [0.3, 4.0]):
        joint = drone.link_poses(q)["body"][0][:3, 3]
        cam = drone.frame_pose("camera_optical_frame", q)[0][:3, 3]
        assert np.linalg.norm(cam - joint) <= bound + 1e-12


def test_numpy_fk_equals_pybullet_fk(drone):
    from viewsel.robots.pybullet_world import World

    rng = np.random.default_rng(11)
    base = planar_base2world(1.5, -0.7, 2.1)[0]
    Q = np.vstack([[[0.3, drone.lower[1]], [2.0, 0.0], [8.0, drone.upper[1]]],
                   rng.uniform(drone.lower, drone.upper, (20, drone.n_joints))])
    P = drone.link_poses(Q, base)
    with World() as world:
        robot = world.add_robot(drone, base)
        for k, q in enumerate(Q):
            robot.set_q(q)
            np.testing.assert_allclose(robot.q(), q, atol=1e-12)
            for link in ("body", "camera_link", "camera_optical_frame"):
                np.testing.assert_allclose(robot.link_pose(link), P[link][k], atol=1e-6, err_msg=f"{link} {q}")
            for link in drone.link_names:
                np.testing.assert_allclose(robot.link_pose(link), P[link][k], atol=1e-6, err_msg=link)


def test_pybullet_loads_grown_boxes(drone):
    """The collision world's box copy of the URDF (the checkers' form) loads with both joints too."""
    from viewsel.robots.pybullet_world import World

    base = planar_base2world(0.0, 0.0, 0.0)[0]
    with World() as world:
        robot = world.add_robot(drone, base, inflate=0.02)
        robot.set_q([3.0, 0.7])
        np.testing.assert_allclose(robot.link_pose("camera_link"),
                                   drone.frame_pose("camera_link", [3.0, 0.7], base)[0], atol=1e-6)
