"""Forward kinematics against docs/robots.md's figures and PyBullet's own FK; boxes, sweeps, helpers."""

import numpy as np
import pytest

from viewsel.geometry.transforms import obb_corners, rot_z, rpy_to_matrix
from viewsel.robots import load_robot, planar_base2world
from viewsel.robots.kinematics import obb_overlap
from viewsel.robots.urdf import matrix_to_rpy


@pytest.fixture(scope="module")
def kr60():
    return load_robot("kr60_3_tracked")


@pytest.fixture(scope="module")
def tb3():
    return load_robot("turtlebot3_omx_d435")


def _in_arm_base(model, q, frame):
    P = model.link_poses(q)
    return (np.linalg.inv(P["base_link"][0]) @ P[frame][0])[:3, 3]


def test_kr60_joints_and_limits_match_robots_md(kr60):
    assert kr60.joint_names == ("a1", "a2", "a3", "a4", "a5", "a6")
    np.testing.assert_allclose(np.degrees(kr60.lower), [-185, -135, -120, -350, -119, -350], atol=1e-4)
    np.testing.assert_allclose(np.degrees(kr60.upper), [185, 35, 158, 350, 119, 350], atol=1e-4)
    np.testing.assert_allclose(np.degrees(kr60.max_velocity), [128, 102, 128, 260, 245, 322], atol=1e-4)


def test_kr60_zero_pose_flange_and_wrist(kr60):
    np.testing.assert_allclose(_in_arm_base(kr60, np.zeros(6), "link_6"), [2.19, 0, 0.96], atol=1e-9)
    np.testing.assert_allclose(_in_arm_base(kr60, np.zeros(6), "link_5"), [2.02, 0, 0.96], atol=1e-9)


def test_kr60_wrist_centre_at_full_stretch_is_the_reach(kr60):
    # a3 turns the forearm (offset 0.145 m up) into line with the upper arm: the arm is straight.
    a3 = np.arctan2(0.145, 0.82)
    q = np.array([0.0, 0.0, a3, 0.0, 0.0, 0.0])
    wrist = _in_arm_base(kr60, q, "link_5")
    assert np.hypot(wrist[0], wrist[1]) == pytest.approx(0.35 + 0.85 + np.hypot(0.82, 0.145), abs=1e-9)
    assert np.hypot(wrist[0], wrist[1]) == pytest.approx(2.0327, abs=1e-4)
    assert wrist[2] == pytest.approx(0.815, abs=1e-9)
    # the same distance from the A1 axis whatever a1 is
    q[0] = 1.1
    wrist = _in_arm_base(kr60, q, "link_5")
    assert np.hypot(wrist[0], wrist[1]) == pytest.approx(2.0327, abs=1e-4)


def test_kr60_home_pose_points_the_upper_arm_up(kr60):
    q = np.radians([0, -90, 90, 0, 0, 0])
    elbow = _in_arm_base(kr60, q, "link_3")
    np.testing.assert_allclose(elbow, [0.35, 0, 0.815 + 0.85], atol=1e-9)


def test_kr60_tool_frame_is_along_tool0_z(kr60):
    P = kr60.link_poses(np.zeros(6))
    tool0, tcp = P["tool0"][0], P["gripper_tcp"][0]
    np.testing.assert_allclose(tool0[:3, 2], P["link_6"][0][:3, 0], atol=1e-12)  # tool0 +z = flange normal
    np.testing.assert_allclose(tcp[:3, 3], tool0[:3, 3] + 0.15 * tool0[:3, 2], atol=1e-12)
    np.testing.assert_allclose(tcp[:3, :3], tool0[:3, :3], atol=1e-12)


def test_omx_end_effector_at_zero_pose(tb3):
    T = tb3.frame_pose("end_effector_link", np.zeros(4))[0]
    np.testing.assert_allclose(T[:3, 3], [0.194, 0, 0.3055], atol=1e-9)


def test_omx_end_effector_at_most_0551_high(tb3):
    from scipy.optimize import minimize

    rng = np.random.default_rng(3)
    q = rng.uniform(tb3.lower, tb3.upper, (50000, 4))
    z = tb3.frame_pose("end_effector_link", q)[:, 2, 3]
    best = -np.inf
    for start in q[np.argsort(z)[-5:]]:
        res = minimize(lambda x: -tb3.frame_pose("end_effector_link", x)[0, 2, 3], start,
                       bounds=list(zip(tb3.lower, tb3.upper)))
        best = max(best, -res.fun)
    assert 0.550 <= best <= 0.5520


