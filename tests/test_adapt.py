"""Adapting to intrusions on the case study (src/viewsel/adapt/, stages/adapt.py, `viewsel adapt`).

The re-selection reuses what the op computed (the candidates' coverage masks, the
mask cache) and removes only what an intrusion hides. These tests hold it to a
full re-run: with nothing intruding it gives back the plan, and with an
intrusion known from the start it gives what filter, optimize, visibility and
allocate give when they run again on the site with the intrusion in it
(``adapt.plan_ahead``): the same candidates, masks, front, choice and goals. The
stage and `viewsel adapt --follow` fed the same lines answer alike.
"""

import json
import shutil

import numpy as np
import pytest

from synthetic import run_stage
from viewsel.adapt import intrusions
from viewsel.adapt.cache import CACHE
from viewsel.adapt.reselect import Fleet, Reselector, fleet_after_allocate
from viewsel.config.load import load_config
from viewsel.navigation.fleet import current_robots
from viewsel.records.op import Op

from conftest import REPO

OP = "02_place_T1"
EXAMPLES = REPO / "src" / "viewsel" / "examples" / "adapt"
TIMING = ("decision_ms", "timings_ms", "schema_version")
"""What may differ between two answers to the same lines: how long they took (and a file's schema version)."""


def _specs(name: str) -> list[dict]:
    """The intrusions of the shipped scenario D-1 or D-2, as JSON data."""
    return [i.model_dump(mode="json", exclude_none=True) for i in load_config(EXAMPLES / f"{name}.yaml").adapt.intrusions]


def _untimed(doc):
    if isinstance(doc, dict):
        return {k: _untimed(v) for k, v in doc.items() if k not in TIMING}
    if isinstance(doc, list):
        return [_untimed(v) for v in doc]
    return doc


@pytest.fixture(scope="module")
def run(case_study, tmp_path_factory):
    """A copy of the shared case-study run (the tests write adapt/ and re-run stages in it)."""
    dst = tmp_path_factory.mktemp("adapt") / "run"
    shutil.copytree(case_study.run_dir, dst)
    return dst


@pytest.fixture(scope="module")
def reselector(run, case_study):
    return Reselector(run / "ops" / OP, case_study.cfg)


def _before_the_op(op_dir, cfg) -> Fleet:
    """The robots where the previous op left them, holding nothing: where the op's own allocate starts."""
    robots, _ = current_robots(Op(op_dir), cfg)
    return Fleet(robots, [None] * len(robots))


def test_with_nothing_intruding_the_reselection_from_the_start_is_the_plan(run, case_study, reselector):
    op = Op(run / "ops" / OP)
    answer, _ = reselector.decide([], 0, _before_the_op(op.dir, case_study.cfg))
    assert [s["candidates"] for s in answer["front"]["solutions"]] == op.pareto.combos
    assert np.allclose([s["coverage"] for s in answer["front"]["solutions"]],
                       [s["coverage"] for s in op.pareto["solutions"]], rtol=0, atol=1e-12)
    assert np.allclose([s["avg_visibility"] for s in answer["front"]["solutions"]],
                       op.visibility.solution_avg_visibility, rtol=0, atol=1e-12)
    assert answer["selected"]["cameras"] == sorted(c["candidate"] for c in op.selection.cameras)
    goals = {a["robot"]: a["goal"] for a in op.assignment.assignments}
    assert {m["robot"]: m["to"] for m in answer["moves"]} == goals
    assert answer["moved"] and answer["active"] == []


def test_the_mask_cache_holds_the_visibility_stage_masks_and_is_cast_once(run, case_study, reselector):
    op = Op(run / "ops" / OP)
    vis = op.visibility
    assert np.array_equal(reselector.visible[vis.camera_candidates], vis.visible)
    again = Reselector(run / "ops" / OP, case_study.cfg)
    assert again.cache.built_s is None and np.array_equal(again.visible, reselector.visible)
    assert (run / "ops" / OP / CACHE).stat().st_size < 0.5e6  # bit-packed: M x K x P / 8 bytes and a header


