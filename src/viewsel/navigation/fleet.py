"""The supervising fleet: its robot models, each one's sampling limits, and where its robots stand before an op.

A fleet (``robots.supervising.fleet``) may mix models: each entry names its
``model`` (a built-in name or a URDF path; ``robots.supervising.urdf`` where it
names none), and ``robots.supervising.models`` holds each model's settings
(``config.robots.SupervisingModelConfig``). A model is ``ground`` (a mobile
manipulator: its base stands on the floor, it drives over the 2D grid) or
``aerial`` (a drone whose URDF's first joint is a prismatic ``altitude``, the
body centre's height above the floor: it flies through free 3D cells).
Models are numbered in the order the fleet first names them; that index is the
``model`` column of a mixed fleet's poses.npz and candidates.npz, and the
segment of the optimiser's chromosome (one gene per robot of that model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from viewsel.config.robots import SupervisingModel
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.navigation import grid2d, grid3d
from viewsel.navigation.grid2d import box_footprints, build_nav_grid
from viewsel.navigation.grid3d import build_flight_grid
from viewsel.robots import load_supervising_robot, load_with_packages

ALTITUDE_JOINT = "altitude"
"""The prismatic joint an aerial model's URDF starts with: the body centre's height above the floor, metres."""


def models(cfg: RunConfig) -> list[SupervisingModel]:
    """The fleet's models with their settings resolved, in the order the fleet first names them."""
    return cfg.robots.supervising.resolved_models()


def load_model(cfg: RunConfig, model: SupervisingModel):
    """A fleet model's RobotModel, checked to have its camera frame (and, for an aerial model, its altitude joint)."""
    sup = cfg.robots.supervising
    if model.name == sup.urdf and model.camera_frame == sup.camera_frame:
        robot = load_supervising_robot(cfg)
    else:
        key = "robots.supervising.urdf" if model.name == sup.urdf else f"robots.supervising.fleet (model {model.name})"
        robot = load_with_packages(cfg, model.name, {f"{model.key}.camera_frame": model.camera_frame}, key=key)
    if model.aerial and (not robot.joint_names or robot.joint_names[0] != ALTITUDE_JOINT
                         or robot.joint_types[0] != "prismatic"):
        raise ViewselError(f"{model.key}.kind: aerial, but {robot.urdf_path}'s first joint is "
                           f"{robot.joint_names[0] if robot.joint_names else 'missing'}; an aerial model's URDF starts "
                           f"with a prismatic joint '{ALTITUDE_JOINT}' along +z (the body's height above the floor), "
                           "or set kind: ground")
    return robot


