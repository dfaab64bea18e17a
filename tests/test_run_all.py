"""Tests for `run-all` and the summary: stage order, skipping fresh stages, --force, errors, Table 3."""

import types
from pathlib import Path

import numpy as np
import pytest
import yaml

from viewsel.stages import allocate, summarize
from viewsel.navigation import fleet
from viewsel.run import folders
from viewsel.run import runner as runner_module
from viewsel.navigation import grid2d
from viewsel.run.folders import op_dirs
from viewsel.io.files import read_json, write_json, write_npz
from viewsel.run.provenance import Outcome
from viewsel.io.errors import ViewselError
from synthetic import make_small_config
from viewsel.geometry.ogm import empty_grid, save_grid

OPS = ("01_pick_T1", "02_place_T1", "03_pick_T2", "04_place_T2")


def _config(tmp_path, extra=None) -> Path:
    data = {"bim": "scene.yaml", "seed": 3, "allocate": {"picture": False}, "simulate": {"enabled": False},
            "summarize": {"pictures": False},  # drawn only where a test looks at the report (PICTURES)
            "robots": {"supervising": {"fleet": [{"id": "sr1", "start": [-2.0, -2.0]},
                                                 {"id": "sr2", "start": [-2.0, 2.0]}]}}}
    data.update(extra or {})
    (tmp_path / "scene.yaml").write_text("objects: []\n")
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


PICTURES = {"summarize": {"pictures": True}}


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


class FakeStages:
    """Stand-ins for the stages before allocate: each writes a tiny output and returns its Outcome (the runner
    writes the manifest); allocate is real.

    ``calls`` records (stage, folder name) in call order; ``fail`` = (op name, stage) raises there.
    """

    def __init__(self, fail=None):
        self.calls: list[tuple[str, str]] = []
        self.fail = fail

    def _op_stage(self, stage, inp, outp, write):
        def run(op_dir, cfg, console=None):
            op_dir = Path(op_dir)
            self.calls.append((stage, op_dir.name))
            getattr(cfg, stage.replace("-", "_")).model_dump()  # a stage reads its section (recorded whole)
            if self.fail == (op_dir.name, stage):
                raise ViewselError(f"{op_dir / inp}: nothing passes the filter (funnel 800 -> 0)")
            write(op_dir, cfg)
            return Outcome(f"{stage} done", inputs=[op_dir / inp], outputs=[op_dir / outp])
        return run

    def module(self, stage):
        name = stage.module
        if name == "allocate":
            return allocate
        if name == "summarize":
            return summarize
        if name == "extract_bim":
            return types.SimpleNamespace(run=self._extract)
        if name == "plan":
            return types.SimpleNamespace(run=self._plan)
        spec = {
            "sample_poses": ("sample-poses", "trajectory.npz", "poses.json",
                             lambda d, c: self._touch(d / "poses.json")),
            "filter": ("filter", "poses.json", "candidates.json",
                             lambda d, c: self._touch(d / "candidates.json")),
            "optimize": ("optimize", "candidates.json", "pareto.json",
                         lambda d, c: write_json(d / "pareto.json", "pareto", {"solutions": []})),
            "visibility": ("visibility", "pareto.json", "selection.json", self._selection),
            "simulate": ("simulate", "assignment.json", "sim/simulation.json",
                         lambda d, c: write_json(_mkdir(d / "sim") / "simulation.json", "simulation",
                                                  {"states": [], "cameras": []})),
        }[name]
        return types.SimpleNamespace(run=self._op_stage(*spec))

    @staticmethod
    def _touch(path):
        path.write_text("x\n")

    def _extract(self, run_dir, cfg, console=None):
        bim = cfg.bim_path
        self.calls.append(("extract-bim", ""))
        bim_dir = Path(run_dir) / "bim"
        write_json(bim_dir / "scene.json", "scene", {"objects": [], "floor_polygons": [
            {"exterior": [[-4, -4], [4, -4], [4, 4], [-4, 4]], "holes": []}]})
        return Outcome("extracted", inputs=[bim], outputs=[bim_dir / "scene.json"])

    def _plan(self, run_dir, cfg, console=None):
        self.calls.append(("plan", ""))
        cfg.plan.model_dump()
        run_dir = Path(run_dir)
        g = empty_grid(np.array([-5.0, -5.0, -0.1]), np.array([5.0, 5.0, 1.0]), 0.1)
        for name in OPS:
            op = run_dir / "ops" / name
            kind, target = name.split("_")[1:]
            write_json(op / "op.json", "op", {"kind": kind, "target": target, "material": "M" + target[1:],
                                              "order": int(target[1:]), "K": 2, "L": 1})
            save_grid(op / "env_ogm.npz", g)
            # the construction robot: one box standing at the origin, still for two states
            write_npz(op / "trajectory.npz", "trajectory", joint_names=np.array(["a1"]), q=np.zeros((2, 1)),
                      t=np.array([0.0, 1.0]), base2world=np.eye(4), box_names=np.array(["base"]),
                      box_center=np.tile([0.0, 0.0, 0.5], (2, 1, 1)), box_rotation=np.tile(np.eye(3), (2, 1, 1, 1)),
                      box_extent=np.array([[0.6, 0.6, 1.0]]), object_index=np.int64(-1),
                      object2world=np.tile(np.eye(4), (2, 1, 1)), object_points_local=np.zeros((0, 3)))
        return Outcome("planned", inputs=[run_dir / "bim" / "scene.json"],
                       outputs=[run_dir / "ops" / n / "op.json" for n in OPS])

    def _selection(self, op_dir, cfg, console=None):
        i = OPS.index(op_dir.name)
        place = "place" in op_dir.name
        cams = []
        for n, (x, y) in enumerate([(1.0 + 0.5 * i, -1.5), (1.0, 1.5 + 0.2 * i)]):
            cam = {"cam2world": np.eye(4).tolist(), "base": [x, y, 0.1 * n], "arm": [0, 0, 0, 0], "candidate": n,
                   "d_envelope": 2.0 + n + 0.1 * i}
            if place:
                cam["d_object"] = 3.0 + n
            cams.append(cam)
        metrics = {"coverage": 0.99 + 0.001 * i, "distance": 2.5}
        if place:
            metrics.update(avg_visibility=0.7 + 0.01 * i, visibility_per_state=[0.7], target_coverage=0.9)
        write_json(op_dir / "selection.json", "selection", {"cameras": cams, "metrics": metrics, "solution": 0,
                                                             "ranking": [0]})


