"""Robot descriptions as ROS users have them: package:// meshes, STL / OBJ / DAE with scale, <mimic>, .xacro."""

import textwrap

import numpy as np
import pytest
import trimesh

from viewsel.config.reads import ConfigReads
from viewsel.config.load import config_from_dict
from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import CORNER_SIGNS, make_transform, rpy_to_matrix
from viewsel.robots import load_construction_robot, load_robot
from viewsel.robots.kinematics import RobotModel
from viewsel.robots.urdf import parse_urdf

PKG = "my_robot_description"

ARM = """<?xml version="1.0"?>
<robot name="arm3">
  <link name="base_link">
    <collision><origin xyz="0 0 0.05" rpy="0.1 -0.2 0.3"/>
      <geometry><mesh filename="{mesh0}"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="10"/></joint>
  <link name="link1">
    <visual><geometry><mesh filename="{mesh1}"/></geometry></visual>
    <collision><origin xyz="0.02 0 0.1" rpy="0.4 0.2 -0.5"/>
      <geometry><mesh filename="{mesh1}"/></geometry></collision>
  </link>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3" rpy="0 0.2 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="1"/></joint>
  <link name="link2">
    <collision><origin xyz="0.15 0 0" rpy="0 1.2 0.3"/>
      <geometry><mesh filename="{mesh2}"/></geometry></collision>
    <collision><origin xyz="0.3 0.02 0" rpy="0.7 0 0"/>
      <geometry><mesh filename="{mesh3}"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.05 0.05 0.05"/></geometry></collision>
  </link>
  <joint name="j3" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.35 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="1"/></joint>
  <link name="link3">
    <collision><origin xyz="0.1 0 0" rpy="-0.3 0.5 0.9"/>
      <geometry><mesh filename="{mesh3}"/></geometry></collision>
  </link>
  <joint name="tool_joint" type="fixed"><parent link="link3"/><child link="tool"/><origin xyz="0.2 0 0"/></joint>
  <link name="tool"/>
</robot>
"""

PACKAGE_XML = f"""<?xml version="1.0"?>
<package format="3"><name>{PKG}</name><version>0.0.1</version><description>test</description>
<maintainer email="a@b.c">a</maintainer><license>MIT</license></package>
"""


def _meshes() -> dict[str, trimesh.Trimesh]:
    """Four meshes off their origins, not boxes, so a box of the wrong frame or corners would show."""
    rng = np.random.default_rng(3)
    out = {}
    for i, (n, shift) in enumerate([(30, [0.01, -0.02, 0.03]), (40, [0.0, 0.03, 0.05]),
                                    (50, [0.1, 0.0, -0.01]), (35, [-0.02, 0.01, 0.0])]):
        pts = rng.normal(size=(n, 3)) * [0.08, 0.04, 0.03] + shift
        out[f"link{i}"] = trimesh.convex.convex_hull(pts)
    return out


def _workspace(tmp_path, fmt: str = "stl"):
    """tmp_path/ws/src/my_robot_description/{package.xml, meshes/linkN.stl} and the arm URDF in tmp_path/robot."""
    pkg = tmp_path / "ws" / "src" / PKG
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "package.xml").write_text(PACKAGE_XML)
    for name, mesh in _meshes().items():
        mesh.export(pkg / "meshes" / f"{name}.{fmt}")
    (tmp_path / "robot").mkdir()
    urdf = tmp_path / "robot" / "arm.urdf"
    urdf.write_text(ARM.format(**{f"mesh{i}": f"package://{PKG}/meshes/link{i}.{fmt}" for i in range(4)}))
    return urdf, pkg


