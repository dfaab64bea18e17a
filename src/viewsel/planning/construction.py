"""Where the construction robot stands and how it grasps: shared by extract-bim, plan and the base search.

``BasePose`` / ``base_of``: the base a target is installed from (``robots.construction``); ``grasp_poses``: the
tool poses that grasp a material (plan's grasp model, which the base search screens with).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Optional

import numpy as np

from viewsel.bim.scene import SceneObject
from viewsel.config.schema import RunConfig
from viewsel.geometry.transforms import make_transform


@dataclass(frozen=True)
class BasePose:
    """Where the tracked base stands: its footprint centre (x, y, z), heading (degrees) and the config key that
    says so (for messages)."""

    position: tuple[float, float, float]
    yaw_deg: float
    key: str


AUTO = "robots.construction.base_position: auto"
"""The key a searched base is reported under."""


def base_of(cfg: RunConfig, target: str) -> Optional[BasePose]:
    """The base a target is installed from: the first of ``robots.construction.stations`` that names it (a
    glob), else ``base_position``; None where that is ``auto`` (``base_search`` finds it)."""
    rc = cfg.robots.construction
    for i, st in enumerate(rc.stations):
        if any(fnmatch.fnmatchcase(target, pat) for pat in st.targets):
            return BasePose(tuple(float(v) for v in st.position), float(st.yaw_deg),
                            f"robots.construction.stations[{i}]")
    if rc.base_position == "auto":
        return None
    return BasePose(tuple(float(v) for v in rc.base_position), float(rc.base_yaw_deg),
                    "robots.construction.base_position")


def grasp_poses(material: SceneObject) -> list[np.ndarray]:
    """The tool poses (4, 4) that grasp a material, in the order tried.

    +z along the picking direction, the contact point ``offset`` before the
    element's centre; x along its height axis (either sign), then along its
    length axis (either sign): the four quarter turns of a flat gripper about
    the picking direction.
    """
    d = np.asarray(material.pick_direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    R = material.object2world[:3, :3]
    for axis in (R[:, 2], R[:, 0], R[:, 1]):
        u = axis - (axis @ d) * d
        if np.linalg.norm(u) > 1e-6:
            break
    x = u / np.linalg.norm(u)
    y = np.cross(d, x)
    p = material.object2world[:3, 3] - float(material.offset) * d
    return [make_transform(np.column_stack([xs, np.cross(d, xs), d]), p) for xs in (x, -x, y, -y)]
