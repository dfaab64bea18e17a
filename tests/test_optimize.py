"""Tests for the `optimize` stage: exact / NSGA-II / auto on synthetic ops, pareto.json, thresholds and errors."""

import json
from pathlib import Path

import numpy as np
import pytest
from synthetic import make_synthetic_op, make_synthetic_poses, write_config, run_stage

from viewsel.selection import bits
from viewsel.selection import pareto
from viewsel.selection import solvers
from viewsel.io.files import read_npz
from viewsel.config.load import load_config
from viewsel.selection.problem import avg_visibility_objective

SMALL_GA = {"population": 40, "generations": 15}


@pytest.fixture(scope="module")
def ops(tmp_path_factory):
    """A filtered place op and a filtered pick op (candidates.npz written)."""
    out = {}
    for kind in ("place", "pick"):
        op = make_synthetic_op(tmp_path_factory.mktemp(kind), kind=kind, K=16)
        make_synthetic_poses(op, n=160, seed=4)
        run_stage("filter", op, load_config(write_config(op.parent.parent)))
        out[kind] = op
    return out


def _run(op, overrides=None):
    cfg = load_config(write_config(op.parent.parent, overrides))
    msg = run_stage("optimize", op, cfg)
    return msg, json.loads((op / "pareto.json").read_text()), cfg


def _fleet(n):
    return {"robots": {"supervising": {"fleet": [{"id": f"r{i}"} for i in range(n)]}}}


@pytest.mark.parametrize("kind", ["place", "pick"])
def test_exact_front_matches_the_candidates(ops, kind):
    op = ops[kind]
    msg, p, cfg = _run(op, {"optimize": {"method": "exact"}})
    assert p["method"] == "exact" and p["kind"] == kind and p["threshold_met"] and "wrote pareto.json" in msg
    c = read_npz(op / "candidates.npz", "candidates")
    tr = read_npz(op / "trajectory.npz", "trajectory")
    n_points = 8 * tr["box_center"].shape[0] * tr["box_center"].shape[1]
    mask = bits.unpack_masks(c["coverage_mask"], n_points)
    dist = c["d_object"] if kind == "place" else c["d_envelope"]
    assert p["distance"] == ("eq9_object_centroid" if kind == "place" else "eq8_envelope_centroid")
    sols = p["solutions"]
    assert sols
    for s in sols:
        idx = s["candidates"]
        assert idx == sorted(set(idx)) and 1 <= len(idx) <= 2
        assert s["coverage"] == pytest.approx(mask[idx].any(axis=0).mean())
        assert s["distance"] == pytest.approx(dist[idx].mean())
        assert s["coverage"] >= cfg.optimize.coverage_threshold
    keys = [(-s["coverage"], s["distance"]) for s in sols]
    assert keys == sorted(keys)
    F = np.array(keys)
    assert pareto.non_dominated(F).all()
    assert p["hv_reference"] == [-cfg.optimize.coverage_threshold, cfg.camera.far]
    assert p["hypervolume"] == pytest.approx(pareto.hypervolume(F, np.array(p["hv_reference"])))
    assert p["n_combinations"] == solvers.count_combinations(len(dist), 2) == p["n_evaluations"]
    manifest = json.loads((op / "optimize.manifest.json").read_text())
    assert set(manifest["timings_s"]) == {"exact"}


def test_nsga2_with_comparison_records_the_share(ops):
    op = ops["place"]
    msg, p, _ = _run(op, {"optimize": {"method": "nsga2", **SMALL_GA}})
    assert p["method"] == "nsga2" and p["nsga2"]["population"] == 40
    assert 0.0 < p["nsga2_hv_share"] <= 1.0 + 1e-12
    assert p["exact_hypervolume"] >= p["hypervolume"] - 1e-12
    exact_F = np.array([(-s["coverage"], s["distance"]) for s in p["exact_solutions"]])
    ga_F = np.array([(-s["coverage"], s["distance"]) for s in p["solutions"]])
    assert not pareto.dominates_any(ga_F, exact_F).any()  # no NSGA-II solution dominates an exact one
    assert "of the exact hypervolume" in msg
    manifest = json.loads((op / "optimize.manifest.json").read_text())
    assert set(manifest["timings_s"]) == {"nsga2", "exact"}