def sampling_limits(robot, model: SupervisingModel, ceiling: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (J,) of the joint values sample-poses draws from: the URDF's limits (a continuous joint's
    +-pi), narrowed by the model's ``joint_limits_deg`` and, for an aerial model, its altitude joint by
    ``altitude`` and by ``ceiling`` (the height above the floor its body centre may reach: the top of M(E) less
    the body radius); an empty range is an error naming the key."""
    lower = np.where(np.isfinite(robot.lower), robot.lower, -np.pi).astype(np.float64)
    upper = np.where(np.isfinite(robot.upper), robot.upper, np.pi).astype(np.float64)
    names = list(robot.joint_names)
    for name, (lo, hi) in model.joint_limits_deg.items():
        if name not in names:
            raise ViewselError(f"{model.key}.joint_limits_deg: {robot.urdf_path} has no movable joint '{name}' "
                               f"(its joints: {', '.join(names)})")
        j = names.index(name)
        scale = 1.0 if robot.joint_types[j] == "prismatic" else math.pi / 180.0
        lower[j], upper[j] = max(lower[j], lo * scale), min(upper[j], hi * scale)
        if lower[j] >= upper[j]:
            raise ViewselError(f"{model.key}.joint_limits_deg.{name}: [{lo}, {hi}] leaves nothing of the URDF's "
                               f"limits [{robot.lower[j] / scale:.4g}, {robot.upper[j] / scale:.4g}]")
    if model.aerial:
        lo, hi = model.altitude
        lower[0], upper[0] = max(lower[0], lo), min(upper[0], hi)
        if lower[0] >= upper[0]:
            raise ViewselError(f"{model.key}.altitude: [{lo}, {hi}] m leaves nothing of the URDF's altitude limits "
                               f"[{robot.lower[0]:.3g}, {robot.upper[0]:.3g}] m")
        if ceiling is not None:
            upper[0] = min(upper[0], ceiling)
            if lower[0] >= upper[0]:
                raise ViewselError(f"{model.key}.altitude: [{lo}, {hi}] m lies above the site's grid M(E), whose top "
                                   f"leaves the body centre {ceiling:.2f} m above the floor; lower the band, or raise "
                                   "extract_bim.grid_margin")
    return lower, upper


# --------------------------------------------------------------------------- where the robots stand


@dataclass
class RobotState:
    """A supervising robot's id, model and current pose (a drone's ``z`` is its body centre's height above the
    floor; None for a ground robot, and for a drone still landed at its start)."""

    id: str
    x: float
    y: float
    yaw: float
    model: int = 0
    z: Optional[float] = None


def current_robots(op, cfg: RunConfig) -> tuple[list[RobotState], Optional[Path]]:
    """Where the supervising robots stand before this op, and the assignment.json that says so (None: the config's
    starts). ``op`` is a ``records.op.Op``."""
    sup = cfg.robots.supervising
    fleet = sup.fleet
    index = {m: i for i, m in enumerate(sup.model_names)}
    prev = op.previous
    if prev is None:
        return [RobotState(r.id, float(r.start[0]), float(r.start[1]), math.radians(r.yaw_deg),
                           index[sup.model_of(r)]) for r in fleet], None
    path = prev.path("assignment.json")
    if not path.exists():
        raise ViewselError(f"{path}: assignment file not found; the previous op leaves the robots there; run "
                           f"`viewsel allocate {prev.dir}` first")
    by_id = {a["robot"]: a for a in prev.assignment.assignments}
    ids = [r.id for r in fleet]
    if sorted(by_id) != sorted(ids):
        raise ViewselError(f"{path}: robots {sorted(by_id)} differ from robots.supervising.fleet {ids}; "
                           f"re-run allocate on the earlier ops with this config")
    robots = []
    for r in fleet:
        a = by_id[r.id]
        gx, gy, gyaw = a["goal"]
        z = a.get("altitude")
        robots.append(RobotState(r.id, float(gx), float(gy), float(gyaw), index[sup.model_of(r)],
                                 None if z is None else float(z)))
    return robots, path


# --------------------------------------------------------------------------- the ways the robots move


def floor_of_scene(scene):
    """(floor polygons as one shapely geometry or None, floor height in metres) of a ``bim.scene.Scene``.

    The floor height is the highest vertex of the floor-role meshes (their top face), 0 where the scene has no
    floor object (docs/formats.md, conventions).
    """
    import shapely

    polys = [p.buffer(0) for p in scene.floor_polygons]
    floor = shapely.union_all(polys) if polys else None
    return floor, scene.floor_height


def op_nav_grid(op, cfg: RunConfig, model: Optional[SupervisingModel] = None, more: Sequence = ()):
    """The op's inflated 2D grid for a ground model (default: the fleet's first): (``grid2d.NavGrid``, floor
    geometry or None, floor height in metres, the files it read). ``more``: shapely polygons that block it too."""
    acfg = cfg.allocate
    floor, floor_z = floor_of_scene(op.scene)
    read = [op.scene_path]
    obstacles = []
    if acfg.block_construction_robot and op.path("trajectory.npz").exists():
        tr = op.trajectory
        lo, hi = acfg.height_band
        obstacles = box_footprints(tr.box_center[0], tr.box_rotation[0], tr.box_extent, floor_z + lo, floor_z + hi)
        read.append(op.path("trajectory.npz"))
    radius = cfg.robots.supervising.footprint_radius if model is None else model.footprint_radius
    nav = build_nav_grid(op.grid, floor, floor_z, acfg.height_band, radius, list(obstacles) + list(more))
    return nav, floor, floor_z, read


def op_flight_grid(op, cfg: RunConfig, model: SupervisingModel, floor_z: float):
    """The op's 3D flight grid for an aerial model (``grid3d.FlightGrid``): M(E), with the construction robot
    where it stands at the op's first state (its boxes grown by the model's ``envelope_margin``), inflated by the
    body radius (measured between cell centres, so a path may pass up to (cell - voxel) sqrt(3)/2 nearer an
    occupied voxel than that; the viewpoints themselves were checked exactly by filter), the body's centre kept
    within the altitude band."""
    tr = op.trajectory
    margin = model.envelope_margin
    boxes = (tr.box_center[0], tr.box_rotation[0], np.asarray(tr.box_extent) + 2.0 * margin)
    # the band bounds the body's centre: its cells are blocked beyond it by a radius, so inflation leaves it whole
    r = model.body_radius
    band = (model.altitude[0] - r, model.altitude[1] + r)
    # nothing is known outside M(E): the sphere stays inside it (closed), as filter's test keeps the viewpoints
    return build_flight_grid(op.grid, floor_z, r, band, cell=model.flight_cell, boxes=boxes, closed=True)


def start_point(robot: RobotState, model: SupervisingModel, floor_z: float) -> np.ndarray:
    """(3,) where a drone's flight begins: its body at its current altitude, or (landed at its start) at the
    lowest altitude of its band, straight above."""
    z = model.altitude[0] if robot.z is None else robot.z
    return np.array([robot.x, robot.y, floor_z + z])


def climb(robot: RobotState, model: SupervisingModel) -> float:
    """The take-off climb a landed drone adds to its first path, metres (0 once it flies)."""
    return float(model.altitude[0]) if robot.z is None else 0.0


class TravelFields:
    """One distance field per robot from where it stands: a viewpoint's path cost is then a lookup.

    ``cost(base (M, 3), arm (M, J), model_of (M,))`` gives (R, M) metres, inf where a robot cannot reach a
    viewpoint or is of another model. A ground robot's field is over the op's 2D grid (``grid2d``), a
    drone's over its 3D flight grid (``grid3d``), its climb from a landed start included. ``grids``: those of
    an earlier instance on the same op (the robots elsewhere), so only the fields are computed.
    """

    def __init__(self, op, cfg: RunConfig, robots: list[RobotState], grids: Optional[dict] = None):
        self.models = models(cfg)
        self.robots = robots
        self.snap = cfg.allocate.snap_radius
        self.read: list[Path] = []
        self.grids: dict[int, object] = dict(grids or {})  # another instance's ``grids``: not built again
        self.fields: list[np.ndarray] = []
        floor, floor_z = floor_of_scene(op.scene)
        self.floor_z = floor_z
        for r in robots:
            m = self.models[r.model]
            if m.index not in self.grids:
                if m.aerial:
                    self.grids[m.index] = op_flight_grid(op, cfg, m, floor_z)
                else:
                    nav, _, _, read = op_nav_grid(op, cfg, m)
                    self.grids[m.index] = nav
                    self.read += [p for p in read if p not in self.read]
            g = self.grids[m.index]
            if m.aerial:
                self.fields.append(grid3d.distance_field(g, start_point(r, m, floor_z), self.snap))
            else:
                self.fields.append(grid2d.distance_field(g, (r.x, r.y), cfg.allocate.connectivity, self.snap))

    def cost(self, base: np.ndarray, arm: np.ndarray, model_of: np.ndarray) -> np.ndarray:
        base = np.asarray(base, dtype=np.float64).reshape(-1, 3)
        model_of = np.asarray(model_of, dtype=np.int64).reshape(-1)
        out = np.full((len(self.robots), len(base)), np.inf)
        for k, r in enumerate(self.robots):
            m = self.models[r.model]
            mine = np.flatnonzero(model_of == m.index)
            if len(mine) == 0:
                continue
            g = self.grids[m.index]
            if m.aerial:
                xyz = np.column_stack([base[mine, :2], self.floor_z + np.asarray(arm)[mine, 0]])
                out[k, mine] = grid3d.field_cost(g, self.fields[k], xyz, self.snap) + climb(r, m)
            else:
                out[k, mine] = grid2d.field_lookup(g, self.fields[k], base[mine, :2], self.snap)
        return out