@pytest.fixture
def fake(monkeypatch):
    stages = FakeStages()
    monkeypatch.setattr(runner_module, "stage_module", stages.module)
    return stages


@pytest.mark.slow
def test_run_all_runs_every_stage_in_order_and_writes_the_summary(tmp_path, fake, cli_runner, cli_app):
    cfg = _config(tmp_path, PICTURES)
    run_dir = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 0, res.output
    order = ["sample-poses", "filter", "optimize", "visibility"]
    assert fake.calls == [("extract-bim", ""), ("plan", "")] + [(s, op) for op in OPS for s in order]
    for op in OPS:
        assert (run_dir / "ops" / op / "assignment.json").exists()
        assert (run_dir / "ops" / op / "allocate.manifest.json").exists()
    data = read_json(run_dir / "summary.json", "summary")
    assert [r["op"] for r in data["ops"]] == list(OPS)
    place = data["ops"][1]
    assert place["kind"] == "place" and place["avg_visibility"] == pytest.approx(0.71)
    assert place["d_object"] == [3.0, 4.0] and place["d_envelope"] == pytest.approx([2.1, 3.1])
    assert {c["robot"] for c in place["cameras"]} == {"sr1", "sr2"}
    measured = read_json(run_dir / "ops" / OPS[1] / "filter.manifest.json", "manifest")["wall_s"]
    assert place["stage_wall_s"]["filter"] == measured > 0  # the runner's measure, from the manifest
    assert data["ops"][0]["avg_visibility"] is None and data["ops"][0]["d_object"] is None
    md = (run_dir / "summary.md").read_text()
    assert "| T1 | 0.990 | 2.00 | 3.00 | 0.991 | 2.10 | 3.10 | 3.00 | 4.00 | 0.71 |" in md
    assert "Place d(G(s),v2)" in md and "d(obj,v1)" in md
    assert "Table 3" in res.output and "AvgVis" in res.output
    assert (run_dir / "report" / "02_place_T1_plan.png").exists()
    # these stand-in places hold no element: no distance spread, no section for it, no distances picture
    assert place["distance_variance"] is None and place["cameras"][0]["d_object_std"] is None
    assert "Distance spread" not in md and not (run_dir / "report" / "02_place_T1_distances.png").exists()
    for e in read_json(run_dir / "ops" / "01_pick_T1" / "assignment.json", "assignment")["assignments"]:
        pts = np.asarray(e["path"])
        assert not ((np.abs(pts[:, 0]) < 0.3) & (np.abs(pts[:, 1]) < 0.3)).any()  # around the robot's box