def test_visibility_objective_gives_a_three_objective_front(ops):
    from viewsel.records.op import Op
    from viewsel.visibility.model import op_visibility

    op = ops["place"]
    _, two, _ = _run(op, {"optimize": {"method": "exact"}})
    msg, p, cfg = _run(op, {"optimize": {"method": "exact", "visibility_objective": True}})
    assert p["objectives"] == ["-coverage", "distance", "-avg_visibility"] and "AvgVis" in msg
    assert p["hv_reference"] == [-cfg.optimize.coverage_threshold, cfg.camera.far, 0.0]
    # recomputed from scratch: each solution's AvgVis (Eq. 4) is the mean over states of the union's Vis (Eq. 7)
    c = read_npz(op / "candidates.npz", "candidates")
    vis, _ = op_visibility(Op(op), cfg, c["cam2world"])
    F = []
    for s in p["solutions"]:
        union = vis[s["candidates"]].any(axis=0)
        assert s["avg_visibility"] == pytest.approx(union.mean(axis=1).mean())
        F.append((-s["coverage"], s["distance"], -s["avg_visibility"]))
    F = np.array(F)
    assert pareto.non_dominated(F).all()
    # a two-objective solution stays on the front with the third objective added, unless a twin with the same
    # coverage and distance sees more of the element
    objective = avg_visibility_objective(vis)
    keys = {tuple(s["candidates"]) for s in p["solutions"]}
    for s in two["solutions"]:
        if tuple(s["candidates"]) not in keys:
            own = -objective(np.array([s["candidates"]]))[0]
            assert any(t["coverage"] == pytest.approx(s["coverage"]) and t["distance"] == pytest.approx(s["distance"])
                       and t["avg_visibility"] > own for t in p["solutions"])
    assert p["hypervolume"] == pytest.approx(pareto.hypervolume(F, np.array(p["hv_reference"])))
    manifest = json.loads((op / "optimize.manifest.json").read_text())
    assert "visibility_objective" in manifest["timings_s"]
    assert {"trajectory.npz", "env_ogm.npz"} <= {Path(i["path"]).name for i in manifest["inputs"]}
    # the visibility settings are part of optimize's config then, so changing epsilon makes it stale
    assert "visibility" in cfg.section("optimize") and "visibility" not in _run(op)[2].section("optimize")
    # NSGA-II takes the same three objectives, and its share is measured in the same three dimensions
    _, ga, _ = _run(op, {"optimize": {"method": "nsga2", "visibility_objective": True, **SMALL_GA}})
    assert ga["objectives"] == p["objectives"] and ga["exact_hypervolume"] == pytest.approx(p["hypervolume"])
    assert 0.0 < ga["nsga2_hv_share"] <= 1.0 + 1e-12 and all("avg_visibility" in s for s in ga["solutions"])
    ga_F = np.array([(-s["coverage"], s["distance"], -s["avg_visibility"]) for s in ga["solutions"]])
    assert not pareto.dominates_any(ga_F, F).any()
    # a pick has no element to see: two objectives whatever the option
    _, pick, _ = _run(ops["pick"], {"optimize": {"method": "exact", "visibility_objective": True}})
    assert pick["objectives"] == ["-coverage", "distance"]


VARIANCE = ["coverage", "distance", "distance_variance"]
ALL_FOUR = ["coverage", "distance", "distance_variance", "visibility"]


