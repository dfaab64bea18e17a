"""The ABB IRB 4600-60/2.05 on the tracked base (`irb4600_tracked`): its URDF against docs/robots.md's figures
(ABB's axis ranges, speeds and dimension drawing), the zero pose and ABB's axis signs worked out by hand, the
closed-form IK, PyBullet's forward kinematics, the reach, the case-study config, and plan on a small site."""

import io
import math

import numpy as np
import pytest
import yaml

from viewsel.config.load import config_from_dict, load_config
from viewsel.robots import BUILTIN_ROBOTS, URDF_DIR, load_construction_robot, load_robot, planar_base2world
from viewsel.robots.analytic_ik import SphericalWristIK
from viewsel.robots.kinematics import obb_overlap
from synthetic import run_stage

# ABB's figures for the IRB 4600-60/2.05 (docs/robots.md)
SHOULDER_OFFSET, SHOULDER_HEIGHT, UPPER_ARM = 0.175, 0.495, 0.900
ELBOW_OFFSET, FOREARM, WRIST_TO_FLANGE = 0.175, 0.960, 0.135
GRIPPER = 0.15  # gripper_tcp beyond the flange (the KR60's gripper)
LOWER_DEG = [-180, -90, -180, -400, -125, -400]
UPPER_DEG = [180, 150, 75, 400, 120, 400]
SPEED_DEG = [175, 175, 175, 250, 250, 360]
ARM_BASE = np.array([-0.2, 0.0, 0.8])
"""base_link in base_footprint: 0.2 m behind the base centre, on the 0.2 m pedestal on the 0.6 m body."""
REPO_CONFIG = "src/viewsel/examples/case_study_irb4600.yaml"


@pytest.fixture(scope="module")
def irb():
    return load_robot("irb4600_tracked")


@pytest.fixture(scope="module")
def irb_ik(irb):
    ik = SphericalWristIK.for_model(irb, "gripper_tcp")
    assert ik is not None
    return ik


def _in_arm_base(model, q, frame):
    P = model.link_poses(np.asarray(q, dtype=float))
    return (np.linalg.inv(P["base_link"][0]) @ P[frame][0])[:3, 3]


def test_builtin_name_and_frames(irb):
    assert BUILTIN_ROBOTS["irb4600_tracked"] == "irb4600_tracked.urdf"
    assert irb.urdf_path == (URDF_DIR / "irb4600_tracked.urdf").resolve()
    assert irb.name == "irb4600_tracked" and irb.n_joints == 6
    for link in ("base_footprint", "track_left", "track_right", "pedestal", "base_link", "tool0", "gripper",
                 "gripper_tcp"):
        assert irb.has_frame(link), link
    np.testing.assert_allclose(irb.link_poses(np.zeros(6))["base_link"][0][:3, 3], ARM_BASE, atol=1e-12)


def test_joints_limits_and_speeds_are_abbs(irb):
    assert irb.joint_names == ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")
    np.testing.assert_allclose(np.degrees(irb.lower), LOWER_DEG, atol=1e-4)
    np.testing.assert_allclose(np.degrees(irb.upper), UPPER_DEG, atol=1e-4)
    np.testing.assert_allclose(np.degrees(irb.max_velocity), SPEED_DEG, atol=1e-4)


def test_zero_pose_wrist_centre_and_flange(irb):
    # upper arm vertical, forearm level along +x, the elbow offset lifting the forearm axis above axis 3
    wrist = [SHOULDER_OFFSET + FOREARM, 0.0, SHOULDER_HEIGHT + UPPER_ARM + ELBOW_OFFSET]
    np.testing.assert_allclose(wrist, [1.135, 0.0, 1.57], atol=1e-12)
    q = np.zeros(6)
    np.testing.assert_allclose(_in_arm_base(irb, q, "link_2"), [SHOULDER_OFFSET, 0, SHOULDER_HEIGHT], atol=1e-9)
    np.testing.assert_allclose(_in_arm_base(irb, q, "link_3"), [SHOULDER_OFFSET, 0, SHOULDER_HEIGHT + UPPER_ARM],
                               atol=1e-9)
    np.testing.assert_allclose(_in_arm_base(irb, q, "link_5"), wrist, atol=1e-9)
    flange = np.add(wrist, [WRIST_TO_FLANGE, 0, 0])
    np.testing.assert_allclose(_in_arm_base(irb, q, "link_6"), flange, atol=1e-9)
    np.testing.assert_allclose(_in_arm_base(irb, q, "tool0"), flange, atol=1e-9)
    np.testing.assert_allclose(_in_arm_base(irb, q, "gripper_tcp"), flange + [GRIPPER, 0, 0], atol=1e-9)


