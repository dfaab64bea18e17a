"""Stage `optimize` (paper §4.4.1): the Pareto front of coverage C(V) and distance d(V); writes pareto.json.

The front is taken over combinations of up to N candidates.

Reads the op's ``candidates.npz`` (from filter) and ``op.json``. The objectives
(maximise C(V), Eq. 3; minimise d(V), the mean over the cameras of Eq. 8 for a
pick or Eq. 9 for a place) live in ``selection.problem.ViewSelectionProblem``,
the solvers in ``selection.solvers``; the methods are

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

``optimize.objectives`` (default ``[coverage, distance]``) may add, for a place
op and in the order listed, up to two more columns of the front:

- ``visibility``: AvgVis (Eq. 4), minimised as -AvgVis ("-avg_visibility"): every
  candidate's Vis(p_k, v_n) (Eq. 6) is cast once with the visibility model
  (``visibility.model.op_visibility``) and a combination's AvgVis is one popcount
  of the OR of its members' bits; each solution carries ``avg_visibility`` and the
  hypervolume's reference point gains AvgVis = 0. The deprecated
  ``optimize.visibility_objective: true`` means the same.
- ``distance_variance``: the variance over the K states of each camera's distance
  to the element's centroid (Eq. 9's terms before their mean), averaged over the
  combination's cameras (the paper's §6; ``selection.coverage.object_distance_variance``
  once per candidate, ``selection.problem.distance_variance_objective`` per
  combination), m^2; each solution carries ``distance_variance`` and the reference
  point gains camera.far^2. It reads ``trajectory.npz`` for the centroids.

- ``travel``: the supervising robots' total path length to the combination's
  viewpoints under the optimal assignment (each camera its own robot of its own
  model), from where the previous op's assignment.json left them (the fleet's
  starts before the first op): one distance field per robot
  (``fleet.TravelFields``: the 2D grid's Dijkstra for a ground robot, the 3D
  flight grid's for a drone), so a candidate's way is a lookup, and a
  combination's total a minimum over the injective maps of its cameras to the
  robots (``selection.problem.travel_objective``). The lengths are the grid
  paths' before allocate's line-of-sight shortening; the hypervolume's
  reference is the sum over the robots of their longest way to a candidate
  (plus a metre), and a combination no assignment can reach counts twice that.
  With it, optimize waits for the previous op's allocate (run-all schedules it so).

A mixed fleet's candidates carry their model: a combination takes at most as
many candidates of each model as the fleet has robots of it, in exact search
and in NSGA-II's chromosome (one segment of genes per model).

Pick ops have no element and keep two objectives, or three with ``travel``. Both methods take any of these
fronts; NSGA-II stays NSGA-II with three or four objectives unless
``optimize.algorithm`` asks for NSGA-III (``nsga3``: with more than two, ``auto``:
from four; pymoo's NSGA-III was measured no better on four, docs/choices.md),
and pareto.json's ``nsga2`` says which algorithm ran whenever there are more
than two objectives.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from rich.progress import Progress

from viewsel.adapt.intrusions import planned_intrusions
from viewsel.adapt.masks import visible_with
from viewsel.config.schema import RunConfig
from viewsel.config.seeds import rng_for, selection_seed
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.navigation.fleet import TravelFields, current_robots
from viewsel.records.docs import ParetoSet
from viewsel.records.op import Op
from viewsel.run.provenance import Outcome
from viewsel.selection import solvers
from viewsel.selection.coverage import object_distance_variance
from viewsel.selection.pareto import hv_reference, hypervolume
from viewsel.selection.problem import (ViewSelectionProblem, avg_visibility_objective, bounded_travel_objective,
                                       distance_variance_objective)
from viewsel.selection.solvers import count_combinations
from viewsel.visibility.model import op_visibility


OBJECTIVE_NAMES = {"visibility": "-avg_visibility", "distance_variance": "distance_variance", "travel": "travel"}
"""The extra objectives of ``optimize.objectives`` as pareto.json's ``objectives`` (the problem's columns) name them."""


def _solutions(combos, F, names: list[str]) -> list[dict]:
    """pareto.json's solution rows: candidates, coverage, distance, then each extra objective in column order
    (``avg_visibility`` from "-avg_visibility", ``distance_variance``); F (S, m) minimised objective rows."""
    out = []
    for c, f in zip(combos, F):
        row = {"candidates": [int(i) for i in c], "coverage": float(-f[0]), "distance": float(f[1])}
        for name, value in zip(names[2:], f[2:]):
            if name.startswith("-"):
                row[name[1:]] = float(-value)
            else:
                row[name] = float(value)
        out.append(row)
    return out


def _visibility_objective(op: Op, cfg: RunConfig, console=None):
    """(-AvgVis of combinations from every candidate's cast visibility, the element files it read beyond the
    op's own); with a progress bar over the states."""

    M = op.candidates.M
    with Progress(transient=True, console=console) as progress:
        task = progress.add_task(f"visibility objective {op.name} ({M} candidates)", total=op.trajectory.K)
        vis, files = op_visibility(op, cfg, op.candidates.cam2world, on_state=lambda i: progress.advance(task))
    ahead = planned_intrusions(cfg, op.name)
    if ahead:  # adapt.plan_ahead: the known intrusions hide what they hide
        tr = op.trajectory
        vis = visible_with(vis, ahead, op.candidates.cam2world, np.stack([tr.object_points(k) for k in range(tr.K)]),
                           tr.t, cfg.visibility.epsilon, float(op.poses.floor_z))
    return avg_visibility_objective(vis), files


def _pareto_json(cfg: RunConfig, kind: str, use_object: bool, problem, method: str, runs: dict, n_comb: int,
                 threshold_met: bool, combos, F: np.ndarray, ref: list[float]) -> dict:
    """pareto.json's content: the method, the front, its hypervolume and, where both ran, NSGA-II's share of exact's."""
    oc = cfg.optimize
    res = runs[method]
    hv = hypervolume(F, ref)
    out = {
        "method": method,
        "method_requested": oc.method,
        "kind": kind,
        "distance": "eq9_object_centroid" if use_object else "eq8_envelope_centroid",
        "objectives": problem.objective_names,
        "n_cameras": problem.n_cameras,
        "n_candidates": problem.n_candidates,
        "n_combinations": n_comb,
        "n_evaluations": res.n_evaluations,
        "coverage_threshold": oc.coverage_threshold,
        "threshold_met": threshold_met,
        "solutions": _solutions(combos, F, problem.objective_names),
        "hypervolume": hv,
        "hv_reference": ref,
    }
    if "nsga2" in runs:
        out["nsga2"] = runs["nsga2"].info
    if method == "nsga2" and "exact" in runs:
        ex = runs["exact"]
        hv_exact = hypervolume(ex.F, ref)
        out["exact_hypervolume"] = hv_exact
        out["nsga2_hv_share"] = hv / hv_exact if hv_exact > 0 else None
        out["exact_solutions"] = _solutions(ex.combos, ex.F, problem.objective_names)
    return out


def _distance_variance_objective(op: Op):
    """The distance variance (§6) of combinations, a function combos (S, n) int -> (S,) float, m^2: the mean of
    the members' variances over the K states of their distance to the element's centroid, computed once per
    candidate from candidates.npz's camera centres and ``records.arrays.Trajectory.object_centroids``."""
    cand = op.candidates
    return distance_variance_objective(object_distance_variance(cand.cam2world[:, :3, 3],
                                                                op.trajectory.object_centroids))


def _travel_objective(op: Op, cfg: RunConfig):
    """(the travel objective over combinations, its hypervolume reference in metres, the files it read): one
    distance field per supervising robot from where it stands before the op (``fleet.TravelFields``), each
    candidate's way a lookup, a combination's travel the optimal assignment's total
    (``selection.problem.travel_objective``)."""
    cand, poses = op.candidates, op.poses
    robots, prev = current_robots(op, cfg)
    fields = TravelFields(op, cfg, robots)
    pi = np.asarray(cand.pose_index, dtype=np.int64)
    model_of = np.zeros(cand.M, dtype=np.int64) if cand.model is None else np.asarray(cand.model, dtype=np.int64)
    cost = fields.cost(poses.base[pi], poses.arm[pi], model_of)
    read = [op.path("poses.npz"), op.path("env_ogm.npz"), op.scene_path, op.path("trajectory.npz")] + fields.read
    if prev is not None:
        read.append(prev)
    objective, ref = bounded_travel_objective(cost, np.array([r.model for r in robots], dtype=np.int64), model_of)
    return objective, ref, list(dict.fromkeys(read))


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Find the op's Pareto front; write ``pareto.json`` (the runner writes the manifest)."""
    t0 = time.perf_counter()
    op = Op(op_dir)
    cand = op.candidates
    oc = cfg.optimize
    kind = op.info.kind
    n_points = 8 * op.trajectory.K * op.trajectory.L
    use_object = kind == "place" and cand.has_target
    distance = cand.d_object if use_object else cand.d_envelope
    sup = cfg.robots.supervising
    N = sup.n_robots
    M = cand.M
    wanted = [o for o in oc.objectives[2:] if M > 0 and (kind == "place" or o == "travel")]
    with_vis = "visibility" in wanted
    with_var = "distance_variance" in wanted
    t_vis = time.perf_counter()
    vis_objective, vis_files = _visibility_objective(op, cfg, console) if with_vis else (None, [])
    t_vis = time.perf_counter() - t_vis
    var_objective = _distance_variance_objective(op) if with_var else None
    travel, travel_ref, travel_files = _travel_objective(op, cfg) if "travel" in wanted else (None, None, [])
    by_name = {"visibility": vis_objective, "distance_variance": var_objective, "travel": travel}
    extras = [(OBJECTIVE_NAMES[name], by_name[name]) for name in wanted]
    groups = {} if cand.model is None else {"groups": np.asarray(cand.model, dtype=np.int64),
                                            "group_sizes": sup.group_sizes}
    problem = ViewSelectionProblem(cand.coverage_mask, n_points, distance, N, extra_objectives=extras, **groups)
    n_comb = count_combinations(M, N, **groups)
    seed = int(rng_for(selection_seed(cfg), "optimize", op.name).integers(0, 2**31 - 1))
    method, runs = solvers.solve_configured(problem, oc, n_comb, seed, str(op.dir))
    res = runs[method]

    ref = hv_reference(oc.coverage_threshold, cfg.camera.far, extra=problem.objective_names[2:], travel=travel_ref)
    threshold_met = bool(res.combos)
    if threshold_met:
        combos, F = res.combos, res.F
    elif oc.allow_below_threshold:
        combos, F = [np.sort(res.best_combo)], res.best_F[None]
    else:
        raise ViewselError(
            f"{op.dir}: no combination of up to {N} of the {M} candidates reaches optimize.coverage_threshold = "
            f"{oc.coverage_threshold} ({method}); the best found has C(V) = {-res.best_F[0]:.4f} with candidates "
            f"{[int(i) for i in np.sort(res.best_combo)]} at d = {res.best_F[1]:.2f} m; lower the threshold, set "
            "optimize.allow_below_threshold to use it, or sample more poses (sample_poses.n_poses)")
    out = _pareto_json(cfg, kind, use_object, problem, method, runs, n_comb, threshold_met, combos, F, ref)
    with StagedOutputs(op.dir) as st:
        ParetoSet(out, st / "pareto.json").save(st / "pareto.json")
    wall = time.perf_counter() - t0
    timings = {name: round(r.wall_s, 6) for name, r in runs.items()}
    if with_vis:
        timings["visibility_objective"] = round(t_vis, 6)
    inputs = [op.path("op.json"), op.path("candidates.npz")]
    if with_vis:
        inputs += [op.path("trajectory.npz"), op.path("env_ogm.npz")] + vis_files
        if cfg.adapt.plan_ahead and cfg.adapt.intrusions:
            inputs.append(op.path("poses.npz"))  # the floor the known intrusions stand on
    elif with_var:
        inputs.append(op.path("trajectory.npz"))
    inputs = list(dict.fromkeys(inputs + travel_files))

    top = out["solutions"][0]
    note = "" if threshold_met else \
        f" (below the threshold {oc.coverage_threshold}: optimize.allow_below_threshold is set)"
    share = f"; NSGA-II reaches {out['nsga2_hv_share']:.4f} of the exact hypervolume" \
        if out.get("nsga2_hv_share") is not None else ""
    vis = f", AvgVis {top['avg_visibility']:.3f}" if "avg_visibility" in top else ""
    if "distance_variance" in top:
        vis += f", distance variance {top['distance_variance']:.3f} m^2"
    if "travel" in top:
        vis += f", travel {top['travel']:.2f} m"
    message = (f"optimize {op.name}: {method} over {n_comb:,} combinations of {M} candidates (N = {N}): "
               f"{len(combos)} Pareto solution(s), best C(V) = {top['coverage']:.4f} at d = {top['distance']:.2f} m"
               f"{vis}{note}"
               f"{share}; wrote pareto.json ({wall:.2f} s)")
    return Outcome(message, inputs=inputs,
                   outputs=[op.path("pareto.json")],
                   extra={"timings_s": timings, "n_evaluations": {k: r.n_evaluations for k, r in runs.items()}})