@pytest.mark.slow
def test_run_all_runs_simulate_after_allocate_when_enabled(tmp_path, fake, cli_runner, cli_app):
    cfg = _config(tmp_path, {"simulate": {"enabled": True}})
    run_dir = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 0, res.output
    order = ["sample-poses", "filter", "optimize", "visibility", "simulate"]
    assert fake.calls == [("extract-bim", ""), ("plan", "")] + [(s, op) for op in OPS for s in order]
    for op in OPS:
        assert (run_dir / "ops" / op / "sim" / "simulation.json").exists()
    # a second run finds simulate fresh too
    fake.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    assert fake.calls == []


@pytest.mark.slow
def test_run_all_skips_fresh_stages_and_force_reruns(tmp_path, fake, cli_runner, cli_app):
    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    n_first = len(fake.calls)
    before = (run_dir / "ops" / OPS[2] / "assignment.json").read_bytes()
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 0 and len(fake.calls) == n_first  # nothing ran again
    assert "ran 0 stage(s), 22 up to date" in res.output

    # a changed filter section makes filter and everything after it stale, not extract-bim or plan
    cfg2 = _config(tmp_path, {"filter": {"c_single": 0.4}})
    fake.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg2), "--out", str(run_dir)]).exit_code == 0
    stages = {s for s, _ in fake.calls}
    assert stages == {"filter"}  # its outputs are byte-identical, so optimize and later stay fresh
    assert (run_dir / "ops" / OPS[2] / "assignment.json").read_bytes() == before

    fake.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg2), "--out", str(run_dir), "--force"]).exit_code == 0
    assert len(fake.calls) == n_first


@pytest.mark.slow
def test_stage_error_exits_2_names_the_op_and_keeps_finished_ops(tmp_path, monkeypatch, cli_runner, cli_app):
    stages = FakeStages(fail=("02_place_T1", "filter"))
    monkeypatch.setattr(runner_module, "stage_module", stages.module)
    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 2
    assert "error: 02_place_T1: filter: " in res.output and "nothing passes the filter" in res.output
    assert "Traceback" not in res.output
    assert (run_dir / "ops" / "01_pick_T1" / "assignment.json").exists()
    assert (run_dir / "ops" / "02_place_T1" / "poses.json").exists()
    assert not (run_dir / "ops" / "02_place_T1" / "candidates.json").exists()
    assert not (run_dir / "ops" / "03_pick_T2" / "poses.json").exists()
    assert not (run_dir / "summary.json").exists() and not (run_dir / "summary.md").exists()
    assert not [p for p in run_dir.rglob("*") if ".tmp" in p.name or ".staging." in p.name]

    # fixing the problem and re-running resumes: op 1 is not run again
    stages.fail = None
    stages.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    assert ("sample-poses", "01_pick_T1") not in stages.calls and ("filter", "02_place_T1") in stages.calls