def test_axis_signs_are_abbs(irb):
    d = np.radians
    wrist0 = np.array([1.135, 0.0, 1.57])
    # axis 1 positive: counter-clockwise seen from above
    np.testing.assert_allclose(_in_arm_base(irb, d([90, 0, 0, 0, 0, 0]), "link_5"), [0, 1.135, 1.57], atol=1e-9)
    # axis 2 positive: the upper arm tips forward (at +90 it lies level, the elbow in front of the shoulder)
    np.testing.assert_allclose(_in_arm_base(irb, d([0, 90, 0, 0, 0, 0]), "link_3"),
                               [SHOULDER_OFFSET + UPPER_ARM, 0, SHOULDER_HEIGHT], atol=1e-9)
    # axis 3 negative raises the forearm: at -90 it stands vertical, the elbow offset pointing back
    np.testing.assert_allclose(_in_arm_base(irb, d([0, 0, -90, 0, 0, 0]), "link_5"),
                               [SHOULDER_OFFSET - ELBOW_OFFSET, 0, SHOULDER_HEIGHT + UPPER_ARM + FOREARM], atol=1e-9)
    # axis 5 positive tips the flange down
    np.testing.assert_allclose(_in_arm_base(irb, d([0, 0, 0, 0, 90, 0]), "link_6"),
                               wrist0 + [0, 0, -WRIST_TO_FLANGE], atol=1e-9)
    # axis 4 about +x (the forearm): after axis 5 = +90, axis 4 = +90 turns the flange from down to +y
    np.testing.assert_allclose(_in_arm_base(irb, d([0, 0, 0, 90, 90, 0]), "link_6"),
                               wrist0 + [0, WRIST_TO_FLANGE, 0], atol=1e-9)
    # axis 6 about +x (the flange normal): tool0's x (down at q = 0) turns to +y at +90
    P = irb.link_poses(d([0, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(P["tool0"][0][:3, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(P["tool0"][0][:3, 2], [1, 0, 0], atol=1e-12)  # tool0 +z = flange normal
    P = irb.link_poses(d([0, 0, 0, 0, 0, 90]))
    np.testing.assert_allclose(P["tool0"][0][:3, 0], [0, 1, 0], atol=1e-12)


def test_reach_is_205_m(irb):
    # axis 3 turns the forearm (offset 0.175 m) into line with the upper arm, axis 2 lays the straight arm level
    straight = math.atan2(FOREARM, ELBOW_OFFSET)
    reach = SHOULDER_OFFSET + UPPER_ARM + math.hypot(FOREARM, ELBOW_OFFSET)
    assert reach == pytest.approx(2.0508, abs=1e-4)
    q = np.array([0.0, math.pi / 2, -straight, 0.0, 0.0, 0.0])
    wrist = _in_arm_base(irb, q, "link_5")
    np.testing.assert_allclose(wrist, [reach, 0, SHOULDER_HEIGHT], atol=1e-9)
    q[0] = -2.3  # the same distance from axis 1 whatever axis 1 is
    assert np.hypot(*_in_arm_base(irb, q, "link_5")[:2]) == pytest.approx(reach, abs=1e-9)
    # no configuration within the limits puts the wrist centre farther from axis 1
    rng = np.random.default_rng(11)
    Q = rng.uniform(irb.lower, irb.upper, (20000, 6))
    P = irb.link_poses(Q)
    w = np.einsum("kji,kj->ki", P["base_link"][:, :3, :3], P["link_5"][:, :3, 3] - P["base_link"][:, :3, 3])
    assert np.hypot(w[:, 0], w[:, 1]).max() <= reach + 1e-9


def test_closed_form_ik_applies(irb, irb_ik):
    assert irb_ik.exact and irb_ik.chain_index.tolist() == list(range(6))
    # the wrist centre is link_5's origin; 0.135 m of flange and 0.15 m of gripper behind the tool frame
    np.testing.assert_allclose(irb_ik.wrist_centre, irb.link_poses(np.zeros(6))["link_5"][0][:3, 3], atol=1e-12)
    np.testing.assert_allclose(irb_ik.wrist_in_frame, [0, 0, -(WRIST_TO_FLANGE + GRIPPER)], atol=1e-12)
    # q = 0: shoulder front, elbow up; the wrist bit 0 at axis 5 >= 0 (axis 5 = 0 aligns axes 4 and 6)
    assert irb_ik.branch(np.zeros(6)).tolist() == [0, 0, 0]
    assert irb_ik.q5_aligned == pytest.approx(0.0, abs=1e-12)


def test_closed_form_ik_round_trips_200_configurations(irb, irb_ik):
    rng = np.random.default_rng(12)
    base = planar_base2world(1.3, -0.4, 0.7)[0]
    counts = []
    for q in rng.uniform(irb.lower, irb.upper, (200, 6)):
        T = irb.frame_pose("gripper_tcp", q, base)[0]
        S = np.array(irb_ik.solve(T, base))
        assert len(S), q.tolist()
        F = irb.frame_pose("gripper_tcp", S, base)
        assert np.abs(F - T).max() < 1e-8, q.tolist()
        assert np.all(irb.within_limits(S, tol=0.0))
        assert np.min(np.max(np.abs(S - q), axis=1)) < 1e-7, f"q = {q.tolist()} is not among the solutions"
        counts.append(len(S))
    # +-400 degrees give axes 4 and 6 two or three forms each: many solutions per pose
    assert max(counts) >= 9


def test_numpy_fk_equals_pybullet_fk(irb):
    from viewsel.robots.pybullet_world import World

    rng = np.random.default_rng(13)
    base = planar_base2world(-0.8, 1.1, -2.0)[0]
    Q = np.vstack([np.zeros(6), rng.uniform(irb.lower, irb.upper, (12, 6))])
    P = irb.link_poses(Q, base)
    with World() as world:
        robot = world.add_robot(irb, base)
        for k, q in enumerate(Q):
            robot.set_q(q)
            for link in irb.link_names:
                np.testing.assert_allclose(robot.link_pose(link), P[link][k], atol=1e-6, err_msg=link)


def test_case_study_config_is_the_case_study_with_the_irb(repo_root, irb):
    mine = yaml.safe_load((repo_root / REPO_CONFIG).read_text())
    theirs = yaml.safe_load((repo_root / "src" / "viewsel" / "examples" / "case_study.yaml").read_text())
    assert mine["name"] == "case_study_irb4600" and mine["bim"] == "bim/case_study.3dm"
    rc = mine["robots"]["construction"]
    assert rc["urdf"] == "irb4600_tracked"
    home = np.radians(rc["home_q_deg"])
    for d in (mine, theirs):  # all but the name and the robot is the case study's
        d.pop("name")
        d["robots"]["construction"].pop("urdf")
        d["robots"]["construction"].pop("home_q_deg")
    assert mine == theirs
    cfg = load_config(repo_root / REPO_CONFIG)
    assert cfg.resolve(cfg.bim).resolve() == (repo_root / "src" / "viewsel" / "examples" / "bim" / "case_study.3dm").resolve()
    assert load_construction_robot(cfg).urdf_path == irb.urdf_path
    # the home is within the limits, off the wrist singularity, and clear of the robot itself and its base
    assert irb.within_limits(home) and abs(home[4]) > math.radians(10)
    names, c, R, e = irb.collision_boxes(home)
    for a, b in irb.self_collision_pairs():
        i, j = names.index(a), names.index(b)
        assert not obb_overlap(c[0, i], R[0, i], e[i], c[0, j], R[0, j], e[j]), (a, b)
    # the gripper is up above the base's tracks and in front of axis 1
    tcp = irb.frame_pose("gripper_tcp", home)[0][:3, 3]
    assert tcp[2] > 2.0 and tcp[0] - ARM_BASE[0] > 1.2


@pytest.mark.slow
def test_plans_the_small_site(tmp_path):
    from rich.console import Console
    from test_plan import _exact_world, write_site

    from viewsel.run.folders import op_dirs
    from viewsel.io.files import read_json, read_npz
    from viewsel.bim.scene import load_scene

    run_dir = write_site(tmp_path / "run")
    cfg = config_from_dict({"bim": "site.yaml", "seed": 3, "robots": {"construction": {
        "urdf": "irb4600_tracked", "home_q_deg": [0, 0, 0, 0, 30, 0]}}}, base_dir=tmp_path)
    message = run_stage("plan", run_dir, cfg, console=Console(file=io.StringIO(), width=120))
    assert "4 ops for 2 target(s)" in message
    dirs = op_dirs(run_dir)
    ops = [read_json(d / "op.json", "op") for d in dirs]
    trs = [read_npz(d / "trajectory.npz", "trajectory") for d in dirs]
    assert [o["kind"] for o in ops] == ["pick", "place", "pick", "place"]
    model = load_construction_robot(cfg)
    scene = load_scene(run_dir)
    np.testing.assert_allclose(trs[0]["q"][0], np.radians([0, 0, 0, 0, 30, 0]), atol=1e-12)
    for k, (op, tr) in enumerate(zip(ops, trs)):
        assert op["robot"]["urdf"] == "irb4600_tracked.urdf"
        assert list(tr["joint_names"]) == list(model.joint_names)
        assert np.all(model.within_limits(tr["q"]))
        T_tool = model.frame_pose("gripper_tcp", tr["q"], tr["base2world"])
        m, t = scene.by_name(op["material"]), scene.by_name(op["target"])
        if op["kind"] == "pick":
            np.testing.assert_allclose(T_tool[-1][:3, 2], m.pick_direction, atol=1e-3)
            np.testing.assert_allclose(T_tool[-1][:3, 3], m.object2world[:3, 3] - m.offset * m.pick_direction,
                                       atol=2e-3)
        else:
            assert np.linalg.norm(tr["object2world"][-1][:3, 3] - t.object2world[:3, 3]) < 5e-3
        # every state keeps the margin under exact distances
        ow = _exact_world(run_dir, cfg, k, ops, tr, cfg.plan.collision_margin)
        try:
            for seg in op["segments"]:
                allowed = frozenset(tuple(p) for p in seg["allowed_contacts"])
                for s in tr["q"][seg["start"]: seg["end"] + 1]:
                    assert not ow.checker.contacts(s, allowed), (dirs[k].name, seg["kind"])
        finally:
            ow.close()
