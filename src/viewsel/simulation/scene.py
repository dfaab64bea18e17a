"""The PyBullet scene of an op's replay: the site as it stands during the op, the construction robot and the supervising robots at their viewpoints."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from viewsel.bim.scene import Scene
from viewsel.config.schema import RunConfig
from viewsel.navigation.fleet import load_model, models
from viewsel.planning.site import Site
from viewsel.records.arrays import Trajectory
from viewsel.records.docs import Assignment, OpInfo
from viewsel.robots import load_construction_robot, planar_base2world
from viewsel.robots.pybullet_render import add_visual_mesh


COLORS = {
    "floor": (0.78, 0.76, 0.70, 1.0),
    "as_built": (0.93, 0.80, 0.35, 1.0),
    "material": (0.35, 0.55, 0.85, 1.0),
    "installed": (0.80, 0.62, 0.40, 1.0),
    "element": (0.85, 0.25, 0.25, 1.0),
}
"""RGBA per kind of body, as in the paper's BIM figure: as-built yellow, materials blue, the moving element red."""

INTRUSION_COLORS = {"person": (1.0, 0.45, 0.0, 1.0), "box": (0.55, 0.40, 0.25, 1.0), "points": (0.75, 0.20, 0.75, 1.0)}
"""RGBA of the intrusions the render draws: a worker in hi-vis orange, a box brown, a point cloud magenta."""

AWAY = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -1000.0], [0, 0, 0, 1.0]])
"""Where an intrusion waits while it is not there: a kilometre under the floor, out of every view."""


@dataclass
class Shape:
    """An intrusion as the render draws it: its mesh in its own frame and its pose at each rendered state."""

    name: str
    kind: str
    vertices: np.ndarray
    """(n, 3) metres"""
    faces: np.ndarray
    """(m, 3) int"""
    poses: np.ndarray
    """(S, 4, 4): its pose at each rendered state, NaN where it is not there"""


def add_intrusions(world, shapes: list[Shape]) -> list[tuple[int, np.ndarray]]:
    """A visual body per intrusion (both windings: it moves), waiting away; returns (body, poses) pairs."""
    out = []
    for sh in shapes:
        body = add_visual_mesh(world, f"intrusion_{sh.name}", sh.vertices, sh.faces, AWAY,
                               INTRUSION_COLORS.get(sh.kind, INTRUSION_COLORS["box"]))
        out.append((body, sh.poses))
    return out


def place_intrusions(world, bodies: list[tuple[int, np.ndarray]], s: int) -> None:
    """Each intrusion where it is at rendered state ``s`` (index into the rendered states), or away."""
    for body, poses in bodies:
        T = poses[s]
        world.set_body_pose(body, T if np.all(np.isfinite(T)) else AWAY)


def add_site(world, scene: Scene, site: Site, op: OpInfo, traj: Trajectory, held: bool, states: np.ndarray,
              clip_boxes: np.ndarray) -> Optional[int]:
    """The site's bodies as the op finds it, less the material in the gripper; returns the held element's body.

    states : (S,) the rendered states (the element's poses there); clip_boxes : (E, 2, 3) world boxes, metres,
    of every rendering camera's near-plane region (``pybullet_render.near_clip_box``): closed parts out of
    their reach are drawn single-sided (``pybullet_render.render_faces``), the same images for less work.
    Added roughly front to back as the cameras see them (the element, the installed elements, the materials,
    the as-built, the floor last): the tiny renderer draws bodies in the order they were made and shades a
    pixel only when it passes the depth test, so nearer bodies first shade fewer hidden pixels. Depth and
    segmentation are the same in any order but where two faces coincide.
    """
    element = None
    if held:
        element = add_visual_mesh(world, "element", *scene.by_name(op["material"]).mesh_local(),
                                  traj.object2world[0], COLORS["element"], clip_boxes, traj.object2world[states])
    for target, material in site.installed:
        add_visual_mesh(world, f"installed_{target.name}", *material.mesh_local(), target.object2world,
                        COLORS["installed"], clip_boxes)
    for obj in site.remaining:
        if obj.name == op["material"] and held:
            continue
        add_visual_mesh(world, obj.name, *obj.mesh_local(), obj.object2world, COLORS["material"], clip_boxes)
    for obj in sorted(scene.as_built, key=lambda o: o.is_floor):
        add_visual_mesh(world, obj.name, *obj.mesh_local(), obj.object2world,
                        COLORS["floor" if obj.is_floor else "as_built"], clip_boxes)
    return element


def add_robots(world, cfg: RunConfig, traj: Trajectory, asg: Assignment, viewpoints: list[dict], floor_z: float):
    """The construction robot at its trajectory's base and the supervising robots where the assignment puts them
    (at their viewpoint, or left where they stand), on the floor at height ``floor_z`` metres; returns the
    construction robot's handle, the handles of the robots with a viewpoint, the viewpoints they stand at (in the
    assignment's order) and ``floor_z``. A mixed fleet's robots are each loaded from their own model (a handle's
    ``fleet_model`` names it; None for a fleet of one model)."""
    robot = world.add_robot(load_construction_robot(cfg), traj.base2world, name="construction_robot")
    fleet = {m.name: m for m in models(cfg)}
    default = next(iter(fleet.values()))
    loaded = {}
    placed = []
    handles = []
    for a in asg.assignments:
        m = fleet.get(a.get("model"), default)
        if m.name not in loaded:
            loaded[m.name] = load_model(cfg, m)
        sup_model = loaded[m.name]
        if a.get("camera") is not None:
            c = viewpoints[a["camera"]]
            x, y, yaw = c["base"]
            arm = np.asarray(c["arm"], dtype=np.float64)
        else:
            x, y, yaw = a["goal"]
            arm = np.clip(np.zeros(sup_model.n_joints), sup_model.lower, sup_model.upper)
            if m.aerial and a.get("altitude") is not None:
                arm[0] = a["altitude"]
        handle = world.add_robot(sup_model, on_floor(x, y, yaw, floor_z), name=f"supervisor_{a['robot']}")
        handle.set_q(arm)
        handles.append(handle)
        handle.fleet_model = a.get("model")
        handle.goal_arm = arm.copy()
        handle.start_arm = np.clip(np.zeros(sup_model.n_joints), sup_model.lower, sup_model.upper)
        handle.assignment = a
        handle.aerial = m.aerial
        if a.get("camera") is not None:
            placed.append((handle, viewpoints[a["camera"]]))
    robot.fleet_handles = handles
    return robot, [h for h, _ in placed], [v for _, v in placed], float(floor_z)


def on_floor(x: float, y: float, yaw: float, floor_z: float) -> np.ndarray:
    """(4, 4) base2world of a supervising robot at (x, y, yaw) on the floor at height floor_z, metres, radians."""
    T = planar_base2world(x, y, yaw)[0]
    T[2, 3] = floor_z
    return T


def stand_robots(robots: list, cams: list[dict], floor_z: float) -> None:
    """Move the robots to the viewpoints of ``cams`` (each with ``base`` (x, y, yaw) and ``arm``), one each, in
    order (a mixed fleet's: each to the next robot of the camera's model), on the floor at height floor_z; robots
    beyond them stay where they are."""
    free = list(robots)
    for c in cams:
        handle = next((h for h in free if getattr(h, "fleet_model", None) == c.get("model")), None)
        if handle is None:
            continue
        free.remove(handle)
        x, y, yaw = c["base"]
        handle.set_base_pose(on_floor(x, y, yaw, floor_z))
        handle.set_q(np.asarray(c["arm"], dtype=np.float64))
