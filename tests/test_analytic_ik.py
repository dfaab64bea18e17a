"""The closed-form IK of 6R arms with a spherical wrist: the KR60-3 as the project loads it, other arm geometries
written here as URDFs (an ABB IRB 4600-like arm on a turned, offset base, a KR60 with other lengths on a tilted
base, one with a lateral shoulder offset), singular and unreachable poses, and the chains it refuses."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewsel.geometry.transforms import make_transform
from viewsel.robots import load_robot, planar_base2world
from viewsel.robots.analytic_ik import SphericalWristIK
from viewsel.robots.kinematics import RobotModel
from viewsel.robots.urdf import parse_urdf

HALF_PI = "1.5707963267948966"

KR60 = [  # name, type, origin xyz, origin rpy, axis, lower, upper (the shipped URDF's a1..a6)
    ("a1", "revolute", "0 0 0", "0 0 0", "0 0 -1", -3.228859, 3.228859),
    ("a2", "revolute", "0.35 0 0.815", "0 0 0", "0 1 0", -2.356194, 0.610865),
    ("a3", "revolute", "0.85 0 0", "0 0 0", "0 1 0", -2.094395, 2.757620),
    ("a4", "revolute", "0.465 0 0.145", "0 0 0", "-1 0 0", -6.108652, 6.108652),
    ("a5", "revolute", "0.355 0 0", "0 0 0", "0 1 0", -2.076942, 2.076942),
    ("a6", "revolute", "0.17 0 0", "0 0 0", "-1 0 0", -6.108652, 6.108652),
]
KR60_TOOL = ("0.15 0 0", f"0 {HALF_PI} 0")  # gripper_tcp: 0.15 m along tool0 z, the flange axis


def _with(joints, name, **changes):
    """A copy of a joint table with one joint's fields changed (xyz, rpy, axis, type, lower, upper)."""
    keys = ("name", "type", "xyz", "rpy", "axis", "lower", "upper")
    out = []
    for j in joints:
        d = dict(zip(keys, j))
        if d["name"] == name:
            d.update(changes)
        out.append(tuple(d[k] for k in keys))
    return out


