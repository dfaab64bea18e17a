"""Transforms, quaternions and boxes: conventions checked by hand-known answers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viewsel.geometry import transforms as g
from viewsel.io.errors import ViewselError

angles = st.floats(-np.pi, np.pi, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(angles, angles, angles)
def test_quaternion_round_trip(r, p, y):
    R = g.rpy_to_matrix((r, p, y))
    q = g.matrix_to_quat(R)
    assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1)
    assert np.allclose(g.quat_to_matrix(q), R, atol=1e-9)


def test_quaternion_order_is_wxyz():
    # 90 deg about z: (w, x, y, z) = (cos 45, 0, 0, sin 45)
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(g.quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0])


def test_invert_and_transform_points():
    T = g.make_transform(g.rot_z(0.3) @ g.rot_x(-1.1), [1, 2, 3])
    p = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(g.transform_points(g.invert_transform(T), g.transform_points(T, p)), p)
    assert np.allclose(g.invert_transform(T[None])[0] @ T, np.eye(4))


def test_check_transform_rejects_bad_input():
    with pytest.raises(ViewselError, match="4 x 4"):
        g.check_transform(np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(ViewselError, match="rigid"):
        g.check_transform(bad)


def test_obb_corner_order_matches_design():
    c = g.obb_corners(np.zeros(3), np.eye(3), np.array([2.0, 4.0, 6.0]))
    assert c.shape == (8, 3)
    assert np.allclose(c[0], [-1, -2, -3]) and np.allclose(c[1], [-1, -2, 3])
    assert np.allclose(c[2], [-1, 2, -3]) and np.allclose(c[7], [1, 2, 3])
    R = g.rot_z(np.pi / 2)
    c2 = g.obb_corners(np.array([1.0, 0, 0]), R, np.array([2.0, 4.0, 6.0]))
    assert np.allclose(c2[0], [1 + 2, -1, -3])


def test_envelope_points_state_major():
    K, L = 3, 2
    center = np.zeros((K, L, 3))
    center[:, :, 0] = np.arange(K)[:, None] * 10 + np.arange(L)[None, :]
    rot = np.broadcast_to(np.eye(3), (K, L, 3, 3))
    pts = g.envelope_points(center, rot, np.ones((L, 3)))
    assert pts.shape == (8 * K * L, 3)
    # point index = (k * L + l) * 8 + corner
    assert np.isclose(pts[(2 * L + 1) * 8 + 7][0], 21 + 0.5)


def test_surface_points_lie_on_the_box_surface():
    R = g.rot_z(0.4) @ g.rot_y(0.2)
    ext = np.array([1.0, 0.5, 0.2])
    pts = g.obb_surface_points(np.array([1.0, 2.0, 3.0]), R, ext, 0.05)
    local = (pts - [1, 2, 3]) @ R
    on_face = np.isclose(np.abs(local), ext / 2, atol=1e-9).any(axis=1)
    assert on_face.all() and np.all(np.abs(local) <= ext / 2 + 1e-9)


def test_frame_from_normal_is_element_frame():
    R = g.frame_from_normal([0, -1, 0])
    assert np.allclose(R[:, 1], [0, -1, 0]) and np.allclose(R[:, 2], [0, 0, 1])
    assert np.isclose(np.linalg.det(R), 1)
    with pytest.raises(ViewselError):
        g.frame_from_normal([0, 0, 0])
