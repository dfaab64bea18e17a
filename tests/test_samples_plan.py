"""Every sample scene (the case study and the ten §6 scenarios) extracts and plans, each op ending where it should."""

import math
from pathlib import Path

import numpy as np
import pytest

from viewsel.run.folders import op_dirs
from viewsel.io.files import read_json, read_npz
from viewsel.geometry.transforms import invert_transform, rotation_angle
from synthetic import run_stage

pytestmark = pytest.mark.slow  # every scenario planned

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ["Sp-1", "Sp-2", "Sp-3", "Se-1", "Se-2", "P-1", "P-2", "P-3", "L-1", "L-2"]
POSITION_TOL = 5e-3
"""Metres: the plan stage's IK tolerance is 2 mm."""
ANGLE_TOL = math.radians(1.0)


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_plans_and_every_op_ends_at_its_grasp_or_target(name, tmp_path):
    from viewsel.config.load import load_config

    cfg = load_config(REPO / "src" / "viewsel" / "examples" / "scenarios" / f"{name}.yaml")
    run_stage("extract-bim", tmp_path, cfg)
    _check_every_op_ends_at_its_grasp_or_target(tmp_path, cfg, run_stage("plan", tmp_path, cfg))


def test_case_study_every_op_ends_at_its_grasp_or_target(case_study):
    _check_every_op_ends_at_its_grasp_or_target(case_study.run_dir, case_study.cfg, case_study.messages["plan"])


def _check_every_op_ends_at_its_grasp_or_target(run_dir: Path, cfg, message: str) -> None:
    from viewsel.bim.scene import load_scene
    from viewsel.robots import load_construction_robot

    scene = load_scene(run_dir)
    assert f"{2 * len(scene.targets)} ops for {len(scene.targets)} target(s)" in message
    model = load_construction_robot(cfg)
    tool = cfg.robots.construction.tool_frame
    dirs = op_dirs(run_dir)
    assert [d.name for d in dirs] == [f"{2 * i + k + 1:02d}_{kind}_{t.name}" for i, t in enumerate(scene.targets)
                                      for k, kind in enumerate(("pick", "place"))]
    used, last_q, tool2element = set(), None, None
    for d in dirs:
        op = read_json(d / "op.json", "op")
        tr = read_npz(d / "trajectory.npz", "trajectory")
        assert op["K"] == len(tr["q"]) > 1
        if last_q is not None:
            np.testing.assert_array_equal(tr["q"][0], last_q)
        last_q = tr["q"][-1]
        end_tool = model.frame_pose(tool, tr["q"][-1], tr["base2world"])[0]
        material = scene.by_name(op["material"])
        if op["kind"] == "pick":
            assert material.type == scene.by_name(op["target"]).type and material.name not in used
            used.add(material.name)
            # the gripper's contact face touches the material's near face, pushing along the picking direction
            contact = material.object2world[:3, 3] - material.offset * np.asarray(material.pick_direction)
            assert np.linalg.norm(end_tool[:3, 3] - contact) < POSITION_TOL
            assert np.dot(end_tool[:3, 2], material.pick_direction) > math.cos(ANGLE_TOL)
            np.testing.assert_allclose(tr["object2world"][-1], material.object2world, atol=1e-9)
            tool2element = invert_transform(end_tool) @ material.object2world
        else:
            target = scene.by_name(op["target"])
            final = tr["object2world"][-1]
            assert np.linalg.norm(final[:3, 3] - target.object2world[:3, 3]) < POSITION_TOL
            assert rotation_angle(final[:3, :3], target.object2world[:3, :3]) < ANGLE_TOL
            # the element stays where the gripper took it: FK of the last state puts it at the target too
            carried = end_tool @ tool2element
            assert np.linalg.norm(carried[:3, 3] - target.object2world[:3, 3]) < POSITION_TOL
            assert rotation_angle(carried[:3, :3], target.object2world[:3, :3]) < ANGLE_TOL
            assert tr["box_names"][int(tr["object_index"])] == material.name
