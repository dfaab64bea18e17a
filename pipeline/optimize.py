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

With ``optimize.visibility_objective`` a place op gets AvgVis (Eq. 4) as a third
objective, minimised as -AvgVis: every candidate's Vis(p_k, v_n) (Eq. 6) is cast
once with the visibility stage's ray caster (``visibility.candidate_visibility``)
and a combination's AvgVis is one popcount of the OR of its members' bits. The
front is then three-dimensional, each solution carries ``avg_visibility``, and
the hypervolume's reference point gains AvgVis = 0. Pick ops have no element to
see and keep two objectives.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .artifacts import StagedOutputs, read_json, read_npz, require_op_dir, rng_for, write_json, write_manifest
from .config import RunConfig
from .errors import ViewselError


def hv_reference(coverage_threshold: float, far: float, visibility: bool = False) -> list[float]:
    """The hypervolume reference point: (-coverage_threshold, far) in the (-C, d) plane, then -AvgVis = 0."""
    return [-float(coverage_threshold), float(far)] + ([0.0] if visibility else [])


def _solutions(combos, F) -> list[dict]:
    out = []
    for c, f in zip(combos, F):
        row = {"candidates": [int(i) for i in c], "coverage": float(-f[0]), "distance": float(f[1])}
        if len(f) > 2:
            row["avg_visibility"] = float(-f[2])
        out.append(row)
    return out


def _visibility_objective(op_dir: Path, op: dict, cfg: RunConfig, n_candidates: int, console=None):
    """(-AvgVis of combinations from every candidate's cast visibility, the element files it read beyond the
    op's own); with a progress bar over the states."""
    from rich.progress import Progress

    from . import raycast
    from .visibility import candidate_visibility

    files: list[Path] = []
    with Progress(transient=True, console=console) as progress:
        task = progress.add_task(f"visibility objective {op_dir.name} ({n_candidates} candidates)", total=int(op["K"]))
        vis = candidate_visibility(op_dir, cfg, range(n_candidates), on_state=lambda i: progress.advance(task),
                                   files_read=files)
    return raycast.avg_visibility_objective(vis), files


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


def run(op_dir: Path, cfg: RunConfig, console=None) -> str:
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
    M = int(len(cand["coverage_mask"]))
    with_vis = oc.visibility_objective and kind == "place" and M > 0
    t_vis = time.perf_counter()
    extra, vis_files = _visibility_objective(op_dir, op, cfg, M, console) if with_vis else (None, [])
    t_vis = time.perf_counter() - t_vis
    problem = cv.ViewSelectionProblem(cand["coverage_mask"], n_points, distance, N, extra_objective=extra,
                                      extra_name="-avg_visibility")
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

    ref = hv_reference(oc.coverage_threshold, cfg.camera.far, visibility=with_vis)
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
    if with_vis:
        timings["visibility_objective"] = round(t_vis, 6)
    inputs = [op_dir / "op.json", op_dir / "candidates.npz"]
    if with_vis:
        inputs += [op_dir / "trajectory.npz", op_dir / "env_ogm.npz"] + vis_files
    write_manifest(op_dir / "optimize.manifest.json", "optimize", cfg.section("optimize"), inputs,
                   [op_dir / "pareto.json"], wall,
                   extra={"timings_s": timings, "n_evaluations": {k: r.n_evaluations for k, r in runs.items()}})

    top = out["solutions"][0]
    note = "" if threshold_met else \
        f" (below the threshold {oc.coverage_threshold}: optimize.allow_below_threshold is set)"
    share = f"; NSGA-II reaches {out['nsga2_hv_share']:.4f} of the exact hypervolume" \
        if out.get("nsga2_hv_share") is not None else ""
    vis = f", AvgVis {top['avg_visibility']:.3f}" if "avg_visibility" in top else ""
    return (f"optimize {op_dir.name}: {method} over {n_comb:,} combinations of {M} candidates (N = {N}): "
            f"{len(combos)} Pareto solution(s), best C(V) = {top['coverage']:.4f} at d = {top['distance']:.2f} m"
            f"{vis}{note}"
            f"{share}; wrote pareto.json ({wall:.2f} s)")
