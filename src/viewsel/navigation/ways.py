"""The ways the supervising robots drive and fly in an op: every model's grid and the paths to a set of viewpoints.

``allocate`` and ``adapt`` build their cost matrices from it (``Ways.table``).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Sequence

import numpy as np

from viewsel.config.schema import RunConfig
from viewsel.navigation import grid3d
from viewsel.navigation.fleet import RobotState, models, op_flight_grid, op_nav_grid, start_point
from viewsel.navigation.grid2d import NavGrid, PathTable, shortest_paths, with_obstacles


class Ways:
    """The op's grids per model (a ground model's 2D grid, a drone's 3D flight grid) and the path tables of a
    solution's viewpoints: a robot gets a path only to viewpoints of its own model. ``op`` is a
    ``records.op.Op``; ``obstacles``: more shapely polygons that block the ground robots' grids (intrusions)."""

    def __init__(self, op, cfg: RunConfig, robots: list[RobotState], obstacles: Sequence = ()):
        self.cfg = cfg
        self.models = models(cfg)
        self.robots = robots
        self.index = {m.name: m.index for m in self.models}
        self.navs: dict[int, NavGrid] = {}
        self.flights: dict[int, object] = {}
        self._fields: dict[int, object] = {}
        self.read: list[Path] = []
        self.floor, self.floor_z = None, 0.0
        first_ground = next((m for m in self.models if not m.aerial), self.models[0])
        nav, self.floor, self.floor_z, read = op_nav_grid(op, cfg, first_ground, obstacles)
        self.read += read
        self.nav = nav  # the picture's background
        self.footprint_radius = first_ground.footprint_radius
        if any(m.aerial for m in self.models) and op.path("trajectory.npz") not in self.read:
            self.read.append(op.path("trajectory.npz"))  # the flight grid holds the construction robot
        for m in self.models:
            if m.aerial:
                self.flights[m.index] = op_flight_grid(op, cfg, m, self.floor_z)
            else:
                self.navs[m.index] = nav if m is first_ground else op_nav_grid(op, cfg, m, obstacles)[0]

    def moved(self, robots: list[RobotState], obstacles: Sequence = ()) -> "Ways":
        """These grids with the robots standing elsewhere and more polygons blocking the ground grids
        (``grid2d.with_obstacles``, each model inflated by its own footprint): no grid is built again. The
        polygons leave free the ground each ground robot stands on (its footprint and a cell and a half around
        it): something beside a robot blocks its way past, not its leaving."""
        import shapely

        other = copy.copy(self)
        other.robots = robots
        other._fields = {}
        keep = [shapely.Point(r.x, r.y).buffer(self.models[r.model].footprint_radius + 1.5 * self.nav.cell)
                for r in robots if not self.models[r.model].aerial]
        if keep and obstacles:
            around = shapely.union_all(keep)
            obstacles = [g.difference(around) for g in obstacles]
        other.navs = {g: with_obstacles(nav, obstacles, self.models[g].footprint_radius)
                      for g, nav in self.navs.items()}
        first = next((g for g, m in enumerate(self.models) if not m.aerial), None)
        if first is not None and first in other.navs:
            other.nav = other.navs[first]
        return other

    def _field(self, r: int, m) -> object:
        """Drone r's distance field over its flight grid, from where it stands: one per op, whichever solutions
        allocate tries."""
        if r not in self._fields:
            self._fields[r] = grid3d.distance_field(self.flights[m.index],
                                                          start_point(self.robots[r], m, self.floor_z),
                                                          self.cfg.allocate.snap_radius)
        return self._fields[r]

    def model_of(self, camera: dict) -> int:
        return self.index[camera["model"]] if "model" in camera else 0

    def table(self, cameras: list[dict]) -> PathTable:
        """Path lengths and paths from every robot to every viewpoint of the solution (inf across models);
        a drone's paths are 3D (``flight``) with their ground track in ``paths``. ``cameras``: each a dict with
        ``base`` [x, y, yaw], ``arm`` and, in a mixed fleet, ``model``."""
        acfg = self.cfg.allocate
        R, V = len(self.robots), len(cameras)
        table = PathTable(cost=np.full((R, V), np.inf), paths=[[None] * V for _ in range(R)],
                          start_ok=np.zeros(R, dtype=bool), goal_ok=np.zeros(V, dtype=bool))
        table.flight = [[None] * V for _ in range(R)]
        cam_model = [self.model_of(c) for c in cameras]
        for m in self.models:
            rs = [r for r, robot in enumerate(self.robots) if robot.model == m.index]
            vs = [v for v in range(V) if cam_model[v] == m.index]
            if not rs or not vs:
                table.start_ok[rs] = True
                continue
            if m.aerial:
                fg = self.flights[m.index]
                goals = [np.array([cameras[v]["base"][0], cameras[v]["base"][1],
                                   self.floor_z + cameras[v]["arm"][0]]) for v in vs]
                for r in rs:
                    field = self._field(r, m)
                    table.start_ok[r] = field.start_cell is not None
                    for v, goal in zip(vs, goals):
                        path = grid3d.path_to(fg, field, goal, acfg.snap_radius, smooth=acfg.smooth_paths)
                        table.goal_ok[v] |= bool(fg.snap(goal, acfg.snap_radius) is not None)
                        if path is None:
                            continue
                        robot = self.robots[r]
                        if robot.z is None:  # the take-off from the start, straight up
                            path = np.vstack([[robot.x, robot.y, self.floor_z], path])
                        table.flight[r][v] = path
                        table.paths[r][v] = path[:, :2]
                        table.cost[r, v] = grid3d.polyline_length(path)
                continue
            starts = np.array([[self.robots[r].x, self.robots[r].y] for r in rs], dtype=np.float64)
            goals = np.array([[cameras[v]["base"][0], cameras[v]["base"][1]] for v in vs], dtype=np.float64)
            sub = shortest_paths(self.navs[m.index], starts, goals, acfg.connectivity, acfg.snap_radius,
                                 acfg.smooth_paths)
            for i, r in enumerate(rs):
                table.start_ok[r] = sub.start_ok[i]
                for j, v in enumerate(vs):
                    table.cost[r, v] = sub.cost[i, j]
                    table.paths[r][v] = sub.paths[i][j]
            for j, v in enumerate(vs):
                table.goal_ok[v] = sub.goal_ok[j]
        return table
