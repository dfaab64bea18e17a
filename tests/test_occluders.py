"""Sight lines against shapes outside the BIM (src/viewsel/geometry/occluders.py): answers known by hand, then
against brute force on random scenes."""

import numpy as np
import pytest

from viewsel.geometry import occluders
from viewsel.geometry.transforms import rot_z

CAMERA = np.array([0.0, 0.0, 1.0])
TARGET = np.array([4.0, 0.0, 1.0])


def _person(x: float, y: float, radius: float = 0.25, height: float = 1.8):
    """A standing person's capsule axis: from the floor plus the radius to the height less it."""
    return np.array([x, y, radius]), np.array([x, y, height - radius]), radius


@pytest.mark.parametrize("x, y, blocked", [
    (2.0, 0.0, True),     # between camera and element
    (2.0, 0.2, True),     # 0.2 m off the line, radius 0.25
    (2.0, 0.3, False),    # 0.3 m off: beside it
    (5.0, 0.0, False),    # behind the element
    (-1.0, 0.0, False),   # behind the camera
    (4.0, 0.0, True),     # standing on the target point: it is inside the person
])
def test_a_person_between_camera_and_element_hides_it_and_beside_it_does_not(x, y, blocked):
    p, q, r = _person(x, y)
    assert occluders.capsule_blocks(CAMERA, TARGET, p, q, r)[0] == blocked


def test_a_capsule_blocks_with_its_rounded_ends():
    # an axis ending 0.3 m above the sight line misses it with radius 0.25; ending 0.2 m above, its cap hits
    assert not occluders.capsule_blocks(CAMERA, TARGET, [2.0, 0.0, 1.3], [2.0, 0.0, 2.0], 0.25)[0]
    assert occluders.capsule_blocks(CAMERA, TARGET, [2.0, 0.0, 1.2], [2.0, 0.0, 2.0], 0.25)[0]
    # a sight line that only touches the surface is not blocked
    assert not occluders.capsule_blocks(CAMERA, TARGET, [2.0, 0.25, 0.0], [2.0, 0.25, 2.0], 0.25)[0]


def _point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, S) distance of S points x (S, 3) to each segment a_i b_i, by projection clamped to the segment."""
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    rel = x[None, :, :] - a[:, None, :]
    s = np.clip(np.einsum("isk,ik->is", rel, d) / dd[:, None], 0.0, 1.0)
    return np.linalg.norm(rel - s[:, :, None] * d[:, None, :], axis=2)


def test_segment_distance_matches_brute_force_on_random_segments():
    # brute force: the nearest of 2001 points along p q to each segment a_i b_i; the distance is 1-Lipschitz in
    # the point, so the sampled minimum is within half a sample spacing above the true one
    rng = np.random.default_rng(4)
    s = np.linspace(0.0, 1.0, 2001)
    for _ in range(40):
        a, b = rng.uniform(-2, 2, (200, 3)), rng.uniform(-2, 2, (200, 3))
        p, q = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        if rng.random() < 0.2:
            q = p.copy()                                         # a point
        if rng.random() < 0.2:
            b = a + np.outer(rng.uniform(-1, 1, 200), q - p)      # parallel to the axis
        got = occluders.segment_segment_distance(a, b, p, q)
        brute = _point_segment_distance(p + s[:, None] * (q - p), a, b).min(axis=1)
        half_step = 0.5 * np.linalg.norm(q - p) / 2000
        assert np.all(got <= brute + 1e-9) and np.all(brute - got <= half_step + 1e-9)


def test_a_wall_between_camera_and_element_hides_it():
    wall = dict(center=[2.0, 0.0, 1.0], rotation=np.eye(3), extent=[0.2, 3.0, 2.0])
    assert occluders.box_blocks(CAMERA, TARGET, **wall)[0]
    assert not occluders.box_blocks(CAMERA, [1.5, 0.0, 1.0], **wall)[0]            # the element before the wall
    assert occluders.box_blocks([0, 1.2, 1.0], [4, 1.2, 1.0], **wall)[0]           # inside its 3 m width
    assert not occluders.box_blocks([0, 1.6, 1.0], [4, 1.6, 1.0], **wall)[0]       # past its edge
    assert not occluders.box_blocks([0, 0, 2.0], [4, 0, 2.0], **wall)[0]           # along its top face: a touch
    assert occluders.box_blocks([2.0, 0.0, 1.0], TARGET, **wall)[0]                # starting inside it


def test_a_turned_box_is_tested_in_its_own_frame():
    # a 2 x 0.2 m pallet turned 90 degrees stands across the sight line; unturned it lies along it, beside it
    along = dict(center=[2.0, 0.6, 1.0], extent=[2.0, 0.2, 0.5])
    assert not occluders.box_blocks(CAMERA, TARGET, rotation=np.eye(3), **along)[0]
    assert occluders.box_blocks(CAMERA, TARGET, rotation=rot_z(np.pi / 2), **along)[0]


def test_box_matches_point_sampling_on_random_boxes():
    rng = np.random.default_rng(7)
    for _ in range(30):
        R = rot_z(rng.uniform(0, np.pi))
        center, extent = rng.uniform(-1, 1, 3), rng.uniform(0.3, 1.5, 3)
        a, b = rng.uniform(-3, 3, (300, 3)), rng.uniform(-3, 3, (300, 3))
        s = np.linspace(0.0, 1.0, 2001)
        local = ((a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]) - center) @ R
        inside = np.all(np.abs(local) < 0.5 * extent - 1e-6, axis=2).any(axis=1)
        got = occluders.box_blocks(a, b, center, R, extent)
        assert np.all(got[inside])                      # every sampled hit is found
        # a miss by sampling is a hit only where the segment crosses a corner region thinner than a sample
        thin = got & ~inside
        assert thin.mean() < 0.01


def test_points_a_sensor_saw_hide_what_lies_behind_them():
    # a column of points 2 m out, 5 cm apart: a ball of 4 cm round each
    column = np.column_stack([np.full(40, 2.0), np.zeros(40), np.linspace(0.0, 2.0, 40)])
    assert occluders.cloud_blocks(CAMERA, TARGET, column, 0.04)[0]
    assert not occluders.cloud_blocks(CAMERA, TARGET, column + [0.0, 0.1, 0.0], 0.04)[0]
    assert not occluders.cloud_blocks(CAMERA, TARGET, column + [3.0, 0.0, 0.0], 0.04)[0]  # beyond the element
    assert not occluders.cloud_blocks(CAMERA, TARGET, np.zeros((0, 3)), 0.04)[0]


def test_the_cloud_test_is_the_same_in_small_blocks(monkeypatch):
    rng = np.random.default_rng(2)
    a, b = rng.uniform(-2, 2, (500, 3)), rng.uniform(-2, 2, (500, 3))
    pts = rng.uniform(-2, 2, (300, 3))
    whole = occluders.cloud_blocks(a, b, pts, 0.1)
    monkeypatch.setattr(occluders, "CLOUD_CHUNK", 1000)
    assert np.array_equal(occluders.cloud_blocks(a, b, pts, 0.1), whole)
    # and each answer is the brute-force one: the nearest point to the segment closer than the radius
    d = np.array([occluders.segment_segment_distance(a, b, p, p) for p in pts]).min(axis=0)
    assert np.array_equal(whole, d < 0.1 - 1e-9)
