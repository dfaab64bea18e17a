"""`viewsel export`: each format read back with the tool a user would open it with (csv, json as compas frames,
ROS PoseStamped YAML, rhino3dm, trimesh for glTF), its poses equal to assignment.json's."""

import csv
import json

import numpy as np
import pytest
import yaml

from viewsel.geometry.transforms import quat_to_matrix


def _cameras(run):
    """(op, robot) -> cam2world of the viewpoint the robot goes to, from assignment.json."""
    out = {}
    for op in sorted((run / "ops").glob("[0-9]*")):
        asg = json.loads((op / "assignment.json").read_text())
        for a in asg["assignments"]:
            if a["camera"] is not None:
                out[op.name, a["robot"]] = np.array(asg["viewpoints"][a["camera"]]["cam2world"])
    return out


@pytest.fixture(scope="module")
def exported(small_run, tmp_path_factory):
    from typer.testing import CliRunner

    from viewsel.cli.main import app

    out = tmp_path_factory.mktemp("export")
    targets = {"csv": out / "v.csv", "json": out / "v.json", "ros": out / "ros", "rhino": out / "v.3dm",
               "gltf": out / "gltf"}
    for fmt, path in targets.items():
        res = CliRunner().invoke(app, ["export", str(small_run.run_dir), "--format", fmt, "--out", str(path)])
        assert res.exit_code == 0, res.output
    return targets, _cameras(small_run.run_dir)


def test_csv_and_json_hold_the_poses(exported):
    targets, cams = exported
    rows = list(csv.DictReader(targets["csv"].open()))
    assert len(rows) == 4 and {r["robot"] for r in rows} == {"sr1", "sr2"}
    for r in rows:
        T = cams[r["op"], r["robot"]]
        assert np.allclose([float(r[k]) for k in ("cam_x", "cam_y", "cam_z")], T[:3, 3], atol=1e-6)
        q = [float(r[k]) for k in ("cam_qw", "cam_qx", "cam_qy", "cam_qz")]
        assert np.allclose(quat_to_matrix(q), T[:3, :3], atol=1e-5)
        assert 0 <= float(r["op_coverage"]) <= 1 and float(r["path_length_m"]) >= 0
    doc = json.loads(targets["json"].read_text())
    for op in doc["ops"]:
        for rob in op["robots"]:
            T, f = cams[op["op"], rob["robot"]], rob["camera_frame"]
            assert np.allclose(f["point"], T[:3, 3], atol=1e-6) and np.allclose(f["xaxis"], T[:3, 0], atol=1e-6)
            assert np.allclose(np.cross(f["xaxis"], f["yaxis"]), T[:3, 2], atol=1e-5)  # z forward


def test_ros_pose_stamped_per_robot(exported):
    targets, cams = exported
    files = sorted(p.name for p in targets["ros"].iterdir())
    assert files == ["sr1.yaml", "sr2.yaml"]
    for name in files:
        doc = yaml.safe_load((targets["ros"] / name).read_text())
        assert doc["robot"] == name[:-5] and len(doc["viewpoints"]) == 2
        for vp in doc["viewpoints"]:
            msg = vp["camera_pose"]
            assert msg["header"]["frame_id"] == "world"
            o, p = msg["pose"]["orientation"], msg["pose"]["position"]
            T = cams[vp["op"], doc["robot"]]
            assert np.allclose(quat_to_matrix([o["w"], o["x"], o["y"], o["z"]]), T[:3, :3], atol=1e-5)
            assert np.allclose([p["x"], p["y"], p["z"]], T[:3, 3], atol=1e-6)
            assert set(vp["arm_joints"]) == {"joint1", "joint2", "joint3", "joint4"}


def test_rhino_layers_frusta_bases_and_the_elements_path(exported):
    import rhino3dm

    targets, cams = exported
    model = rhino3dm.File3dm.Read(str(targets["rhino"]))
    layers = {i: model.Layers[i].FullPath for i in range(len(model.Layers))}
    assert {"01_pick_T1", "02_place_T1", "02_place_T1::frusta", "02_place_T1::element path"} <= set(layers.values())
    apexes = {}
    for obj in model.Objects:
        path = layers[obj.Attributes.LayerIndex]
        if path.endswith("::frusta"):
            a = obj.Geometry.PointAtStart
            apexes.setdefault(path.split("::")[0], []).append([a.X, a.Y, a.Z])
    for (op, robot), T in cams.items():
        assert np.min(np.linalg.norm(np.array(apexes[op]) - T[:3, 3], axis=1)) < 1e-6  # a frustum from the camera
    assert sum(1 for o in model.Objects if layers[o.Attributes.LayerIndex].endswith("::frusta")) == 8 * len(cams)


def test_gltf_of_each_op_opens_with_the_scene_cameras_and_paths(exported):
    import trimesh

    targets, cams = exported
    scene = trimesh.load(targets["gltf"] / "02_place_T1.glb")
    names = set(scene.geometry)
    assert {"sr1_frustum", "sr2_frustum", "element_path", "floor_slab"} <= names, names
    assert "M1" not in names and any(n.startswith("element_") and n != "element_path" for n in names)
    frustum = scene.geometry["sr1_frustum"]
    T = cams["02_place_T1", "sr1"]
    assert np.min(np.linalg.norm(frustum.vertices - T[:3, 3], axis=1)) < 1e-5
    assert any(n.startswith("state") for n in names)  # the robot's boxes at sampled states


def test_bad_export_requests_are_one_line(small_run, tmp_path, cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["export", str(small_run.run_dir), "--format", "dxf", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "expected one of csv, json, ros, rhino, gltf" in res.output
    res = cli_runner.invoke(cli_app, ["export", str(tmp_path), "--format", "csv", "--out", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "no op folders" in res.output
    (tmp_path / "afile").write_text("")
    res = cli_runner.invoke(cli_app, ["export", str(small_run.run_dir), "--format", "ros", "--out",
                                      str(tmp_path / "afile")])
    assert res.exit_code == 2 and "writes a folder" in res.output