def write_arm(path, joints, tool=KR60_TOOL, base=None, extra=""):
    """Write a serial-arm URDF: root link `root`, (fixed joint ``base`` = (xyz, rpy) to) `base_link`, the joints in
    a chain link_1 .. link_n, a fixed tool frame `tool0` on the last link at ``tool`` = (xyz, rpy). Returns the path."""
    links = ["root"] + (["base_link"] if base else []) + [f"link_{i + 1}" for i in range(len(joints))] + ["tool0"]
    text = ['<?xml version="1.0"?>', '<robot name="test_arm">']
    text += [f'  <link name="{n}"/>' for n in links]
    parent = "root"
    if base:
        text.append(f'  <joint name="base_joint" type="fixed"><parent link="root"/><child link="base_link"/>'
                    f'<origin xyz="{base[0]}" rpy="{base[1]}"/></joint>')
        parent = "base_link"
    for i, (name, jtype, xyz, rpy, axis, lo, hi) in enumerate(joints):
        limit = ('<limit velocity="1"/>' if jtype == "continuous"
                 else f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/>')
        text.append(f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="link_{i + 1}"/>'
                    f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>')
        parent = f"link_{i + 1}"
    text.append(f'  <joint name="tool_joint" type="fixed"><parent link="{parent}"/><child link="tool0"/>'
                f'<origin xyz="{tool[0]}" rpy="{tool[1]}"/></joint>')
    text += [extra, "</robot>"]
    path.write_text("\n".join(text))
    return path


def arm_model(tmp_path, joints, name="arm.urdf", **kw) -> RobotModel:
    return RobotModel(parse_urdf(write_arm(tmp_path / name, joints, **kw)))


def pose_errors(model, frame, S, T, base=None):
    """(largest position error m, largest rotation error rad) of configurations S (N, J) against target T (4, 4)."""
    F = model.frame_pose(frame, S, base)
    pe = np.linalg.norm(F[:, :3, 3] - T[:3, 3], axis=1).max()
    oe = Rotation.from_matrix(F[:, :3, :3] @ T[:3, :3].T).magnitude().max()
    return pe, oe


def check_round_trip(model, ik, frame, qs, base=None, must_contain=True, tol=1e-8):
    """FK(q) -> solve for each q (M, J): every solution reproduces the pose, is within the limits, the set is
    distinct, closed under the whole turns the limits allow, ordered by branch, and holds q itself.
    returns : the solution counts (M,)"""
    counts = []
    rev = np.array([t != "prismatic" for t in model.joint_types])
    for q in qs:
        T = model.frame_pose(frame, q, base)[0]
        sols = ik.solve(T, base)
        assert sols, f"no solution for q = {q.tolist()}"
        S = np.array(sols)
        assert S.shape[1] == model.n_joints
        pe, oe = pose_errors(model, frame, S, T, base)
        assert pe < tol and oe < tol, (q.tolist(), pe, oe)
        assert np.all(model.within_limits(S, tol=0.0))
        if must_contain:
            assert np.min(np.max(np.abs(S - q), axis=1)) < 1e-7, f"q = {q.tolist()} is not among the solutions"
        d = np.max(np.abs(S[:, None, :] - S[None, :, :]), axis=2) + np.eye(len(S))
        assert d.min() > 1e-7, "two solutions are the same"
        for s in S:  # every whole-turn form the limits allow is there
            for j in np.flatnonzero(rev):
                for k in (-1, 1):
                    t = s.copy()
                    t[j] += 2 * np.pi * k
                    if model.lower[j] <= t[j] <= model.upper[j]:
                        assert np.min(np.max(np.abs(S - t), axis=1)) < 1e-9
        b = ik.branch(S)
        num = 4 * b[:, 0] + 2 * b[:, 1] + b[:, 2]
        assert np.all(np.diff(num) >= 0), num
        counts.append(len(S))
    return np.array(counts)


def sample(model, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(model.lower, model.upper, (n, model.n_joints))


# ------------------------------------------------------------------ the KR60-3 as the project loads it


@pytest.fixture(scope="module")
def kr60():
    return load_robot("kr60_3_tracked")


@pytest.fixture(scope="module")
def kr60_ik(kr60):
    ik = SphericalWristIK.for_model(kr60, "gripper_tcp")
    assert ik is not None
    return ik


def test_kr60_is_a_spherical_wrist_arm_read_from_its_urdf(kr60, kr60_ik):
    assert kr60_ik.exact
    assert kr60_ik.chain_index.tolist() == list(range(6))
    # the wrist centre is link_5's origin (A5 on the A4 and A6 axes): (2.02, 0, 0.96) in base_link at q = 0
    P = kr60.link_poses(np.zeros(6))
    np.testing.assert_allclose(kr60_ik.wrist_centre, P["link_5"][0][:3, 3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(P["base_link"][0]) @ np.append(kr60_ik.wrist_centre, 1),
                               [2.02, 0, 0.96, 1], atol=1e-12)
    # 0.15 m of gripper plus 0.17 m from A5 to the flange, behind the tool frame along its z
    np.testing.assert_allclose(kr60_ik.wrist_in_frame, [0, 0, -0.32], atol=1e-12)
    assert kr60_ik.q5_aligned == pytest.approx(0.0, abs=1e-12)


def test_kr60_random_configurations_come_back_with_all_their_forms(kr60, kr60_ik):
    counts = check_round_trip(kr60, kr60_ik, "gripper_tcp", sample(kr60, 300, 0))
    assert counts.max() > 8  # a4 and a6 (+-350 deg) and a1 (+-185 deg) give more than one form of a branch


def test_kr60_on_a_placed_base(kr60, kr60_ik):
    base = planar_base2world(3.0, -1.5, 2.2)[0]
    check_round_trip(kr60, kr60_ik, "gripper_tcp", sample(kr60, 40, 1), base=base)
    # the same target without the base pose is another pose (relative to the robot): the solutions differ
    q = sample(kr60, 1, 2)[0]
    T = kr60.frame_pose("gripper_tcp", q, base)[0]
    assert not any(np.allclose(s, q) for s in kr60_ik.solve(T))


def test_kr60_branch_bits(kr60_ik):
    home = np.radians([0, -90, 90, 0, 30, 0])
    assert kr60_ik.branch(home).tolist() == [0, 0, 0]  # front, elbow up, q5 > 0
    assert kr60_ik.branch(np.zeros(6)).tolist() == [0, 1, 0]  # q = 0: the forearm bent 10 degrees up: elbow down
    assert kr60_ik.branch(np.radians([0, -90, 90, 0, -30, 0])).tolist() == [0, 0, 1]
    straight = math.degrees(math.atan2(0.145, 0.82))
    assert kr60_ik.branch(np.radians([0, 0, straight + 0.01, 0, 0, 0]))[1] == 0
    assert kr60_ik.branch(np.radians([0, 0, straight - 0.01, 0, 0, 0]))[1] == 1
    # leaning back over A1 (a2 = -135 deg, the upper arm 45 degrees past vertical, the forearm pointing back)
    assert kr60_ik.branch(np.radians([0, -135, 30, 0, 30, 0]))[0] == 1


def test_kr60_home_pose_has_its_eight_branches_within_the_limits_or_fewer(kr60, kr60_ik):
    home = np.radians([0, -90, 90, 0, 30, 0])
    T = kr60.frame_pose("gripper_tcp", home)[0]
    S = np.array(kr60_ik.solve(T))
    b = kr60_ik.branch(S)
    # home (front, elbow up) and its wrist flip are there, each in its forms for a4 and a6 (+-350 deg)
    assert {(0, 0, 0), (0, 0, 1)} <= {tuple(x) for x in b.tolist()}
    assert np.min(np.max(np.abs(S - home), axis=1)) < 1e-9


def test_kr60_out_of_reach_gives_nothing(kr60, kr60_ik):
    T = make_transform(np.eye(3), [6.0, 0.0, 1.0])  # the reach is 2.03 m from A1
    assert kr60_ik.solve(T) == []
    # at the reach's rim, just outside: nothing; just inside: solutions
    q = np.array([0.3, -0.4, math.atan2(0.145, 0.82), 0.2, 0.5, -0.1])  # the arm straight
    T = kr60.frame_pose("gripper_tcp", q)[0]
    P = kr60.link_poses(q)
    out = (P["link_5"][0][:3, 3] - P["link_2"][0][:3, 3]) * 1e-6  # move the target 1 um further out
    far = T.copy()
    far[:3, 3] += out
    assert kr60_ik.solve(far) == []
    sols = kr60_ik.solve(T)
    assert sols
    pe, oe = pose_errors(kr60, "gripper_tcp", np.array(sols), T)
    assert pe < 1e-8 and oe < 1e-8


@pytest.mark.parametrize("q5", [0.0, 1e-13, 1e-9, 1e-7, -1e-6])
def test_kr60_wrist_singularity_gives_solutions_that_reproduce_the_pose(kr60, kr60_ik, q5):
    q = np.array([0.4, -1.2, 1.5, 0.7, q5, -0.3])
    T = kr60.frame_pose("gripper_tcp", q)[0]
    sols = kr60_ik.solve(T)
    assert sols
    S = np.array(sols)
    assert np.all(np.isfinite(S))
    pe, oe = pose_errors(kr60, "gripper_tcp", S, T)
    assert pe < 1e-8 and oe < 1e-8
    assert np.all(kr60.within_limits(S))
    # the arm posture of q is there, with the same wrist turn q4 + q6 (A4 and A6 in line)
    same_arm = S[np.max(np.abs(S[:, :3] - q[:3]), axis=1) < 1e-6]
    assert len(same_arm)
    turn = np.remainder(same_arm[:, 3] + same_arm[:, 5] - (q[3] + q[5]) + np.pi, 2 * np.pi) - np.pi
    assert np.min(np.abs(turn)) < 1e-6
    if q5 == 0.0:  # the convention: q4 = 0, q6 takes the turn; one wrist branch per arm posture
        sing = S[np.abs(S[:, 4]) < 1e-9]
        assert len(sing) and np.all(sing[:, 3] == 0.0)


def test_kr60_shoulder_singularity_wrist_centre_on_a1(kr60, kr60_ik):
    P = kr60.link_poses(np.zeros(6))
    a1 = P["base_link"][0]  # A1 is base_link's z axis
    R = Rotation.from_euler("xyz", [2.8, 0.3, -0.4]).as_matrix()
    W = a1[:3, :3] @ np.array([0.0, 0.0, 1.45]) + a1[:3, 3]  # 1.45 m up A1
    T = make_transform(R, W - R @ kr60_ik.wrist_in_frame)
    sols = kr60_ik.solve(T)
    assert sols
    S = np.array(sols)
    pe, oe = pose_errors(kr60, "gripper_tcp", S, T)
    assert pe < 1e-8 and oe < 1e-8
    assert np.all(S[:, 0] == 0.0)  # the convention: q1 = 0 (its whole turns are outside +-185 deg)
    d = np.max(np.abs(S[:, None, :] - S[None, :, :]), axis=2) + np.eye(len(S))
    assert d.min() > 1e-7


def test_kr60_other_frames_and_refusals(kr60):
    assert SphericalWristIK.for_model(kr60, "tool0") is not None
    assert SphericalWristIK.for_model(kr60, "link_6") is not None
    assert SphericalWristIK.for_model(kr60, "link_5") is None  # five joints
    assert SphericalWristIK.for_model(kr60, "base_link") is None
    tb3 = load_robot("turtlebot3_omx_d435")
    assert SphericalWristIK.for_model(tb3, "camera_optical_frame") is None


def test_solutions_are_fixed_points_of_refine_ik(kr60, kr60_ik):
    # RobotModel.refine_ik (its own error measure, 1e-9) started on a solution stays there
    q = sample(kr60, 1, 5)[0]
    T = kr60.frame_pose("gripper_tcp", q)[0]
    for s in kr60_ik.solve(T)[:4]:
        np.testing.assert_allclose(kr60.refine_ik("gripper_tcp", T, s), s, atol=1e-9)


def test_bad_target_shape(kr60_ik):
    with pytest.raises(ValueError):
        kr60_ik.solve(np.eye(3))


# ------------------------------------------------------------------ other geometries


def irb4600_joints():
    """An ABB IRB 4600-60/2.05 (DH: a1 0.175, d1 0.495, a2 0.9, a3 0.175, d4 0.96, d6 0.135), written with turned
    link frames (the forearm link's z along the forearm) and axis 3 reversed, so nothing is in the usual form."""
    return [
        ("joint_1", "revolute", "0 0 0", "0 0 0", "0 0 1", -math.pi, math.pi),
        ("joint_2", "revolute", "0.175 0 0.495", "0 0 0", "0 1 0", -math.pi / 2, math.radians(150)),
        ("joint_3", "revolute", "0 0 0.9", "0 0 0", "0 -1 0", -math.radians(75), math.pi),
        ("joint_4", "revolute", "0 0 0.175", f"0 {HALF_PI} 0", "0 0 1", -math.radians(400), math.radians(400)),
        ("joint_5", "revolute", "0 0 0.96", f"0 -{HALF_PI} 0", "0 1 0", -math.radians(125), math.radians(120)),
        ("joint_6", "revolute", "0.135 0 0", "0 0 0", "1 0 0", -math.radians(400), math.radians(400)),
    ]


FINGER = ('  <link name="finger"/><joint name="finger_joint" type="prismatic"><parent link="tool0"/>'
          '<child link="finger"/><origin xyz="0 0.05 0.1"/><axis xyz="0 1 0"/>'
          '<limit lower="0" upper="0.04" effort="1" velocity="0.1"/></joint>')


def test_irb4600_like_arm_on_a_turned_base_with_an_extra_joint(tmp_path):
    model = arm_model(tmp_path, irb4600_joints(), tool=("0.02 -0.03 0.25", "0.3 1.2 -0.5"),
                      base=("1.0 -2.0 0.3", "0 0 0.8"), extra=FINGER)
    assert model.n_joints == 7  # the finger is off the chain to tool0
    ik = SphericalWristIK.for_model(model, "tool0")
    assert ik is not None and ik.exact
    qs = sample(model, 150, 3)
    qs[:, 6] = 0.0  # the finger gets `rest` (0, clipped into its limits)
    base = planar_base2world(-4.0, 2.0, -0.7)[0]
    counts = check_round_trip(model, ik, "tool0", qs, base=base)
    # +-400 deg give a4 and a6 up to three forms each
    assert counts.max() >= 9
    # at q = 0 the upper arm is vertical and the forearm level: front, elbow up
    assert ik.branch(np.zeros(7))[:2].tolist() == [0, 0]


def test_a_kr60_with_other_lengths_on_a_tilted_offset_base(tmp_path):
    joints = _with(_with(_with(_with(KR60, "a2", xyz="0.5 0 0.9"), "a3", xyz="1.1 0 0"),
                         "a4", xyz="0.6 0 -0.2"), "a5", xyz="0.5 0 0")
    joints = _with(joints, "a6", xyz="0.1 0 0")
    model = arm_model(tmp_path, joints, tool=("0.05 -0.02 0.2", "0.1 1.2 -0.4"), base=("1 2 0.5", "0.3 -0.2 1.0"))
    ik = SphericalWristIK.for_model(model, "tool0")
    assert ik is not None
    check_round_trip(model, ik, "tool0", sample(model, 100, 4))


def test_every_branch_without_limits(tmp_path):
    # continuous joints (limits -pi .. pi): a generic pose has its 8 branches (4 if the back posture is out of
    # reach), one form each
    joints = [(n, "continuous", x, r, a, -math.pi, math.pi) for n, _, x, r, a, _, _ in KR60]
    model = arm_model(tmp_path, joints)
    ik = SphericalWristIK.for_model(model, "tool0")
    counts = []
    rng = np.random.default_rng(6)
    for q in rng.uniform(-math.pi, math.pi, (100, 6)):
        T = model.frame_pose("tool0", q)[0]
        S = np.array(ik.solve(T))
        b = ik.branch(S)
        num = (4 * b[:, 0] + 2 * b[:, 1] + b[:, 2]).tolist()
        assert num in (list(range(8)), [0, 1, 2, 3], [4, 5, 6, 7]), num
        assert np.min(np.max(np.abs(np.remainder(S - q + np.pi, 2 * np.pi) - np.pi), axis=1)) < 1e-7
        pe, oe = pose_errors(model, "tool0", S, T)
        assert pe < 1e-8 and oe < 1e-8
        counts.append(len(S))
    assert 8 in counts


def test_a_lateral_shoulder_offset(tmp_path):
    # the arm plane 0.25 - 0.1 = 0.15 m beside A1 (a UR-like shoulder), its wrist spherical
    joints = _with(_with(KR60, "a2", xyz="0.3 0.25 0.7"), "a4", xyz="0.6 -0.1 0.1")
    model = arm_model(tmp_path, joints)
    ik = SphericalWristIK.for_model(model, "tool0")
    assert ik is not None
    assert abs(ik._wy) == pytest.approx(0.15, abs=1e-12)
    check_round_trip(model, ik, "tool0", sample(model, 100, 7))
    # a wrist centre closer to A1 than the offset: no q1 brings it into the arm plane
    W = np.array([0.05, 0.05, 1.5])
    T = make_transform(np.eye(3), W - ik.wrist_in_frame)
    assert ik.solve(T) == []


def test_a_wrist_within_the_tolerance_is_polished(tmp_path):
    # A6 0.3 um off A4's line: not exactly spherical, within for_model's 1 um; Newton steps make up the rest
    model = arm_model(tmp_path, _with(KR60, "a6", xyz="0.17 3e-7 0"))
    ik = SphericalWristIK.for_model(model, "tool0")
    assert ik is not None and not ik.exact
    check_round_trip(model, ik, "tool0", sample(model, 40, 8), tol=2e-9)
    # on the wrist singularity too (there the misfit decides q4, so q itself need not come back)
    q = np.array([0.4, -1.2, 1.5, 0.7, 0.0, -0.3])
    T = model.frame_pose("tool0", q)[0]
    S = np.array(ik.solve(T))
    assert len(S)
    pe, oe = pose_errors(model, "tool0", S, T)
    assert pe < 2e-9 and oe < 2e-9


@pytest.mark.parametrize("change", [
    {"name": "a6", "xyz": "0.17 0.05 0"},           # A6 5 cm beside A4: the wrist axes do not meet
    {"name": "a5", "xyz": "0.355 0 0.02"},          # A5 2 cm above A4's line
    {"name": "a3", "axis": "0 1 0.2"},              # A3 not parallel to A2
    {"name": "a2", "rpy": "0.1 0 0"},               # A2 tilted off the normal of A1
    {"name": "a5", "axis": "-1 0 0"},               # A5 parallel to A4: no wrist
    {"name": "a1", "type": "prismatic", "axis": "0 0 1"},  # a linear axis
])
def test_chains_of_another_form_are_refused(tmp_path, change):
    name = change.pop("name")
    model = arm_model(tmp_path, _with(KR60, name, **change))
    assert SphericalWristIK.for_model(model, "tool0") is None


def test_a_seven_joint_chain_is_refused(tmp_path):
    track = ("track", "prismatic", "0 0 0", "0 0 0", "1 0 0", -2.0, 2.0)
    model = arm_model(tmp_path, [track] + KR60)
    assert SphericalWristIK.for_model(model, "tool0") is None
    # without the track, the same arm is solved
    assert SphericalWristIK.for_model(arm_model(tmp_path, KR60, name="b.urdf"), "tool0") is not None


def test_the_test_urdf_matches_the_shipped_kr60(tmp_path, kr60):
    # the KR60 table above is the shipped arm: same flange pose relative to base_link at random q
    model = arm_model(tmp_path, KR60)
    qs = sample(kr60, 20, 9)
    P = kr60.link_poses(qs)
    shipped = np.linalg.inv(P["base_link"]) @ P["gripper_tcp"]
    np.testing.assert_allclose(model.frame_pose("tool0", qs), shipped, atol=1e-12)
