"""The supervising robots' drive to their viewpoints, as frames from a camera above the site."""

from __future__ import annotations

import math

import numpy as np

from viewsel.config.schema import RunConfig
from viewsel.robots import pybullet_render
from viewsel.robots.pybullet_render import Intrinsics
from viewsel.simulation.scene import on_floor


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) OpenCV cam2world (x right, y down, z forward) at ``eye`` looking at ``target``, world z up."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


def point_along(points: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The point at fraction t of a polyline's length (m, d), and the direction of the segment it lies on."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return pts[0], np.zeros(pts.shape[1])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return pts[-1], np.zeros(pts.shape[1])
    d = t * total
    k = int(min(np.searchsorted(np.cumsum(seg), d, side="left"), len(seg) - 1))
    before = float(seg[:k].sum())
    u = 0.0 if seg[k] == 0 else (d - before) / seg[k]
    return pts[k] + u * (pts[k + 1] - pts[k]), pts[k + 1] - pts[k]


def drive_frames(world, robot, cfg: RunConfig, floor_z: float) -> list[np.ndarray]:
    """The supervising robots driving (and flying) from their starts to their viewpoints along assignment.json's
    paths, seen from an overview camera above the site, with the construction robot at the op's first state:
    ``simulate.drive_frames`` RGB frames (H, W, 3) uint8, the last with every robot at its viewpoint. A ground
    robot heads along its path and unfolds its arm over the last fifth; a drone follows its 3D flight path,
    turning to its viewpoint's yaw and gimbal pitch on the way."""
    F = cfg.simulate.drive_frames
    handles = getattr(robot, "fleet_handles", [])
    if F <= 0 or not handles:
        return []
    tracks = []
    pts = [robot.base2world[:3, 3]]
    for h in handles:
        a = h.assignment
        if a.get("flight_path") is not None:
            path = np.asarray(a["flight_path"], dtype=np.float64)
        else:
            xy = np.asarray(a["path"], dtype=np.float64).reshape(-1, 2)
            path = np.column_stack([xy, np.full(len(xy), floor_z)])
        goal_arm = h.goal_arm
        tracks.append((h, path, goal_arm, np.asarray(a["goal"], dtype=np.float64)))
        pts.append(path)
    pts = np.vstack(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2.0
    size = max(float(np.max(hi - lo)), 2.0)
    direction = np.array([-0.45, -0.75, 0.65])
    eye = centre + direction / np.linalg.norm(direction) * (0.62 * size / math.tan(math.radians(25.0)) + 1.0)
    T = look_at(eye, centre)
    W, H = 640, 400
    f = (W / 2.0) / math.tan(math.radians(30.0))
    K = Intrinsics(W, H, f, f, W / 2.0, H / 2.0)
    frames = []
    for k in range(F):
        t = k / max(F - 1, 1)
        for h, path, goal_arm, goal in tracks:
            p, d = point_along(path, t)
            heading = goal[2] if t >= 1.0 or np.linalg.norm(d[:2]) < 1e-9 else math.atan2(d[1], d[0])
            if getattr(h, "aerial", False):
                yaw = goal[2] if t >= 1.0 else heading
                q = goal_arm.copy()
                q[0] = p[2] - floor_z
                q[1:] = h.start_arm[1:] + min(1.0, t / 0.8) * (goal_arm[1:] - h.start_arm[1:])
                h.set_base_pose(on_floor(p[0], p[1], yaw, floor_z))
            else:
                u = min(1.0, max(0.0, (t - 0.8) / 0.2))
                q = h.start_arm + u * (goal_arm - h.start_arm)
                h.set_base_pose(on_floor(p[0], p[1], heading, floor_z))
            h.set_q(q)
        r = pybullet_render.render_view(world, T, K, 0.05, 200.0, rgb=True, link=False)
        frames.append(r.rgb)
    return frames
