"""Typed artifacts (src/viewsel/records/): round trips, and every format check at the boundary giving one clear line."""

import json

import numpy as np
import pytest

from synthetic import make_synthetic_op, make_synthetic_poses, run_stage
from viewsel.io.errors import ViewselError
from viewsel.records.docs import Assignment, OpInfo, ParetoSet, Selection
from viewsel.records.arrays import Candidates, Poses, Trajectory, VisibilityArrays, camera_entries
from viewsel.records.op import Op


@pytest.fixture
def op(tmp_path):
    op = make_synthetic_op(tmp_path, kind="place", K=6, n_object_points=20)
    make_synthetic_poses(op, n=30)
    return op


def _trajectory_arrays(op):
    tr = Trajectory.load(op / "trajectory.npz")
    return {k: v.copy() for k, v in tr.arrays().items()}


def test_trajectory_round_trip_is_byte_identical_and_derives_the_envelope(op, tmp_path):
    tr = Trajectory.load(op / "trajectory.npz")
    again = tmp_path / "again.npz"
    tr.save(again)
    assert again.read_bytes() == (op / "trajectory.npz").read_bytes()
    assert tr.K == 6 and tr.P == 20 and tr.holds_element
    assert tr.envelope.shape == (8 * tr.K * tr.L, 3)
    np.testing.assert_allclose(tr.envelope_centroid, tr.envelope.mean(axis=0))
    # Eq. 9's centroids: the element's pose applied to the mean of its local points
    i = 3
    np.testing.assert_allclose(tr.object_centroids[i], tr.object_points(i).mean(axis=0), atol=1e-12)
    centre, rotation, extent = tr.boxes(without_element=True)
    assert centre.shape == (tr.K, tr.L - 1, 3) and len(extent) == tr.L - 1


@pytest.mark.parametrize("key, change, words", [
    ("box_center", lambda a: a[:, :-1], "box_center has shape"),
    ("box_center", lambda a: np.where(a > 0, np.nan, a), "NaN"),
    ("base2world", lambda a: a * 2.0, "not a rigid transform"),
    ("box_rotation", lambda a: a * 1.5, "not a rotation"),
    ("object_index", lambda a: np.int64(99), "object_index is 99"),
    ("q", lambda a: a.astype(np.int64), "q has dtype int64, expected float"),
    ("box_extent", lambda a: -a, "negative"),
])
def test_a_bad_trajectory_array_is_one_line_naming_the_file_the_key_and_the_fix(op, key, change, words):
    arrays = _trajectory_arrays(op)
    arrays[key] = change(arrays[key])
    Trajectory(**arrays).save(op / "trajectory.npz")
    with pytest.raises(ViewselError) as e:
        Trajectory.load(op / "trajectory.npz")
    text = str(e.value)
    assert str(op / "trajectory.npz") in text and words in text and "re-run `viewsel plan" in text
    assert "\n" not in text


def test_poses_and_candidates_round_trip(op, tmp_path):
    from viewsel.config.load import load_config
    from synthetic import write_config

    poses = Poses.load(op / "poses.npz")
    poses.save(tmp_path / "p.npz")
    assert (tmp_path / "p.npz").read_bytes() == (op / "poses.npz").read_bytes()
    cfg = load_config(write_config(op.parent.parent, {"filter": {"c_single": 0.0, "c_single_target": 0.0}}))
    run_stage("filter", op, cfg)
    c = Op(op).candidates
    assert c.has_target and np.array_equal(c.distance, c.d_object)
    c.save(tmp_path / "c.npz")
    assert (tmp_path / "c.npz").read_bytes() == (op / "candidates.npz").read_bytes()
    cams = camera_entries(c, poses, [0, 1])
    assert [k for k in cams[0]] == ["candidate", "cam2world", "base", "arm", "d_envelope", "d_object"]
    assert cams[1]["base"] == poses.base[c.pose_index[1]].tolist()


