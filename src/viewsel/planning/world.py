"""The collision world of one op: the construction robot at its base in PyBullet, the static site, the held element, and the clearances its shapes are grown by."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from viewsel.bim.scene import Scene, SceneObject
from viewsel.planning.site import Site
from viewsel.robots.pybullet_collision import Attached, ContactChecker, DistanceChecker
from viewsel.robots.pybullet_world import Carried, World


Pairs = frozenset
"""Allowed contacts: (robot link or held element, static body) name pairs."""


@dataclass
class Clearance:
    """How the planner's shapes are grown for one kind of op (``robots.kinematics.clearances``)."""

    pad: float
    """Growth of robot and held element against the static world, metres."""
    pairs: dict
    """{(link a, link b): growth of each} for the self-collision pairs."""
    radii: np.ndarray
    """(J,) sweep radii that space the motion checks."""


@dataclass
class OpWorld:
    """A PyBullet world for one op: the robot at its base, the static site, the held element if any."""

    world: object
    checker: object
    radii: np.ndarray
    """(J,) sweep radii of the robot (with what it carries)."""

    def close(self) -> None:
        self.world.close()


def build_world(model, base2world: np.ndarray, scene: Scene, site: Site, held: Optional[SceneObject] = None,
                object_in_tool: Optional[np.ndarray] = None, tool_frame: str = "gripper_tcp",
                clearance: Optional[Clearance] = None, margin: float = 0.0) -> OpWorld:
    """The collision world of an op.

    clearance given: the planner's ContactChecker (shapes grown as it says);
    None: the exact DistanceChecker at ``margin``. A held material is left out
    of the static site and carried at ``tool_frame`` with its pose
    ``object_in_tool`` (4, 4).
    """
    world = World()
    try:
        static = [world.add_object(name, V, F, T) for name, V, F, T in
                  site.static_objects(scene, without=held.name if held is not None else None)]
        pairs = model.self_collision_pairs()
        ignore = frozenset(tool_links(model, tool_frame))
        if clearance is None:
            robot = world.add_robot(model, base2world)
            checker = DistanceChecker(world, robot, static, pairs, margin=margin)
            radii = model.sweep_radii()
            if held is not None:
                V, F = held.mesh_local()
                body = world.add_object(held.name, V, F, held.object2world, movable=True)
                checker.attach(Attached(body, tool_frame, np.asarray(object_in_tool, dtype=np.float64), ignore))
        else:
            carried = None
            if held is not None:
                carried = Carried(held.name, tool_frame, held.mesh_local()[0],
                                  np.asarray(object_in_tool, dtype=np.float64), ignore)
            checker = ContactChecker(world, model, base2world, static, pairs, clearance.pad, clearance.pairs,
                                     carried=carried)
            radii = clearance.radii
        return OpWorld(world, checker, radii)
    except BaseException:
        world.close()
        raise


def tool_links(model, tool_frame: str) -> list[str]:
    """The links with collision boxes that are rigidly fixed to the tool frame (the gripper and the flange)."""
    groups = model.rigid_groups()
    return [n for n in model.box_names if groups[n] == groups[tool_frame]]


def shifted(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """T moved by a world offset (3,)."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] += offset
    return out
