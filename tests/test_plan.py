"""The plan stage on a small hand-made site: artifacts, clearance re-checked exactly, continuity, targets, errors."""

import math

import numpy as np
import pytest

from viewsel.geometry import ogm
from viewsel.io.files import read_json, read_npz, write_json, write_ply
from viewsel.config.load import config_from_dict
from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import frame_from_normal, make_transform, rotation_angle, transform_points
from synthetic import run_stage

A1 = np.array([-0.2, 0.0])
"""The KR60's A1 axis for the tracked base at the origin (docs/robots.md: 0.2 m behind the base centre)."""
FRAME = (1.2, 0.089, 2.4)


def _box(extent, center=(0.0, 0.0, 0.0)):
    import trimesh

    m = trimesh.creation.box(extents=extent)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces)


def _stud_frame():
    """A 1.2 x 0.089 x 2.4 frame of two studs and two plates, in its own frame (four boxes, one mesh)."""
    parts = [_box((0.038, 0.089, 2.324), (x, 0, 0)) for x in (-0.581, 0.581)]
    parts += [_box((1.2, 0.089, 0.038), (0, 0, z)) for z in (-1.181, 1.181)]
    V = np.concatenate([v for v, _ in parts])
    F = np.concatenate([f + 8 * i for i, (_, f) in enumerate(parts)])
    return V, F


def _polar(angle_deg, radius):
    a = math.radians(angle_deg)
    return A1 + radius * np.array([math.cos(a), math.sin(a)])


def _facing_a1(xy, z):
    """An element pose at (x, y, z) whose face normal (local y) points to A1."""
    n = np.append(A1 - xy, 0.0)
    return make_transform(frame_from_normal(n / np.linalg.norm(n)), [xy[0], xy[1], z]), n / np.linalg.norm(n)


def write_site(run_dir, wall=True, targets=(("T1", 90.0), ("T2", 55.0)), materials=(("M1", -90.0), ("M2", -45.0)),
               radius=2.0, target_type="frame"):
    """A run folder with bim/scene.json, bim/meshes/*.ply and bim/env_ogm.npz (docs/formats.md) for a small site.

    Elements stand on arcs about A1, facing it; materials on the floor, picked away from A1; an as-built frame
    stands beside the first target; with ``wall`` a 1 m high wall east of A1 blocks the direct swing.
    """
    bim = run_dir / "bim"
    (bim / "meshes").mkdir(parents=True)
    objects = []

    def add(name, layer, V, F, T=np.eye(4), **extra):
        write_ply(bim / "meshes" / f"{name}.ply", V, F)
        objects.append({"name": name, "layer": layer, "type": extra.pop("type", ""), "role": extra.pop("role", ""),
                        "mesh": f"meshes/{name}.ply", "object2world": np.asarray(T).tolist(), **extra})

    add("floor", "as_built", *_box((9, 9, 0.2), (0, 0, -0.1)), role="floor")
    if wall:
        add("low_wall", "as_built", *_box((0.3, 1.2, 1.0), (1.45, 0.0, 0.5)))
    V, F = _stud_frame()
    # 7 mm beside the first target at 2 m; nearer A1 as far apart as there (the chord of 34.3 deg at 2 m)
    apart = max(34.3, np.degrees(2 * np.arcsin(min(1.0, 2 * np.sin(np.radians(34.3 / 2)) / radius))))
    T0, _ = _facing_a1(_polar(targets[0][1] + apart, radius), 1.2)
    add("neighbour", "as_built", transform_points(T0, V), F)
    for name, ang in materials:
        T, n = _facing_a1(_polar(ang, radius), 1.2)
        add(name, "material", V, F, T, type="frame", pick_direction=(-n).tolist(), offset=0.0445)
    for k, (name, ang) in enumerate(targets):
        T, n = _facing_a1(_polar(ang, radius), 1.2)
        add(name, "target", V, F, T, type=target_type, position=T[:3, 3].tolist(), normal=n.tolist(), order=k + 1)
    write_json(bim / "scene.json", "scene", {
        "source": {"file": "test", "format": "yaml", "units": "m"}, "objects": objects,
        "floor_polygons": [{"exterior": [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]], "holes": []}]})
    from viewsel.bim.scene import grid_from_meshes

    solid = [(transform_points(np.asarray(o["object2world"]), _read(bim / o["mesh"])[0]), _read(bim / o["mesh"])[1])
             for o in objects if o["layer"] != "target"]
    ogm.save_grid(bim / "env_ogm.npz", grid_from_meshes(solid, lo=(-4.5, -4.5, -0.2), hi=(4.5, 4.5, 3.2),
                                                         voxel_size=0.1))
    return run_dir