def test_candidates_whose_masks_do_not_fit_op_json_are_refused(op, tmp_path):
    n = 5
    Candidates(pose_index=np.arange(n), cam2world=np.tile(np.eye(4), (n, 1, 1)),
               coverage_mask=np.zeros((n, 3), np.uint8), coverage=np.ones(n), d_envelope=np.ones(n),
               funnel_names=np.array(["sampled"]), funnel_counts=np.array([n])).save(op / "candidates.npz")
    with pytest.raises(ViewselError, match=r"coverage_mask has shape \(5, 3\), expected \(5, \d+\).*viewsel filter"):
        Op(op).candidates
    # a place op without its target arrays
    info = OpInfo.load(op / "op.json")
    width = -(-8 * int(info["K"]) * int(info["L"]) // 8)
    Candidates(pose_index=np.arange(n), cam2world=np.tile(np.eye(4), (n, 1, 1)),
               coverage_mask=np.zeros((n, width), np.uint8), coverage=np.ones(n), d_envelope=np.ones(n),
               funnel_names=np.array(["sampled"]), funnel_counts=np.array([n])).save(op / "candidates.npz")
    with pytest.raises(ViewselError, match="a place op needs target_mask"):
        Op(op).candidates


def test_json_artifacts_check_their_format(op):
    from viewsel.io.files import write_json

    write_json(op / "pareto.json", "pareto", {"solutions": 5})
    with pytest.raises(ViewselError, match=r"pareto.json: solutions: input should be a valid list \(found 5\); "
                                           r"re-run `viewsel optimize"):
        ParetoSet.load(op / "pareto.json")
    write_json(op / "pareto.json", "pareto", {"solutions": [{"candidates": [0, -1]}]})
    with pytest.raises(ViewselError, match=r"solutions\[0\]\.candidates\[1\]: input should be greater than or "
                                           r"equal to 0 \(found -1\)"):
        ParetoSet.load(op / "pareto.json")
    sol = {"candidates": [0, 1], "coverage": 0.5, "distance": 1.0}
    for bad, says in (({"coverage": "0.5"}, r"coverage: input should be a valid number \(found '0.5'\)"),
                      ({"distance": -1.0}, r"distance: input should be greater than or equal to 0"),
                      ({"candidates": [0, True]}, r"candidates\[1\]: input should be a valid integer")):
        write_json(op / "pareto.json", "pareto", {"solutions": [{**sol, **bad}]})
        with pytest.raises(ViewselError, match=says):
            ParetoSet.load(op / "pareto.json")
    (op / "pareto.json").write_text('{"schema_version": 1, "solutions": [{"candidates": [0], "coverage": NaN, '
                                    '"distance": 1.0}]}')
    with pytest.raises(ViewselError, match=r"coverage: input should be a finite number"):
        ParetoSet.load(op / "pareto.json")
    (op / "pareto.json").write_bytes(b"\x82\x00binary")
    with pytest.raises(ViewselError, match=r"pareto.json: not a JSON text file"):
        ParetoSet.load(op / "pareto.json")
    cam = {"cam2world": (2 * np.eye(4)).tolist(), "base": [0, 0, 0], "arm": [0, 0, 0, 0]}
    metrics = {"coverage": 0.5, "distance": 1.0}
    write_json(op / "selection.json", "selection", {"solution": 0, "cameras": [cam], "metrics": metrics,
                                                    "ranking": [0]})
    with pytest.raises(ViewselError, match=r"cameras\[0\]\.cam2world: not a rigid transform.*viewsel visibility"):
        Selection.load(op / "selection.json")
    write_json(op / "assignment.json", "assignment", {"solution": 0, "viewpoints": [], "assignments": [],
                                                      "total_cost": 0.0})
    with pytest.raises(ViewselError, match="missing key.*metrics"):
        Assignment.load(op / "assignment.json")
    write_json(op / "op.json", "op", {"kind": "drop", "target": "T1", "material": "M1", "K": 6, "L": 5})
    with pytest.raises(ViewselError, match="kind is 'drop'"):
        OpInfo.load(op / "op.json")


def test_op_names_the_stage_to_run_for_a_missing_file_and_checks_op_json_against_the_trajectory(op):
    handle = Op(op)
    with pytest.raises(ViewselError, match=r"candidates file not found; run `viewsel filter .*01_place_T1` first"):
        handle.candidates
    with pytest.raises(ViewselError, match=r"selection file not found; run `viewsel visibility"):
        handle.selection
    data = json.loads((op / "op.json").read_text())
    data["K"] = 99
    (op / "op.json").write_text(json.dumps(data))
    with pytest.raises(ViewselError, match="K = 6, L = 5 differ from op.json's 99"):
        Op(op).trajectory
    with pytest.raises(ViewselError, match="not an op folder"):
        Op(op.parent)
    with pytest.raises(ViewselError, match="op folder not found"):
        Op(op.parent / "07_pick_T9")
    assert handle.previous is None


def test_visibility_arrays_keep_nan_for_a_pick(tmp_path):
    arrays = VisibilityArrays(camera_candidates=np.arange(2), visible=np.zeros((2, 3, 0), bool),
                              solution_cameras=np.array([[0, 1]]), solution_avg_visibility=np.array([np.nan]),
                              solution_vis_per_state=np.full((1, 3), np.nan), ranking=np.array([0]),
                              epsilon=np.float64(0.1))
    arrays.save(tmp_path / "visibility.npz")
    back = VisibilityArrays.load(tmp_path / "visibility.npz")
    assert np.isnan(back.solution_avg_visibility).all() and back.visible.shape == (2, 3, 0)
