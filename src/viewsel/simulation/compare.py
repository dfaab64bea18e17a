"""The render against the grid estimate (paper §5): every Pareto solution's cameras rendered, and the Spearman rank correlation of rendered and estimated AvgVis."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class FrontCameras:
    """The cameras of every Pareto solution as ``simulate.all_solutions`` renders them: the assigned solution's
    with the frames, every other solution's on their own, its supervising robots standing at its viewpoints."""

    candidates: list[list[int]]
    """per Pareto solution j, its candidates (indices into candidates.npz)"""
    columns: list[list[int]]
    """per solution j, its cameras' columns in ``Renders.visibility``: the assigned solution's are the assigned
    cameras' columns 0 .. N-1 (assignment.json's ``viewpoints`` order), every other solution's its own columns
    N, N+1, ... in solution order"""
    groups: list[list[dict]]
    """per solution other than the assigned one, in column order, its cameras (``records.arrays.camera_entries``: each
    with ``cam2world``, ``base`` (x, y, yaw) and ``arm``): rendered together, the supervising robots moved to
    these viewpoints first"""

    @property
    def extra(self) -> list[np.ndarray]:
        """(4, 4) cam2world of every group's cameras, column N onwards."""
        return [np.asarray(c["cam2world"], dtype=np.float64) for g in self.groups for c in g]


def front_cameras(combos: list[list[int]], entries: list[list[dict]], viewpoints: list[dict]) -> FrontCameras:
    """Map every Pareto solution's cameras to render columns.

    combos : per solution its candidates; entries : per solution ``records.arrays.camera_entries`` of them (each with
    ``candidate``, ``cam2world`` (4, 4) metres, ``base``, ``arm``); viewpoints : assignment.json's. The assigned
    solution is the one whose cameras are exactly the viewpoints (the same candidates at the same poses); its
    cameras are the assigned ones, rendered once with the frames. Every other solution's cameras get columns of
    their own, since its robots stand elsewhere and hide other things.
    """
    column: dict[int, int] = {}
    for n, v in enumerate(viewpoints):
        if v.get("candidate") is not None:
            column.setdefault(int(v["candidate"]), n)
    poses = {c: np.asarray(viewpoints[n]["cam2world"], dtype=np.float64) for c, n in column.items()}

    def assigned(cams: list[dict]) -> bool:
        return len(cams) == len(viewpoints) and len({int(c["candidate"]) for c in cams}) == len(cams) and all(
            int(c["candidate"]) in column and np.allclose(poses[int(c["candidate"])], c["cam2world"], atol=1e-9)
            for c in cams)

    columns, groups, nxt = [], [], len(viewpoints)
    for cams in entries:
        if assigned(cams):
            columns.append([column[int(c["candidate"])] for c in cams])
            continue
        columns.append(list(range(nxt, nxt + len(cams))))
        groups.append(list(cams))
        nxt += len(cams)
    return FrontCameras([list(map(int, c)) for c in combos], columns, groups)


def spearman(grid: np.ndarray, rendered: np.ndarray) -> Optional[float]:
    """Spearman's rank correlation of two scores of the same solutions (scipy.stats.spearmanr, ties ranked by
    their mean rank); None for fewer than two solutions or where either score is constant (no ranking).

    grid, rendered : (J,) the solutions' AvgVis, shares of points in [0, 1].
    """
    from scipy.stats import spearmanr

    grid, rendered = np.asarray(grid, dtype=np.float64), np.asarray(rendered, dtype=np.float64)
    if len(grid) < 2 or np.ptp(grid) == 0 or np.ptp(rendered) == 0:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rho = float(spearmanr(grid, rendered).statistic)
    return rho if np.isfinite(rho) else None


def compare_solutions(front: FrontCameras, rendered_vis: np.ndarray, grid_per_state: np.ndarray,
                      states: np.ndarray, ranking: list[int], chosen: int) -> dict:
    """simulation.json's ``solutions``: every Pareto solution's rendered AvgVis beside its grid estimate.

    rendered_vis : (S, P, C) bool, target point p shown by render column c at rendered state s;
    grid_per_state : (J, K) float, visibility.npz's ``solution_vis_per_state`` (Eq. 7, shares in [0, 1]);
    states : (S,) the rendered trajectory states; ranking : selection.json's ranking (best first);
    chosen : selection.json's ``solution``, the one the grid ranking chose.
    Each row has the grid AvgVis at the rendered states (like for like with the render) and over all K states
    (Eq. 4, what the visibility stage ranked by); ``spearman_rho`` correlates the first with the rendered
    AvgVis, ``spearman_rho_all_states`` the second. The render's best is the solution with the highest
    rendered AvgVis, ties going to the earliest in ``ranking``; ``gap`` is its rendered AvgVis minus the
    chosen solution's (0 when they are the same).
    """
    grid_all = np.asarray(grid_per_state, dtype=np.float64)
    grid, full = grid_all[:, states].mean(axis=1), grid_all.mean(axis=1)
    rendered = np.array([rendered_vis[:, :, cols].any(axis=2).mean(axis=1).mean() for cols in front.columns])
    rows = [{"solution": j, "candidates": front.candidates[j], "grid_avg": round(float(grid[j]), 6),
             "grid_avg_all_states": round(float(full[j]), 6), "rendered_avg": round(float(rendered[j]), 6),
             "difference": round(float(rendered[j] - grid[j]), 6)}
            for j in range(len(front.columns))]
    order = [j for j in ranking if 0 <= j < len(rows)] + [j for j in range(len(rows)) if j not in ranking]
    best = max(order, key=lambda j: (rows[j]["rendered_avg"], -order.index(j)))
    rho, rho_all = spearman(grid, rendered), spearman(full, rendered)
    return {
        "n_solutions": len(rows),
        "n_cameras": int(rendered_vis.shape[2]),
        "rows": rows,
        "spearman_rho": None if rho is None else round(rho, 6),
        "spearman_rho_all_states": None if rho_all is None else round(rho_all, 6),
        "grid_choice": int(chosen),
        "grid_choice_rendered_avg": rows[chosen]["rendered_avg"],
        "render_best": int(best),
        "render_best_rendered_avg": rows[best]["rendered_avg"],
        "gap": round(rows[best]["rendered_avg"] - rows[chosen]["rendered_avg"], 6),
    }
