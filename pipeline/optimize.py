"""Stage `optimize` (paper §4.4.1): the Pareto front of coverage C(V) and distance d(V); writes pareto.json.

The front is taken over combinations of up to N candidates.

Reads the op's ``candidates.npz`` (from filter) and ``op.json``. The objectives
(maximise C(V), Eq. 3; minimise d(V), the mean over the cameras of Eq. 8 for a
pick or Eq. 9 for a place) live in ``coverage.ViewSelectionProblem``; the
methods are

- ``exact``: every combination of 1..N candidates, the true front;
- ``nsga2``: the paper's NSGA-II (pymoo), population x generations, seeded by
  ``rng_for(seed, "optimize", op name)``; with ``compare_with_exact`` and an
  affordable exact, exact runs too and ``nsga2_hv_share`` records how much of
  the exact front's hypervolume NSGA-II reaches;
- ``auto``: exact when sum_{n <= N} C(M, n) <= ``max_exact_combinations``, else nsga2.

N is the number of supervising robots (``robots.supervising.fleet``). The front
is filtered by ``coverage_threshold`` as in the paper. Hypervolume is measured
in the (-C, d) plane against the reference point (-coverage_threshold,
camera.far): it is the area between the front and the corner "just meets the
threshold, at the camera's far distance", so it grows with every gain in
coverage above the threshold and every metre of distance saved. The stage's
times are in ``optimize.manifest.json`` (not in pareto.json, which must be
byte-identical between runs).

The third objective (``optimize.visibility_objective``, AvgVis) is not computed
here: ray casting belongs to the visibility stage, which re-solves with
``ViewSelectionProblem(..., extra_objective=...)``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .artifacts import StagedOutputs, read_json, read_npz, require_op_dir, rng_for, write_json, write_manifest
from .config import RunConfig
from .errors import ViewselError


def hv_reference(coverage_threshold: float, far: float) -> list[float]:
    """The hypervolume reference point in the (-C, d) plane: (-coverage_threshold, far)."""
    return [-float(coverage_threshold), float(far)]


def _solutions(combos, F) -> list[dict]:
    return [{"candidates": [int(i) for i in c], "coverage": float(-f[0]), "distance": float(f[1])}
            for c, f in zip(combos, F)]


def _load(op_dir: Path):
    op = read_json(op_dir / "op.json", "op", required=("kind", "K", "L"), hint="re-run `viewsel plan`")
    cand = read_npz(op_dir / "candidates.npz", "candidates",
                    required=("pose_index", "coverage_mask", "coverage", "d_envelope"),
                    hint=f"run `viewsel filter {op_dir}` first")
    n_points = 8 * int(op["K"]) * int(op["L"])
    if cand["coverage_mask"].ndim != 2 or cand["coverage_mask"].shape[1] != -(-n_points // 8):
        raise ViewselError(f"{op_dir / 'candidates.npz'}: coverage masks do not match op.json's K and L "
                           f"({n_points} envelope points); re-run `viewsel filter {op_dir}`")
    return op, cand, n_points


def run(op_dir: Path, cfg: RunConfig) -> str:
    """Find the op's Pareto front; write ``pareto.json`` and ``optimize.manifest.json``."""
    from . import coverage as cv

    t0 = time.perf_counter()
    op_dir = require_op_dir(op_dir)
    op, cand, n_points = _load(op_dir)
    oc = cfg.optimize
    kind = op["kind"]
    use_object = kind == "place" and "d_object" in cand
    distance = cand["d_object"] if use_object else cand["d_envelope"]
    N = cfg.robots.supervising.n_robots
    problem = cv.ViewSelectionProblem(cand["coverage_mask"], n_points, distance, N)
    M = problem.n_candidates
    n_comb = cv.count_combinations(M, N)
    exact_ok = n_comb <= oc.max_exact_combinations
    method = oc.method if oc.method != "auto" else ("exact" if exact_ok else "nsga2")
    if method == "exact" and not exact_ok:
        raise ViewselError(f"{op_dir}: exact would score {n_comb:,} combinations of {M} candidates (N = {N}), "
                           f"more than optimize.max_exact_combinations = {oc.max_exact_combinations:,}; raise it, "
                           "or set optimize.method to nsga2 or auto")
    seed = int(rng_for(cfg.seed, "optimize", op_dir.name).integers(0, 2**31 - 1))

    runs: dict[str, cv.SolveResult] = {}
    if method == "nsga2":
        runs["nsga2"] = cv.solve_nsga2(problem, oc.coverage_threshold, oc.population, oc.generations, seed)
        if oc.compare_with_exact and exact_ok:
            runs["exact"] = cv.solve_exact(problem, oc.coverage_threshold)
    else:
        runs["exact"] = cv.solve_exact(problem, oc.coverage_threshold)
    res = runs[method]

    ref = hv_reference(oc.coverage_threshold, cfg.camera.far)
    threshold_met = bool(res.combos)
    if threshold_met:
        combos, F = res.combos, res.F
    elif oc.allow_below_threshold:
        combos, F = [np.sort(res.best_combo)], res.best_F[None]
    else:
        raise ViewselError(
            f"{op_dir}: no combination of up to {N} of the {M} candidates reaches optimize.coverage_threshold = "
            f"{oc.coverage_threshold} ({method}); the best found has C(V) = {-res.best_F[0]:.4f} with candidates "
            f"{[int(i) for i in np.sort(res.best_combo)]} at d = {res.best_F[1]:.2f} m; lower the threshold, set "
            "optimize.allow_below_threshold to use it, or sample more poses (sample_poses.n_poses)")
    hv = cv.hypervolume(F, ref)

    out = {
        "method": method,
        "method_requested": oc.method,
        "kind": kind,
        "distance": "eq9_object_centroid" if use_object else "eq8_envelope_centroid",
        "objectives": problem.objective_names,
        "n_cameras": N,
        "n_candidates": M,
        "n_combinations": n_comb,
        "n_evaluations": res.n_evaluations,
        "coverage_threshold": oc.coverage_threshold,
        "threshold_met": threshold_met,
        "solutions": _solutions(combos, F),
        "hypervolume": hv,
        "hv_reference": ref,
    }
    if "nsga2" in runs:
        out["nsga2"] = runs["nsga2"].info
    if method == "nsga2" and "exact" in runs:
        ex = runs["exact"]
        hv_exact = cv.hypervolume(ex.F, ref)
        out["exact_hypervolume"] = hv_exact
        out["nsga2_hv_share"] = hv / hv_exact if hv_exact > 0 else None
        out["exact_solutions"] = _solutions(ex.combos, ex.F)
    with StagedOutputs(op_dir) as st:
        write_json(st / "pareto.json", "pareto", out)
    wall = time.perf_counter() - t0
    timings = {name: round(r.wall_s, 6) for name, r in runs.items()}
    write_manifest(op_dir / "optimize.manifest.json", "optimize", cfg.section("optimize"),
                   [op_dir / "op.json", op_dir / "candidates.npz"], [op_dir / "pareto.json"], wall,
                   extra={"timings_s": timings, "n_evaluations": {k: r.n_evaluations for k, r in runs.items()}})

    top = out["solutions"][0]
    note = "" if threshold_met else \
        f" (below the threshold {oc.coverage_threshold}: optimize.allow_below_threshold is set)"
    share = f"; NSGA-II reaches {out['nsga2_hv_share']:.4f} of the exact hypervolume" \
        if out.get("nsga2_hv_share") is not None else ""
    return (f"optimize {op_dir.name}: {method} over {n_comb:,} combinations of {M} candidates (N = {N}): "
            f"{len(combos)} Pareto solution(s), best C(V) = {top['coverage']:.4f} at d = {top['distance']:.2f} m{note}"
            f"{share}; wrote pareto.json ({wall:.2f} s)")
