"""Robot models: the built-in URDFs, loading a robot by name or path, numpy forward kinematics.

Built-in robots (``urdf/``): ``kr60_3_tracked`` (the construction robot, tool
frame ``gripper_tcp``) and ``turtlebot3_omx_d435`` (the supervising robot,
camera frame ``camera_optical_frame``). The config names one of them or a
URDF file of the user's, relative to the config file. PyBullet lives in
``pybullet_world`` and is imported only by those who need it.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Mapping, Optional

from ..errors import ViewselError
from .kinematics import RobotModel, planar_base2world
from .urdf import parse_urdf

URDF_DIR = Path(__file__).resolve().parent / "urdf"
"""Folder of the built-in URDFs."""

BUILTIN_ROBOTS: dict[str, str] = {
    "kr60_3_tracked": "kr60_3_tracked.urdf",
    "turtlebot3_omx_d435": "turtlebot3_omx_d435.urdf",
}
"""Built-in robot name -> URDF file in ``URDF_DIR``."""

__all__ = ["BUILTIN_ROBOTS", "RobotModel", "load_robot", "load_construction_robot", "load_supervising_robot",
           "planar_base2world", "resolve_urdf"]


def resolve_urdf(name_or_path: str, base_dir: Optional[Path] = None, key: str = "urdf") -> Path:
    """The URDF file of a built-in robot name, or of a path relative to ``base_dir``; ViewselError if there is none."""
    if name_or_path in BUILTIN_ROBOTS:
        return URDF_DIR / BUILTIN_ROBOTS[name_or_path]
    p = Path(name_or_path)
    looks_like_path = p.suffix != "" or "/" in name_or_path or "\\" in name_or_path
    if not looks_like_path:
        raise ViewselError(f"{key}: unknown robot '{name_or_path}'; use a built-in name "
                           f"({', '.join(BUILTIN_ROBOTS)}) or a path to a .urdf file")
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    if not p.exists():
        raise ViewselError(f"{key}: URDF file {p} not found; give an existing .urdf (relative to the config file) "
                           f"or a built-in name ({', '.join(BUILTIN_ROBOTS)})")
    return p


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, mtime_ns: int) -> RobotModel:
    return RobotModel(parse_urdf(Path(path)))


def load_robot(name_or_path: str, base_dir: Optional[Path] = None, frames: Optional[Mapping[str, str]] = None,
               key: str = "urdf") -> RobotModel:
    """Load a robot by built-in name or URDF path (relative to ``base_dir``).

    frames : config key -> link name that must exist (for example
    ``{"robots.construction.tool_frame": "gripper_tcp"}``); a missing one is a
    ViewselError naming the key. Models are cached per file and modification
    time; treat them as read-only.
    """
    path = resolve_urdf(name_or_path, base_dir, key).resolve()
    model = _load_cached(str(path), path.stat().st_mtime_ns)
    if model.n_joints == 0:
        raise ViewselError(f"{key}: {path} has no movable joint; a robot needs at least one")
    for frame_key, link in (frames or {}).items():
        model.require_frame(link, frame_key)
    return model


def load_construction_robot(cfg) -> RobotModel:
    """The construction robot of a RunConfig, checked to have its tool frame."""
    c = cfg.robots.construction
    return load_robot(c.urdf, cfg.base_dir, {"robots.construction.tool_frame": c.tool_frame},
                      key="robots.construction.urdf")


def load_supervising_robot(cfg) -> RobotModel:
    """The supervising robot of a RunConfig, checked to have its camera frame."""
    s = cfg.robots.supervising
    return load_robot(s.urdf, cfg.base_dir, {"robots.supervising.camera_frame": s.camera_frame},
                      key="robots.supervising.urdf")