@pytest.mark.slow
def test_ctrl_c_mid_stage_exits_130_and_leaves_every_file_whole(tmp_path, monkeypatch, cli_runner, cli_app):
    from viewsel.io.staged import StagedOutputs

    stages = FakeStages()
    monkeypatch.setattr(runner_module, "stage_module", stages.module)
    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}

    def interrupted_filter(op_dir, cfg, console=None):
        with StagedOutputs(Path(op_dir)) as st:
            (st / "candidates.json").write_text("half of the new candidates")
            raise KeyboardInterrupt  # Ctrl-C while the stage is writing

    def module(stage):
        return types.SimpleNamespace(run=interrupted_filter) if stage.name == "filter" else stages.module(stage)

    monkeypatch.setattr(runner_module, "stage_module", module)
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir), "--force"])
    assert res.exit_code == 130 and "interrupted" in res.output and "Traceback" not in res.output
    after = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    assert not [p for p in after if ".tmp" in p.name or ".staging." in str(p)]
    assert set(after) == set(before)  # nothing lost, nothing new
    candidates = run_dir / "ops" / "01_pick_T1" / "candidates.json"
    assert after[candidates] == before[candidates]  # the interrupted stage's old output stands
    assert not [p for p, data in after.items() if b"half of the new" in data]