def _read(path):
    from viewsel.io.files import read_ply

    return read_ply(path)


def site_config(tmp_path, **plan):
    return config_from_dict({"bim": "site.yaml", "seed": 3, "plan": plan}, base_dir=tmp_path)


def _blocker_site(run_dir, center, extent):
    """write_site plus one more as-built box."""
    write_site(run_dir)
    bim = run_dir / "bim"
    scene = read_json(bim / "scene.json", "scene")
    V, F = _box(extent, center)
    write_ply(bim / "meshes" / "blocker.ply", V, F)
    scene["objects"].append({"name": "blocker", "layer": "as_built", "type": "", "role": "", "mesh": "meshes/blocker.ply",
                             "object2world": np.eye(4).tolist()})
    write_json(bim / "scene.json", "scene", scene)
    return run_dir


# --------------------------------------------------------------------------- one planned site, checked many ways


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    import io

    from rich.console import Console


    tmp = tmp_path_factory.mktemp("plan")
    run_dir = write_site(tmp / "run")
    cfg = site_config(tmp)
    out = io.StringIO()
    message = run_stage("plan", run_dir, cfg, console=Console(file=out, width=120))
    return run_dir, cfg, message, out.getvalue()


def _ops(run_dir):
    from viewsel.run.folders import op_dirs

    dirs = op_dirs(run_dir)
    return dirs, [read_json(d / "op.json", "op") for d in dirs], [read_npz(d / "trajectory.npz", "trajectory")
                                                                  for d in dirs]


def _model(cfg):
    from viewsel.robots import load_construction_robot

    return load_construction_robot(cfg)


