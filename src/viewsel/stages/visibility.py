"""Stage `visibility` (paper §4.1.4, §4.4.2): ray-cast visibility of the held element and the final selection.

Reads an op's ``pareto.json``, ``candidates.npz``, ``poses.npz``,
``trajectory.npz`` and ``env_ogm.npz``; writes ``selection.json``,
``visibility.npz`` (the runner writes ``visibility.manifest.json`` from what it returns).

For a place (the trajectory holds an element: ``object_index`` >= 0 and P > 0),
every distinct camera of the Pareto front is ray-cast once
(``visibility.model``) against each per-state grid M(theta_i) (Eq. 5: M(E) plus the surface voxels of every box
at state i, the held element's box included; with ``visibility.element_model:
surface`` the element occupies the voxels of its own mesh surfaces at state i
instead of its box's, read from ``bim/meshes/``), for the target points
``object2world[i] @ object_points_local``; Vis(p, v) follows Eq. 6 as defined
in ``visibility.model`` (first occupied voxel on the segment camera -> p, its centre
within ``visibility.epsilon`` of p; a clear segment is measured at p's own
voxel). A solution's Vis per state (Eq. 7) ORs its cameras' masks, AvgVis
(Eq. 4) averages them over the states. The selected solution has the highest
AvgVis; ties go to higher coverage, then smaller distance, then the smaller
candidate indices. For a pick nothing is cast: the solution with the highest
coverage wins, ties to smaller distance, then smaller candidate indices.

With ``adapt.plan_ahead`` the op's known intrusions (``adapt.intrusions``) hide, while they are there, what
they hide (``adapt.masks.visible_with``).

With ``visibility.model: mesh`` Eq. 6 is judged on the true geometry instead
(``visibility.model.mesh_visibility_masks``: the meshes standing during the op,
the robot's link boxes and the element's own mesh at state i, the first surface
on the segment within ``visibility.epsilon`` of p); with
``visibility.occluding_robots`` too, a solution's Vis per state also lets the
supervising robots at its other viewpoints hide points
(``visibility.model.combination_visibility_with_robots``), while
``visibility.npz``'s ``visible`` stays each camera's own.

``selection.json`` (docs/formats.md): ``solution`` (index into pareto.json),
``kind``, ``selected_by``, ``cameras`` (each: ``candidate``, ``cam2world``,
``base`` [x, y, yaw], ``arm``, ``d_envelope``, for a place ``d_object``, and
where pareto.json's objectives hold ``distance_variance``, ``d_object_std`` and
``d_object_variance``: the spread of the camera's distance to the element's
centroid over the states), ``metrics`` (``coverage`` C(V) from the OR of the
coverage masks, ``distance`` the objective: mean d_object for a place (Eq. 9),
mean d_envelope for a pick (Eq. 8); for a place also ``avg_visibility``,
``visibility_per_state`` (K,), ``target_coverage`` of the OR of the target
masks and, with the ``distance_variance`` objective, ``distance_variance``;
for a pick ``avg_visibility`` is null), ``visibility`` (``epsilon``, ``voxel_size``,
``raycaster``, ``element_model``, for the mesh model ``model`` (and ``occluding_robots`` when set),
``n_points``, ``n_states``, ``n_cameras_cast``, and ``camera``: the view it used, ``sensor``, ``fov_h_deg``,
``fov_v_deg``, ``near``, ``far``), ``ranking``
(every solution index, best first, so `allocate` can fall back in order) and
``ranking_avg_visibility`` (each ranked solution's AvgVis, null for a pick).

``visibility.npz``:
- ``camera_candidates`` (C,) int64: the distinct candidates of the front, ascending (indices into candidates.npz);
- ``visible`` (C, K, P) bool: Vis(p_k, v_n) of every target point at every state from each of those cameras;
- ``solution_cameras`` (S, N) int64: each solution's cameras as rows of ``camera_candidates``, -1 padding;
- ``solution_avg_visibility`` (S,) float64: AvgVis of each solution (NaN for a pick);
- ``solution_vis_per_state`` (S, K) float64: Vis of each solution at each state (NaN for a pick);
- ``ranking`` (S,) int64: solution indices, best first;
- ``epsilon`` () float64, metres.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from viewsel.adapt.intrusions import planned_intrusions
from viewsel.adapt.masks import visible_with
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.records.arrays import VisibilityArrays, camera_entries
from viewsel.records.docs import Selection
from viewsel.records.op import Op
from viewsel.run.provenance import Outcome
from viewsel.run.registry import stage
from viewsel.selection.coverage import combination_coverage, object_distance_variance
from viewsel.selection.ranking import rank_solutions
from viewsel.visibility.model import (combination_visibility, combination_visibility_with_robots, op_robot_boxes,
                                      op_visibility)

STAGE = "visibility"


def _front(op: Op) -> tuple[list[list[int]], np.ndarray, np.ndarray]:
    """The Pareto solutions as lists of candidate indices, the distinct cameras among them (C,) and each
    solution's cameras as rows of those (S, N), -1 padding."""
    solutions = op.pareto.combos
    if not solutions:
        raise ViewselError(f"{op.path('pareto.json')}: the Pareto front of {op.name} is empty; re-run optimize, "
                           "e.g. with a lower optimize.coverage_threshold or optimize.allow_below_threshold: true")
    camera_candidates = np.array(sorted({c for s in solutions for c in s}), dtype=np.int64)
    row_of = {int(c): r for r, c in enumerate(camera_candidates)}
    solution_cameras = np.full((len(solutions), max(len(s) for s in solutions)), -1, dtype=np.int64)
    for j, s in enumerate(solutions):
        solution_cameras[j, :len(s)] = [row_of[c] for c in s]
    return solutions, camera_candidates, solution_cameras