def _cloud(tmp_path) -> dict:
    """A scissor lift as a depth sensor saw it: points on a 0.8 x 0.8 x 1.6 m box west of the robot."""
    g = np.arange(-0.4, 0.41, 0.1)
    pts = [[-2.2 + x, -0.2 + y, z] for x in g for y in g for z in np.arange(0.0, 1.61, 0.2)
           if abs(x) > 0.35 or abs(y) > 0.35 or z > 1.55]
    np.save(tmp_path / "lift.npy", np.array(pts))
    return {"kind": "points", "id": "lift", "file": str(tmp_path / "lift.npy"), "radius": 0.06, "states": [20, 121]}


@pytest.mark.parametrize("kind", ["person", "box", "points"])
def test_the_reselection_equals_a_full_rerun_on_the_site_with_the_intrusion(kind, run, case_study, reselector,
                                                                            tmp_path):
    spec = {"person": _specs("D-1")[0], "box": _specs("D-2")[0], "points": _cloud(tmp_path)}[kind]
    # the full run: a copy of the run, filter .. allocate again, the intrusion standing in the site (plan ahead)
    full = tmp_path / "full"
    shutil.copytree(run, full, ignore=shutil.ignore_patterns(CACHE, "adapt"))
    data = case_study.cfg.model_dump(mode="json")
    data["adapt"] = {"plan_ahead": True, "intrusions": [{**spec, "op": OP}]}
    from viewsel.config.load import config_from_dict

    cfg = config_from_dict(data, base_dir=case_study.cfg.base_dir)
    op_dir = full / "ops" / OP
    for name in ("filter", "optimize", "visibility", "allocate"):
        run_stage(name, op_dir, cfg)
    fresh = Op(op_dir)
    # the re-selection: the op as planned without it, the intrusion known at state 0
    intrusion = intrusions.parse_intrusion(spec, "test")
    answer, _ = reselector.decide([intrusion], 0, _before_the_op(run / "ops" / OP, case_study.cfg), react=False)
    old = reselector.cand.pose_index
    kept = reselector.last_front.kept
    assert old[kept].tolist() == fresh.candidates.pose_index.tolist()                   # the same candidates
    as_pose = lambda combos: [sorted(int(old[c]) for c in s) for s in combos]           # noqa: E731
    fresh_pose = [sorted(int(fresh.candidates.pose_index[c]) for c in s) for s in fresh.pareto.combos]
    assert as_pose(s["candidates"] for s in answer["front"]["solutions"]) == fresh_pose  # the same front
    assert np.allclose([s["coverage"] for s in answer["front"]["solutions"]],
                       [s["coverage"] for s in fresh.pareto["solutions"]], rtol=0, atol=1e-12)
    cams = np.searchsorted(old, fresh.candidates.pose_index[fresh.visibility.camera_candidates])
    masks = reselector.visibility([intrusion], cams, np.arange(reselector.K))
    assert np.array_equal(masks, fresh.visibility.visible)                              # the same masks
    assert np.allclose([s["avg_visibility"] for s in answer["front"]["solutions"]],
                       fresh.visibility.solution_avg_visibility, rtol=0, atol=1e-12)
    chosen = sorted(int(fresh.candidates.pose_index[c["candidate"]]) for c in fresh.selection.cameras)
    assert as_pose([answer["selected"]["cameras"]])[0] == chosen                        # the same choice
    goals = {a["robot"]: a["goal"] for a in fresh.assignment.assignments}
    assert {m["robot"]: m["to"] for m in answer["moves"]} == goals                      # the same goals
    # and the intrusion changed something: the plan without it chose otherwise, or saw more
    plain = Op(run / "ops" / OP)
    assert (chosen != sorted(int(old[c["candidate"]]) for c in plain.selection.cameras)
            or fresh.selection["metrics"]["avg_visibility"] < plain.selection["metrics"]["avg_visibility"] - 0.01
            or len(kept) < reselector.M)


