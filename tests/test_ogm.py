"""Occupancy grid basics: indexing, voxelising, box queries, I/O."""

import numpy as np
import pytest

from viewsel.geometry import ogm
from viewsel.io.errors import ViewselError


def test_index_and_center_conventions():
    grid = ogm.empty_grid(np.zeros(3), np.ones(3), 0.1)
    assert grid.shape == (10, 10, 10)
    assert np.array_equal(grid.world_to_index([[0.05, 0.15, 0.999]]), [[0, 1, 9]])
    assert np.allclose(grid.index_to_center([[0, 1, 9]]), [[0.05, 0.15, 0.95]])
    assert list(grid.inside(np.array([[0, 0, 0], [10, 0, 0], [-1, 0, 0]]))) == [True, False, False]


def test_voxelize_points_marks_only_voxels_with_points():
    pts = np.array([[0.01, 0.01, 0.01], [0.55, 0.55, 0.55]])
    grid = ogm.voxelize_points(pts, 0.1, lo=np.zeros(3), hi=np.ones(3))
    assert grid.occupied.sum() == 2
    assert grid.occupied[0, 0, 0] and grid.occupied[5, 5, 5]


def test_any_occupied_in_box_uses_voxel_centres():
    grid = ogm.empty_grid(np.zeros(3), np.ones(3), 0.1)
    grid.occupied[5, 5, 5] = True  # centre (0.55, 0.55, 0.55)
    assert grid.any_occupied_in_box(np.full(3, 0.5), np.full(3, 0.6))
    assert not grid.any_occupied_in_box(np.full(3, 0.56), np.full(3, 0.9))
    assert not grid.any_occupied_in_box(np.full(3, 2.0), np.full(3, 3.0))


def test_grid_round_trip_and_missing_file(tmp_path):
    grid = ogm.voxelize_points(np.random.default_rng(1).random((50, 3)), 0.25)
    p = ogm.save_grid(tmp_path / "env_ogm.npz", grid)
    back = ogm.load_grid(p)
    assert np.array_equal(back.occupied, grid.occupied) and np.allclose(back.origin, grid.origin)
    assert back.voxel_size == pytest.approx(0.25)
    with pytest.raises(ViewselError, match="not found"):
        ogm.load_grid(tmp_path / "missing.npz")