def _visibility_record(op: Op, cfg: RunConfig, P: int, K: int, n_cast: int) -> dict:
    """selection.json's ``visibility``: the model's settings and sizes. ``model`` (and ``occluding_robots``) are
    written only for the mesh model, so the default's selection.json keeps its bytes."""
    vc = cfg.visibility
    out = {"epsilon": float(vc.epsilon), "voxel_size": float(op.grid.voxel_size), "raycaster": vc.raycaster,
           "element_model": vc.element_model}
    if vc.model == "mesh":
        out["model"] = "mesh"
        if vc.occluding_robots:
            out["occluding_robots"] = True
    out.update({"n_points": int(P), "n_states": int(K), "n_cameras_cast": int(n_cast)})
    cam = cfg.camera  # the view Eq. 2 and Eq. 6 judged by (filter's masks came from the same: the CLI checks it)
    out["camera"] = {"sensor": cam.sensor, "fov_h_deg": round(float(np.degrees(cam.fov_h)), 9),
                     "fov_v_deg": round(float(np.degrees(cam.fov_v)), 9), "near": float(cam.near), "far": float(cam.far)}
    return out


def select(op: Op, cfg: RunConfig, on_state: Optional[Callable[[int], None]] = None) -> tuple[dict, dict, list[Path]]:
    """Compute visibility of the front and pick the solution: (selection.json data, visibility.npz arrays, the
    files read beyond the op folder)."""
    cand, tr = op.candidates, op.trajectory
    solutions, camera_candidates, solution_cameras = _front(op)
    S, K, P = len(solutions), tr.K, tr.P
    is_place = tr.holds_element
    files: list[Path] = []
    if is_place:
        visible, files = op_visibility(op, cfg, cand.cam2world[camera_candidates], on_state)
        ahead = planned_intrusions(cfg, op.name)
        if ahead:  # adapt.plan_ahead: the known intrusions hide what they hide (adapt.masks)
            points = np.stack([tr.object_points(k) for k in range(K)])
            visible = visible_with(visible, ahead, cand.cam2world[camera_candidates], points, tr.t,
                                   cfg.visibility.epsilon, float(op.poses.floor_z))
        if cfg.visibility.model == "mesh" and cfg.visibility.occluding_robots:
            boxes, urdf = op_robot_boxes(op, cfg, camera_candidates)
            vis_per_state = combination_visibility_with_robots(
                visible, solution_cameras, cand.cam2world[camera_candidates], tr.object2world,
                tr.object_points_local, cfg.visibility.epsilon, boxes)  # Eq. 7, the other robots hiding points too
            files += urdf
        else:
            vis_per_state = combination_visibility(visible, solution_cameras)  # Eq. 7
        avg_vis = vis_per_state.mean(axis=1)  # Eq. 4
    else:
        visible = np.zeros((len(camera_candidates), K, 0), dtype=bool)
        vis_per_state = np.full((S, K), np.nan)
        avg_vis = np.full(S, np.nan)

    coverage = np.array([combination_coverage(cand.coverage_mask, s, 8 * K * tr.L) for s in solutions])  # Eq. 3
    distance = np.array([float(np.mean(cand.distance[s])) for s in solutions])
    ranking = rank_solutions(is_place, coverage, distance, avg_vis, solutions)
    best = ranking[0]

    metrics: dict = {"coverage": float(coverage[best]), "distance": float(distance[best])}
    if is_place:
        metrics["avg_visibility"] = float(avg_vis[best])
        metrics["visibility_per_state"] = vis_per_state[best].tolist()
        metrics["target_coverage"] = combination_coverage(cand.target_mask, solutions[best], 8 * K)
    else:
        metrics["avg_visibility"] = None
    cameras = camera_entries(cand, op.poses, solutions[best])
    if is_place and "distance_variance" in (op.pareto.get("objectives") or []):
        # the front was taken over the distance variance (§6): report it, and each camera's spread behind it
        var = object_distance_variance(cand.cam2world[solutions[best]][:, :3, 3], tr.object_centroids)
        for cam, v in zip(cameras, var):
            cam["d_object_std"] = float(np.sqrt(v))
            cam["d_object_variance"] = float(v)
        metrics["distance_variance"] = float(var.mean())
    selection = {
        "op": op.name,
        "kind": op.info.get("kind"),
        "solution": int(best),
        "selected_by": "avg_visibility" if is_place else "coverage",
        "cameras": cameras,
        "metrics": metrics,
        "visibility": _visibility_record(op, cfg, P, K, len(camera_candidates) if is_place else 0),
        "ranking": [int(j) for j in ranking],
        "ranking_avg_visibility": [float(avg_vis[j]) if is_place else None for j in ranking],
    }
    arrays = VisibilityArrays(camera_candidates=camera_candidates, visible=visible, solution_cameras=solution_cameras,
                              solution_avg_visibility=avg_vis, solution_vis_per_state=vis_per_state,
                              ranking=np.asarray(ranking, dtype=np.int64), epsilon=np.float64(cfg.visibility.epsilon))
    return selection, arrays, files