@pytest.mark.parametrize("scenario", ["D-1", "D-2"])
def test_the_stage_and_follow_fed_the_same_lines_answer_alike(scenario, run, case_study, cli_runner, cli_app):
    op_dir = run / "ops" / OP
    data = case_study.cfg.model_dump(mode="json")
    data["adapt"] = load_config(EXAMPLES / f"{scenario}.yaml").adapt.model_dump(mode="json")
    from viewsel.config.load import config_from_dict

    cfg = config_from_dict(data, base_dir=case_study.cfg.base_dir)
    message = run_stage("adapt", op_dir, cfg)
    assert "moved 1 time(s)" in message, message
    staged = {p.name: json.loads(p.read_text()) for p in sorted((op_dir / "adapt").glob("*.json"))}
    summary = staged["adapt.json"]
    decision = staged["001.json"]
    # the scenario's goal: the adapted choice sees more of the element than the held one, with the intrusion
    assert decision["moved"] and decision["after"]["avg_visibility"] >= decision["before"]["avg_visibility"] + 0.1
    assert summary["adapted"]["avg_visibility"] > summary["kept"]["avg_visibility"] + 0.05
    lines = "\n".join(json.dumps(s) for s in _specs(scenario)) + "\n"
    res = cli_runner.invoke(cli_app, ["adapt", str(op_dir), "--follow"], input=lines)
    assert res.exit_code == 0, res.output
    out = [json.loads(line) for line in res.stdout.splitlines() if line.strip()]
    assert [o["ok"] for o in out] == [True] * len(_specs(scenario))
    assert _untimed([{k: v for k, v in o.items() if k != "ok"} for o in out]) == _untimed([decision])
    followed = {p.name: json.loads(p.read_text()) for p in sorted((op_dir / "adapt").glob("*.json"))}
    assert _untimed(followed) == _untimed(staged)


def test_follow_answers_every_line_goes_on_after_a_bad_one_and_lets_an_intrusion_leave(run, cli_runner, cli_app):
    op_dir = run / "ops" / OP
    worker = _specs("D-1")[0]
    lines = [json.dumps(worker), "not json", json.dumps({"kind": "box", "id": "b", "size": [1, 1, 1]}),
             json.dumps({"leave": "nobody", "at": 50}), json.dumps({"leave": "worker", "at": 60}),
             json.dumps({**worker, "id": "late", "at": 10}), "# a comment", ""]
    res = cli_runner.invoke(cli_app, ["adapt", str(op_dir), "--follow"], input="\n".join(lines) + "\n")
    assert res.exit_code == 0, res.output
    out = [json.loads(line) for line in res.stdout.splitlines() if line.strip()]
    assert [o["ok"] for o in out] == [True, False, False, False, True, False]
    assert "stdin line 2: not a JSON object" in out[1]["error"]
    assert "stdin line 3" in out[2]["error"] and "center" in out[2]["error"]
    assert "no active intrusion is called 'nobody'" in out[3]["error"]
    assert out[4]["event"] == {"leave": "worker", "at": 60} and out[4]["active"] == []
    assert "before the last event's state 60" in out[5]["error"]
    summary = json.loads((op_dir / "adapt" / "adapt.json").read_text())
    assert [d["state"] for d in summary["decisions"]] == [30, 60]
    assert summary["intrusions"][0]["states"] == [30, 59]  # its window cut where it left


def test_adapt_with_a_file_and_the_errors_it_names(run, cli_runner, cli_app, tmp_path):
    op_dir = run / "ops" / OP
    path = tmp_path / "pallet.yaml"
    path.write_text(json.dumps({"intrusions": _specs("D-2")}))  # JSON is YAML
    res = cli_runner.invoke(cli_app, ["--json", "adapt", str(op_dir), "--intrusions", str(path)])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["ok"] and doc["summary"]["decisions"][0]["moved"] and len(doc["summary"]["schedule"]) == 2
    bad = tmp_path / "bad.yaml"
    for text, needle in [("- {kind: person, id: w}", "path"), ("- {kind: ghost, id: w}", "`kind` is 'ghost'"),
                         ("- {kind: box, id: b, center: [0, 0, 0], size: [1, 1, 1], op: 04_place_T2}",
                          "names op 04_place_T2"),
                         ("- {kind: box, id: b, center: [0, 0, 0], size: [1, 1, 1], at: 500}", "after the op's last")]:
        bad.write_text(text)
        res = cli_runner.invoke(cli_app, ["adapt", str(op_dir), "--intrusions", str(bad)])
        assert res.exit_code == 2 and needle in res.output and "Traceback" not in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1, res.output
    res = cli_runner.invoke(cli_app, ["adapt", str(op_dir), "--follow", "--intrusions", str(path)])
    assert res.exit_code == 2 and "--follow reads standard input" in res.output
    res = cli_runner.invoke(cli_app, ["adapt", str(op_dir), "--intrusions", str(tmp_path / "none.yaml")])
    assert res.exit_code == 2 and "none.yaml" in res.output


