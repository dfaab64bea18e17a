"""Joint-space motion helpers: interpolation, check spacing, timing, search bounds, RRT-Connect, straight tool lines."""

import numpy as np
import pytest

from viewsel.planning import motion


def test_interpolate_bounds_the_joint_step_and_keeps_vertices():
    path = np.array([[0.0, 0.0], [0.3, -0.1], [0.3, 0.5]])
    out = motion.interpolate(path, 0.05)
    assert np.max(np.abs(np.diff(out, axis=0))) <= 0.05 + 1e-12
    for v in path:
        assert np.any(np.all(np.isclose(out, v), axis=1))
    assert len(out) == 1 + 6 + 12
    np.testing.assert_array_equal(motion.interpolate(path[:1], 0.05), path[:1])


def test_motion_states_bound_the_sweep():
    radii = np.array([2.0, 1.0, 0.5])
    a, b = np.zeros(3), np.array([0.1, -0.2, 0.3])
    states = motion.motion_states(a, b, radii, 0.01)
    steps = np.diff(np.vstack([a, states]), axis=0)
    assert np.all(np.abs(steps) @ radii <= 0.01 + 1e-12)
    np.testing.assert_allclose(states[-1], b)
    assert len(states) == int(np.ceil((0.2 + 0.2 + 0.15) / 0.01))
    assert len(motion.motion_states(a, a, radii, 0.01)) == 1


def test_time_stamps_follow_the_slowest_joint():
    q = np.array([[0.0, 0.0], [1.0, 0.1], [1.0, 1.1]])
    t = motion.time_stamps(q, np.array([2.0, 0.5]))
    np.testing.assert_allclose(t, [0.0, 0.5, 2.5])


def test_planning_bounds_hold_wide_joints_near_start_and_goal():
    lo, hi = np.array([-3.0, -6.1]), np.array([3.0, 6.1])
    blo, bhi = motion.planning_bounds(np.array([0.0, 0.5]), np.array([1.0, 1.0]), lo, hi)
    np.testing.assert_allclose(blo, [-3.0, 0.5 - np.pi])
    np.testing.assert_allclose(bhi, [3.0, 1.0 + np.pi])


def _wall(q):
    """Free unless inside the wall |x| < 0.2, y > -0.5 of the square [-1, 1]^2."""
    return not (abs(q[0]) < 0.2 and q[1] > -0.5)


def test_rrt_connect_goes_around_a_wall_and_is_seeded():
    lo, hi = -np.ones(2), np.ones(2)
    radii = np.ones(2)
    a, b = np.array([-0.8, 0.8]), np.array([0.8, 0.8])
    r1 = motion.rrt_connect(_wall, a, b, lo, hi, radii, 0.01, 5.0, seed=11)
    r2 = motion.rrt_connect(_wall, a, b, lo, hi, radii, 0.01, 5.0, seed=11)
    np.testing.assert_array_equal(r1.path, r2.path)
    np.testing.assert_array_equal(r1.path[0], a)
    np.testing.assert_array_equal(r1.path[-1], b)
    assert r1.checks > 0 and r1.raw_states >= 2
    assert motion.check_path(_wall, r1.path, radii, 0.005) is None
    assert np.min(r1.path[:, 1]) < -0.5  # it went below the wall


def test_rrt_connect_fails_when_the_goal_is_walled_in():
    def boxed(q):
        return not (0.4 < q[0] < 0.9 and abs(q[1]) < 0.5 and not (0.5 < q[0] < 0.8 and abs(q[1]) < 0.3))

    with pytest.raises(motion.PlanningFailed):
        motion.rrt_connect(boxed, np.array([-0.8, 0.0]), np.array([0.65, 0.0]), -np.ones(2), np.ones(2), np.ones(2),
                           0.01, 0.2, seed=3)


def test_check_path_finds_the_blocked_step():
    path = np.array([[-0.8, 0.0], [-0.5, 0.0], [0.5, 0.0], [0.8, 0.0]])
    assert motion.check_path(_wall, path, np.ones(2), 0.01) == 1
    assert motion.check_path(_wall, np.array([[0.0, 0.0]]), np.ones(2), 0.01) == 0


def _planar_arm():
    """A 2R planar arm (links 1 and 1): fk q -> pose, and its elbow-down IK."""
    def fk(q):
        T = np.eye(4)
        a = q[0] + q[1]
        T[:3, 3] = [np.cos(q[0]) + np.cos(a), np.sin(q[0]) + np.sin(a), 0.0]
        T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        return T

    def ik(T, seed):
        x, y = T[0, 3], T[1, 3]
        c = (x * x + y * y - 2) / 2
        if abs(c) > 1:
            return None
        q2 = np.arccos(c)
        q1 = np.arctan2(y, x) - np.arctan2(np.sin(q2), 1 + np.cos(q2))
        return np.array([q1, q2])

    return fk, ik


def test_straight_line_keeps_the_tool_on_the_line():
    fk, ik = _planar_arm()
    T0, T1 = np.eye(4), np.eye(4)
    T0[:3, 3] = [1.6, -0.4, 0]
    T1[:3, 3] = [0.9, 0.9, 0]
    q0 = ik(T0, None)
    states = motion.straight_line(ik, fk, T0, T1, q0, 0.05, 1e-3)
    assert states is not None
    assert np.max(np.abs(np.diff(states, axis=0))) <= 0.05 + 1e-12
    p = np.array([fk(q)[:3, 3] for q in states])
    d = (T1[:3, 3] - T0[:3, 3]) / np.linalg.norm(T1[:3, 3] - T0[:3, 3])
    off = (p - T0[:3, 3]) - np.outer((p - T0[:3, 3]) @ d, d)
    assert np.max(np.linalg.norm(off, axis=1)) < 1e-9  # waypoints lie on the line
    mid = np.array([fk(0.5 * (a + b))[:3, 3] for a, b in zip(states[:-1], states[1:])])
    off = (mid - T0[:3, 3]) - np.outer((mid - T0[:3, 3]) @ d, d)
    assert np.max(np.linalg.norm(off, axis=1)) <= 1e-3  # and so do the joint-space midpoints, within tolerance
    np.testing.assert_allclose(fk(states[-1])[:3, 3], T1[:3, 3], atol=1e-12)
    T2 = np.eye(4)
    T2[:3, 3] = [2.5, 0.0, 0]  # out of reach half-way
    assert motion.straight_line(ik, fk, T0, T2, q0, 0.05, 1e-3) is None
