"""Stage `simulate` (paper §5): replay an op in PyBullet and render what the selected cameras see.

The site is rebuilt as it stands during the op (as-built, the materials still
on the rack, the elements installed by earlier ops at their targets), the
construction robot follows the trajectory with the element attached during a
place, and the supervising robots stand at their assigned configurations
(robots without a viewpoint where they are). Every ``simulate.every_nth_state``
state (at most ``simulate.max_frames``) each selected camera renders RGB, depth
and segmentation. Writes into ``OP_DIR/sim/``:

- ``frames/cam<n>_<state>.png`` (RGB) and ``frames/cam<n>_<state>_depth.png``
  (16-bit depth in millimetres, 0 = no return, as a RealSense writes it);
- ``cam<n>.gif``: the frames of camera n as an animation;
- ``fused_cloud.ply``: the registered depth of all cameras at one state, in
  world coordinates with colours (Fig. 13), down-sampled with Open3D;
- ``simulation.json``: the rendered visibility of the target points state by
  state (a point counts when it projects inside the image and in the view, the
  segmentation there shows the element, and the rendered depth is no more than
  ``visibility.epsilon`` in front of it: Eq. 6 with the renderer as the ray
  caster), next to the grid estimate of the visibility stage (§2.6).

The renderer uses the intrinsics of the configured frustum (fx = (W/2) /
tan(fov_h/2), fy = (H/2) / tan(fov_v/2), principal point at the image centre),
so the rendered views and the grid estimate judge the same view.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from . import geometry
from .artifacts import StagedOutputs, atomic_write_bytes, write_json, write_manifest, write_ply
from .bim.scene import Scene
from .config import RunConfig
from .records import Assignment, Op, OpInfo, Trajectory
from .site import Site, op_records, site_before

STAGE = "simulate"

COLORS = {
    "floor": (0.78, 0.76, 0.70, 1.0),
    "as_built": (0.93, 0.80, 0.35, 1.0),
    "material": (0.35, 0.55, 0.85, 1.0),
    "installed": (0.80, 0.62, 0.40, 1.0),
    "element": (0.85, 0.25, 0.25, 1.0),
}
"""RGBA per kind of body, as in the paper's BIM figure: as-built yellow, materials blue, the moving element red."""


def intrinsics_for(cfg: RunConfig):
    """The render intrinsics of the configured camera at ``simulate.scale`` of its resolution."""
    from .robots.pybullet_render import Intrinsics

    w, h = cfg.camera.image_size
    w, h = max(int(round(w * cfg.simulate.scale)), 8), max(int(round(h * cfg.simulate.scale)), 8)
    fx = (w / 2.0) / np.tan(cfg.camera.fov_h / 2.0)
    fy = (h / 2.0) / np.tan(cfg.camera.fov_v / 2.0)
    return Intrinsics(w, h, fx, fy, w / 2.0, h / 2.0)


def rendered_states(K: int, every: int, max_frames: int) -> np.ndarray:
    """(S,) int: every ``every``-th of K states, thinned evenly to at most ``max_frames``, always with the last."""
    idx = np.arange(0, K, every)
    if idx[-1] != K - 1:
        idx = np.append(idx, K - 1)
    if len(idx) > max_frames:
        idx = idx[np.unique(np.round(np.linspace(0, len(idx) - 1, max_frames)).astype(int))]
    return idx


def render_visibility(points_world: np.ndarray, cam2world: np.ndarray, depth: np.ndarray, body: np.ndarray,
                      element_body: int, K, cfg: RunConfig) -> np.ndarray:
    """Which target points a rendered view shows (see the module docstring).

    points_world : (P, 3); cam2world : (4, 4); depth, body : (H, W) from ``render_view``.
    returns : (P,) bool
    """
    cam = cfg.camera
    inside = geometry.in_view(points_world, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far)
    local = geometry.transform_points(geometry.invert_transform(cam2world), points_world)
    z = np.maximum(local[:, 2], 1e-9)
    u = np.round(K.fx * local[:, 0] / z + K.cx).astype(np.int64)
    v = np.round(K.fy * local[:, 1] / z + K.cy).astype(np.int64)
    ok = inside & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    vis = np.zeros(len(points_world), dtype=bool)
    uu, vv = u[ok], v[ok]
    vis[ok] = (body[vv, uu] == element_body) & (depth[vv, uu] >= z[ok] - cfg.visibility.epsilon)
    return vis