def test_run_level_error_names_the_stage(tmp_path, monkeypatch, cli_runner, cli_app):
    stages = FakeStages()

    def broken_plan(run_dir, cfg, console=None):
        raise ViewselError("T2: no material of type 'wall_b' left to pick; add one to the Materials layer")

    def module(stage):
        return types.SimpleNamespace(run=broken_plan) if stage.name == "plan" else stages.module(stage)

    monkeypatch.setattr(runner_module, "stage_module", module)
    res = cli_runner.invoke(cli_app, ["run-all", str(_config(tmp_path)), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "error: plan: T2: no material" in res.output


def test_default_run_dir_is_runs_config_stem(tmp_path):
    from viewsel.config.load import load_config

    cfg = load_config(_config(tmp_path))
    assert folders.default_run_dir(cfg) == Path("runs") / "cfg"


@pytest.mark.slow
def test_summary_of_a_fallback_row_uses_the_assigned_cameras(tmp_path, fake, cli_runner, cli_app):
    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    op = run_dir / "ops" / "02_place_T1"
    asg = read_json(op / "assignment.json", "assignment")
    cam = {"cam2world": np.eye(4).tolist(), "arm": [0, 0, 0, 0]}
    asg.update(fallback_from=0, solution=4, metrics={"coverage": 0.98, "distance": 3.0, "avg_visibility": 0.64},
               viewpoints=[{**cam, "base": [0.5, 0.5, 0.0], "candidate": 7, "d_envelope": 2.5, "d_object": 2.7},
                           {**cam, "base": [1.5, 0.5, 0.0], "candidate": 8, "d_envelope": 2.6, "d_object": 2.8}])
    write_json(op / "assignment.json", "assignment", asg)
    row = summarize.op_row(op)
    # assignment.json is the one record of the final cameras: selection.json's choice does not enter the row
    assert row["coverage"] == 0.98 and row["d_object"] == [2.7, 2.8] and row["avg_visibility"] == 0.64
    assert row["fallback_from"] == 0 and row["solution"] == 4
    text = summarize.markdown(summarize.build_summary(run_dir))
    assert "fell back from solution 0 to 4" in text


# --------------------------------------------------------------------------- end to end, real stages

def _check_paths_collision_free(run_dir: Path) -> None:
    """Every segment of every robot's path lies in free cells of the op's inflated 2D grid, rebuilt here."""
    from test_allocate import _segment_cells_free

    from viewsel.io.files import read_npz
    from viewsel.bim.scene import load_scene
    from viewsel.config.load import load_config
    from viewsel.geometry.ogm import load_grid

    cfg = load_config(run_dir / "run_config.yaml")
    floor, floor_z = fleet.floor_of_scene(load_scene(run_dir))
    lo, hi = cfg.allocate.height_band
    for op in op_dirs(run_dir):
        traj = read_npz(op / "trajectory.npz", "trajectory")
        robot = grid2d.box_footprints(traj["box_center"][0], traj["box_rotation"][0], traj["box_extent"],
                                        floor_z + lo, floor_z + hi)
        nav = grid2d.build_nav_grid(load_grid(op / "env_ogm.npz"), floor, floor_z, cfg.allocate.height_band,
                                      cfg.robots.supervising.footprint_radius, robot)
        for e in read_json(op / "assignment.json", "assignment")["assignments"]:
            path = np.asarray(e["path"])
            # a start or goal in a blocked cell was snapped: only its short connector may leave the free cells
            a = 0 if nav.is_free(path[:1])[0] else 1
            b = len(path) if nav.is_free(path[-1:])[0] else len(path) - 1
            limit = cfg.allocate.snap_radius + nav.cell
            assert a == 0 or np.linalg.norm(path[1] - path[0]) <= limit
            assert b == len(path) or np.linalg.norm(path[-1] - path[-2]) <= limit
            assert _segment_cells_free(nav, path[a:b]), (op.name, e["robot"])


@pytest.mark.slow
def test_run_all_end_to_end_on_a_small_scene(small_run, cli_runner, cli_app):
    cfg, run_dir = small_run.config, small_run.run_dir
    names = [p.name for p in op_dirs(run_dir)]
    assert names == ["01_pick_T1", "02_place_T1"]
    data = read_json(run_dir / "summary.json", "summary")
    pick, place = data["ops"]
    assert pick["coverage"] >= 0.97 and place["coverage"] >= 0.97
    assert place["avg_visibility"] is not None and 0 < place["avg_visibility"] <= 1
    assert len(place["d_object"]) == len(place["cameras"])
    for row in data["ops"]:
        robots = [c["robot"] for c in row["cameras"]]
        assert None not in robots and len(set(robots)) == len(robots)  # one robot per viewpoint
    # the second op's robots start where the first op left them
    first = read_json(run_dir / "ops" / names[0] / "assignment.json", "assignment")["assignments"]
    first = {e["robot"]: e for e in first}
    second = read_json(run_dir / "ops" / names[1] / "assignment.json", "assignment")["assignments"]
    for e in second:
        assert e["start"] == first[e["robot"]]["goal"][:2]
    assert "T1" in (run_dir / "summary.md").read_text()
    _check_distance_spread(run_dir, names, data)
    _check_paths_collision_free(run_dir)
    _check_simulation(run_dir, names, place)
    # everything is fresh now: a second run runs nothing
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 0 and "ran 0 stage(s), 14 up to date" in res.output


def _check_distance_spread(run_dir: Path, names: list[str], data: dict) -> None:
    """The place's cameras' distance spread (§6) in summary.json, recomputed state by state; summary.md's last
    section; the distances picture for the place only."""
    from viewsel.io.files import read_npz

    pick, place = data["ops"]
    assert pick["distance_variance"] is None and all(c["d_object_std"] is None for c in pick["cameras"])
    tr = read_npz(run_dir / "ops" / names[1] / "trajectory.npz", "trajectory")
    centroids = tr["object2world"][:, :3, :3] @ tr["object_points_local"].mean(axis=0) + tr["object2world"][:, :3, 3]
    viewpoints = read_json(run_dir / "ops" / names[1] / "assignment.json", "assignment")["viewpoints"]
    variances = []
    for cam, vp in zip(place["cameras"], viewpoints):
        d = np.linalg.norm(centroids - np.asarray(vp["cam2world"])[:3, 3], axis=1)
        assert cam["d_object"] == pytest.approx(d.mean()) and cam["d_object_std"] == pytest.approx(d.std())
        assert cam["d_object_variance"] == pytest.approx(d.var())
        variances.append(d.var())
    assert place["distance_variance"] == pytest.approx(np.mean(variances)) and place["distance_variance"] > 0
    md = (run_dir / "summary.md").read_text()
    section = md[md.index("## Distance spread per camera"):]
    assert "## " not in section[3:]  # the last section
    sds = " | ".join([f"{c['d_object_std']:.2f}" for c in place["cameras"]]
                     + ["–"] * (data["n_cameras"] - len(place["cameras"])))
    assert f"| {names[1]} | {sds} | {place['distance_variance']:.3f} |" in section and names[0] not in section
    assert (run_dir / "report" / f"{names[1]}_distances.png").exists()
    assert not (run_dir / "report" / f"{names[0]}_distances.png").exists()


def _check_simulation(run_dir: Path, names: list[str], place_row: dict) -> None:
    """simulate ran last for both ops: frames, animations, a fused cloud, and the place's rendered AvgVis."""
    from viewsel.io.files import read_ply_vertices

    for name in names:
        sim = run_dir / "ops" / name / "sim"
        data = read_json(sim / "simulation.json", "simulation")
        assert len(data["states"]) == 3 and data["image"]["width"] == 480  # 1920 (colour) x 0.25
        for n, cam in enumerate(data["cameras"]):
            assert (sim / cam["animation"]).stat().st_size > 0
            for state in data["states"]:
                assert (sim / f"frames/cam{n + 1}_{state:03d}.png").exists(), (name, n, state)
                assert (sim / f"frames/cam{n + 1}_{state:03d}_depth.png").exists(), (name, n, state)
        assert len(read_ply_vertices(sim / "fused_cloud.ply")) == data["cloud_points"] > 100
    vis = read_json(run_dir / "ops" / names[1] / "sim" / "simulation.json", "simulation")["visibility"]
    assert 0 < vis["rendered_avg"] <= 1 and len(vis["grid_per_state"]) == 3
    assert place_row["rendered_avg_visibility"] == pytest.approx(vis["rendered_avg"])
    assert place_row["grid_avg_visibility_at_rendered_states"] == vis["grid_avg_at_rendered_states"]
    diff = abs(vis["rendered_avg"] - vis["grid_avg_at_rendered_states"])
    assert place_row["rendered_visibility_abs_difference"] == pytest.approx(diff, abs=1e-6)
    assert place_row["solutions_spearman_rho"] is None and place_row["chosen_is_render_best"] is None
    md = (run_dir / "summary.md").read_text()
    assert "## Simulation" in md
    assert ("| Op | AvgVis(V), grid (Eq. 4) | AvgVis(V), rendered | grid at the rendered states | abs. difference |"
            in md)  # without simulate.all_solutions no Spearman or best-solution columns
    assert (f"| {names[1]} | {place_row['avg_visibility']:.2f} | {vis['rendered_avg']:.2f} | "
            f"{vis['grid_avg_at_rendered_states']:.2f} | {diff:.2f} |") in md


@pytest.mark.slow
def test_real_stage_error_names_the_op(tmp_path, cli_runner, cli_app):
    # no camera on a TurtleBot's arm reaches 1.5 m: sample-poses of the first op gives up
    cfg = make_small_config(tmp_path, {"sample_poses": {"min_camera_height": 1.5, "max_draws": 4000}})
    run_dir = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 2, res.output
    assert "error: 01_pick_T1: sample-poses: " in res.output and "min_camera_height" in res.output
    assert "Traceback" not in res.output
    for name in ("01_pick_T1", "02_place_T1"):  # plan's outputs stay
        assert (run_dir / "ops" / name / "trajectory.npz").exists()
    assert not (run_dir / "ops" / "01_pick_T1" / "poses.npz").exists()
    assert not (run_dir / "summary.json").exists()


# --------------------------------------------------------------------------- freshness: the keys read, the BIM, the code


@pytest.mark.slow
def test_another_bim_file_reruns_extraction_and_the_same_bytes_elsewhere_do_not(tmp_path, fake, cli_runner, cli_app):
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(_config(tmp_path)), "--out", str(run_dir)]).exit_code == 0
    (tmp_path / "other.yaml").write_text("objects: []  # another model\n")
    fake.calls.clear()
    res = cli_runner.invoke(cli_app, ["run-all", str(_config(tmp_path, {"bim": "other.yaml"})), "--out", str(run_dir)])
    assert res.exit_code == 0 and ("extract-bim", "") in fake.calls, res.output
    (tmp_path / "moved").mkdir()
    (tmp_path / "moved" / "same.yaml").write_bytes((tmp_path / "other.yaml").read_bytes())
    fake.calls.clear()
    res = cli_runner.invoke(cli_app, ["run-all", str(_config(tmp_path, {"bim": "moved/same.yaml"})), "--out",
                                      str(run_dir)])
    assert res.exit_code == 0 and fake.calls == [], res.output