def _collision_points(urdf_path, link: str, resolve) -> list[np.ndarray]:
    """The link-frame vertices of every collision element of ``link`` (meshes as read from their files, boxes'
    corners), origin and scale applied."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_path) if isinstance(urdf_path, str) else ET.parse(urdf_path).getroot()
    le = next(e for e in root.findall("link") if e.get("name") == link)
    out = []
    for ce in le.findall("collision"):
        o = ce.find("origin")
        xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
        rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
        T = make_transform(rpy_to_matrix(rpy), xyz)
        g = list(ce.find("geometry"))[0]
        if g.tag == "mesh":
            V = np.asarray(trimesh.load(resolve(g.get("filename")), force="mesh", process=False).vertices)
            V = V * np.array([float(v) for v in g.get("scale", "1 1 1").split()])
        else:
            V = CORNER_SIGNS * np.array([float(v) for v in g.get("size").split()]) / 2
        out.append(V @ T[:3, :3].T + T[:3, 3])
    return out


def _assert_boxes_enclose(model, resolve, n_q=6, tol=1e-9):
    """At a few configurations, every collision vertex of every link, moved by the link's FK pose, lies in that
    link's OBB within tol."""
    rng = np.random.default_rng(0)
    qs = np.vstack([np.zeros(model.n_joints), rng.uniform(model.lower, model.upper, (n_q, model.n_joints))])
    base = make_transform(rpy_to_matrix([0.1, 0.2, -0.4]), [1.0, -2.0, 0.3])
    names, c, R, e = model.collision_boxes(qs, base)
    poses = model.link_poses(qs, base)
    checked = 0
    for li, link in enumerate(names):
        for V in _collision_points(model.urdf_path, link, resolve):
            for m in range(len(qs)):
                T = poses[link][m]
                W = V @ T[:3, :3].T + T[:3, 3]
                local = (W - c[m, li]) @ R[m, li]
                assert np.all(np.abs(local) <= e[li] / 2 + tol), (link, m, np.max(np.abs(local) - e[li] / 2))
                checked += 1
    return checked


def _resolver(pkg):
    return lambda fn: pkg / fn.split(f"package://{PKG}/")[1] if fn.startswith("package://") else fn


