"""A URDF's collision meshes in the exact visibility model: cast against as meshes, not as the boxes that bound them.

A link whose collision geometry is an L-shaped mesh: a point seen through the L's notch is hidden by the link's
box (which fills the notch) but visible past the mesh; a point behind the L's solid leg is hidden either way.
The link's pose recovered from its box equals forward kinematics.
"""

import numpy as np
import pytest
import trimesh

from viewsel.geometry.transforms import invert_transform
from viewsel.visibility.meshcast import TriangleScene
from viewsel.robots import load_robot
from viewsel.visibility.model import mesh_visibility_masks

URDF = """<?xml version="1.0"?>
<robot name="l_arm">
  <link name="base_link"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="ell"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1"/></joint>
  <link name="ell"><collision><origin xyz="0 0 0"/><geometry><mesh filename="ell.stl"/></geometry></collision></link>
  <joint name="j2" type="revolute"><parent link="ell"/><child link="tip"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="1"/></joint>
  <link name="tip"><collision><geometry><mesh filename="ell.stl" scale="0.5 0.5 0.5"/></geometry></collision></link>
</robot>
"""


def _ell() -> trimesh.Trimesh:
    """An L in the link's x-z plane, 0.2 thick in y: a leg along x (x 0..1, z 0..0.2) and one up (x 0..0.2,
    z 0..1); its bounding box fills the notch x 0.2..1, z 0.2..1."""
    leg = trimesh.creation.box(extents=[1.0, 0.2, 0.2])
    leg.apply_translation([0.5, 0.0, 0.1])
    up = trimesh.creation.box(extents=[0.2, 0.2, 1.0])
    up.apply_translation([0.1, 0.0, 0.5])
    return trimesh.util.concatenate([leg, up])


@pytest.fixture
def robot(tmp_path):
    _ell().export(tmp_path / "ell.stl")
    (tmp_path / "arm.urdf").write_text(URDF)
    return load_robot(str(tmp_path / "arm.urdf"))


def test_mesh_links_are_kept_and_their_poses_follow_from_their_boxes(robot):
    meshes = robot.link_meshes()
    assert sorted(meshes) == ["ell", "tip"]  # the base is a box
    V, F = meshes["tip"]
    assert np.allclose(V.max(axis=0), [0.5, 0.05, 0.5]) and len(F) == 24
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (20, robot.n_joints))
    names, centre, rotation, _ = robot.collision_boxes(q)
    idx = [names.index("ell"), names.index("tip")]
    got = robot.link_poses_from_boxes(["ell", "tip"], centre[:, idx], rotation[:, idx])
    poses = robot.link_poses(q)
    assert np.allclose(got[:, 0], poses["ell"], atol=1e-12) and np.allclose(got[:, 1], poses["tip"], atol=1e-12)


def _cast(robot, point, use_mesh: bool) -> bool:
    """Whether a camera 4 m in front of ``point`` (world, along -y, looking +y) sees it at q = 0."""
    q = np.zeros((1, robot.n_joints))
    names, centre, rotation, extent = robot.collision_boxes(q)
    i = names.index("ell")
    cam = np.eye(4)
    cam[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # x right, y down (-z), z = +y
    cam[:3, 3] = [point[0], point[1] - 4.0, point[2]]
    empty = TriangleScene(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    object2world = np.eye(4)[None]
    local = np.asarray(point, dtype=np.float64)[None]
    if use_mesh:
        link2world = robot.link_poses_from_boxes(["ell"], centre[:, [i]], rotation[:, [i]])[:, 0]
        moving = [(TriangleScene(*robot.link_meshes()["ell"]), invert_transform(link2world))]
        vis = mesh_visibility_masks(empty, np.zeros((1, 0, 3)), np.zeros((1, 0, 3, 3)), np.zeros((0, 3)),
                                    object2world, local, cam[None], 1.2, 1.0, 0.1, 10.0, 0.01, moving=moving)
    else:
        vis = mesh_visibility_masks(empty, centre[:, [i]], rotation[:, [i]], extent[[i]], object2world, local,
                                    cam[None], 1.2, 1.0, 0.1, 10.0, 0.01)
    return bool(vis[0, 0, 0])


def test_a_point_through_the_notch_is_seen_past_the_mesh_not_past_the_box(robot):
    # the L stands at z 0.5 .. 1.5 (the joint's height); the notch is x 0.2 .. 1, z 0.7 .. 1.5; behind it (y = 1)
    behind_notch = [0.6, 1.0, 1.1]
    assert _cast(robot, behind_notch, use_mesh=True)
    assert not _cast(robot, behind_notch, use_mesh=False)
    behind_leg = [0.6, 1.0, 0.6]  # behind the leg along x (z 0.5 .. 0.7)
    assert not _cast(robot, behind_leg, use_mesh=True)
    assert not _cast(robot, behind_leg, use_mesh=False)
    beside = [1.6, 1.0, 1.1]  # past the L's end: nothing in the way
    assert _cast(robot, beside, use_mesh=True) and _cast(robot, beside, use_mesh=False)
