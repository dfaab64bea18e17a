"""Stage `visibility` (paper §4.1.4, §4.4.2): ray-cast visibility of the held element and the final selection.

Reads an op's ``pareto.json``, ``candidates.npz``, ``poses.npz``,
``trajectory.npz`` and ``env_ogm.npz``; writes ``selection.json``,
``visibility.npz`` and ``visibility.manifest.json``.

For a place (the trajectory holds an element: ``object_index`` >= 0 and P > 0),
every distinct camera of the Pareto front is ray-cast once against each
per-state grid M(theta_i) (Eq. 5: M(E) plus the surface voxels of every box
at state i, the held element's box included; with ``visibility.element_model:
surface`` the element occupies the voxels of its own mesh surfaces at state i
instead of its box's, read from ``bim/meshes/``), for the target points
``object2world[i] @ object_points_local``; Vis(p, v) follows Eq. 6 as defined
in ``raycast`` (first occupied voxel on the segment camera -> p, its centre
within ``visibility.epsilon`` of p; a clear segment is measured at p's own
voxel). A solution's Vis per state (Eq. 7) ORs its cameras' masks, AvgVis
(Eq. 4) averages them over the states. The selected solution has the highest
AvgVis; ties go to higher coverage, then smaller distance, then the smaller
candidate indices. For a pick nothing is cast: the solution with the highest
coverage wins, ties to smaller distance, then smaller candidate indices.

``selection.json`` (DESIGN §4): ``solution`` (index into pareto.json),
``kind``, ``selected_by``, ``cameras`` (each: ``candidate``, ``cam2world``,
``base`` [x, y, yaw], ``arm``, ``d_envelope`` and for a place ``d_object``),
``metrics`` (``coverage`` C(V) from the OR of the coverage masks, ``distance``
the objective: mean d_object for a place (Eq. 9), mean d_envelope for a pick
(Eq. 8); for a place also ``avg_visibility``, ``visibility_per_state`` (K,)
and ``target_coverage`` of the OR of the target masks; for a pick
``avg_visibility`` is null), ``visibility`` (``epsilon``, ``voxel_size``,
``raycaster``, ``element_model``, ``n_points``, ``n_states``, ``n_cameras_cast``), ``ranking``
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

import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from .artifacts import (StagedOutputs, read_json, read_npz, require_op_dir, run_dir_of_op, write_json,
                        write_manifest, write_npz)
from .config import RunConfig
from .errors import ViewselError
from .ogm import Grid, load_grid
from . import raycast

STAGE = "visibility"


# --------------------------------------------------------------------------- inputs


class OpInputs:
    """The files of one op that visibility reads, checked, with the fix named in every error."""

    def __init__(self, op_dir: Path):
        self.op_dir = op_dir = require_op_dir(op_dir)
        self.op = read_json(op_dir / "op.json", "op", required=("kind",))
        self.trajectory = read_npz(
            op_dir / "trajectory.npz", "trajectory",
            required=("box_center", "box_rotation", "box_extent", "object_index", "object2world", "object_points_local"),
            hint=f"run `viewsel plan {op_dir.parent.parent}` first")
        self.env: Grid = load_grid(op_dir / "env_ogm.npz")
        self.candidates = read_npz(
            op_dir / "candidates.npz", "candidates",
            required=("pose_index", "cam2world", "coverage_mask", "d_envelope"),
            hint=f"run `viewsel filter {op_dir}` first (then optimize)")
        self.pareto = read_json(op_dir / "pareto.json", "pareto", required=("solutions",),
                                hint=f"run `viewsel optimize {op_dir}` first")
        self.poses = read_npz(op_dir / "poses.npz", "poses", required=("base", "arm"),
                              hint=f"run `viewsel sample-poses {op_dir}` first")
        tr = self.trajectory
        self.K, self.L = tr["box_center"].shape[:2]
        self.P = len(tr["object_points_local"])
        self.is_place = int(tr["object_index"]) >= 0 and self.P > 0
        self.paths = [op_dir / f for f in ("op.json", "trajectory.npz", "env_ogm.npz", "candidates.npz",
                                           "pareto.json", "poses.npz")]
        self._check()

    def element_surface(self, cfg: RunConfig) -> Optional[np.ndarray]:
        """The held element's surface points for ``visibility.element_model: surface`` (else None); adds its files to ``paths``."""
        surface, files = element_surface(self.op_dir, self.op, self.trajectory, self.env, cfg)
        self.paths += [f for f in files if f not in self.paths]
        return surface

    def _check(self) -> None:
        cand, name = self.candidates, self.op_dir.name
        M = len(cand["pose_index"])
        n_bits = 8 * self.K * self.L
        if cand["coverage_mask"].shape != (M, -(-n_bits // 8)):
            raise ViewselError(f"{self.op_dir / 'candidates.npz'}: coverage_mask has shape {cand['coverage_mask'].shape}, "
                               f"expected ({M}, {-(-n_bits // 8)}) for K = {self.K}, L = {self.L}; re-run filter")
        if self.is_place:
            missing = [k for k in ("target_mask", "d_object") if k not in cand]
            if missing:
                raise ViewselError(f"{self.op_dir / 'candidates.npz'}: a place op needs {', '.join(missing)}; re-run filter")
            if cand["target_mask"].shape != (M, self.K):
                raise ViewselError(f"{self.op_dir / 'candidates.npz'}: target_mask has shape {cand['target_mask'].shape}, "
                                   f"expected ({M}, {self.K}) (8 K corner bits); re-run filter")
        solutions = self.pareto["solutions"]
        if not solutions:
            raise ViewselError(f"{self.op_dir / 'pareto.json'}: the Pareto front of {name} is empty; re-run optimize, "
                               "e.g. with a lower optimize.coverage_threshold or optimize.allow_below_threshold: true")
        n_poses = len(self.poses["base"])
        if np.any(cand["pose_index"] >= n_poses) or np.any(cand["pose_index"] < 0):
            raise ViewselError(f"{self.op_dir / 'candidates.npz'}: pose_index points outside poses.npz ({n_poses} poses); "
                               "re-run filter")
        for j, sol in enumerate(solutions):
            c = sol.get("candidates")
            if not c or any((not isinstance(x, int)) or x < 0 or x >= M for x in c):
                raise ViewselError(f"{self.op_dir / 'pareto.json'}: solution {j} has candidates {c!r}, expected "
                                   f"indices into candidates.npz's {M} candidates; re-run optimize")


# --------------------------------------------------------------------------- computation


def element_object(op_dir: Path, op: dict, tr: dict, cfg: RunConfig):
    """The held element's scene object for ``visibility.element_model: surface`` and the files it comes from.

    (None, []) unless that model is set and the op holds an element; the object is the op's material (op.json
    ``material``), its mesh in RUN_DIR/bim/meshes/.
    """
    if cfg.visibility.element_model != "surface" or int(tr["object_index"]) < 0 or len(tr["object_points_local"]) == 0:
        return None, []
    from .bim.scene import SCENE_FILE, load_scene

    run_dir = run_dir_of_op(op_dir)
    name = op.get("material")
    if not name:
        raise ViewselError(f"{op_dir / 'op.json'}: no 'material' to take the element's mesh from "
                           "(visibility.element_model: surface); re-run `viewsel plan`, or set element_model: obb")
    obj = load_scene(run_dir).by_name(str(name))
    return obj, [run_dir / "bim" / SCENE_FILE, run_dir / "bim" / obj.mesh]


def element_surface(op_dir: Path, op: dict, tr: dict, env: Grid, cfg: RunConfig) -> tuple[Optional[np.ndarray], list[Path]]:
    """Points on the held element's mesh in its own frame, half a voxel apart, and the files they came from.

    (None, []) unless ``element_object`` finds one. The mesh is sampled as extract-bim samples M(E)'s meshes,
    so the moving element occupies its voxels the way the materials on the rack do.
    """
    from .bim.scene import sample_surface

    obj, files = element_object(op_dir, op, tr, cfg)
    if obj is None:
        return None, []
    V, F = obj.mesh_local()
    return sample_surface(V, F, env.voxel_size / 2.0), files


def candidate_visibility(op_dir: Path | str, cfg: RunConfig, candidates: Sequence[int],
                         on_state: Optional[Callable[[int], None]] = None,
                         files_read: Optional[list[Path]] = None) -> np.ndarray:
    """Vis(p_k, v_n) (Eq. 6) of the op's target points from the given candidates at every state.

    candidates : (n,) indices into the op's candidates.npz.
    returns : (n, K, P) bool (P = 0 for a pick).
    The op's op.json, trajectory.npz, env_ogm.npz and candidates.npz are read, and with
    ``visibility.element_model: surface`` the element's mesh; ``files_read``, where given, gets the files read
    beyond the op folder (for a manifest). ``raycast.visibility_masks`` is the same computation on arrays, and
    ``raycast.avg_visibility_objective`` turns its result into -AvgVis of combinations.
    """
    op_dir = require_op_dir(op_dir)
    tr = read_npz(op_dir / "trajectory.npz", "trajectory",
                  required=("box_center", "box_rotation", "box_extent", "object2world", "object_points_local"),
                  hint=f"run `viewsel plan {op_dir.parent.parent}` first")
    cand = read_npz(op_dir / "candidates.npz", "candidates", required=("cam2world",),
                    hint=f"run `viewsel filter {op_dir}` first")
    idx = np.asarray(candidates, dtype=np.int64).reshape(-1)
    if np.any(idx < 0) or np.any(idx >= len(cand["cam2world"])):
        raise ViewselError(f"{op_dir / 'candidates.npz'}: candidate indices {idx.tolist()} outside 0..{len(cand['cam2world']) - 1}")
    env = load_grid(op_dir / "env_ogm.npz")
    op = read_json(op_dir / "op.json", "op", hint="re-run `viewsel plan`")
    surface, files = element_surface(op_dir, op, tr, env, cfg)
    if files_read is not None:
        files_read += files
    return _masks(env, tr, cand["cam2world"][idx], cfg, on_state, surface)


def _masks(env: Grid, tr: dict, cam2world: np.ndarray, cfg: RunConfig,
           on_state: Optional[Callable[[int], None]], surface: Optional[np.ndarray] = None) -> np.ndarray:
    """raycast.visibility_masks on the op's arrays; with ``surface`` the element's box is left out of the boxes."""
    cam = cfg.camera
    centre, rotation, extent = tr["box_center"], tr["box_rotation"], tr["box_extent"]
    if surface is not None:
        keep = np.arange(len(extent)) != int(tr["object_index"])
        centre, rotation, extent = centre[:, keep], rotation[:, keep], extent[keep]
    return raycast.visibility_masks(
        env, centre, rotation, extent, tr["object2world"], tr["object_points_local"],
        cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far, cfg.visibility.epsilon,
        raycaster=cfg.visibility.raycaster, on_state=on_state, element_surface_local=surface)


def _union_share(packed: np.ndarray, rows: Sequence[int], n_bits: int) -> float:
    """Share of n_bits points set in the OR of the packed masks of the given rows."""
    union = np.bitwise_or.reduce(packed[np.asarray(rows, dtype=np.int64)], axis=0)
    return int(np.unpackbits(union, count=n_bits).sum()) / n_bits


def _rank(is_place: bool, coverage: np.ndarray, distance: np.ndarray, avg_vis: np.ndarray,
          solutions: list[list[int]]) -> list[int]:
    """Solution indices, best first (§4.4.2): AvgVis for a place, else coverage; then coverage, distance, indices."""
    def key(j):
        head = (-avg_vis[j],) if is_place else ()
        return head + (-coverage[j], distance[j], tuple(sorted(solutions[j])))

    return sorted(range(len(solutions)), key=key)


def select(inputs: OpInputs, cfg: RunConfig, on_state: Optional[Callable[[int], None]] = None) -> tuple[dict, dict]:
    """Compute visibility of the front and pick the solution; returns (selection.json data, visibility.npz arrays)."""
    cand, tr = inputs.candidates, inputs.trajectory
    solutions = [[int(c) for c in s["candidates"]] for s in inputs.pareto["solutions"]]
    S = len(solutions)
    camera_candidates = np.array(sorted({c for s in solutions for c in s}), dtype=np.int64)
    row_of = {int(c): r for r, c in enumerate(camera_candidates)}
    N = max(len(s) for s in solutions)
    solution_cameras = np.full((S, N), -1, dtype=np.int64)
    for j, s in enumerate(solutions):
        solution_cameras[j, :len(s)] = [row_of[c] for c in s]

    K, L, P = inputs.K, inputs.L, inputs.P
    if inputs.is_place:
        visible = _masks(inputs.env, tr, cand["cam2world"][camera_candidates], cfg, on_state,
                         inputs.element_surface(cfg))
        vis_per_state = raycast.combination_visibility(visible, solution_cameras)
        avg_vis = vis_per_state.mean(axis=1)
    else:
        visible = np.zeros((len(camera_candidates), K, 0), dtype=bool)
        vis_per_state = np.full((S, K), np.nan)
        avg_vis = np.full(S, np.nan)

    n_env_bits = 8 * K * L
    coverage = np.array([_union_share(cand["coverage_mask"], s, n_env_bits) for s in solutions])
    per_camera_distance = cand["d_object"] if inputs.is_place else cand["d_envelope"]
    distance = np.array([float(np.mean(per_camera_distance[s])) for s in solutions])
    ranking = _rank(inputs.is_place, coverage, distance, avg_vis, solutions)
    best = ranking[0]

    cameras = []
    for c in solutions[best]:
        pi = int(cand["pose_index"][c])
        cam = {"candidate": c, "cam2world": cand["cam2world"][c].tolist(), "base": inputs.poses["base"][pi].tolist(),
               "arm": inputs.poses["arm"][pi].tolist(), "d_envelope": float(cand["d_envelope"][c])}
        if inputs.is_place:
            cam["d_object"] = float(cand["d_object"][c])
        cameras.append(cam)
    metrics: dict = {"coverage": float(coverage[best]), "distance": float(distance[best])}
    if inputs.is_place:
        metrics["avg_visibility"] = float(avg_vis[best])
        metrics["visibility_per_state"] = vis_per_state[best].tolist()
        metrics["target_coverage"] = _union_share(cand["target_mask"], solutions[best], 8 * K)
    else:
        metrics["avg_visibility"] = None
    selection = {
        "op": inputs.op_dir.name,
        "kind": inputs.op.get("kind"),
        "solution": int(best),
        "selected_by": "avg_visibility" if inputs.is_place else "coverage",
        "cameras": cameras,
        "metrics": metrics,
        "visibility": {"epsilon": float(cfg.visibility.epsilon), "voxel_size": float(inputs.env.voxel_size),
                       "raycaster": cfg.visibility.raycaster, "element_model": cfg.visibility.element_model,
                       "n_points": int(P), "n_states": int(K),
                       "n_cameras_cast": int(len(camera_candidates)) if inputs.is_place else 0},
        "ranking": [int(j) for j in ranking],
        "ranking_avg_visibility": [float(avg_vis[j]) if inputs.is_place else None for j in ranking],
    }
    arrays = {"camera_candidates": camera_candidates, "visible": visible, "solution_cameras": solution_cameras,
              "solution_avg_visibility": avg_vis, "solution_vis_per_state": vis_per_state,
              "ranking": np.asarray(ranking, dtype=np.int64), "epsilon": np.float64(cfg.visibility.epsilon)}
    return selection, arrays


# --------------------------------------------------------------------------- the stage


def run(op_dir: Path, cfg: RunConfig, show_progress: bool = True, console=None) -> str:
    """`viewsel visibility OP_DIR`: write selection.json, visibility.npz and visibility.manifest.json; returns a summary line.

    A progress bar over the camera views shows on ``console`` (a rich Console; default: stderr) unless
    ``show_progress`` is False; pass run-all's console so the bar nests in its display.
    """
    t0 = time.perf_counter()
    op_dir = Path(op_dir)
    inputs = OpInputs(op_dir)
    n_cams = len({int(c) for s in inputs.pareto["solutions"] for c in s["candidates"]})
    if inputs.is_place and show_progress:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
        with Progress(*columns, console=console if console is not None else Console(stderr=True),
                      transient=True) as progress:
            task = progress.add_task(f"visibility {op_dir.name}: camera views ({n_cams} cameras x {inputs.K} states)",
                                     total=n_cams * inputs.K)
            selection, arrays = select(inputs, cfg, on_state=lambda i: progress.advance(task, n_cams))
    else:
        selection, arrays = select(inputs, cfg)
    outputs = ("selection.json", "visibility.npz")
    with StagedOutputs(op_dir) as st:
        write_json(st / "selection.json", "selection", selection)
        write_npz(st / "visibility.npz", "visibility", **arrays)
    wall = time.perf_counter() - t0
    write_manifest(op_dir / f"{STAGE}.manifest.json", STAGE, cfg.section(STAGE), inputs.paths,
                   [op_dir / f for f in outputs], wall)
    m = selection["metrics"]
    cams = ", ".join(f"{c['candidate']}" for c in selection["cameras"])
    head = f"visibility {op_dir.name}: solution {selection['solution']} of {len(selection['ranking'])} (cameras {cams}), " \
           f"C(V) = {m['coverage']:.3f}, d = {m['distance']:.2f} m"
    if inputs.is_place:
        head += f", AvgVis = {m['avg_visibility']:.3f} over {inputs.K} states ({n_cams} cameras cast)"
    return head + f"; wrote {op_dir / 'selection.json'}"