def test_package_meshes_load_with_package_paths_and_their_boxes_hold_every_vertex(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    urdf, pkg = _workspace(tmp_path)
    # ws/src holds the package; ws holds src, which holds my_robot_description/package.xml (one level deep)
    for folders in (["ws/src"], ["elsewhere", "ws"]):
        cfg = config_from_dict({"bim": "x.yaml", "robots": {"package_paths": folders, "construction": {
            "urdf": "robot/arm.urdf", "tool_frame": "tool"}}}, base_dir=tmp_path)
        model = load_construction_robot(cfg)
        assert model.joint_names == ("j1", "j2", "j3")
        assert model.box_names == ("base_link", "link1", "link2", "link3")
        assert model.urdf.packages == (PKG,) and not model.urdf.loads_as_is
        assert _assert_boxes_enclose(model, _resolver(pkg)) == 7 * 6
    # a link with one mesh keeps the mesh's frame: its box axes are the collision origin's
    np.testing.assert_allclose(model.box_local_rotation[1], rpy_to_matrix([0.4, 0.2, -0.5]), atol=1e-12)


def test_package_meshes_load_with_ros_package_path(tmp_path, monkeypatch):
    urdf, pkg = _workspace(tmp_path)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nowhere'}:{tmp_path / 'ws' / 'src'}")
    model = load_robot(str(urdf))
    assert model.n_joints == 3
    _assert_boxes_enclose(model, _resolver(pkg))
    # the same boxes as through robots.package_paths
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    other = RobotModel(parse_urdf(urdf, [tmp_path / "ws" / "src"]))
    np.testing.assert_array_equal(model.box_extent, other.box_extent)
    np.testing.assert_array_equal(model.box_local_center, other.box_local_center)


def test_file_uris_relative_paths_obj_and_millimetre_scale(tmp_path):
    (tmp_path / "robot" / "meshes").mkdir(parents=True)
    meshes = _meshes()
    mm = meshes["link1"].copy()
    mm.apply_scale(1000.0)  # a mesh drawn in millimetres, as CAD exports are
    mm.export(tmp_path / "robot" / "meshes" / "link1_mm.obj")
    meshes["link0"].export(tmp_path / "abs0.stl")
    meshes["link2"].export(tmp_path / "robot" / "meshes" / "link2.stl")
    meshes["link3"].export(tmp_path / "robot" / "meshes" / "link3.obj")
    urdf = tmp_path / "robot" / "arm.urdf"
    text = ARM.format(mesh0=f"file://{tmp_path / 'abs0.stl'}", mesh1="meshes/link1_mm.obj",
                      mesh2="meshes/link2.stl", mesh3="./meshes/link3.obj")
    urdf.write_text(text.replace('<mesh filename="meshes/link1_mm.obj"/>',
                                 '<mesh filename="meshes/link1_mm.obj" scale="0.001 0.001 0.001"/>'))
    model = load_robot(str(urdf))
    assert model.urdf.packages == () and not model.urdf.loads_as_is  # file:// needs the resolved copy

    def resolve(fn):
        return fn[len("file://"):] if fn.startswith("file://") else tmp_path / "robot" / fn

    _assert_boxes_enclose(model, resolve)
    # scaled to metres: the box of the millimetre mesh is the metre mesh's
    lo, hi = meshes["link1"].bounds
    np.testing.assert_allclose(model.box_extent[1], hi - lo, rtol=1e-6)


def test_collada_meshes_with_their_unit(tmp_path):
    pytest.importorskip("collada")
    (tmp_path / "meshes").mkdir()
    meshes = _meshes()
    for name, mesh in meshes.items():
        mesh.export(tmp_path / "meshes" / f"{name}.dae")
    # link3's file says its unit is the millimetre, and holds the mesh 1000 times larger
    big = meshes["link3"].copy()
    big.apply_scale(1000.0)
    big.export(tmp_path / "meshes" / "link3.dae")
    dae = (tmp_path / "meshes" / "link3.dae").read_text()
    (tmp_path / "meshes" / "link3.dae").write_text(dae.replace("<asset>", '<asset><unit meter="0.001" name="mm"/>', 1))
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(ARM.format(**{f"mesh{i}": f"meshes/link{i}.dae" for i in range(4)}))
    model = load_robot(str(urdf))
    assert model.urdf.loads_as_is  # relative paths: PyBullet reads the file itself
    lo, hi = meshes["link3"].bounds
    np.testing.assert_allclose(model.box_extent[3], hi - lo, rtol=1e-6)  # the file holds float32
    # every vertex, as the files hold them (link3's in metres), inside its link's box; link2's two meshes and its
    # box share one
    read = {n: np.asarray(trimesh.load(tmp_path / "meshes" / f"{n}.dae", force="mesh", process=False).vertices)
            for n in meshes}
    read["link3"] = read["link3"] * 0.001
    rng = np.random.default_rng(2)
    qs = np.vstack([np.zeros(3), rng.uniform(model.lower, model.upper, (5, 3))])
    _, c, R, e = model.collision_boxes(qs)
    poses = model.link_poses(qs)
    mesh_of = {"base_link": ["link0"], "link1": ["link1"], "link2": ["link2", "link3"], "link3": ["link3"]}
    for i, link in enumerate(model.box_names):
        for col, name in zip(model.urdf.links[link].collisions, mesh_of[link]):
            V = read[name] @ col.origin[:3, :3].T + col.origin[:3, 3]
            for m in range(len(qs)):
                T = poses[link][m]
                local = (V @ T[:3, :3].T + T[:3, 3] - c[m, i]) @ R[m, i]
                assert np.all(np.abs(local) <= e[i] / 2 + 1e-9)


def test_an_unknown_package_names_the_package_the_link_and_the_fix(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    urdf, _ = _workspace(tmp_path)
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"package_paths": ["other"], "construction": {
        "urdf": "robot/arm.urdf", "tool_frame": "tool"}}}, base_dir=tmp_path)
    with pytest.raises(ViewselError) as e:
        load_construction_robot(cfg)
    msg = str(e.value)
    assert "\n" not in msg
    assert f"ROS package '{PKG}'" in msg and "robots.package_paths" in msg and "ROS_PACKAGE_PATH" in msg
    assert "link 'base_link'" in msg and "arm.urdf" in msg and str(tmp_path / "other") in msg
    with pytest.raises(ViewselError, match="uses a URL"):
        urdf.write_text(ARM.format(**{f"mesh{i}": "http://example.com/a.stl" for i in range(4)}))
        parse_urdf(urdf)


GRIPPER = """<?xml version="1.0"?>
<robot name="gripper">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <joint name="wrist" type="revolute"><parent link="base"/><child link="palm"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="2"/></joint>
  <link name="palm"><collision><geometry><box size="0.12 0.04 0.02"/></geometry></collision></link>
  <joint name="finger1_joint" type="prismatic"><parent link="palm"/><child link="finger1"/>
    <origin xyz="0 0.01 0.03"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" velocity="0.1"/></joint>
  <link name="finger1"><collision><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.01 0.04"/></geometry>
    </collision></link>
  <joint name="finger2_joint" type="prismatic"><parent link="palm"/><child link="finger2"/>
    <origin xyz="0 -0.01 0.03" rpy="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-0.04" upper="0" velocity="0.1"/>
    <mimic joint="finger1_joint" multiplier="-1"/></joint>
  <link name="finger2"><collision><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.01 0.04"/></geometry>
    </collision></link>
  <joint name="tip_joint" type="revolute"><parent link="finger2"/><child link="tip"/>
    <origin xyz="0 0 0.04"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1"/>
    <mimic joint="wrist" multiplier="0.5" offset="0.2"/></joint>
  <link name="tip"/>
</robot>
"""