# --------------------------------------------------------------------------- the stage


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """`viewsel visibility OP_DIR`: write selection.json and visibility.npz; returns their Outcome.

    A progress bar over the camera views shows on ``console`` (a rich Console; default: stderr); pass run-all's
    console so the bar nests in its display.
    """
    op = Op(op_dir)
    op.candidates.check_poses(op.poses)
    n_cams = len({c for s in op.pareto.combos for c in s})
    K = op.trajectory.K
    if op.trajectory.holds_element:
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
        with Progress(*columns, console=console if console is not None else Console(stderr=True),
                      transient=True) as progress:
            task = progress.add_task(f"visibility {op.name}: camera views ({n_cams} cameras x {K} states)",
                                     total=n_cams * K)
            selection, arrays, files = select(op, cfg, on_state=lambda i: progress.advance(task, n_cams))
    else:
        selection, arrays, files = select(op, cfg)
    outputs = ("selection.json", "visibility.npz")
    with StagedOutputs(op.dir) as st:
        Selection(selection, st / "selection.json").save(st / "selection.json")
        arrays.save(st / "visibility.npz")
    declared = [op.path(f) for f in stage(STAGE).inputs]  # the registry's, then the earlier ops' it cast against
    inputs = declared + [f for f in files if f not in declared]
    m = selection["metrics"]
    cams = ", ".join(f"{c['candidate']}" for c in selection["cameras"])
    head = f"visibility {op.name}: solution {selection['solution']} of {len(selection['ranking'])} (cameras {cams}), " \
           f"C(V) = {m['coverage']:.3f}, d = {m['distance']:.2f} m"
    if op.trajectory.holds_element:
        head += f", AvgVis = {m['avg_visibility']:.3f} over {K} states ({n_cams} cameras cast)"
    message = head + f"; wrote {op.path('selection.json')}"
    return Outcome(message, inputs=inputs, outputs=[op.path(f) for f in outputs])
