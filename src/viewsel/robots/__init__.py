"""Robot models: the built-in URDFs, loading a robot by name or path, numpy forward kinematics.

Built-in robots (``urdf/``): ``kr60_3_tracked`` (the construction robot, tool
frame ``gripper_tcp``), ``irb4600_tracked`` (an ABB IRB 4600-60/2.05 on the
same tracked base with the same gripper and tool frame, another construction
robot; its config gives ``robots.construction.home_q_deg``, as the KUKA home
default is outside its limits), ``turtlebot3_omx_d435`` (the supervising
robot, camera frame ``camera_optical_frame``) and ``quadrotor_d435`` (a
supervising drone: prismatic ``altitude`` and a ``gimbal_pitch`` carrying a
D435, camera frame ``camera_optical_frame``). The config names one of them or a
URDF (or .xacro) file of the user's, relative to the config file; the ROS
packages its ``package://`` meshes and ``$(find PKG)`` name are searched for in
``robots.package_paths``, then ROS_PACKAGE_PATH. PyBullet lives in
``pybullet_world`` and is imported only by those who need it.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Mapping, Optional, Sequence

from viewsel.io.errors import ViewselError
from viewsel.robots.kinematics import RobotModel, planar_base2world
from viewsel.robots.urdf import parse_urdf

URDF_DIR = Path(__file__).resolve().parent / "urdf"
"""Folder of the built-in URDFs."""

BUILTIN_ROBOTS: dict[str, str] = {
    "kr60_3_tracked": "kr60_3_tracked.urdf",
    "irb4600_tracked": "irb4600_tracked.urdf",
    "turtlebot3_omx_d435": "turtlebot3_omx_d435.urdf",
    "quadrotor_d435": "quadrotor_d435.urdf",
}
"""Built-in robot name -> URDF file in ``URDF_DIR``."""

__all__ = ["BUILTIN_ROBOTS", "RobotModel", "check_robots", "load_robot", "load_construction_robot",
           "load_supervising_robot", "planar_base2world", "resolve_urdf"]


def resolve_urdf(name_or_path: str, base_dir: Optional[Path] = None, key: str = "urdf") -> Path:
    """The URDF file of a built-in robot name, or of a path relative to ``base_dir``; ViewselError if there is none."""
    if name_or_path in BUILTIN_ROBOTS:
        return URDF_DIR / BUILTIN_ROBOTS[name_or_path]
    p = Path(name_or_path)
    looks_like_path = p.suffix != "" or "/" in name_or_path or "\\" in name_or_path
    if not looks_like_path:
        raise ViewselError(f"{key}: unknown robot '{name_or_path}'; use a built-in name "
                           f"({', '.join(BUILTIN_ROBOTS)}) or a path to a .urdf or .xacro file")
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    if not p.exists():
        raise ViewselError(f"{key}: URDF file {p} not found; give an existing .urdf or .xacro (relative to the "
                           f"config file) or a built-in name ({', '.join(BUILTIN_ROBOTS)})")
    return p


def check_robots(cfg) -> None:
    """Every robot the config names resolves (``resolve_urdf``: a built-in name, or a file relative to the config
    file): the construction robot and each supervising model of the fleet; one line naming the key otherwise.
    Cheap (no file is parsed): `run-all` checks it before extract-bim."""
    sup = cfg.robots.supervising
    resolve_urdf(cfg.robots.construction.urdf, cfg.base_dir, "robots.construction.urdf")
    for n, robot in enumerate(sup.fleet):
        key = f"robots.supervising.fleet[{n}].model" if robot.model else "robots.supervising.urdf"
        resolve_urdf(sup.model_of(robot), cfg.base_dir, key)


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, mtime_ns: int, package_paths: tuple[str, ...], env: tuple[str, str]) -> RobotModel:
    return RobotModel(parse_urdf(Path(path), package_paths))


def load_robot(name_or_path: str, base_dir: Optional[Path] = None, frames: Optional[Mapping[str, str]] = None,
               key: str = "urdf", package_paths: Sequence[Path | str] = ()) -> RobotModel:
    """Load a robot by built-in name or URDF / .xacro path (relative to ``base_dir``).

    frames : config key -> link name that must exist (for example
    ``{"robots.construction.tool_frame": "gripper_tcp"}``); a missing one is a
    ViewselError naming the key. package_paths : folders searched for ROS
    packages before ROS_PACKAGE_PATH (``robots.package_paths``, already
    resolved). Models are cached per file, modification time and package
    search path; treat them as read-only.
    """
    path = resolve_urdf(name_or_path, base_dir, key).resolve()
    env = (os.environ.get("ROS_PACKAGE_PATH", ""), os.environ.get("AMENT_PREFIX_PATH", ""))
    model = _load_cached(str(path), path.stat().st_mtime_ns, tuple(str(Path(f)) for f in package_paths), env)
    if model.n_joints == 0:
        raise ViewselError(f"{key}: {path} has no movable joint; a robot needs at least one")
    for frame_key, link in (frames or {}).items():
        model.require_frame(link, frame_key)
    return model


def load_with_packages(cfg, urdf: str, frames: Mapping[str, str], key: str) -> RobotModel:
    """load_robot with the config's ``robots.package_paths`` (resolved against the config file's folder).

    A stage's config (``config.reads.ConfigReads``) records the key only when the description looked for a ROS
    package, so the manifests of robots that name none keep their bytes."""
    raw = cfg.unwrap() if hasattr(type(cfg), "unwrap") else cfg
    folders = [raw.resolve(f) for f in raw.robots.package_paths]
    model = load_robot(urdf, cfg.base_dir, frames, key=key, package_paths=folders)
    if model.urdf.packages:
        cfg.robots.package_paths  # noqa: B018 - the read is recorded: these packages were searched for there
    return model


def load_construction_robot(cfg) -> RobotModel:
    """The construction robot of a RunConfig, checked to have its tool frame."""
    c = cfg.robots.construction
    return load_with_packages(cfg, c.urdf, {"robots.construction.tool_frame": c.tool_frame},
                          key="robots.construction.urdf")


def load_supervising_robot(cfg) -> RobotModel:
    """The supervising robot of a RunConfig, checked to have its camera frame."""
    s = cfg.robots.supervising
    return load_with_packages(cfg, s.urdf, {"robots.supervising.camera_frame": s.camera_frame},
                          key="robots.supervising.urdf")