def backproject(depth: np.ndarray, rgb: np.ndarray, cam2world: np.ndarray, K, far: float) -> tuple[np.ndarray, np.ndarray]:
    """World points (n, 3) and colours (n, 3) uint8 of every pixel with a depth return closer than ``far``."""
    v, u = np.nonzero(np.isfinite(depth) & (depth < far))
    z = depth[v, u]
    local = np.column_stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z])
    return geometry.transform_points(cam2world, local), rgb[v, u]


def _png(array: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _gif(frames: list[np.ndarray], fps: float = 8.0) -> bytes:
    from PIL import Image

    imgs = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return buf.getvalue()


@dataclass
class _Renders:
    """What the cameras saw over the rendered states."""

    frames: dict[int, list[np.ndarray]]
    """camera n -> its RGB frames (H, W, 3) uint8, in state order"""
    files: dict[str, bytes]
    """sim/-relative path -> PNG bytes of every RGB and 16-bit depth frame"""
    visibility: np.ndarray
    """(S, max(P, 1), N) bool: target point p shown by camera n at rendered state s (all False for a pick)"""
    cloud_points: list[np.ndarray]
    """per camera, (n, 3) float world points, metres, of its depth at the cloud state"""
    cloud_colors: list[np.ndarray]
    """per camera, (n, 3) uint8 colours of those points"""


def _add_site(world, scene: Scene, site: Site, op: OpInfo, traj: Trajectory, held: bool) -> Optional[int]:
    """The site's bodies as the op finds it, less the material in the gripper; returns the held element's body."""
    from .robots.pybullet_render import add_visual_mesh

    for obj in scene.as_built:
        add_visual_mesh(world, obj.name, *obj.mesh_local(), obj.object2world,
                        COLORS["floor" if obj.is_floor else "as_built"])
    for obj in site.remaining:
        if obj.name == op["material"] and held:
            continue
        add_visual_mesh(world, obj.name, *obj.mesh_local(), obj.object2world, COLORS["material"])
    for target, material in site.installed:
        add_visual_mesh(world, f"installed_{target.name}", *material.mesh_local(), target.object2world,
                        COLORS["installed"])
    if not held:
        return None
    return add_visual_mesh(world, "element", *scene.by_name(op["material"]).mesh_local(), traj.object2world[0],
                           COLORS["element"])


def _add_robots(world, cfg: RunConfig, traj: Trajectory, asg: Assignment, viewpoints: list[dict]):
    """The construction robot at its trajectory's base and the supervising robots where the assignment puts them
    (at their viewpoint, or left where they stand); returns the construction robot's handle."""
    from .robots import load_construction_robot, load_supervising_robot, planar_base2world

    robot = world.add_robot(load_construction_robot(cfg), traj.base2world, name="construction_robot")
    sup_model = load_supervising_robot(cfg)
    for a in asg.assignments:
        if a.get("camera") is not None:
            c = viewpoints[a["camera"]]
            x, y, yaw = c["base"]
            arm = np.asarray(c["arm"], dtype=np.float64)
        else:
            x, y, yaw = a["goal"]
            arm = np.clip(np.zeros(sup_model.n_joints), sup_model.lower, sup_model.upper)
        handle = world.add_robot(sup_model, planar_base2world(x, y, yaw)[0], name=f"supervisor_{a['robot']}")
        handle.set_q(arm)
    return robot


def _render_states(world, robot, element: Optional[int], traj: Trajectory, states: np.ndarray, cameras: list[np.ndarray],
                   cloud_pick: int, K, cfg: RunConfig, label: str, console) -> _Renders:
    """Step the construction robot (and the element) through the rendered states and render every camera there."""
    from rich.progress import Progress

    from .robots.pybullet_render import render_view

    cam = cfg.camera
    held = element is not None
    points_local = np.asarray(traj.object_points_local, dtype=np.float64)
    out = _Renders(frames={n: [] for n in range(len(cameras))}, files={},
                   visibility=np.zeros((len(states), max(len(points_local), 1), len(cameras)), dtype=bool),
                   cloud_points=[], cloud_colors=[])
    with Progress(transient=True, console=console) as progress:
        task = progress.add_task(label, total=len(states) * len(cameras))
        for s, i in enumerate(states):
            robot.set_q(traj.q[i])
            if held:
                world.set_body_pose(element, traj.object2world[i])
            pts_world = geometry.transform_points(traj.object2world[i], points_local) if held else None
            for n, T in enumerate(cameras):
                r = render_view(world, T, K, cam.near, cam.far)
                out.frames[n].append(r.rgb)
                stem = f"frames/cam{n + 1}_{int(i):03d}"
                out.files[f"{stem}.png"] = _png(r.rgb)
                depth_mm = np.where(np.isfinite(r.depth), np.clip(r.depth * 1000.0, 0, 65535), 0).astype(np.uint16)
                out.files[f"{stem}_depth.png"] = _png(depth_mm)
                if held:
                    out.visibility[s, :, n] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
                if s == cloud_pick:
                    p, c = backproject(r.depth, r.rgb, T, K, cam.far)
                    out.cloud_points.append(p)
                    out.cloud_colors.append(c)
                progress.advance(task)
    return out


def _fuse_cloud(points: list[np.ndarray], colors: list[np.ndarray], voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """The cameras' points (n, 3) float metres and colours (n, 3) uint8 as one cloud, down-sampled to ``voxel``
    metres with Open3D: ((m, 3) float64, (m, 3) uint8)."""
    from ._open3d import import_open3d

    o3d = import_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.concatenate(points) if points else np.zeros((0, 3)))
    pcd.colors = o3d.utility.Vector3dVector((np.concatenate(colors) / 255.0) if colors else np.zeros((0, 3)))
    pcd = pcd.voxel_down_sample(voxel)
    return np.asarray(pcd.points), np.clip(np.round(np.asarray(pcd.colors) * 255), 0, 255).astype(np.uint8)


def _result(op_dir: Path, op: dict, cfg: RunConfig, K, solution, states: np.ndarray, cameras: list[np.ndarray],
            cloud_state: int, n_cloud: int, rendered_vis: Optional[np.ndarray], grid_vis) -> dict:
    """simulation.json's content; rendered_vis (S, P, N) bool is None for a pick, which holds no element."""
    cam = cfg.camera
    result = {
        "op": op_dir.name,
        "kind": op["kind"],
        "image": {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy,
                  "near": cam.near, "far": cam.far},
        "solution": solution,
        "states": states.tolist(),
        "cameras": [{"index": n, "cam2world": T.tolist(), "animation": f"cam{n + 1}.gif"} for n, T in enumerate(cameras)],
        "cloud_state": int(cloud_state),
        "cloud_points": int(n_cloud),
        "cloud_voxel": cfg.simulate.cloud_voxel,
    }
    if rendered_vis is None:
        return result
    per_state = rendered_vis.any(axis=2).mean(axis=1)
    result["visibility"] = {
        "epsilon": cfg.visibility.epsilon,
        "rendered_per_state": per_state.round(6).tolist(),
        "rendered_per_camera": rendered_vis.mean(axis=1).T.round(6).tolist(),
        "rendered_avg": round(float(per_state.mean()), 6),
    }
    if grid_vis is not None:
        g = np.asarray(grid_vis, dtype=np.float64)[states]
        result["visibility"].update({
            "grid_per_state": g.round(6).tolist(),
            "grid_avg_at_rendered_states": round(float(g.mean()), 6),
            "mean_abs_difference": round(float(np.abs(g - per_state).mean()), 6),
        })
    return result


def _write_sim(sim_dir: Path, renders: _Renders, cloud_xyz: np.ndarray, cloud_col: np.ndarray, result: dict) -> None:
    with StagedOutputs(sim_dir) as st:
        for rel, data in renders.files.items():
            atomic_write_bytes(st / rel, data)
        for n in renders.frames:
            atomic_write_bytes(st / f"cam{n + 1}.gif", _gif(renders.frames[n]))
        write_ply(st / "fused_cloud.ply", cloud_xyz, colors=cloud_col)
        write_json(st / "simulation.json", "simulation", result)


def run(op_dir: Path | str, cfg: RunConfig, console=None) -> str:
    """Replay one op in PyBullet, render the selected cameras and write ``sim/``; returns a one-line summary."""
    from .robots.pybullet_world import World

    t0 = time.perf_counter()
    handle = Op(op_dir)
    op_dir, run_dir = handle.dir, handle.run_dir
    op, traj, asg, scene = handle.info, handle.trajectory, handle.assignment, handle.scene
    earlier = op_records(run_dir, before=op_dir.name)
    site = site_before(scene, earlier, len(earlier))
    held = int(traj.object_index) >= 0 and op.is_place

    K = intrinsics_for(cfg)
    states = rendered_states(len(traj.q), cfg.simulate.every_nth_state, cfg.simulate.max_frames)
    # assignment.json is the one record of the cameras the robots actually went to
    viewpoints, solution = asg.viewpoints, asg["solution"]
    cameras = [np.asarray(c["cam2world"], dtype=np.float64) for c in viewpoints]
    cloud_pick = len(states) // 2 if cfg.simulate.cloud_state is None else int(
        np.argmin(np.abs(states - cfg.simulate.cloud_state)))

    with World() as world:
        element = _add_site(world, scene, site, op, traj, held)
        robot = _add_robots(world, cfg, traj, asg, viewpoints)
        renders = _render_states(world, robot, element, traj, states, cameras, cloud_pick, K, cfg,
                                 f"simulate {op_dir.name}", console)
    cloud_xyz, cloud_col = _fuse_cloud(renders.cloud_points, renders.cloud_colors, cfg.simulate.cloud_voxel)
    result = _result(op_dir, op, cfg, K, solution, states, cameras, states[cloud_pick], len(cloud_xyz),
                     renders.visibility if held else None, asg.metrics.get("visibility_per_state"))

    inputs = [op_dir / "op.json", op_dir / "trajectory.npz", handle.path("assignment.json"), handle.scene_path]
    sim_dir = op_dir / "sim"
    _write_sim(sim_dir, renders, cloud_xyz, cloud_col, result)
    # Written after sim/ is in place: an interrupted stage leaves an old manifest, which only makes it stale.
    write_manifest(op_dir / f"{STAGE}.manifest.json", STAGE, cfg.section(STAGE), inputs,
                   [sim_dir / "simulation.json", sim_dir / "fused_cloud.ply"], time.perf_counter() - t0)
    vis_txt = ""
    if held:
        vis_txt = f", rendered AvgVis {result['visibility']['rendered_avg']:.3f}"
        if "grid_avg_at_rendered_states" in result["visibility"]:
            vis_txt += f" (grid estimate {result['visibility']['grid_avg_at_rendered_states']:.3f})"
    return (f"simulate {op_dir.name}: {len(states)} states x {len(cameras)} camera(s) at {K.width}x{K.height}"
            f"{vis_txt}, fused cloud {len(cloud_xyz)} points; wrote sim/ ({time.perf_counter() - t0:.1f} s)")