def test_camera_optical_frame_is_opencv_on_link5(tb3):
    rng = np.random.default_rng(4)
    q = rng.uniform(tb3.lower, tb3.upper, (20, 4))
    P = tb3.link_poses(q, planar_base2world(1.0, 2.0, 0.3))
    cam, l5 = P["camera_optical_frame"], P["link5"]
    np.testing.assert_allclose(cam[:, :3, 2], l5[:, :3, 0], atol=1e-12)   # optical axis = link5 +x
    np.testing.assert_allclose(cam[:, :3, 0], -l5[:, :3, 1], atol=1e-12)  # right = link5 -y
    np.testing.assert_allclose(cam[:, :3, 1], -l5[:, :3, 2], atol=1e-12)  # down = link5 -z
    offset = np.einsum("mji,mj->mi", l5[:, :3, :3], cam[:, :3, 3] - l5[:, :3, 3])
    np.testing.assert_allclose(offset, np.tile([0.06, 0, 0.05], (20, 1)), atol=1e-12)


@pytest.mark.parametrize("name", ["kr60_3_tracked", "turtlebot3_omx_d435"])
def test_numpy_fk_equals_pybullet_fk(name):
    from viewsel.robots.pybullet_world import World

    model = load_robot(name)
    rng = np.random.default_rng(5)
    base = planar_base2world(1.5, -0.7, 2.1)[0]
    base[2, 3] = 0.25
    Q = rng.uniform(model.lower, model.upper, (40, model.n_joints))
    P = model.link_poses(Q, base)
    with World() as world:
        robot = world.add_robot(model, base)
        for k, q in enumerate(Q):
            robot.set_q(q)
            for link in model.link_names:
                np.testing.assert_allclose(robot.link_pose(link), P[link][k], atol=1e-6, err_msg=link)


def test_vectorised_shapes_and_broadcasting(kr60):
    rng = np.random.default_rng(6)
    Q = rng.uniform(kr60.lower, kr60.upper, (7, 6))
    B = planar_base2world(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7), rng.uniform(-3, 3, 7))
    P = kr60.link_poses(Q, B)
    assert set(P) == set(kr60.link_names)
    assert all(T.shape == (7, 4, 4) for T in P.values())
    for k in range(7):
        Pk = kr60.link_poses(Q[k], B[k])
        np.testing.assert_allclose(Pk["gripper_tcp"][0], P["gripper_tcp"][k], atol=1e-12)
    assert kr60.link_poses(Q[0], B)["link_3"].shape == (7, 4, 4)
    assert kr60.link_poses(Q, B[0])["link_3"].shape == (7, 4, 4)
    np.testing.assert_allclose(kr60.frame_pose("link_4", Q, B), P["link_4"], atol=1e-12)
    np.testing.assert_allclose(P["base_footprint"], B)


def test_collision_boxes_are_the_link_boxes_in_world(kr60, tb3):
    rng = np.random.default_rng(7)
    Q = rng.uniform(kr60.lower, kr60.upper, (5, 6))
    names, c, R, e = kr60.collision_boxes(Q)
    assert names == kr60.box_names and "gripper" in names and "gripper_tcp" not in names
    assert c.shape == (5, len(names), 3) and R.shape == (5, len(names), 3, 3) and e.shape == (len(names), 3)
    i = names.index("link_2")
    np.testing.assert_allclose(e[i], [1.17, 0.42, 0.39])
    T = kr60.link_poses(Q)["link_2"]
    np.testing.assert_allclose(c[:, i], T[:, :3, 3] + T[:, :3, :3] @ [0.41, -0.30, 0.0], atol=1e-12)
    np.testing.assert_allclose(R[:, i], T[:, :3, :3], atol=1e-12)
    g = names.index("gripper")
    np.testing.assert_allclose(sorted(e[g]), sorted([0.6, 0.4, 0.15]))
    # a cylinder becomes its bounding box: the wheel (r 0.033, length 0.018, axis along base_link y)
    names, c, R, e = tb3.collision_boxes(np.zeros(4))
    w = names.index("wheel_left_link")
    np.testing.assert_allclose(e[w], [0.066, 0.066, 0.018])
    np.testing.assert_allclose(np.abs(R[0, w][:, 2]), [0, 1, 0], atol=1e-12)


