"""Tests of the scene model, surface sampling, M(E) voxelisation and the shapes the sample BIMs are made of."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from viewsel.io.files import write_json
from viewsel.bim.scene import Scene, SceneObject, grid_from_meshes, load_scene
from viewsel.geometry.sampling import sample_surface
from viewsel.bim.shapes import box_mesh, boxes_mesh, slab_mesh
from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import make_transform, rot_z
from viewsel.geometry.ogm import empty_grid


def test_unit_cube_voxelises_to_exactly_its_surface_shell():
    # a 1 m cube whose faces lie on voxel centres (x = 0.05 and 1.05 at 0.1 m voxels): M(E) is surface-only,
    # so the occupied set is the shell of an 11 x 11 x 11 block of voxels and the inside stays free
    v, f = box_mesh((1.0, 1.0, 1.0), make_transform(translation=(0.55, 0.55, 0.55)))
    grid = grid_from_meshes([(v, f)], lo=(0, 0, 0), hi=(1.1, 1.1, 1.1), voxel_size=0.1)
    assert grid.shape == (11, 11, 11)
    idx = np.indices(grid.shape).reshape(3, -1).T
    shell = np.any((idx == 0) | (idx == 10), axis=1).reshape(grid.shape)
    assert np.array_equal(grid.occupied, shell)
    assert int(grid.occupied.sum()) == 11 ** 3 - 9 ** 3
    assert not grid.occupied[5, 5, 5]


def test_grid_like_keeps_origin_shape_and_drops_outside_points():
    like = empty_grid(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.05)
    v, f = box_mesh((3.0, 0.2, 0.2), make_transform(translation=(0, 0, 0.5)))  # sticks out in x on both sides
    grid = grid_from_meshes([(v, f)], like=like)
    assert grid.shape == like.shape and np.allclose(grid.origin, like.origin) and grid.voxel_size == like.voxel_size
    assert grid.occupied.any()
    occ = grid.occupied_centers()
    assert occ[:, 0].min() > -1.0 and occ[:, 0].max() < 1.0


def test_grid_needs_a_voxel_size_or_a_template():
    v, f = box_mesh((1, 1, 1))
    with pytest.raises(ViewselError, match="voxel_size"):
        grid_from_meshes([(v, f)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sample_surface_leaves_no_gap_wider_than_the_spacing(seed):
    rng = np.random.default_rng(seed)
    v = rng.uniform(-1, 1, (3, 3)) * [2.0, 0.5, 1.0]
    f = np.array([[0, 1, 2]])
    spacing = 0.05
    pts = sample_surface(v, f, spacing)
    # dense random points on the same triangle: each must have a sample within the spacing
    ab = rng.uniform(0, 1, (5000, 2))
    ab[ab.sum(1) > 1] = 1 - ab[ab.sum(1) > 1]
    probe = v[0] + ab[:, :1] * (v[1] - v[0]) + ab[:, 1:] * (v[2] - v[0])
    d, _ = cKDTree(pts).query(probe)
    assert d.max() <= spacing
    # all samples lie on the triangle's plane
    n = np.cross(v[1] - v[0], v[2] - v[0])
    assert np.abs((pts - v[0]) @ (n / np.linalg.norm(n))).max() < 1e-9


def test_sample_surface_is_deterministic_and_handles_empty_meshes():
    v, f = box_mesh((1, 2, 3))
    assert np.array_equal(sample_surface(v, f, 0.1), sample_surface(v, f, 0.1))
    assert sample_surface(v, np.zeros((0, 3), dtype=int), 0.1).shape == (0, 3)
    with pytest.raises(ViewselError):
        sample_surface(v, f, 0.0)


def test_box_and_slab_meshes_are_closed_and_outward():
    v, f = box_mesh((1.0, 2.0, 3.0), make_transform(rot_z(0.3), (1, 2, 3)))
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume == pytest.approx(6.0)
    v, f = boxes_mesh([((1, 1, 1), None), ((1, 1, 1), make_transform(translation=(3, 0, 0)))])
    assert trimesh.Trimesh(v, f, process=False).volume == pytest.approx(2.0)
    v, f = slab_mesh([(0, 0, 4, 2), (0, 2, 2, 4)], [(0.5, 0.5, 0.8, 0.8)], z_bottom=-0.2, z_top=0.0)
    m = trimesh.Trimesh(v, f, process=True)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume == pytest.approx((12.0 - 0.09) * 0.2)
    assert v[:, 2].min() == -0.2 and v[:, 2].max() == 0.0


def _write_scene(run_dir, objects, polygons):
    bim = run_dir / "bim"
    (bim / "meshes").mkdir(parents=True)
    for o in objects:
        v, f = o.mesh_local()
        from viewsel.io.files import write_ply

        write_ply(bim / o.mesh, v, f)
    write_json(bim / "scene.json", "scene", {"source": {"format": "yaml"}, "objects": [o.to_json() for o in objects],
                                             "floor_polygons": polygons})


def test_load_scene_round_trip_and_accessors(tmp_path):
    v, f = box_mesh((1.2, 0.089, 2.4))
    pose = make_transform(rot_z(np.pi / 2), (1.0, 2.0, 1.2))
    objs = [
        SceneObject("floor", "as_built", "", "floor", "meshes/floor.ply", np.eye(4), _mesh_cache=box_mesh((4, 4, 0.2))),
        SceneObject("M1", "material", "frame", "", "meshes/M1.ply", pose, pick_direction=np.array([0, 1.0, 0]),
                    offset=0.0445, _mesh_cache=(v, f)),
        SceneObject("T2", "target", "frame", "", "meshes/T2.ply", pose, position=pose[:3, 3], normal=pose[:3, 1],
                    order=2, _mesh_cache=(v, f)),
        SceneObject("T1", "target", "frame", "", "meshes/T1.ply", pose, position=pose[:3, 3], normal=pose[:3, 1],
                    order=1, _mesh_cache=(v, f)),
    ]
    polygons = [{"exterior": [[0, 0], [4, 0], [4, 4], [0, 4]], "holes": [[[1, 1], [1, 2], [2, 2], [2, 1]]]}]
    _write_scene(tmp_path, objs, polygons)
    scene = load_scene(tmp_path)
    assert isinstance(scene, Scene)
    assert [t.name for t in scene.targets] == ["T1", "T2"]
    assert [m.name for m in scene.materials] == ["M1"] and [a.name for a in scene.as_built] == ["floor"]
    assert scene.floors[0].is_floor
    assert scene.floor_polygons[0].area == pytest.approx(15.0)
    m1 = scene.by_name("M1")
    assert m1.offset == pytest.approx(0.0445) and np.allclose(m1.pick_direction, [0, 1, 0])
    lv, lf = m1.mesh_local()
    wv, wf = m1.mesh_world()
    assert np.allclose(lv, v, atol=1e-6) and np.array_equal(lf, f)
    assert np.allclose(wv, lv @ pose[:3, :3].T + pose[:3, 3])
    with pytest.raises(ViewselError, match="no object named"):
        scene.by_name("nope")
    assert json.loads((tmp_path / "bim" / "scene.json").read_text())["objects"][2]["order"] == 2


def test_load_scene_without_extract_bim_says_what_to_run(tmp_path):
    with pytest.raises(ViewselError, match="extract-bim"):
        load_scene(tmp_path)