def _translation(v):
    return make_transform(translation=v)


def test_a_mimic_joint_is_no_joint_of_q_and_fk_follows_it(tmp_path):
    p = tmp_path / "gripper.urdf"
    p.write_text(GRIPPER)
    model = load_robot(str(p))
    assert model.joint_names == ("wrist", "finger1_joint") and model.n_joints == 2
    np.testing.assert_array_equal(model.lower, [-3, 0]) and np.testing.assert_array_equal(model.upper, [3, 0.04])
    assert model.mimic_joints == (("finger2_joint", 1, -1.0, 0.0), ("tip_joint", 0, 0.5, 0.2))
    for q in ([0.0, 0.0], [0.7, 0.03], [-1.2, 0.01]):
        palm = model.frame_pose("palm", q)[0]
        f1 = palm @ _translation([0, 0.01, 0.03]) @ _translation([0, q[1], 0])
        f2 = palm @ make_transform(rpy_to_matrix([0, 0, 0.1]), [0, -0.01, 0.03]) @ _translation([0, -q[1], 0])
        np.testing.assert_allclose(model.frame_pose("finger1", q)[0], f1, atol=1e-12)
        np.testing.assert_allclose(model.frame_pose("finger2", q)[0], f2, atol=1e-12)
        tip = f2 @ _translation([0, 0, 0.04]) @ make_transform(rpy_to_matrix([0.5 * q[0] + 0.2, 0, 0]))
        np.testing.assert_allclose(model.frame_pose("tip", q)[0], tip, atol=1e-12)
    # the Jacobian counts the mimic joints' motion (finite differences)
    q = np.array([0.4, 0.02])
    T, J = model.jacobian("tip", q)
    h = 1e-7
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        dT = (model.frame_pose("tip", q + dq)[0] - model.frame_pose("tip", q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(J[:3, k], dT[:3, 3], atol=1e-6)
        W = dT[:3, :3] @ T[:3, :3].T
        np.testing.assert_allclose(J[3:, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)
    assert model.chain_joints("tip") == ["wrist", "finger1_joint", "wrist"]
    # no point moves farther than sum |dq_j| radii_j: finger2 moves with finger1's step too
    radii = model.sweep_radii()
    assert radii[1] == pytest.approx(2.0)  # two prismatic joints follow finger1_joint, one metre per metre each
    rng = np.random.default_rng(1)
    for _ in range(20):
        q0 = rng.uniform(model.lower, model.upper)
        dq = rng.normal(size=2) * 1e-3
        _, c0, R0, e = model.collision_boxes(q0)
        _, c1, R1, _ = model.collision_boxes(q0 + dq)
        for i in range(len(model.box_names)):
            k0 = c0[0, i] + (CORNER_SIGNS * e[i] / 2) @ R0[0, i].T
            k1 = c1[0, i] + (CORNER_SIGNS * e[i] / 2) @ R1[0, i].T
            assert np.max(np.linalg.norm(k1 - k0, axis=1)) <= np.abs(dq) @ radii + 1e-12


def test_mimic_joints_follow_in_pybullet(tmp_path):
    from viewsel.robots.pybullet_collision import ContactChecker
    from viewsel.robots.pybullet_world import World

    p = tmp_path / "gripper.urdf"
    p.write_text(GRIPPER)
    model = load_robot(str(p))
    base = make_transform(rpy_to_matrix([0, 0, 0.3]), [1, 2, 0])
    pairs = model.self_collision_pairs()
    with World() as world:
        robot = world.add_robot(model, base)
        checker = ContactChecker(world, model, base, [], pairs, 0.01, {pr: 0.01 for pr in pairs}, name="boxes")
        for q in ([0.5, 0.03], [-0.8, 0.01]):
            robot.set_q(q)
            checker.set_state(q)
            np.testing.assert_allclose(robot.q(), q, atol=1e-12)
            for link in ("finger1", "finger2", "tip"):
                want = model.frame_pose(link, q, base)[0]
                np.testing.assert_allclose(robot.link_pose(link), want, atol=1e-6)
                np.testing.assert_allclose(checker.robot.link_pose(link), want, atol=1e-6)
        # IK answers in q's order, mimic joints left out
        target = model.frame_pose("finger1", [0.3, 0.02], base)[0]
        robot.set_q([0.0, 0.02])
        assert robot.ik_step("finger1", target).shape == (2,)


def test_a_bad_mimic_says_what_is_wrong(tmp_path):
    p = tmp_path / "g.urdf"
    p.write_text(GRIPPER.replace('<mimic joint="finger1_joint"', '<mimic joint="finger9"'))
    with pytest.raises(ViewselError, match="joint 'finger2_joint'.*names no joint"):
        parse_urdf(p)


XACRO = """<?xml version="1.0"?>
<robot name="arm3" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="mesh_dir" value="$(find my_robot_description)/meshes"/>
  <xacro:property name="lim" value="2"/>
  <xacro:macro name="arm_joint" params="name parent child xyz rpy:='0 0 0' axis">
    <joint name="${name}" type="revolute"><parent link="${parent}"/><child link="${child}"/>
      <origin xyz="${xyz}" rpy="${rpy}"/><axis xyz="${axis}"/>
      <limit lower="${-lim}" upper="${lim}" velocity="1"/></joint>
  </xacro:macro>
  <link name="base_link">
    <collision><origin xyz="0 0 0.05" rpy="0.1 -0.2 0.3"/>
      <geometry><mesh filename="package://my_robot_description/meshes/link0.stl"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="10"/></joint>
  <link name="link1">
    <visual><geometry><mesh filename="package://my_robot_description/meshes/link1.stl"/></geometry></visual>
    <collision><origin xyz="0.02 0 0.1" rpy="0.4 0.2 -0.5"/>
      <geometry><mesh filename="package://my_robot_description/meshes/link1.stl"/></geometry></collision>
  </link>
  <xacro:arm_joint name="j2" parent="link1" child="link2" xyz="0 0 0.3" rpy="0 0.2 0" axis="0 1 0"/>
  <link name="link2">
    <collision><origin xyz="0.15 0 0" rpy="0 1.2 0.3"/>
      <geometry><mesh filename="file://${mesh_dir}/link2.stl"/></geometry></collision>
    <collision><origin xyz="0.3 0.02 0" rpy="0.7 0 0"/>
      <geometry><mesh filename="package://my_robot_description/meshes/link3.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.05 0.05 0.05"/></geometry></collision>
  </link>
  <xacro:arm_joint name="j3" parent="link2" child="link3" xyz="${0.7 / 2} 0 0" axis="0 1 0"/>
  <link name="link3">
    <collision><origin xyz="0.1 0 0" rpy="-0.3 0.5 0.9"/>
      <geometry><mesh filename="${mesh_dir}/link3.stl"/></geometry></collision>
  </link>
  <joint name="tool_joint" type="fixed"><parent link="link3"/><child link="tool"/><origin xyz="0.2 0 0"/></joint>
  <link name="tool"/>
</robot>
"""


def test_a_xacro_expands_to_the_model_of_its_urdf(tmp_path, monkeypatch):
    pytest.importorskip("xacro")
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    urdf, pkg = _workspace(tmp_path)
    (tmp_path / "robot" / "arm.urdf.xacro").write_text(XACRO)
    models = []
    for name in ("robot/arm.urdf", "robot/arm.urdf.xacro"):
        cfg = config_from_dict({"bim": "x.yaml", "robots": {"package_paths": ["ws/src"], "construction": {
            "urdf": name, "tool_frame": "tool"}}}, base_dir=tmp_path)
        models.append(load_construction_robot(cfg))
    a, b = models
    assert b.urdf_path.name == "arm.urdf.xacro" and not b.urdf.loads_as_is
    assert a.joint_names == b.joint_names and a.link_names == b.link_names and a.box_names == b.box_names
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.upper, b.upper)
    np.testing.assert_allclose(a.box_extent, b.box_extent, atol=1e-12)
    np.testing.assert_allclose(a.box_local_center, b.box_local_center, atol=1e-12)
    rng = np.random.default_rng(5)
    for q in [np.zeros(3)] + list(rng.uniform(a.lower, a.upper, (4, 3))):
        for link in a.link_names:
            np.testing.assert_allclose(a.frame_pose(link, q)[0], b.frame_pose(link, q)[0], atol=1e-12)
    # what PyBullet gets: the expanded URDF, every mesh an absolute path
    assert "xacro:" not in b.urdf.resolved_xml and "package://" not in b.urdf.resolved_xml
    assert b.urdf.resolved_xml.count(f'filename="{(pkg / "meshes").resolve()}/') == 6


def test_a_bad_xacro_is_one_line_naming_the_file(tmp_path, monkeypatch):
    pytest.importorskip("xacro")
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    p = tmp_path / "bad.xacro"
    p.write_text(XACRO.replace('<xacro:property name="lim" value="2"/>', ""))
    with pytest.raises(ViewselError) as e:
        parse_urdf(p, [tmp_path])
    assert "\n" not in str(e.value) and str(p) in str(e.value) and "xacro" in str(e.value)
    assert "name 'lim' is not defined" in str(e.value)
    # $(find PKG) of a package that is nowhere
    p.write_text(XACRO)
    with pytest.raises(ViewselError, match=r"arm.xacro: xacro could not expand it.*ROS package "
                                           r"'my_robot_description'.*robots.package_paths") as e:
        parse_urdf(p.rename(tmp_path / "arm.xacro"), [tmp_path / "nowhere"])
    assert "\n" not in str(e.value)
    # not XML at all
    p = tmp_path / "broken.xacro"
    p.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ViewselError, match="broken.xacro: xacro could not expand it") as e:
        parse_urdf(p)
    assert "\n" not in str(e.value)


def test_pybullet_loads_the_package_mesh_robot(tmp_path, monkeypatch):
    import pybullet

    from viewsel.robots.pybullet_collision import ContactChecker
    from viewsel.robots.pybullet_world import World

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    urdf, pkg = _workspace(tmp_path)
    (tmp_path / "robot" / "arm.urdf.xacro").write_text(XACRO)
    for name in ("arm.urdf", "arm.urdf.xacro"):
        model = load_robot(str(tmp_path / "robot" / name), package_paths=[tmp_path / "ws" / "src"])
        q = np.array([0.3, -0.5, 0.8])
        pairs = model.self_collision_pairs()
        with World() as world:
            robot = world.add_robot(model, np.eye(4))
            robot.set_q(q)
            for link in ("link1", "link2", "link3"):
                np.testing.assert_allclose(robot.link_pose(link), model.frame_pose(link, q)[0], atol=1e-6)
                shapes = pybullet.getCollisionShapeData(robot.body, robot.link_index[link],
                                                        physicsClientId=world.client)
                # the package's meshes, found through the absolute paths of the URDF PyBullet got
                assert any(s[2] == pybullet.GEOM_MESH and str(pkg / "meshes") in s[4].decode() for s in shapes)
            checker = ContactChecker(world, model, np.eye(4), [], pairs, 0.01, {pr: 0.01 for pr in pairs},
                                     name="boxes")
            checker.set_state(q)
            np.testing.assert_allclose(checker.robot.link_pose("tool"), model.frame_pose("tool", q)[0], atol=1e-6)


def test_package_paths_is_a_later_key_and_recorded_only_when_searched(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    cfg = config_from_dict({"bim": "x.yaml"}, base_dir=tmp_path)
    assert "package_paths" not in cfg.robots.model_dump() and cfg.robots.package_paths == []
    reads = ConfigReads(cfg)
    load_construction_robot(reads)
    assert "robots.package_paths" not in reads.fingerprint()
    _workspace(tmp_path)
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"package_paths": ["ws/src"], "construction": {
        "urdf": "robot/arm.urdf", "tool_frame": "tool"}}}, base_dir=tmp_path)
    assert cfg.robots.model_dump()["package_paths"] == ["ws/src"]
    reads = ConfigReads(cfg)
    load_construction_robot(reads)
    assert reads.fingerprint()["robots.package_paths"] == ["ws/src"]


def test_urdf_text_is_unchanged_for_plain_descriptions(tmp_path):
    """A URDF without package:// or file:// meshes is loaded by PyBullet from its own file, as before."""
    p = tmp_path / "g.urdf"
    p.write_text(textwrap.dedent(GRIPPER))
    assert parse_urdf(p).loads_as_is