def test_planning_ahead_splits_the_schedule_at_most_max_moves_times(run, case_study):
    op_dir = run / "ops" / OP
    data = case_study.cfg.model_dump(mode="json")
    from viewsel.config.load import config_from_dict

    for moves in (0, 1):
        data["adapt"] = {"plan_ahead": True, "max_moves": moves, "intrusions": [{**_specs("D-2")[0], "op": OP}]}
        cfg = config_from_dict(data, base_dir=case_study.cfg.base_dir)
        run_stage("adapt", op_dir, cfg)
        summary = json.loads((op_dir / "adapt" / "adapt.json").read_text())
        assert len(summary["schedule"]) <= moves + 1
        assert all(d["event"].get("planned") for d in summary["decisions"])
        assert summary["schedule"][0]["first"] == 0 and summary["schedule"][-1]["last"] == reselector_K(op_dir)


def reselector_K(op_dir) -> int:
    return Op(op_dir).trajectory.K - 1


def test_an_op_no_intrusion_enters_keeps_its_plan(run, case_study):
    op_dir = run / "ops" / "04_place_T2"
    data = case_study.cfg.model_dump(mode="json")
    data["adapt"] = {"intrusions": [{**_specs("D-1")[0], "op": OP}]}
    from viewsel.config.load import config_from_dict

    message = run_stage("adapt", op_dir, config_from_dict(data, base_dir=case_study.cfg.base_dir))
    assert "no intrusion enters this op" in message
    summary = json.loads((op_dir / "adapt" / "adapt.json").read_text())
    fleet = fleet_after_allocate(Op(op_dir), case_study.cfg)
    assert summary["decisions"] == [] and summary["schedule"][0]["cameras"] == fleet.cameras
    assert not (op_dir / CACHE).exists()


def test_the_viewer_shows_the_intrusion_while_it_is_there_and_the_cameras_that_hold(run, case_study):
    import socket

    import viser

    from viewsel.config.load import config_from_dict
    from viewsel.tools import viewer

    op_dir = run / "ops" / OP
    data = case_study.cfg.model_dump(mode="json")
    data["adapt"] = load_config(EXAMPLES / "D-1.yaml").adapt.model_dump(mode="json")
    run_stage("adapt", op_dir, config_from_dict(data, base_dir=case_study.cfg.base_dir))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        v = viewer.build(server, run, case_study.cfg, op=OP)
        h = v._handles[OP]
        worker = intrusions.parse_intrusion(_specs("D-1")[0], "test")
        t = Op(op_dir).trajectory.t
        v.show_state(10)
        assert not h["intrusion:worker"].visible and h["camera0"].visible and not h["adapted1_0"].visible
        v.show_state(55)
        assert h["intrusion:worker"].visible and not h["camera0"].visible and h["adapted1_0"].visible
        assert np.allclose(h["intrusion:worker"].position[:2], worker.foot(55, t), atol=1e-6)
        v.show_state(100)  # gone again; the adapted set still holds
        assert not h["intrusion:worker"].visible and h["adapted1_1"].visible
    finally:
        server.stop()


def _scenario_cfg(case_study, name: str):
    from viewsel.config.load import config_from_dict

    data = case_study.cfg.model_dump(mode="json")
    data["adapt"] = load_config(EXAMPLES / f"{name}.yaml").adapt.model_dump(mode="json")
    return config_from_dict(data, base_dir=case_study.cfg.base_dir)


def test_run_all_schedules_adapt_after_allocate_and_skips_it_when_fresh(run, case_study):
    from viewsel.run.folders import op_dirs
    from viewsel.run.registry import STAGES
    from viewsel.run.runner import Runner, run_stages

    cfg = _scenario_cfg(case_study, "D-1")
    names = [s.name for s in STAGES if s.name != "simulate"]
    (run / "ops" / OP / "adapt.manifest.json").unlink(missing_ok=True)  # whatever the tests before left there
    runner = run_stages(cfg, run, names, runner=Runner(cfg))
    assert f"{OP}: adapt" in runner.ran and all(f"{o.name}: adapt" in runner.ran + runner.skipped
                                                for o in op_dirs(run))
    assert not any(label.endswith(("filter", "visibility", "allocate")) for label in runner.ran)  # plan unchanged
    again = run_stages(cfg, run, names, runner=Runner(cfg))
    assert again.ran == [] and f"{OP}: adapt" in again.skipped