def test_writes_a_pick_and_a_place_per_target(planned):
    run_dir, cfg, message, progress = planned
    dirs, ops, trajs = _ops(run_dir)
    assert [d.name for d in dirs] == ["01_pick_T1", "02_place_T1", "03_pick_T2", "04_place_T2"]
    assert "4 ops for 2 target(s)" in message
    assert all(d.name in progress for d in dirs) and "states" in progress
    model = _model(cfg)
    for op, tr, d in zip(ops, trajs, dirs):
        K, J = tr["q"].shape
        place = op["kind"] == "place"
        L = len(model.box_names) + place
        assert {p.name for p in d.iterdir()} >= {"op.json", "trajectory.npz", "env_ogm.npz"}
        assert op["K"] == K and op["L"] == L and op["files"] == {"trajectory": "trajectory.npz",
                                                                  "env_ogm": "env_ogm.npz"}
        assert op["target"] == d.name.split("_", 2)[2] and op["order"] == int(op["target"][1])
        assert op["camera"] == pytest.approx({"fov_h": math.radians(69.4), "fov_v": math.radians(42.5),
                                              "near": 0.28, "far": 10.0})  # the default: the colour camera
        assert list(tr["joint_names"]) == list(model.joint_names) and J == model.n_joints
        assert tr["t"].shape == (K,) and tr["t"][0] == 0 and np.all(np.diff(tr["t"]) >= 0)
        assert tr["box_center"].shape == (K, L, 3) and tr["box_rotation"].shape == (K, L, 3, 3)
        assert tr["box_extent"].shape == (L, 3) and tr["object2world"].shape == (K, 4, 4)
        R = tr["box_rotation"]
        np.testing.assert_allclose(np.einsum("klji,kljm->klim", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
        np.testing.assert_allclose(tr["base2world"], np.eye(4))
        if place:
            assert int(tr["object_index"]) == L - 1 and list(tr["box_names"])[-1] == op["material"]
            assert tr["object_points_local"].shape == (cfg.plan.object_points, 3)
            np.testing.assert_allclose(tr["box_extent"][-1], FRAME, atol=1e-6)
        else:
            assert int(tr["object_index"]) == -1 and tr["object_points_local"].shape == (0, 3)
            assert list(tr["box_names"]) == list(model.box_names)
        # the trajectory's boxes are the robot's own boxes along q
        _, c, Rb, e = model.collision_boxes(tr["q"], tr["base2world"])
        np.testing.assert_allclose(tr["box_center"][:, : len(model.box_names)], c, atol=1e-9)
        seg = op["segments"]
        assert seg[0]["start"] == 0 and seg[-1]["end"] == K - 1
        assert all(a["end"] == b["start"] for a, b in zip(seg, seg[1:]))
        assert [s["kind"] for s in seg][-2:] == ["free", "approach"]


def test_states_stay_within_limits_and_steps(planned):
    run_dir, cfg, _, _ = planned
    model = _model(cfg)
    for tr in _ops(run_dir)[2]:
        assert np.all(model.within_limits(tr["q"]))
        assert np.max(np.abs(np.diff(tr["q"], axis=0))) <= cfg.plan.max_joint_step + 1e-9
        # the time stamps follow the joint speed limits
        dt = np.max(np.abs(np.diff(tr["q"], axis=0)) / model.max_velocity, axis=1)
        np.testing.assert_allclose(np.diff(tr["t"]), dt, atol=1e-12)


def test_each_op_starts_where_the_last_ended(planned):
    run_dir, cfg, _, _ = planned
    trajs = _ops(run_dir)[2]
    np.testing.assert_allclose(trajs[0]["q"][0], np.radians(cfg.robots.construction.home_q_deg), atol=1e-12)
    for a, b in zip(trajs, trajs[1:]):
        np.testing.assert_array_equal(a["q"][-1], b["q"][0])


def test_grasp_and_install_poses(planned):
    from viewsel.bim.scene import load_scene

    run_dir, cfg, _, _ = planned
    scene = load_scene(run_dir)
    model = _model(cfg)
    tool = cfg.robots.construction.tool_frame
    for op, tr in zip(*_ops(run_dir)[1:]):
        m, t = scene.by_name(op["material"]), scene.by_name(op["target"])
        T_tool = model.frame_pose(tool, tr["q"], tr["base2world"])
        if op["kind"] == "pick":
            d = m.pick_direction
            grasp = T_tool[-1]
            np.testing.assert_allclose(grasp[:3, 2], d, atol=1e-3)
            np.testing.assert_allclose(grasp[:3, 3], m.object2world[:3, 3] - m.offset * d, atol=2e-3)
            np.testing.assert_allclose(tr["object2world"], np.broadcast_to(m.object2world, tr["object2world"].shape))
        else:
            obj = tr["object2world"]
            # carried rigidly: the element's pose in the tool frame never changes
            rel = np.linalg.inv(T_tool) @ obj
            np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-9)
            assert np.linalg.norm(obj[0][:3, 3] - m.object2world[:3, 3]) < 5e-3  # taken from where it was stored
            assert rotation_angle(obj[0][:3, :3], m.object2world[:3, :3]) < math.radians(1)
            assert np.linalg.norm(obj[-1][:3, 3] - t.object2world[:3, 3]) < 5e-3  # installed at its target
            assert rotation_angle(obj[-1][:3, :3], t.object2world[:3, :3]) < math.radians(1)
            # the approach ends along -normal: the element moves onto its target against the normal
            seg = op["segments"][-1]
            move = obj[seg["end"]][:3, 3] - obj[seg["start"]][:3, 3]
            assert np.dot(move, t.normal) < -0.9 * cfg.plan.approach_distance


def _exact_world(run_dir, cfg, k, ops, tr, margin):
    """The exact collision world of op k, rebuilt from the files, its element carried as the trajectory says."""
    from viewsel.planning import world
    from viewsel.bim.scene import load_scene
    from viewsel.planning.site import site_before

    scene = load_scene(run_dir)
    model = _model(cfg)
    site = site_before(scene, [(o["kind"], o["target"], o["material"]) for o in ops], k)
    tool = cfg.robots.construction.tool_frame
    held = object_in_tool = None
    if ops[k]["kind"] == "place":
        held = scene.by_name(ops[k]["material"])
        object_in_tool = np.linalg.inv(model.frame_pose(tool, tr["q"][0], tr["base2world"])[0]) @ tr["object2world"][0]
    return world.build_world(model, tr["base2world"], scene, site, held=held, object_in_tool=object_in_tool,
                            tool_frame=tool, margin=margin)


def test_every_motion_keeps_the_margin_when_checked_exactly_and_densely(planned):
    """Exact distances (not the planner's grown shapes), at states 5 mm of motion apart, between every neighbour pair."""
    from viewsel.planning import motion

    run_dir, cfg, _, _ = planned
    dirs, ops, trajs = _ops(run_dir)
    for k, (op, tr) in enumerate(zip(ops, trajs)):
        ow = _exact_world(run_dir, cfg, k, ops, tr, cfg.plan.collision_margin)
        try:
            for seg in op["segments"]:
                allowed = frozenset(tuple(p) for p in seg["allowed_contacts"])
                q = tr["q"][seg["start"]: seg["end"] + 1]
                assert ow.checker.is_free(q[0], allowed), (dirs[k].name, seg["kind"])
                for a, b in zip(q[:-1], q[1:]):
                    for s in motion.motion_states(a, b, ow.radii, 0.005):
                        hits = ow.checker.contacts(s, allowed)
                        assert not hits, (dirs[k].name, seg["kind"], [h.describe() for h in hits])
        finally:
            ow.close()


def test_intended_contacts_are_the_gripper_on_the_material_and_the_element_on_floor_and_neighbour(planned):
    run_dir, _, _, _ = planned
    dirs, ops, _ = _ops(run_dir)
    pick, place = ops[0], ops[1]
    assert pick["segments"][-1]["allowed_contacts"] == [["gripper", pick["material"]], ["link_6", pick["material"]]]
    assert all(s["allowed_contacts"] == [] for s in pick["segments"] + place["segments"] if s["kind"] == "free")
    install = {b for _, b in place["segments"][-1]["allowed_contacts"]}
    assert install == {"floor", "neighbour"}
    leave = place["segments"][0]
    assert leave["kind"] == "retreat" and {b for _, b in leave["allowed_contacts"]} == {"floor"}
    # the next pick first backs the gripper off the frame it has just installed
    retreat = ops[2]["segments"][0]
    assert retreat["kind"] == "retreat" and {b for _, b in retreat["allowed_contacts"]} == {"T1"}


def test_replay_in_pybullet_without_collision(planned):
    """Replay each trajectory in a fresh PyBullet world from the files alone; the element placed by object2world."""
    from viewsel.bim.scene import load_scene
    from viewsel.robots.pybullet_collision import DistanceChecker
    from viewsel.robots.pybullet_world import World

    run_dir, cfg, _, _ = planned
    scene = load_scene(run_dir)
    model = _model(cfg)
    installed, gone = [], set()
    for op, tr in zip(*_ops(run_dir)[1:]):
        with World() as w:
            static = []
            for o in scene.as_built + [m for m in scene.materials if m.name not in gone]:
                static.append(w.add_object(o.name, *o.mesh_local(), o.object2world))
            for t, m in installed:
                static.append(w.add_object(t, *scene.by_name(m).mesh_local(), scene.by_name(t).object2world))
            robot = w.add_robot(model, tr["base2world"])
            checker = DistanceChecker(w, robot, static, model.self_collision_pairs(), margin=1e-6)
            element = None
            if op["kind"] == "place":
                element = w.add_object(op["material"], *scene.by_name(op["material"]).mesh_local(),
                                       tr["object2world"][0], movable=True)
            for seg in op["segments"]:
                allowed = {tuple(p) for p in seg["allowed_contacts"]}
                for k in range(seg["start"], seg["end"] + 1):
                    hits = checker.contacts(tr["q"][k], frozenset(allowed))
                    assert not hits, [h.describe() for h in hits]
                    if element is not None:
                        w.set_body_pose(element, tr["object2world"][k])
                        for body in static:
                            name = w.body_name(body)
                            if (op["material"], name) not in allowed:
                                assert not w.closest_points(element, body, 1e-6), (k, name)
                        robot_hits = [lb for _, lb, _ in w.closest_points(element, robot.body, 1e-6)]
                        assert {robot.link_name[i] for i in robot_hits} <= {"gripper", "link_6"}
        gone.add(op["material"])
        if op["kind"] == "place":
            installed.append((op["target"], op["material"]))


def test_op_grids_follow_the_site(planned):
    from viewsel.bim.scene import load_scene

    run_dir, _, _, _ = planned
    scene = load_scene(run_dir)
    bim = ogm.load_grid(run_dir / "bim" / "env_ogm.npz")
    dirs, ops, _ = _ops(run_dir)
    grids = [ogm.load_grid(d / "env_ogm.npz") for d in dirs]
    for g in grids:
        assert g.shape == bim.shape and np.array_equal(g.origin, bim.origin) and g.voxel_size == bim.voxel_size
    np.testing.assert_array_equal(grids[0].occupied, bim.occupied)  # nothing has moved before the first pick

    def voxels(name, pose_of=None):
        o = scene.by_name(name)
        V, _ = o.mesh_local()
        T = scene.by_name(pose_of).object2world if pose_of else o.object2world
        P = transform_points(T, V)
        idx = bim.world_to_index(P[P[:, 2] > 0.15])  # clear of the floor's voxels
        return idx[bim.inside(idx)]

    m1, t1 = ops[1]["material"], ops[1]["target"]
    corners = voxels(m1)
    assert grids[0].occupied[tuple(corners.T)].all()          # pick: the material stands on the floor
    assert not grids[1].occupied[tuple(corners.T)].any()      # place: it is in the gripper
    at_target = voxels(m1, pose_of=t1)
    at_target = at_target[~bim.occupied[tuple(at_target.T)]]  # not shared with the frame beside it
    assert len(at_target) and not grids[1].occupied[tuple(at_target.T)].any()
    assert grids[2].occupied[tuple(at_target.T)].all()        # afterwards it stands at its target


def test_manifest_and_stale_ops(planned, tmp_path):
    run_dir, cfg, _, _ = planned
    m = read_json(run_dir / "ops" / "plan.manifest.json", "manifest")
    assert m["stage"] == "plan" and m["wall_s"] > 0 and len(m["ops"]) == 4
    outs = {e["path"] for e in m["outputs"]}
    assert "01_pick_T1/trajectory.npz" in outs and "04_place_T2/env_ogm.npz" in outs
    ins = {e["path"] for e in m["inputs"]}
    assert "../bim/scene.json" in ins
    assert all(s["checks"] > 0 and s["K"] > 1 for s in m["ops"])


@pytest.mark.slow
def test_same_config_plans_byte_identical_files(planned, tmp_path):
    import shutil


    run_dir, cfg, _, _ = planned
    again = tmp_path / "again"
    shutil.copytree(run_dir / "bim", again / "bim")
    (again / "ops" / "09_place_old").mkdir(parents=True)
    (again / "ops" / "09_place_old" / "op.json").write_text("{}")
    run_stage("plan", again, cfg)
    assert not (again / "ops" / "09_place_old").exists()  # folders of an older plan go
    for d in sorted((run_dir / "ops").iterdir()):
        if d.is_dir():
            for f in ("op.json", "trajectory.npz", "env_ogm.npz"):
                assert (d / f).read_bytes() == (again / "ops" / d.name / f).read_bytes(), (d.name, f)


# --------------------------------------------------------------------------- errors


def test_no_material_of_the_type(tmp_path):

    run_dir = write_site(tmp_path / "run", target_type="window")
    with pytest.raises(ViewselError, match="op 01_pick_T1: no material of type 'window' left for target 'T1'"):
        run_stage("plan", run_dir, site_config(tmp_path))


def test_target_out_of_reach_says_distance_and_reach(tmp_path):

    run_dir = write_site(tmp_path / "run", wall=False, materials=(("M1", -90.0), ("M2", -45.0)), radius=3.6)
    with pytest.raises(ViewselError, match=r"op 01_pick_T1: the grasp of material 'M\d' is out of reach: the tool must "
                                           r"get to 3\.\d\d m from the arm's a1 axis, the robot reaches 2\.90 m"):
        run_stage("plan", run_dir, site_config(tmp_path))


@pytest.mark.slow
def test_no_ik_solution(tmp_path):

    run_dir = write_site(tmp_path / "run", wall=False, radius=2.6)
    with pytest.raises(ViewselError, match="op 01_pick_T1: cannot pick .* no IK solution for the grasp .*the robot "
                                           "cannot reach it from robots.construction.base_position: move the base"):
        run_stage("plan", run_dir, site_config(tmp_path))


@pytest.mark.slow
def test_no_path_within_the_time_limit_lands_no_op(tmp_path):
    # the ops land together: op 01 planned before op 02 failed is not left without a plan manifest

    run_dir = write_site(tmp_path / "run")
    with pytest.raises(ViewselError, match=r"op 02_place_T1: RRT-Connect found no collision-free path within "
                                           r"plan.time_limit_s = 1e-05 s"):
        run_stage("plan", run_dir, site_config(tmp_path, time_limit_s=1e-5))
    assert not (run_dir / "ops" / "01_pick_T1").exists() and not (run_dir / "ops" / "plan.manifest.json").exists()
    assert not [p for p in run_dir.rglob("*") if ".staging." in p.name]


def test_start_in_collision_names_the_bodies(tmp_path):

    cfg = site_config(tmp_path)
    model = _model(cfg)
    tcp = model.frame_pose("gripper_tcp", np.radians(cfg.robots.construction.home_q_deg))[0][:3, 3]
    run_dir = _blocker_site(tmp_path / "run", tcp - [0.1, 0, 0], (0.3, 0.3, 0.3))  # around the gripper
    with pytest.raises(ViewselError, match=r"op 01_pick_T1: the start configuration is in collision: robot/link_\d "
                                           r"and blocker \(-\d+\.\d mm\)"):
        run_stage("plan", run_dir, cfg)


def test_base_inside_an_object_and_bad_home(tmp_path):

    run_dir = write_site(tmp_path / "run")
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"base_position": [1.2, 0.0, 0.0]}}},
                           base_dir=tmp_path)
    with pytest.raises(ViewselError, match=r"the robot's base \(\w+\) overlaps 'low_wall'") as e:
        run_stage("plan", run_dir, cfg)
    assert not str(e.value).startswith("plan:")  # the runner says "plan: " once, where it runs the stage
    from viewsel.run.registry import stage
    from viewsel.run.runner import Runner

    with pytest.raises(ViewselError) as e:
        Runner(cfg).stage(stage("plan"), run_dir)
    assert str(e.value).startswith("plan: the robot's base") and "plan: plan:" not in str(e.value)
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"home_q_deg": [0, -90, 90]}}},
                           base_dir=tmp_path)
    with pytest.raises(ViewselError, match="home_q_deg has 3 values, but the robot kr60_3_tracked has 6 joints"):
        run_stage("plan", run_dir, cfg)
    cfg = config_from_dict({"bim": "x.yaml", "robots": {"construction": {"home_q_deg": [0, -150, 90, 0, 0, 0]}}},
                           base_dir=tmp_path)
    with pytest.raises(ViewselError, match="joint\\(s\\) a2 outside their limits"):
        run_stage("plan", run_dir, cfg)


