"""Loading robots by name or path, URDF errors, the PyBullet world: conversions, checkers, IK."""

import textwrap

import numpy as np
import pytest

from viewsel.io.files import write_ply
from viewsel.config.load import config_from_dict
from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import make_transform, rotation_angle, rpy_to_matrix
from viewsel.robots import (BUILTIN_ROBOTS, URDF_DIR, load_construction_robot, load_robot,
                                     load_supervising_robot)

ONE_JOINT = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.2"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1"/></joint>
  <link name="arm">{arm}</link>
  <joint name="fix" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
  <link name="tip"/>
</robot>
"""


def _write(tmp_path, text, name="r.urdf"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_builtin_urdfs_ship_inside_the_package():
    for name, fname in BUILTIN_ROBOTS.items():
        assert (URDF_DIR / fname).exists()
        assert load_robot(name).urdf_path.name == fname


def test_config_picks_robots_and_checks_their_frames(tmp_path):
    cfg = config_from_dict({"bim": "x.yaml"}, base_dir=tmp_path)
    assert load_construction_robot(cfg).has_frame("gripper_tcp")
    assert load_supervising_robot(cfg).has_frame("camera_optical_frame")
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"tool_frame": "suction_cup"}}},
                           base_dir=tmp_path)
    with pytest.raises(ViewselError, match=r"no link 'suction_cup' \(config key robots.construction.tool_frame\)"):
        load_construction_robot(cfg)


def test_unknown_name_and_missing_file(tmp_path):
    with pytest.raises(ViewselError, match="unknown robot 'kr61'.*kr60_3_tracked"):
        load_robot("kr61")
    with pytest.raises(ViewselError, match="not found"):
        load_robot("robots/mine.urdf", tmp_path)


def test_user_urdf_relative_to_the_config_folder(tmp_path):
    (tmp_path / "robots").mkdir()
    _write(tmp_path / "robots", ONE_JOINT.format(arm='<collision><geometry><cylinder radius="0.05" length="0.4"/>'
                                                 '</geometry></collision>'), "mine.urdf")
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"urdf": "robots/mine.urdf",
                                                                         "tool_frame": "tip"}}}, base_dir=tmp_path)
    model = load_construction_robot(cfg)
    assert model.joint_names == ("j1",) and model.box_names == ("base", "arm")
    np.testing.assert_allclose(model.frame_pose("tip", [np.pi / 2])[0][:3, 3], [0, 0.5, 0.1], atol=1e-12)
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"urdf": "robots/mine.urdf"}}},
                           base_dir=tmp_path)
    with pytest.raises(ViewselError, match="gripper_tcp"):
        load_construction_robot(cfg)


def test_mesh_collision_becomes_its_bounding_box(tmp_path):
    V = np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.2, 0], [0, 0, 0.1]], dtype=float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    write_ply(tmp_path / "part.ply", V, F)
    p = _write(tmp_path, ONE_JOINT.format(arm='<collision><origin xyz="1 0 0"/><geometry>'
                                                '<mesh filename="part.ply" scale="2 2 2"/></geometry></collision>'))
    model = load_robot(str(p))
    _, c, R, e = model.collision_boxes([0.0])
    np.testing.assert_allclose(e[1], [0.6, 0.4, 0.2], atol=1e-6)
    np.testing.assert_allclose(c[0, 1], [1.3, 0.2, 0.2], atol=1e-6)


@pytest.mark.parametrize("body, match", [
    ("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
     "<axis xyz='0 0 1'/></joint><link name='b'/></robot>", "needs <limit"),
    ("<robot name='x'><link name='a'/><joint name='j' type='floating'><parent link='a'/><child link='b'/>"
     "</joint><link name='b'/></robot>", "not supported"),
    ("<robot name='x'><link name='a'/><link name='b'/></robot>", "one root link"),
    ("<robot name='x'><link name='a'/><joint name='j' type='fixed'><parent link='a'/><child link='c'/></joint>"
     "</robot>", "child link 'c' is not defined"),
    ("<robot name='x'><link name='a'>", "not valid XML"),
    ("<robot name='x'><link name='a'/></robot>", "no movable joint"),
])
def test_bad_urdfs_say_what_is_wrong(tmp_path, body, match):
    p = _write(tmp_path, body)
    with pytest.raises(ViewselError, match=match):
        load_robot(str(p))


# --------------------------------------------------------------------------- PyBullet world


def test_pose_conversion_round_trip():
    from viewsel.robots.pybullet_world import pb_to_pose, pose_to_pb

    T = make_transform(rpy_to_matrix([0.3, -1.2, 2.5]), [1, 2, 3])
    pos, xyzw = pose_to_pb(T)
    np.testing.assert_allclose(pb_to_pose(pos, xyzw), T, atol=1e-12)
    # PyBullet's own conversion agrees on the quaternion order
    import pybullet

    R = np.array(pybullet.getMatrixFromQuaternion(xyzw)).reshape(3, 3)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-6)


def _box(extent):
    import trimesh

    m = trimesh.creation.box(extents=extent)
    return np.asarray(m.vertices), np.asarray(m.faces)


def _static(world):
    V, F = _box([10, 10, 0.2])
    floor = world.add_object("floor", V, F, make_transform(translation=[0, 0, -0.1]))
    V, F = _box([0.2, 4, 2.5])
    wall = world.add_object("wall", V, F, make_transform(translation=[2.2, 0, 1.25]))
    return [floor, wall]


def _checker(world, model, pad, margin=None):
    """A ContactChecker grown by pad (self pairs by the same), or the exact DistanceChecker when pad is None."""
    from viewsel.robots.pybullet_collision import ContactChecker, DistanceChecker

    pairs = model.self_collision_pairs()
    static = _static(world)
    if pad is None:
        robot = world.add_robot(model, np.eye(4))
        return DistanceChecker(world, robot, static, pairs, margin=margin)
    return ContactChecker(world, model, np.eye(4), static, pairs, pad, {pr: pad for pr in pairs})


def test_contact_checker_agrees_with_exact_distances():
    from viewsel.robots.pybullet_world import World

    model = load_robot("kr60_3_tracked")
    rng = np.random.default_rng(1)
    Q = rng.uniform(model.lower, model.upper, (150, 6))
    pad = 0.03
    with World() as w:
        fast0 = _checker(w, model, 1e-9)
        free0 = np.array([fast0.is_free(q) for q in Q])
    with World() as w:
        fast = _checker(w, model, pad)
        fast_free = np.array([fast.is_free(q) for q in Q])
    with World() as w:
        touch = _checker(w, model, None, margin=1e-6)
        touch_free = np.array([touch.is_free(q) for q in Q])
    with World() as w:
        far = _checker(w, model, None, margin=pad)
        far_free = np.array([far.is_free(q) for q in Q])
    # ungrown, the contact pass and exact distances agree; both answers occur here
    assert free0.any() and (~free0).any()
    assert np.sum(free0 != touch_free) <= 1
    # grown by the pad, "free" means at least the pad from the world (2 pad between links)
    assert fast_free.sum() < free0.sum()
    assert not np.any(fast_free & ~far_free)


def _down_at(model, robot, xyz):
    """IK: gripper_tcp at xyz pointing straight down, its long side along world y."""
    target = make_transform(np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=float), xyz)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, pe, oe = robot.solve_ik("gripper_tcp", target, rng.uniform(model.lower, model.upper), 100, 1e-4, 1e-3)
        if pe < 1e-4 and oe < 1e-3 and model.within_limits(q):
            return q, target
    raise AssertionError("no IK solution for the test pose")


def test_allowed_pairs_and_the_held_body():
    from viewsel.robots.pybullet_collision import Attached, ContactChecker, DistanceChecker
    from viewsel.robots.pybullet_world import Carried, World

    model = load_robot("kr60_3_tracked")
    pairs = model.self_collision_pairs()
    # a 35 cm block under the gripper's contact face: it reaches 2 cm into the floor at q_low
    V, F = _box([1.0, 0.6, 0.35])
    block_in_tcp = make_transform(translation=[0, 0, 0.175])
    for exact in (False, True):
        with World() as w:
            if exact:
                ch = DistanceChecker(w, w.add_robot(model, np.eye(4)), _static(w), pairs, margin=0.02)
                body = w.add_object("block", V, F, np.eye(4), movable=True)
                ch.attach(Attached(body, "gripper_tcp", block_in_tcp, frozenset({"gripper"})))
            else:
                ch = ContactChecker(w, model, np.eye(4), _static(w), pairs, 0.02, {pr: 0.02 for pr in pairs},
                                    carried=Carried("block", "gripper_tcp", V, block_in_tcp, frozenset({"gripper"})))
            robot = ch.robot
            q_high, T_high = _down_at(model, robot, [1.6, 0.0, 1.0])
            q_low, T_low = _down_at(model, robot, [1.3, 0.0, 0.33])
            assert ch.is_free(q_high), [c.describe() for c in ch.contacts(q_high)]
            hits = ch.contacts(q_low)
            assert hits and all({c.body_a, c.body_b} == {"block", "floor"} for c in hits)
            assert ch.is_free(q_low, allowed=frozenset({("block", "floor")}))
            assert not ch.is_free(q_low, allowed=frozenset({("gripper", "floor")}))
            if exact:
                np.testing.assert_allclose(w.body_pose(body), robot.link_pose("gripper_tcp") @ block_in_tcp, atol=1e-6)
            else:
                assert ch.held_contacts(T_low @ block_in_tcp) == ["floor"]
                assert ch.held_contacts(T_high @ block_in_tcp) == []
                assert ch.is_free(q_high)  # the probe went back out of the way
    with World() as w:
        assert _checker(w, model, 0.02).is_free(q_low)  # without the block, the gripper itself clears the floor


def test_ik_reaches_poses_made_by_fk():
    from viewsel.robots.pybullet_world import World

    model = load_robot("kr60_3_tracked")
    rng = np.random.default_rng(2)
    solved = 0
    with World() as w:
        robot = w.add_robot(model, np.eye(4))
        for _ in range(8):
            target = model.frame_pose("gripper_tcp", rng.uniform(model.lower, model.upper))[0]
            for _seed in range(6):
                q, pe, oe = robot.solve_ik("gripper_tcp", target, rng.uniform(model.lower, model.upper), 100,
                                           1e-3, np.radians(0.3))
                if pe <= 1e-3 and oe <= np.radians(0.3):
                    T = model.frame_pose("gripper_tcp", q)[0]
                    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1.1e-3
                    assert rotation_angle(T[:3, :3], target[:3, :3]) < np.radians(0.31)
                    assert model.within_limits(q)
                    solved += 1
                    break
    assert solved >= 6


def test_clearances_keep_the_margin_between_checked_states():
    """Two states one check apart, both free for the grown shapes: exact distances keep the margin in between."""
    from viewsel.robots.kinematics import clearances
    from viewsel.robots.pybullet_collision import ContactChecker, DistanceChecker
    from viewsel.robots.pybullet_world import World

    model = load_robot("kr60_3_tracked")
    margin, sweep = 0.005, 0.04
    pad, grow, radii = clearances(model, margin, sweep)
    assert pad == pytest.approx(margin + sweep / 2) and all(margin / 2 < g <= pad for g in grow.values())
    assert grow[("link_4", "link_6")] < grow[("link_1", "gripper")]
    np.testing.assert_allclose(radii, model.sweep_radii())
    pairs = model.self_collision_pairs()
    rng = np.random.default_rng(11)
    q0 = rng.uniform(model.lower, model.upper, (400, 6))
    d = rng.normal(size=(400, 6))
    q1 = q0 + sweep * d / (np.abs(d) @ radii)[:, None]  # one check apart: sum |dq| radii = sweep
    with World() as w:
        fast = ContactChecker(w, model, np.eye(4), _static(w), pairs, pad, grow)
        both = np.array([fast.is_free(a) and fast.is_free(b) for a, b in zip(q0, q1)])
    assert both.sum() > 50
    with World() as w:
        exact = DistanceChecker(w, w.add_robot(model, np.eye(4)), _static(w), pairs, margin=margin)
        for a, b in zip(q0[both], q1[both]):
            for s in np.linspace(0, 1, 9):
                assert exact.is_free(a + s * (b - a)), [c.describe() for c in exact.contacts(a + s * (b - a))]


def test_an_open_as_built_mesh_is_kept_as_its_surface():
    """An open part (a box without its lid, as BIMs have them) stays open, its holes unfilled and without networkx
    (trimesh's repair would need it); it collides as a surface, and a closed part beside it as a solid."""
    from viewsel.robots.pybullet_world import World, _mesh_parts

    V, F = _box([1.0, 1.0, 1.0])
    lid = np.all(V[F][:, :, 2] > 0.49, axis=1)
    V2, F2 = _box([0.2, 0.2, 0.2])
    V = np.vstack([V, V2 + [3.0, 0, 0]])
    F = np.vstack([F[~lid], F2 + 8])
    parts = sorted(_mesh_parts(V, F), key=lambda p: len(p[1]))
    assert [(len(f), closed) for _, f, closed in parts] == [(10, False), (12, True)]
    with World() as w:
        cup = w.add_object("cup", V, F, np.eye(4))
        pv, pf = _box([0.1, 0.1, 0.1])
        probe = w.add_object("probe", pv, pf, make_transform(translation=[0.4, 0.0, 0.0]), movable=True)
        d = [dist for _, _, dist in w.closest_points(probe, cup, 0.5)]
        assert d and min(d) == pytest.approx(0.05, abs=0.01)  # inside the cup, 5 cm from its wall