def test_simulate_draws_the_intrusion_and_the_render_confirms_the_adaptation(run, case_study):
    cfg = _scenario_cfg(case_study, "D-1")
    op_dir = run / "ops" / OP
    run_stage("adapt", op_dir, cfg)
    small = cfg.model_copy(update={"simulate": cfg.simulate.model_copy(update={"max_frames": 8, "scale": 0.25})})
    message = run_stage("simulate", op_dir, small)
    sim = json.loads((op_dir / "sim" / "simulation.json").read_text())
    ad = sim["adaptation"]
    assert ad["moves_at"] == [30] and ad["states"] and min(ad["states"]) >= 30, message
    assert ad["new"]["rendered_avg"] > ad["old"]["rendered_avg"] + 0.05
    assert abs(ad["new"]["rendered_avg"] - ad["new"]["estimate_avg"]) <= 0.08
    frames = sorted(p.name for p in (op_dir / "sim" / "frames").glob("adapted_cam*.png"))
    assert len(frames) == 2 * len(ad["states"])
    # before the worker comes, the plan's camera 1 sees as without it; while it walks, less
    plain = json.loads((op_dir / "adapt" / "adapt.json").read_text())
    assert plain["kept"]["avg_visibility"] < plain["planned"]["avg_visibility"]


def test_a_worker_beside_a_robot_makes_it_leave_and_does_not_wall_it_in(run, case_study, reselector):
    fleet = fleet_after_allocate(Op(run / "ops" / OP), case_study.cfg)
    robot = fleet.robots[0]
    beside = [robot.x + 0.4, robot.y]   # 0.4 m off: the worker's capsule (0.25) meets the robot's cylinder (0.45)
    worker = intrusions.parse_intrusion({"kind": "person", "id": "w", "path": [beside], "states": [20, 121]}, "test")
    answer, after = reselector.decide([worker], 20, fleet)
    assert answer["moved"] and answer["reason"].startswith("an intrusion stands where a robot does"), answer["reason"]
    move = next(m for m in answer["moves"] if m["robot"] == robot.id)
    assert move["moves"] and move["path_length"] > 0.3
    path = np.asarray(move["path"])
    assert np.linalg.norm(path[1:] - np.asarray(beside), axis=1).min() > 0.25  # it drives away, not through them


def test_with_nsga2_the_reselection_from_the_start_equals_optimize_on_the_site_with_the_pallet(run, case_study,
                                                                                              tmp_path):
    """NSGA-II too: the re-selection draws optimize's own seed, so on the same site it finds optimize's front."""
    from viewsel.config.load import config_from_dict

    spec = _specs("D-2")[0]
    full = tmp_path / "full"
    shutil.copytree(run, full, ignore=shutil.ignore_patterns(CACHE, "adapt"))
    data = case_study.cfg.model_dump(mode="json")
    data["optimize"] = {**data["optimize"], "method": "nsga2", "population": 60, "generations": 20}
    plain = config_from_dict(data, base_dir=case_study.cfg.base_dir)
    data["adapt"] = {"plan_ahead": True, "intrusions": [{**spec, "op": OP}]}
    ahead = config_from_dict(data, base_dir=case_study.cfg.base_dir)
    op_dir = full / "ops" / OP
    for name in ("filter", "optimize"):
        run_stage(name, op_dir, ahead)
    fresh = Op(op_dir)
    r = Reselector(run / "ops" / OP, plain)
    answer, _ = r.decide([intrusions.parse_intrusion(spec, "test")], 0, _before_the_op(run / "ops" / OP, plain),
                         react=False)
    assert answer["front"]["method"] == fresh.pareto["method"] == "nsga2"
    old = r.cand.pose_index
    got = [sorted(int(old[c]) for c in s["candidates"]) for s in answer["front"]["solutions"]]
    want = [sorted(int(fresh.candidates.pose_index[c]) for c in s) for s in fresh.pareto.combos]
    assert got == want