@pytest.mark.slow
def test_a_run_folder_moved_deeper_stays_fresh(tmp_path, fake, cli_runner, cli_app):
    import shutil

    cfg = _config(tmp_path)
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(tmp_path / "run")]).exit_code == 0
    moved = tmp_path / "a" / "b" / "run"
    shutil.copytree(tmp_path / "run", moved)
    fake.calls.clear()
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(moved)])
    assert res.exit_code == 0 and fake.calls == [] and "ran 0 stage(s), 22 up to date" in res.output, res.output


@pytest.mark.slow
def test_a_manifest_of_other_code_is_stale(tmp_path, fake, cli_runner, cli_app):
    import json

    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    path = run_dir / "ops" / OPS[1] / "optimize.manifest.json"
    data = json.loads(path.read_text())
    data["code_sha256"] = "0" * 64  # written by another version of viewsel
    path.write_text(json.dumps(data))
    fake.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    assert fake.calls == [("optimize", OPS[1])]


@pytest.mark.slow
def test_run_config_is_the_config_of_the_last_command_that_wrote_the_run(tmp_path, fake, cli_runner, cli_app):
    from viewsel.config.load import load_config

    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    op = run_dir / "ops" / OPS[0]
    res = cli_runner.invoke(cli_app, ["allocate", str(op), "--set", "allocate.snap_radius=0.75"])
    assert res.exit_code == 0, res.output
    assert load_config(run_dir / "run_config.yaml").allocate.snap_radius == 0.75  # the next stage without --config
    assert read_json(op / "allocate.manifest.json", "manifest")["reads"]["allocate.snap_radius"] == 0.75
    fake.calls.clear()
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    assert load_config(run_dir / "run_config.yaml").allocate.snap_radius != 0.75  # run-all's config again