def test_planar_base2world():
    T = planar_base2world([1.0, 2.0], [3.0, 4.0], [0.0, np.pi / 2])
    assert T.shape == (2, 4, 4)
    np.testing.assert_allclose(T[1, :3, :3], rot_z(np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 3], [[1, 3, 0], [2, 4, 0]])
    assert planar_base2world(0.0, 0.0, 0.0).shape == (1, 4, 4)


def test_obb_overlap():
    I = np.eye(3)
    e = np.ones(3)
    assert obb_overlap(np.zeros(3), I, e, np.array([0.99, 0, 0]), I, e)
    assert not obb_overlap(np.zeros(3), I, e, np.array([1.01, 0, 0]), I, e)
    R = rot_z(np.pi / 4)
    # rotated 45 degrees, a unit cube reaches sqrt(2)/2 along x
    assert obb_overlap(np.zeros(3), I, e, np.array([0.5 + 0.70, 0, 0]), R, e)
    assert not obb_overlap(np.zeros(3), I, e, np.array([0.5 + 0.72, 0, 0]), R, e)


def test_self_collision_pairs_skip_adjacent_and_touching(kr60):
    pairs = set(kr60.self_collision_pairs())
    assert ("link_1", "link_3") in pairs and ("link_2", "link_4") in pairs and ("base_link", "gripper") in pairs
    assert ("link_2", "link_3") not in pairs          # adjacent
    assert ("track_left", "base_link") not in pairs   # one rigid group
    assert ("base_link", "link_2") not in pairs       # their boxes overlap at the zero pose


def test_sweep_radii_bound_the_motion_of_every_box_corner(kr60):
    rng = np.random.default_rng(8)
    radii = kr60.sweep_radii()
    q0 = rng.uniform(kr60.lower, kr60.upper, (300, 6))
    dq = rng.normal(0, 0.01, (300, 6))
    _, c0, R0, e = kr60.collision_boxes(q0)
    _, c1, R1, _ = kr60.collision_boxes(q0 + dq)
    moved = np.linalg.norm(obb_corners(c1, R1, np.broadcast_to(e, c1.shape)) -
                           obb_corners(c0, R0, np.broadcast_to(e, c0.shape)), axis=-1).max(axis=(1, 2))
    bound = np.abs(dq) @ radii
    # first-order bound: allow the second-order term of a 0.01 rad step
    assert np.all(moved <= bound * 1.02 + 1e-6)
    with_load = kr60.sweep_radii("gripper_tcp", 1.3)
    assert np.all(with_load >= radii) and with_load[0] > radii[0]


def test_wrap_into_limits(kr60):
    q = kr60.wrap_into_limits(np.array([7.0, 0.0, 0.0, -7.0, 3.0, 13.0]))
    np.testing.assert_allclose(q[[0, 3, 5]], [7 - 2 * np.pi, -7 + 2 * np.pi, 13 - 4 * np.pi])
    assert q[4] == pytest.approx(kr60.upper[4])  # no whole turn brings 3.0 into +-119 deg: clipped
    assert kr60.within_limits(q)


def test_rpy_round_trip():
    rng = np.random.default_rng(9)
    for rpy in rng.uniform(-3, 3, (50, 3)):
        R = rpy_to_matrix(rpy)
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-10)
    R = rpy_to_matrix([0.3, np.pi / 2, 0.2])
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-10)


def test_jacobian_matches_finite_differences_and_refine_ik_converges(kr60):
    rng = np.random.default_rng(10)
    base = planar_base2world(0.5, 0.2, 0.4)[0]
    for q in rng.uniform(kr60.lower / 2, kr60.upper / 2, (5, 6)):
        T, Jac = kr60.jacobian("gripper_tcp", q, base)
        np.testing.assert_allclose(T, kr60.frame_pose("gripper_tcp", q, base)[0], atol=1e-12)
        h = 1e-6
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            T1 = kr60.frame_pose("gripper_tcp", q + dq, base)[0]
            np.testing.assert_allclose((T1[:3, 3] - T[:3, 3]) / h, Jac[:3, j], atol=1e-5)
            dR = (T1[:3, :3] @ T[:3, :3].T - np.eye(3)) / h  # skew(omega)
            np.testing.assert_allclose([dR[2, 1], dR[0, 2], dR[1, 0]], Jac[3:, j], atol=1e-5)
        target = kr60.frame_pose("gripper_tcp", q + rng.normal(0, 0.05, 6), base)[0]
        q2 = kr60.refine_ik("gripper_tcp", target, q, base)
        np.testing.assert_allclose(kr60.frame_pose("gripper_tcp", q2, base)[0], target, atol=1e-8)
