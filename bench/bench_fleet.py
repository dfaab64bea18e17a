"""Benchmark: a mixed fleet's path costs and the travel objective.

On a synthetic 15 x 15 x 4 m site at 0.05 m voxels (a floor slab, 40 box obstacles) it times the drone's 3D
flight grid (src/viewsel/navigation/grid3d.py, 0.2 m cells) and one distance field, the lookups of 2000 candidate
viewpoints in it, and the travel objective (src/viewsel/selection/problem.py: the best assignment of each
combination's cameras to robots of their models) on 10^5 combinations of three cameras for two ground robots
and a drone, and of six cameras for one model of six robots. Prints figures only.
"""

from __future__ import annotations

import time

import numpy as np

from viewsel.navigation import grid3d
from viewsel.geometry.ogm import Grid
from viewsel.selection.problem import travel_objective


def site(rng) -> Grid:
    vs = 0.05
    occ = np.zeros((300, 300, 80), dtype=bool)
    occ[:, :, :4] = True  # the floor slab, 0.2 m
    for _ in range(40):
        x, y = rng.integers(0, 280, 2)
        w, d, h = rng.integers(4, 20, 3)
        occ[x:x + w, y:y + d, 4:4 + 4 * h] = True
    return Grid(occ, np.array([-7.5, -7.5, -0.2]), vs)


def main() -> None:
    rng = np.random.default_rng(0)
    grid = site(rng)
    t0 = time.perf_counter()
    fg = grid3d.build_flight_grid(grid, 0.0, 0.4, (1.1, 3.9), cell=0.2)
    t_grid = time.perf_counter() - t0
    t0 = time.perf_counter()
    field = grid3d.distance_field(fg, np.array([-6.0, -6.0, 1.5]), 0.5)
    t_field = time.perf_counter() - t0
    goals = np.column_stack([rng.uniform(-7, 7, (2000, 2)), rng.uniform(1.5, 3.5, 2000)])
    t0 = time.perf_counter()
    cost = grid3d.field_cost(fg, field, goals, 0.3)
    t_lookup = time.perf_counter() - t0
    print(f"flight grid {fg.free.shape} cells ({int(fg.free.sum())} free): {t_grid:.2f} s; one distance field "
          f"{t_field:.2f} s; 2000 lookups {t_lookup * 1e3:.0f} ms ({np.isfinite(cost).mean():.0%} reachable)")

    M = 600
    cand_groups = (rng.random(M) < 0.4).astype(np.int64)
    robots = np.array([0, 0, 1])
    costs = rng.uniform(0, 15, (3, M))
    costs[robots[:, None] != cand_groups[None, :]] = np.inf
    objective = travel_objective(costs, robots, cand_groups)
    combos = np.sort(np.column_stack([rng.choice(np.flatnonzero(cand_groups == 0), (100_000, 2)),
                                      rng.choice(np.flatnonzero(cand_groups == 1), 100_000)]), axis=1)
    t0 = time.perf_counter()
    objective(combos)
    t_mixed = time.perf_counter() - t0
    six = travel_objective(rng.uniform(0, 15, (6, M)), np.zeros(6, dtype=np.int64), np.zeros(M, dtype=np.int64))
    combos6 = np.sort(rng.integers(0, M // 6, (100_000, 6)) + np.arange(6) * (M // 6), axis=1)  # distinct
    t0 = time.perf_counter()
    six(combos6)
    t_six = time.perf_counter() - t0
    print(f"travel objective, 10^5 combinations: 2 ground + 1 drone camera {t_mixed:.2f} s; six cameras of one model "
          f"(720 assignments each) {t_six:.2f} s")