def _per_state_variance(op, combo):
    """The distance variance of a combination recomputed state by state from the files: for each camera the
    distance to Centroid(P_obj, theta_i) at every state, their population variance, the mean over the cameras."""
    c = read_npz(op / "candidates.npz", "candidates")
    tr = read_npz(op / "trajectory.npz", "trajectory")
    centre_local = tr["object_points_local"].mean(axis=0)
    per_camera = []
    for n in combo:
        eye = c["cam2world"][n][:3, 3]
        d = [float(np.linalg.norm(T[:3, :3] @ centre_local + T[:3, 3] - eye)) for T in tr["object2world"]]
        mean = sum(d) / len(d)
        per_camera.append(sum((x - mean) ** 2 for x in d) / len(d))
    return sum(per_camera) / len(per_camera)


def test_distance_variance_gives_a_three_objective_front(ops):
    op = ops["place"]
    _, two, _ = _run(op, {"optimize": {"method": "exact"}})
    msg, p, cfg = _run(op, {"optimize": {"method": "exact", "objectives": VARIANCE}})
    assert p["objectives"] == ["-coverage", "distance", "distance_variance"] and "distance variance" in msg
    far = cfg.camera.far
    assert p["hv_reference"] == [-cfg.optimize.coverage_threshold, far, far ** 2]
    F = []
    for s in p["solutions"]:
        assert list(s) == ["candidates", "coverage", "distance", "distance_variance"]
        assert s["distance_variance"] == pytest.approx(_per_state_variance(op, s["candidates"]), rel=1e-9)
        F.append((-s["coverage"], s["distance"], s["distance_variance"]))
    F = np.array(F)
    assert len(F) > len(two["solutions"]) and pareto.non_dominated(F).all()
    assert p["hypervolume"] == pytest.approx(pareto.hypervolume(F, np.array(p["hv_reference"])))
    # a two-objective solution stays on the front, unless a twin with the same coverage and distance varies less
    keys = {tuple(s["candidates"]) for s in p["solutions"]}
    for s in two["solutions"]:
        if tuple(s["candidates"]) not in keys:
            own = _per_state_variance(op, s["candidates"])
            assert any(t["coverage"] == pytest.approx(s["coverage"]) and t["distance"] == pytest.approx(s["distance"])
                       and t["distance_variance"] < own for t in p["solutions"])
    # it reads the trajectory (the centroids), casts nothing, and adds no visibility settings to the config
    manifest = json.loads((op / "optimize.manifest.json").read_text())
    names = {Path(i["path"]).name for i in manifest["inputs"]}
    assert "trajectory.npz" in names and "env_ogm.npz" not in names
    assert set(manifest["timings_s"]) == {"exact"} and "visibility" not in cfg.section("optimize")
    # a pick has no element: two objectives whatever the list
    _, pick, _ = _run(ops["pick"], {"optimize": {"method": "exact", "objectives": ALL_FOUR}})
    assert pick["objectives"] == ["-coverage", "distance"] and "distance_variance" not in pick["solutions"][0]


def test_four_objectives_with_nsga2_in_the_configured_order(ops):
    op = ops["place"]
    overrides = {"optimize": {"method": "nsga2", "objectives": ALL_FOUR, **SMALL_GA}}
    _, p, cfg = _run(op, overrides)
    first = (op / "pareto.json").read_bytes()
    assert p["objectives"] == ["-coverage", "distance", "distance_variance", "-avg_visibility"]
    assert p["hv_reference"] == [-cfg.optimize.coverage_threshold, cfg.camera.far, cfg.camera.far ** 2, 0.0]
    assert p["nsga2"]["algorithm"] == "nsga2" and "enumerated" not in p["nsga2"]
    assert all(list(s)[3:] == ["distance_variance", "avg_visibility"] for s in p["solutions"])
    # exact ran beside it (compare_with_exact): no NSGA-II solution dominates an exact one, the share is <= 1
    def F(rows):
        return np.array([(-s["coverage"], s["distance"], s["distance_variance"], -s["avg_visibility"]) for s in rows])
    assert not pareto.dominates_any(F(p["solutions"]), F(p["exact_solutions"])).any()
    assert 0.0 < p["nsga2_hv_share"] <= 1.0 + 1e-12
    assert "visibility" in cfg.section("optimize")  # it casts rays, so the visibility settings make it stale
    _run(op, overrides)
    assert (op / "pareto.json").read_bytes() == first  # seeded
    # the two-objective NSGA-II record is what it was: no algorithm key
    _, two, _ = _run(op, {"optimize": {"method": "nsga2", **SMALL_GA}})
    assert "algorithm" not in two["nsga2"]


