"""Mixed fleets (issue 11): TurtleBots and a drone, the travel objective, the control output and the drive GIF.

``mixed`` runs src/viewsel/examples/case_study_mixed.yaml (two TurtleBots and the built-in drone, the travel objective)
through run-all once, with a short replay; ``six`` runs the small scene with four TurtleBots and two drones.
The drone's sampling is property-tested against its band, pitch limits and clearance (the travel costs against
path searches and brute-force assignments: tests/test_selection_groups.py, on the small run).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.xdist_group("mixed_fleet")


def _run_all(config: Path, run_dir: Path, *extra: str):
    from typer.testing import CliRunner

    from viewsel.cli.main import app

    return CliRunner().invoke(app, ["run-all", str(config), "--out", str(run_dir), *extra])


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """src/viewsel/examples/case_study_mixed.yaml through run-all with 400 poses per model, simulate with two states at a fifth
    of the width, no report pictures."""
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config

    tmp = tmp_path_factory.mktemp("mixed")
    cfg = yaml.safe_load((REPO / "src" / "viewsel" / "examples" / "case_study_mixed.yaml").read_text())
    cfg["bim"] = str(REPO / "src" / "viewsel" / "examples" / "bim" / "case_study.3dm")
    cfg["simulate"] = {**cfg.get("simulate", {}), "max_frames": 2, "scale": 0.2, "drive_frames": 4}
    cfg["summarize"] = {"pictures": False}  # the report is tested on the small run; these tests read the rest
    cfg["sample_poses"] = {**cfg["sample_poses"], "n_poses": 400}  # per model, half the shipped config's
    config = tmp / "mixed.yaml"
    config.write_text(yaml.safe_dump(cfg, sort_keys=False))
    run_dir = tmp / "run"
    res = _run_all(config, run_dir)
    assert res.exit_code == 0, res.output
    return SimpleNamespace(config=config, cfg=load_config(config), run_dir=run_dir, ops=op_dirs(run_dir),
                           output=res.output)


# --------------------------------------------------------------------------- the config


def test_fleet_models_resolve_in_order_with_their_settings():
    from viewsel.config.robots import SupervisingRobotConfig

    sup = SupervisingRobotConfig(fleet=[{"id": "a", "start": [0, 0]}, {"id": "d", "model": "quadrotor_d435"},
                                        {"id": "b", "start": [1, 0]}],
                                 models={"quadrotor_d435": {"altitude": [2.0, 3.0], "body_radius": 0.3},
                                         "turtlebot3_omx_d435": {"radius": 0.5}})
    assert sup.model_names == ["turtlebot3_omx_d435", "quadrotor_d435"]
    assert sup.group_sizes == [2, 1] and sup.mixed
    ground, drone = sup.resolved_models()
    assert (ground.kind, ground.robots, ground.radius, ground.height) == ("ground", ["a", "b"], 0.5, sup.height)
    assert (drone.kind, drone.robots, drone.altitude, drone.body_radius) == ("aerial", ["d"], (2.0, 3.0), 0.3)
    # a single-model fleet's dump keeps its old keys
    assert "models" not in SupervisingRobotConfig().model_dump()
    assert "model" not in SupervisingRobotConfig().model_dump()["fleet"][0]


@pytest.mark.parametrize("patch, says", [
    ({"models": {"quadrotor_d435": {"altitude": [1.0, 2.0]}}}, "models: ['quadrotor_d435'] name no model of the fleet"),
    ({"fleet": [{"id": "d", "model": "quadrotor_d435"}], "models": {"quadrotor_d435": {"altitude": [3.0, 2.0]}}},
     "altitude must be [low, high]"),
    ({"fleet": [{"id": "d", "model": "quadrotor_d435"}],
      "models": {"quadrotor_d435": {"joint_limits_deg": {"gimbal_pitch": [10, -10]}}}}, "must be below upper"),
])
def test_a_bad_fleet_is_one_line_and_exit_2(tmp_path, cli_runner, cli_app, patch, says):
    cfg = yaml.safe_load((REPO / "src" / "viewsel" / "examples" / "case_study.yaml").read_text())
    cfg["bim"] = str(REPO / "src" / "viewsel" / "examples" / "bim" / "case_study.3dm")
    cfg["robots"]["supervising"].update(patch)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = cli_runner.invoke(cli_app, ["run-all", str(path), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2, res.output
    assert says in res.output and "Traceback" not in res.output
    assert not (tmp_path / "run").exists()


def test_sampling_limits_narrow_the_urdf_and_name_bad_keys():
    from viewsel.config.robots import SupervisingRobotConfig
    from viewsel.io.errors import ViewselError
    from viewsel.navigation.fleet import sampling_limits
    from viewsel.robots import load_robot

    robot = load_robot("quadrotor_d435")
    sup = SupervisingRobotConfig(fleet=[{"id": "d", "model": "quadrotor_d435"}],
                                 models={"quadrotor_d435": {"altitude": [1.5, 4.0],
                                                            "joint_limits_deg": {"gimbal_pitch": [0, 45]}}})
    lo, hi = sampling_limits(robot, sup.resolved_models()[0])
    assert lo.tolist() == pytest.approx([1.5, 0.0]) and hi.tolist() == pytest.approx([4.0, math.radians(45)])
    bad = SupervisingRobotConfig(fleet=[{"id": "d", "model": "quadrotor_d435"}],
                                 models={"quadrotor_d435": {"joint_limits_deg": {"roll": [0, 1]}}})
    with pytest.raises(ViewselError, match="has no movable joint 'roll'"):
        sampling_limits(robot, bad.resolved_models()[0])
    ground_as_drone = SupervisingRobotConfig(fleet=[{"id": "t"}], models={"turtlebot3_omx_d435": {"kind": "aerial"}})
    from viewsel.config.schema import RunConfig
    from viewsel.navigation.fleet import load_model

    cfg = RunConfig(bim="x.3dm", robots={"supervising": ground_as_drone.model_dump()})
    with pytest.raises(ViewselError, match="starts with a prismatic joint 'altitude'"):
        load_model(cfg, cfg.robots.supervising.resolved_models()[0])


# --------------------------------------------------------------------------- the drone's poses (property tests)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lo=st.floats(0.5, 3.0), span=st.floats(0.2, 3.0), p_lo=st.floats(-30.0, 0.0), p_span=st.floats(10.0, 90.0),
       seed=st.integers(0, 2**31 - 1))
def test_drone_draws_keep_their_band_pitch_and_eq10(lo, span, p_lo, p_span, seed):
    from viewsel.geometry import transforms
    from viewsel.config.schema import RunConfig
    from viewsel.navigation.fleet import load_model, sampling_limits
    from viewsel.stages.sample_poses import _draw_poses

    hi, p_hi = min(lo + span, 7.9), min(p_lo + p_span, 90.0)
    cfg = RunConfig(bim="x.3dm", sample_poses={"n_poses": 60, "max_draws": 20000, "batch_size": 2000},
                    robots={"supervising": {"fleet": [{"id": "d", "model": "quadrotor_d435"}],
                                            "models": {"quadrotor_d435": {
                                                "altitude": [lo, hi], "joint_limits_deg": {"gimbal_pitch": [p_lo, p_hi]}}}}})
    model = cfg.robots.supervising.resolved_models()[0]
    robot = load_model(cfg, model)
    grid = np.stack(np.meshgrid(np.linspace(-5, 5, 11), np.linspace(-5, 5, 11)), -1).reshape(-1, 2)
    centroid = np.array([0.0, 0.0, 0.2 + (lo + hi) / 2 - 0.16])  # level with the band: some draws face it
    kept, n_kept, _, _ = _draw_poses(robot, cfg, grid, 0.2, centroid, np.random.default_rng(seed), None,
                                     sampling_limits(robot, model), model.camera_frame)
    assert n_kept > 0
    cam = np.concatenate([k[0] for k in kept])
    arm = np.concatenate([k[2] for k in kept])
    assert np.all((arm[:, 0] >= lo - 1e-12) & (arm[:, 0] <= hi + 1e-12))
    assert np.all((arm[:, 1] >= math.radians(p_lo) - 1e-12) & (arm[:, 1] <= math.radians(p_hi) + 1e-12))
    angle = transforms.angle_to_target(cam, centroid)
    assert np.all(angle <= math.radians(cfg.sample_poses.alpha_threshold_deg) + 1e-9)
    # the camera hangs under the body: height = floor + altitude - 0.16 - 0.02 sin(pitch) (docs/robots.md)
    assert np.allclose(cam[:, 2, 3], 0.2 + arm[:, 0] - 0.16 - 0.02 * np.sin(arm[:, 1]), atol=1e-9)


def test_aerial_collision_by_hand():
    from viewsel.stages.filter import aerial_collision, envelope_clearance, sphere_hits_grid
    from viewsel.geometry.ogm import Grid

    occ = np.zeros((40, 40, 40), dtype=bool)
    occ[18:22, 18:22, 0:20] = True  # a pillar at x, y in [0.9, 1.1], up to z = 1.0
    grid = Grid(occ, np.zeros(3), 0.05)
    centers = np.array([[1.0, 1.0, 1.3], [1.0, 1.0, 1.5], [1.45, 1.0, 0.5], [1.6, 1.0, 0.5], [0.1, 1.0, 1.0]])
    hit = sphere_hits_grid(centers, grid, 0.4)
    # 0.3 m above the pillar's top voxel centres (z 0.975): hit; 0.525 m: clear; 0.375 m beside: hit; 0.525 m: clear;
    # 0.1 m from the grid's side: outside what is known, so hit
    assert hit.tolist() == [True, False, True, False, True]
    # a 1 m box of G(s) at (1, 1, 1.5) over two states, standing still
    tr = SimpleNamespace(box_center=np.array([[[1.0, 1.0, 1.5]], [[1.0, 1.0, 1.5]]]),
                         box_rotation=np.broadcast_to(np.eye(3), (2, 1, 3, 3)).copy(),
                         box_extent=np.array([[1.0, 1.0, 1.0]]))
    probe = np.array([[1.0, 1.0, 2.8], [1.0, 1.0, 2.95], [1.0, 1.0, 3.1]])
    assert envelope_clearance(probe, tr.box_center, tr.box_rotation, tr.box_extent) == pytest.approx([0.8, 0.95, 1.1])
    free = Grid(np.zeros((40, 40, 80), dtype=bool), np.zeros(3), 0.05)
    assert aerial_collision(probe, free, tr, 0.4, 0.5).tolist() == [True, False, False]


# --------------------------------------------------------------------------- the mixed case study


def test_mixed_case_study_meets_the_threshold_with_a_kind_per_camera(mixed):
    from viewsel.records.op import Op

    summary = json.loads((mixed.run_dir / "summary.json").read_text())
    assert len(summary["ops"]) == 6 and summary["n_cameras"] == 3
    for row in summary["ops"]:
        assert row["coverage"] >= 0.97, row["op"]
        kinds = sorted(c["robot_kind"] for c in row["cameras"])
        assert kinds.count("aerial") <= 1 and kinds.count("ground") <= 2
    md = (mixed.run_dir / "summary.md").read_text()
    assert "Pick kind v1" in md and "Place kind v3" in md and "aerial" in md
    for d in mixed.ops:
        assert (d / "control.json").exists() and (d / "sim" / "drive.gif").exists()
        assert (d / "sim" / "overview.png").exists()
        Op(d).assignment  # noqa: B018 - loads and checks the format


def test_every_combination_has_the_fleets_count_of_each_model(mixed):
    from viewsel.records.op import Op

    for d in mixed.ops:
        op = Op(d)
        model = op.candidates.model
        assert model is not None and set(np.unique(model)) <= {0, 1}
        for combo in op.pareto.combos:
            counts = np.bincount(model[np.asarray(combo)], minlength=2)
            assert counts[0] <= 2 and counts[1] <= 1, (d.name, combo)
        poses = op.poses
        assert poses.model_names.tolist() == ["turtlebot3_omx_d435", "quadrotor_d435"]
        assert poses.joints_of(1) == ["altitude", "gimbal_pitch"]
        assert np.all(model == poses.model[op.candidates.pose_index])


def test_each_viewpoint_goes_to_a_robot_of_its_own_model(mixed):
    from viewsel.records.op import Op

    of = {"sr1": "turtlebot3_omx_d435", "sr2": "turtlebot3_omx_d435", "uav1": "quadrotor_d435"}
    for d in mixed.ops:
        asg = Op(d).assignment
        for e in asg.assignments:
            assert e["model"] == of[e["robot"]]
            if e["camera"] is not None:
                assert asg.viewpoints[e["camera"]]["model"] == e["model"]
        # infinite cost across models
        for r, row in enumerate(asg["cost_matrix"]):
            for v, c in enumerate(row):
                if asg.viewpoints[v]["model"] != asg.assignments[r]["model"]:
                    assert c is None


def test_the_drones_flights_are_collision_free_in_3d(mixed):
    """Every point of every flight after the take-off keeps the body sphere (less the flight grid's cell-centre
    slack) clear of M(E), and stays in the altitude band; the control file says the same."""
    from viewsel.stages.filter import sphere_hits_grid
    from viewsel.records.op import Op

    m = mixed.cfg.robots.supervising.resolved_models()[1]
    flights = 0
    for d in mixed.ops:
        op = Op(d)
        grid = op.grid
        slack = (0.2 - grid.voxel_size) * math.sqrt(3) / 2
        for e in op.assignment.assignments:
            if e.get("flight_path") is None or e["camera"] is None:
                continue
            pts = np.asarray(e["flight_path"])
            assert np.allclose(pts[0, :2], e["start"])
            air = pts[1:] if d == mixed.ops[0] else pts  # the first op starts landed: a climb, then the flight
            samples = np.vstack([a + t * (b - a) for a, b in zip(air[:-1], air[1:])
                                 for t in np.linspace(0, 1, max(2, int(np.linalg.norm(b - a) / 0.02)))])
            assert not sphere_hits_grid(samples, grid, m.body_radius - slack).any(), d.name
            z = samples[:, 2] - op.scene.floor_height
            assert z.min() >= m.altitude[0] - 0.2 and z.max() <= m.altitude[1] + 0.2
            assert e["path_length"] == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            flights += 1
        ctl = json.loads((d / "control.json").read_text())
        assert all(r["collision_free"] for r in ctl["robots"]), d.name
    assert flights >= 3


def test_the_drone_takes_views_where_the_turtlebots_cannot_stand(mixed):
    from viewsel.navigation.fleet import op_nav_grid
    from viewsel.records.op import Op

    for d in mixed.ops:
        op = Op(d)
        nav = op_nav_grid(op, mixed.cfg)[0]
        for e in op.assignment.assignments:
            if e.get("flight_path") is not None and e["camera"] is not None:
                assert not nav.is_free(np.array([e["goal"][:2]]))[0], d.name
                assert e["altitude"] >= 1.5 - 1e-9


def test_control_json_holds_drives_flights_and_joint_targets(mixed):
    from viewsel.records.docs import Control
    from viewsel.records.op import Op

    for d in mixed.ops:
        ctl = Control.load(d / "control.json")
        asg = Op(d).assignment
        for r, e in zip(ctl.robots, asg.assignments):
            assert r["robot"] == e["robot"] and r["camera"] == e["camera"]
            if r["kind"] == "aerial":
                wps = np.asarray(r["flight"]["waypoints"])
                assert np.allclose(wps[:, :3], e["flight_path"])
                if e["camera"] is not None:
                    vp = asg.viewpoints[e["camera"]]
                    assert set(r["joints"]) == {"altitude", "gimbal_pitch"}
                    assert r["joints"]["gimbal_pitch"] == vp["arm"][1]
                    assert wps[-1, 3] == pytest.approx(vp["base"][2])
            else:
                wps = np.asarray(r["drive"]["waypoints"])
                assert np.allclose(wps[[0, -1], :2], np.asarray(e["path"])[[0, -1]])
                assert wps[-1, 2] == pytest.approx(e["goal"][2])
                # every turning point heads for the next
                for a, b in zip(wps[1:-1], wps[2:]):
                    if np.linalg.norm(b[:2] - a[:2]) > 1e-9:
                        assert a[2] == pytest.approx(math.atan2(b[1] - a[1], b[0] - a[0]))
                if e["camera"] is not None:
                    assert list(r["joints"].values()) == asg.viewpoints[e["camera"]]["arm"]


def test_the_travel_objective_reaches_the_front_and_waits_for_the_previous_allocate(mixed):
    from viewsel.run import runner as run_all
    from viewsel.records.op import Op
    from viewsel.run.registry import OP_STAGES

    for d in mixed.ops:
        par = Op(d).pareto
        assert par["objectives"][2] == "travel"
        assert all("travel" in s for s in par["solutions"])
    groups = run_all._groups(list(OP_STAGES), mixed.cfg)
    assert [[s.name for s in g] for g, _ in groups] == [["sample-poses", "filter"], ["optimize"], ["visibility"],
                                                        ["allocate"], ["adapt", "simulate"]]
    assert [w for _, w in groups] == [False, True, False, True, False]
    manifest = json.loads((mixed.ops[1] / "optimize.manifest.json").read_text())
    assert any(i["path"].endswith("01_pick_T1/assignment.json") for i in manifest["inputs"])


# --------------------------------------------------------------------------- six robots of two models


@pytest.mark.slow
def test_six_robots_of_two_models_run_through(tmp_path):
    from synthetic import make_small_config

    from viewsel.run.folders import op_dirs
    from viewsel.records.op import Op

    fleet = [{"id": f"g{k}", "start": [x, -3.0]} for k, x in enumerate((-3.0, -1.0, 1.0, 3.0))]
    fleet += [{"id": "u0", "model": "quadrotor_d435", "start": [-3.5, 3.0]},
              {"id": "u1", "model": "quadrotor_d435", "start": [3.5, 3.0]}]
    config = make_small_config(tmp_path, {
        "robots": {**yaml.safe_load((REPO / "src" / "viewsel" / "examples" / "case_study.yaml").read_text())["robots"],
                   "supervising": {"urdf": "turtlebot3_omx_d435", "fleet": fleet,
                                   "models": {"quadrotor_d435": {"altitude": [1.5, 3.5]}}}},
        "simulate": {"enabled": False}, "optimize": {"population": 40, "generations": 10, "method": "nsga2"}})
    res = _run_all(config, tmp_path / "run")
    assert res.exit_code == 0, res.output
    for d in op_dirs(tmp_path / "run"):
        op = Op(d)
        assert op.pareto["n_cameras"] == 6
        for combo in op.pareto.combos:
            counts = np.bincount(op.candidates.model[np.asarray(combo)], minlength=2)
            assert counts[0] <= 4 and counts[1] <= 2
        by = {e["robot"]: e for e in op.assignment.assignments}
        for e in by.values():
            if e["camera"] is not None:
                assert op.assignment.viewpoints[e["camera"]]["model"] == e["model"]


def test_a_mixed_fleet_with_the_travel_objective_adapts_to_a_pallet(mixed, tmp_path):
    """adapt re-scores travel from where the robots stand: the drone's flight grid and the ground robots' grid."""
    import shutil

    from viewsel.adapt import intrusions
    from viewsel.adapt.reselect import Reselector, fleet_after_allocate
    from viewsel.records.op import Op

    run = tmp_path / "run"
    shutil.copytree(mixed.run_dir, run)  # adapt writes its mask cache into the op folder
    op = run / "ops" / "02_place_T1"
    r = Reselector(op, mixed.cfg)
    fleet = fleet_after_allocate(r.op, mixed.cfg)
    pallet = intrusions.parse_intrusion({"kind": "box", "id": "p", "center": [1.6, 0.3, 0.55],
                                         "size": [1.2, 1.0, 1.1], "yaw_deg": 108, "states": [40, 121]}, "test")
    answer, after = r.decide([pallet], 40, fleet)
    assert "travel" in Op(op).pareto["objectives"]
    assert answer["front"]["solutions"] and answer["selected"] is not None
    assert len(after.robots) == len(fleet.robots) and {m["robot"] for m in answer["moves"]} == \
        {x.id for x in fleet.robots}
