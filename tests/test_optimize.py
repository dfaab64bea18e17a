"""Tests for the `optimize` stage: exact / NSGA-II / auto on synthetic ops, pareto.json, thresholds and errors."""

import json
from pathlib import Path

import numpy as np
import pytest
from synthetic import make_synthetic_op, make_synthetic_poses, write_config

from viewsel.pipeline.selection import bits
from viewsel.pipeline.selection import pareto
from viewsel.pipeline.selection import solvers
from viewsel.pipeline import filter_poses, optimize
from viewsel.pipeline.artifacts import read_npz
from viewsel.pipeline.config import load_config
from viewsel.pipeline.selection.problem import avg_visibility_objective

SMALL_GA = {"population": 40, "generations": 15}


@pytest.fixture(scope="module")
def ops(tmp_path_factory):
    """A filtered place op and a filtered pick op (candidates.npz written)."""
    out = {}
    for kind in ("place", "pick"):
        op = make_synthetic_op(tmp_path_factory.mktemp(kind), kind=kind, K=16)
        make_synthetic_poses(op, n=160, seed=4)
        filter_poses.run(op, load_config(write_config(op.parent.parent)))
        out[kind] = op
    return out


def _run(op, overrides=None):
    cfg = load_config(write_config(op.parent.parent, overrides))
    msg = optimize.run(op, cfg)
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
    from viewsel.pipeline.records import Op
    from viewsel.pipeline.visibility_model import op_visibility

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
    filter_poses.run(op, load_config(write_config(op.parent.parent, narrow)))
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