def test_config_reads_records_what_a_stage_reads():
    from viewsel.config.reads import ConfigReads, read_key
    from viewsel.config.load import config_from_dict

    cfg = config_from_dict({"bim": "scene.yaml", "seed": 5}, base_dir=Path("."))
    reads = ConfigReads(cfg)
    assert reads.camera.fov_h == cfg.camera.fov_h  # a derived property is recorded with its value
    assert reads.seed == 5 and reads.robots.supervising.radius == cfg.robots.supervising.radius
    reads.visibility.model_dump()  # a section's method sees it whole
    reads.visibility.epsilon
    reads.section("simulate"), reads.base_dir, reads.run_name  # neither a key nor where the config lies
    got = reads.fingerprint()
    assert sorted(got) == ["camera.fov_h", "robots.supervising", "seed", "visibility"]
    assert got["visibility"]["epsilon"] == cfg.visibility.epsilon and got["seed"] == 5
    assert got["robots.supervising"]["radius"] == cfg.robots.supervising.radius
    assert read_key(cfg, "bim") is None  # no such file here
    assert read_key(cfg, "camera.no_such_key") != read_key(cfg, "camera.fov_h")
    with pytest.raises(AttributeError):
        reads.seed = 6


# --------------------------------------------------------------------------- one writer, signals, leftovers