def test_the_deprecated_visibility_objective_means_objectives_with_visibility(ops):
    op = ops["place"]
    _, _, cfg = _run(op, {"optimize": {"method": "exact", "visibility_objective": True}})
    alias = (op / "pareto.json").read_bytes()
    assert cfg.optimize.objectives == ["coverage", "distance", "visibility"]
    _, _, cfg2 = _run(op, {"optimize": {"method": "exact", "objectives": ["coverage", "distance", "visibility"]}})
    assert (op / "pareto.json").read_bytes() == alias and cfg2.optimize.visibility_objective
    assert cfg.section("optimize") == cfg2.section("optimize")


def test_selection_reports_the_spread_only_with_the_distance_variance_objective(ops):

    op = ops["place"]
    _, p, cfg = _run(op, {"optimize": {"method": "exact", "objectives": VARIANCE}})
    run_stage("visibility", op, cfg)
    sel = json.loads((op / "selection.json").read_text())
    chosen = p["solutions"][sel["solution"]]
    assert sel["metrics"]["distance_variance"] == pytest.approx(chosen["distance_variance"], rel=1e-12)
    var = []
    for cam in sel["cameras"]:
        v = _per_state_variance(op, [cam["candidate"]])
        assert cam["d_object_variance"] == pytest.approx(v, rel=1e-9)
        assert cam["d_object_std"] == pytest.approx(v ** 0.5, rel=1e-9)
        var.append(cam["d_object_variance"])
    assert sel["metrics"]["distance_variance"] == pytest.approx(np.mean(var))
    # with the default objectives selection.json keeps its keys (the golden case study depends on it)
    _, _, cfg = _run(op, {"optimize": {"method": "exact"}})
    run_stage("visibility", op, cfg)
    sel = json.loads((op / "selection.json").read_text())
    assert "distance_variance" not in sel["metrics"]
    assert not any({"d_object_std", "d_object_variance"} & set(cam) for cam in sel["cameras"])


@pytest.mark.parametrize("objectives, says", [
    ("[coverage, distance, speed]", "optimize.objectives[2]': Input should be 'coverage', 'distance', 'visibility', "
                                    "'distance_variance' or 'travel' (got 'speed')"),
    ("[distance, coverage]", "must start with coverage, distance"),
    ("[coverage, distance, visibility, visibility]", "names an objective twice"),
])
def test_a_bad_objective_list_is_one_line_and_exit_2(ops, cli_runner, cli_app, objectives, says):
    op = ops["pick"]
    res = cli_runner.invoke(cli_app, ["optimize", str(op), "--config", str(write_config(op.parent.parent)),
                                      "--set", f"optimize.objectives={objectives}"])
    assert res.exit_code == 2, res.output
    assert says in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_auto_picks_exact_or_nsga2_by_the_combination_budget(ops):
    op = ops["pick"]
    _, p, _ = _run(op, {"optimize": {"method": "auto"}})
    assert p["method"] == "exact" and p["method_requested"] == "auto"
    _, p, _ = _run(op, {"optimize": {"method": "auto", "max_exact_combinations": 10, **SMALL_GA}})
    assert p["method"] == "nsga2" and "nsga2_hv_share" not in p  # exact is over budget, so nothing to compare