@pytest.mark.slow
def test_cli_plan(tmp_path, cli_runner, cli_app):
    run_dir = write_site(tmp_path / "run", targets=(("T1", 90.0),), materials=(("M1", -90.0),))
    config = tmp_path / "c.yaml"
    config.write_text("bim: site.yaml\nseed: 1\n")
    res = cli_runner.invoke(cli_app, ["plan", str(run_dir), "--config", str(config)])
    assert res.exit_code == 0, res.output
    assert "plan: 2 ops for 1 target(s)" in res.output
    res = cli_runner.invoke(cli_app, ["plan", str(tmp_path / "nowhere"), "--config", str(config)])
    assert res.exit_code == 2 and "scene file not found" in res.output


@pytest.mark.slow
def test_elements_too_close_to_the_robot_are_named_as_such(tmp_path):

    run_dir = write_site(tmp_path / "run", wall=False, radius=1.6)
    with pytest.raises(ViewselError, match="op 01_pick_T1: cannot pick .*robot/link_3 .*the arm folds into itself or "
                                           r"the element: it stands (\d+\.\d+) m from the arm's first axis in plan, "
                                           r"too close for a reach of (\d+\.\d+) m: move it .* about (\d+\.\d+) m "
                                           r"farther, along \[[-+]\d\.\d\d, [-+]\d\.\d\d\]") as e:
        run_stage("plan", run_dir, site_config(tmp_path))
    import re

    dist, reach, more = (float(x) for x in re.search(r"stands (\S+) m .* reach of (\S+) m: .* about (\S+) m",
                                                     str(e.value)).groups())
    assert dist < 2 * reach / 3 and abs(dist + more - 2 * reach / 3) < 0.02  # by how much: to two thirds of it