@pytest.mark.slow
def test_a_second_writer_refuses_with_no_wait_and_otherwise_waits(tmp_path, fake, cli_runner, cli_app):
    import threading
    import time

    from viewsel.run.lock import op_lock, run_lock

    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    op = run_dir / "ops" / OPS[0]
    with run_lock(run_dir):
        for args in (["run-all", str(cfg), "--out", str(run_dir)], ["allocate", str(op)], ["summarize", str(run_dir)]):
            res = cli_runner.invoke(cli_app, args + ["--no-wait"])
            assert res.exit_code == 2, res.output
            assert "is being written by another viewsel command" in res.output and len(res.output.splitlines()) == 1
    with op_lock(op):  # another op's command shares the run; this op's and the whole run's wait
        assert cli_runner.invoke(cli_app, ["allocate", str(run_dir / "ops" / OPS[1]), "--no-wait"]).exit_code == 0
        assert cli_runner.invoke(cli_app, ["allocate", str(op), "--no-wait"]).exit_code == 2
        assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir), "--no-wait"]).exit_code == 2
    held = threading.Event()

    def hold():
        with run_lock(run_dir):
            held.set()
            time.sleep(1.0)

    t = threading.Thread(target=hold)
    t.start()
    held.wait()
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    t.join()
    assert res.exit_code == 0 and "waiting: " in res.output and "up to date" in res.output, res.output


@pytest.mark.slow
def test_leftovers_of_a_killed_command_are_removed_at_the_next_start(tmp_path, fake, cli_runner, cli_app):
    cfg = _config(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    staged = run_dir / "ops" / OPS[1] / ".staging.x1y2"
    staged.mkdir()
    (staged / "pareto.json").write_text("{")
    (run_dir / ".summary.json.abc.tmp").write_text("half")
    (tmp_path / ".run.staging.old").mkdir()  # where an older viewsel staged a run's own files
    res = cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)])
    assert res.exit_code == 0 and "removed 3 temporary file(s) or folder(s)" in res.output, res.output
    assert not staged.exists() and not (run_dir / ".summary.json.abc.tmp").exists()
    assert not (tmp_path / ".run.staging.old").exists()


@pytest.mark.slow
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_sigterm_ends_run_all_with_one_line_and_whole_files(tmp_path, signame):
    import json
    import signal
    import subprocess
    import sys
    import time

    sig = getattr(signal, signame)

    config = make_small_config(tmp_path, {"simulate": {"enabled": False}})
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", "from viewsel.cli.main import main; main()", "run-all",
                             str(config), "--out", str(run_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while not (run_dir / "bim" / "extract-bim.manifest.json").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)  # planning, most likely
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, (out, err)
    assert err.strip().splitlines()[-1].startswith(f"terminated by {signame}: finished files are kept"), err
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp") or ".staging." in p.name]
    for p in run_dir.rglob("*.json"):
        json.loads(p.read_text())  # every file that is there is whole


@pytest.mark.slow
def test_the_summary_and_its_pictures_land_together(tmp_path, fake, cli_runner, cli_app, monkeypatch):
    from viewsel.report import pictures

    cfg = _config(tmp_path, PICTURES)
    run_dir = tmp_path / "run"
    assert cli_runner.invoke(cli_app, ["run-all", str(cfg), "--out", str(run_dir)]).exit_code == 0
    (run_dir / "report" / pictures.DRAWN).unlink()  # without its record every picture is drawn again
    before = {p: p.read_bytes() for p in (run_dir / "report").iterdir()}
    (run_dir / "summary.json").unlink()
    (run_dir / "summary.md").unlink()
    real = pictures.plot_pareto

    def failing(op, path):
        real(op, path)
        raise ViewselError(f"{path}: cannot draw (stand-in failure)")

    monkeypatch.setattr(pictures, "plot_pareto", failing)
    res = cli_runner.invoke(cli_app, ["summarize", str(run_dir)])
    assert res.exit_code == 2 and "stand-in failure" in res.output, res.output
    assert not (run_dir / "summary.json").exists() and not (run_dir / "summary.md").exists()
    assert {p: p.read_bytes() for p in (run_dir / "report").iterdir()} == before
    assert not [p for p in run_dir.rglob("*") if ".staging." in p.name]