@pytest.mark.parametrize("n", [1, 3])
def test_any_number_of_supervising_robots(ops, n):
    op = ops["pick"]
    for method in ("exact", "nsga2"):
        _, p, _ = _run(op, {"optimize": {"method": method, "compare_with_exact": False, **SMALL_GA}, **_fleet(n)})
        assert p["n_cameras"] == n and p["solutions"]
        assert all(1 <= len(s["candidates"]) <= n for s in p["solutions"])
    if n == 1:
        c = read_npz(op / "candidates.npz", "candidates")
        best = max(c["coverage"])
        _, p, _ = _run(op, {"optimize": {"method": "exact"}, **_fleet(1)})
        assert p["solutions"][0]["coverage"] == pytest.approx(best)


def test_same_seed_gives_byte_identical_pareto(ops):
    op = ops["place"]
    overrides = {"optimize": {"method": "nsga2", **SMALL_GA}}
    _run(op, overrides)
    first = (op / "pareto.json").read_bytes()
    _run(op, overrides)
    assert (op / "pareto.json").read_bytes() == first
    _, p, _ = _run(op, {**overrides, "seed": 99})
    assert p["nsga2"]["seed"] != json.loads(first)["nsga2"]["seed"]


def test_threshold_not_reached_is_exit_2_unless_allowed(tmp_path, cli_runner, cli_app):
    # a narrow camera, so that no single candidate sees the whole envelope
    op = make_synthetic_op(tmp_path, kind="place", K=10)
    make_synthetic_poses(op, n=120, seed=2)
    narrow = {"camera": {"fov_h_deg": 40.0, "fov_v_deg": 30.0}, "filter": {"c_single": 0.2, "c_single_target": 0.2}}
    run_stage("filter", op, load_config(write_config(op.parent.parent, {**narrow, **_fleet(1)})))
    c = read_npz(op / "candidates.npz", "candidates")
    assert c["coverage"].max() < 1.0
    cfg = write_config(op.parent.parent, {**narrow, "optimize": {"coverage_threshold": 1.0}, **_fleet(1)})
    res = cli_runner.invoke(cli_app, ["optimize", str(op), "--config", str(cfg)])
    assert res.exit_code == 2, res.output
    assert "optimize.coverage_threshold" in res.output and "best found" in res.output
    assert "optimize.allow_below_threshold" in res.output and "Traceback" not in res.output
    assert not (op / "pareto.json").exists()
    _, p, _ = _run(op, {**narrow, "optimize": {"coverage_threshold": 1.0, "allow_below_threshold": True}, **_fleet(1)})
    assert not p["threshold_met"] and len(p["solutions"]) == 1
    assert p["solutions"][0]["coverage"] == pytest.approx(c["coverage"].max())
    assert p["hypervolume"] == 0.0


def test_exact_over_budget_is_exit_2(ops, cli_runner, cli_app):
    op = ops["pick"]
    cfg = write_config(op.parent.parent, {"optimize": {"method": "exact", "max_exact_combinations": 5}})
    res = cli_runner.invoke(cli_app, ["optimize", str(op), "--config", str(cfg)])
    assert res.exit_code == 2 and "optimize.max_exact_combinations" in res.output


def test_missing_candidates_is_exit_2(tmp_path, cli_runner, cli_app):
    op = make_synthetic_op(tmp_path, kind="pick", K=5)
    res = cli_runner.invoke(cli_app, ["optimize", str(op), "--config", str(write_config(op.parent.parent))])
    assert res.exit_code == 2 and "viewsel filter" in res.output


# --------------------------------------------------------------------------- the case study


def test_case_study_ops_all_reach_the_coverage_threshold(case_study):
    cfg, ops = case_study.cfg, case_study.ops
    assert len(ops) == 6  # three frames, a pick and a place each
    for op in ops:
        p = json.loads((op / "pareto.json").read_text())
        assert p["threshold_met"], op.name
        best = p["solutions"][0]
        assert best["coverage"] >= 0.97 and best["coverage"] >= cfg.optimize.coverage_threshold, op.name
        assert 1 <= len(best["candidates"]) <= cfg.robots.supervising.n_robots