@pytest.mark.slow
def test_an_op_that_fails_leaves_every_op_of_the_run_before_as_it_was(planned, tmp_path, monkeypatch):
    # the ops land together or not at all: a failure at the last op of a re-plan changes none of the others
    import shutil

    from viewsel.stages import plan
    from viewsel.io.errors import ViewselError

    src, cfg, _, _ = planned
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    before = {p.relative_to(run_dir): p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    real = plan._plan_place

    def failing(planner, name, *args, **kwargs):
        if name.startswith("04_"):
            raise ViewselError(f"op {name}: no path to the pre-place pose (stand-in failure)")
        return real(planner, name, *args, **kwargs)

    monkeypatch.setattr(plan, "_plan_place", failing)
    other = cfg.model_copy(update={"seed": cfg.seed + 1})  # another seed: the ops before would change
    with pytest.raises(ViewselError, match="stand-in failure"):
        run_stage("plan", run_dir, other)
    after = {p.relative_to(run_dir): p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    assert after == before
    assert not [p for p in run_dir.rglob("*") if ".staging." in p.name]


def test_an_ops_grid_is_the_voxels_of_its_sites_world_meshes(planned):
    """Site.grid (each object's voxels cached) marks exactly what grid_from_meshes of the standing meshes marks."""
    from viewsel.bim.scene import grid_from_meshes, load_scene
    from viewsel.planning.site import Site

    run_dir, cfg, _, _ = planned
    scene = load_scene(run_dir)
    bim = ogm.load_grid(run_dir / "bim" / "env_ogm.npz")
    site = Site.initial(scene)
    dirs, ops, _ = _ops(run_dir)
    for op in ops:
        for _ in range(2):  # the second time from the cache
            fast = site.grid(scene, bim, cfg.extract_bim.sample_spacing)
            slow = grid_from_meshes([(transform_points(T, V), F) for _, V, F, T in site.static_objects(scene)],
                                    like=bim, spacing=cfg.extract_bim.sample_spacing)
            np.testing.assert_array_equal(fast.occupied, slow.occupied)
        site = site.after(op["kind"], scene.by_name(op["target"]), scene.by_name(op["material"]))
