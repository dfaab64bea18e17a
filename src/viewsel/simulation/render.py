"""Rendering an op's replay: the cameras' intrinsics, the rendered states, RGB and metric depth per camera and state (in worker processes), what each view shows of the element, and the fused point cloud."""

from __future__ import annotations

import multiprocessing
import signal
from dataclasses import dataclass
from typing import Optional

import numpy as np
from rich.progress import Progress

from viewsel.config.schema import RunConfig
from viewsel.geometry import transforms
from viewsel.io import media
from viewsel.io.open3d_lib import import_open3d
from viewsel.records.arrays import Trajectory
from viewsel.robots import pybullet_render
from viewsel.robots.pybullet_render import Intrinsics
from viewsel.run.executor import default_cores
from viewsel.simulation.compare import FrontCameras
from viewsel.simulation.scene import place_intrusions, stand_robots


def intrinsics_for(cfg: RunConfig):
    """The render intrinsics of the configured camera at ``simulate.scale`` of its width, with square pixels.

    returns : Intrinsics, pixels: width W = round(scale x camera width) (at least 8), focal length
    f = (W/2) / tan(fov_h/2) = fx = fy, height H = round(2 f tan(fov_v/2)) (at least 8), principal point
    (W/2, H/2). The image then spans fov_h exactly and fov_v to within half a pixel; the camera's
    configured height is not used (its aspect would make fx != fy).
    """
    w0, _ = cfg.camera.image_size
    w = max(int(round(w0 * cfg.simulate.scale)), 8)
    f = (w / 2.0) / np.tan(cfg.camera.fov_h / 2.0)
    h = max(int(round(2.0 * f * np.tan(cfg.camera.fov_v / 2.0))), 8)
    return Intrinsics(w, h, f, f, w / 2.0, h / 2.0)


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

    points_world : (P, 3) world, metres; cam2world : (4, 4) OpenCV camera pose; depth : (H, W) metres along
    the optical axis, body : (H, W) body ids, both from ``render_view``; element_body : the element's body id;
    K : the render's Intrinsics (pixels).
    returns : (P,) bool
    """
    cam = cfg.camera
    inside = transforms.in_view(points_world, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far)
    local = transforms.transform_points(transforms.invert_transform(cam2world), points_world)
    z = np.maximum(local[:, 2], 1e-9)
    u = np.round(K.fx * local[:, 0] / z + K.cx).astype(np.int64)
    v = np.round(K.fy * local[:, 1] / z + K.cy).astype(np.int64)
    ok = inside & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    vis = np.zeros(len(points_world), dtype=bool)
    uu, vv = u[ok], v[ok]
    vis[ok] = (body[vv, uu] == element_body) & (depth[vv, uu] >= z[ok] - cfg.visibility.epsilon)
    return vis


def backproject(depth: np.ndarray, rgb: np.ndarray, cam2world: np.ndarray, K, far: float) -> tuple[np.ndarray, np.ndarray]:
    """World points (n, 3) metres and colours (n, 3) uint8 of every pixel with a depth return closer than ``far``.

    depth : (H, W) metres along the optical axis (inf: no return); rgb : (H, W, 3) uint8; cam2world : (4, 4);
    K : Intrinsics (pixels); far : metres.
    """
    v, u = np.nonzero(np.isfinite(depth) & (depth < far))
    z = depth[v, u]
    local = np.column_stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z])
    return transforms.transform_points(cam2world, local), rgb[v, u]


@dataclass
class Renders:
    """What the cameras saw over the rendered states."""

    frames: dict[int, list]
    """assigned camera n -> its frames as GIF frames (``media.gif_frame``), in state order"""
    files: dict[str, bytes]
    """sim/-relative path -> PNG bytes of every RGB and 16-bit depth frame"""
    visibility: np.ndarray
    """(S, max(P, 1), C) bool: target point p shown by camera c at rendered state s (all False for a pick);
    columns 0 .. N-1 are the assigned cameras, the rest the other cameras of the Pareto front"""
    cloud_points: list[np.ndarray]
    """per assigned camera, (n, 3) float world points, metres, of its depth at the cloud state"""
    cloud_colors: list[np.ndarray]
    """per assigned camera, (n, 3) uint8 colours of those points"""
    adapted_column: int = 0
    """the first column of the adapted cameras (``Extras.schedule``): camera n of the set a state's segment holds
    is column adapted_column + n at that state (all False at states before the first move)"""


@dataclass
class Extras:
    """What an adapted op adds to its replay: the intrusions' bodies and the schedule's later viewpoint sets."""

    intrusions: list
    """(body, poses (S, 4, 4), NaN where absent) per intrusion (``scene.add_intrusions``)"""
    schedule: list
    """(first state, last state, cameras (``records.arrays.camera_entries``)) of each set after the first: at the
    rendered states within it the supervising robots stand at its viewpoints and its cameras render too"""

    @property
    def width(self) -> int:
        return max((len(c) for _, _, c in self.schedule), default=0)


def render_some(world, robot, element: Optional[int], traj: Trajectory, states: np.ndarray, picks: list[int],
                 cameras: list[np.ndarray], front: Optional[FrontCameras], cloud_pick: int, K, cfg: RunConfig,
                 extras: Optional[Extras], tick) -> list[dict]:
    """Render the rendered states ``picks`` (indices into ``states``): per state a dict of its RGB frames, PNG
    files, visibility columns (P, C) and, at ``cloud_pick``, the back-projected cloud. ``tick()`` after each view.
    ``extras`` (an adapted op): the intrusions placed at each state, and the later sets' cameras rendered where
    they hold (their RGB as ``frames/adapted_cam<n>_<state>.png``, their visibility after the front's columns).
    ``robot`` is (the construction robot's handle, the placed supervising robots' handles, their viewpoints, the
    floor's height)."""
    cam = cfg.camera
    held = element is not None
    points_local = np.asarray(traj.object_points_local, dtype=np.float64)
    robot, supervisors, viewpoints, floor_z = robot
    groups = _groups(front, held)
    n_cols = len(cameras) + sum(len(g) for g in groups) + (extras.width if extras is not None else 0)
    out = []
    for s in picks:
        i = states[s]
        robot.set_q(traj.q[i])
        if extras is not None:
            place_intrusions(world, extras.intrusions, s)
        if held:
            world.set_body_pose(element, traj.object2world[i])
        pts_world = transforms.transform_points(traj.object2world[i], points_local) if held else None
        got = {"s": s, "frames": [], "files": {}, "cloud": [],
               "visibility": np.zeros((max(len(points_local), 1), n_cols), dtype=bool)}
        for n, T in enumerate(cameras):
            r = pybullet_render.render_view(world, T, K, cam.near, cam.far, rgb=True, link=False)
            got["frames"].append(media.gif_frame(r.rgb))
            stem = f"frames/cam{n + 1}_{int(i):03d}"
            got["files"][f"{stem}.png"] = media.png(r.rgb)
            got["files"][f"{stem}_depth.png"] = media.depth_png(r.depth)
            if held:
                got["visibility"][:, n] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
            if s == cloud_pick:
                got["cloud"].append(backproject(r.depth, r.rgb, T, K, cam.far))
            tick()
        col = len(cameras)
        for group in groups:  # another solution: its robots at its viewpoints, depth and segmentation only
            stand_robots(supervisors, group, floor_z)
            for c in group:
                T = np.asarray(c["cam2world"], dtype=np.float64)
                r = pybullet_render.render_view(world, T, K, cam.near, cam.far, rgb=False, link=False)
                got["visibility"][:, col] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
                col += 1
                tick()
        if groups:
            stand_robots(supervisors, viewpoints, floor_z)
        segment = next((c for first, last, c in (extras.schedule if extras is not None else []) if first <= i <= last),
                       None)
        if segment is not None:  # an adapted set holds this state: its robots there, its cameras' views
            stand_robots(supervisors, segment, floor_z)
            for n, c in enumerate(segment):
                T = np.asarray(c["cam2world"], dtype=np.float64)
                r = pybullet_render.render_view(world, T, K, cam.near, cam.far, rgb=True, link=False)
                got["files"][f"frames/adapted_cam{n + 1}_{int(i):03d}.png"] = media.png(r.rgb)
                if held:
                    got["visibility"][:, col] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
                col += 1
                tick()
            stand_robots(supervisors, viewpoints, floor_z)
        out.append(got)
    return out


def _groups(front: Optional[FrontCameras], held: bool) -> list[list[dict]]:
    """The other solutions' camera groups rendered at each state: none without ``all_solutions`` or in a pick."""
    return front.groups if (front is not None and held) else []


def render_workers(cfg: RunConfig, n_states: int) -> int:
    """How many processes render: ``simulate.workers``, no more than the cores this process may use or the
    states to render (in a pool worker of ``--jobs N``: its share of the cores, ``executor.default_cores``); one
    in a daemonic process (a Dask worker's), which may not start processes of its own."""

    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(cfg.simulate.workers, default_cores(), n_states))


def render_states(world, robot, element: Optional[int], traj: Trajectory, states: np.ndarray, cameras: list[np.ndarray],
                   front: Optional[FrontCameras], cloud_pick: int, K, cfg: RunConfig, label: str, console,
                   extras: Optional[Extras] = None) -> Renders:
    """Step the construction robot (and the element) through the rendered states and render every camera there.

    states : (S,) trajectory indices; cameras : the assigned cameras' (4, 4) cam2world (frames, GIFs, cloud);
    robot : (the construction robot's handle, the placed supervising robots' handles, their viewpoints, the
    floor's height);
    front : with ``simulate.all_solutions``, the other solutions' cameras, rendered for the visibility check alone
    (depth and segmentation, no files), each solution with its robots at its viewpoints;
    cloud_pick : the index into ``states`` whose depth makes the fused cloud; K : Intrinsics (pixels).

    The states are dealt out to ``render_workers`` processes (``simulate.workers``): each forked from this one
    after the world is built, so it holds the same bodies, renders every W-th state and sends its images back.
    The renderer is deterministic, so the files are the same for any number of workers. A worker that fails or
    dies leaves its states to this process.
    """
    held = element is not None
    first_adapted = len(cameras) + sum(len(g) for g in _groups(front, held))
    n_cols = first_adapted + (extras.width if extras is not None else 0)
    P = max(len(traj.object_points_local), 1)
    W = render_workers(cfg, len(states))
    deal = [list(range(w, len(states), W)) for w in range(W)]
    args = (world, robot, element, traj, states)
    tail = (cameras, front, cloud_pick, K, cfg, extras)
    results: list[dict] = []
    with Progress(transient=True, console=console) as progress:
        later = sum(len(c) for i in states for first, last, c in (extras.schedule if extras else []) if first <= i <= last)
        task = progress.add_task(label, total=len(states) * first_adapted + later)
        ctx = multiprocessing.get_context("fork") if W > 1 else None
        children = []
        for w in range(1, W):
            ticks = ctx.Queue()
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=render_child, args=(send, ticks, args, deal[w], tail), daemon=True)
            proc.start()
            send.close()
            children.append((w, proc, recv, ticks))

        def tick():
            progress.advance(task)
            for _, _, _, q in children:
                while not q.empty():
                    progress.advance(task, q.get_nowait())

        results += render_some(*args, deal[0], *tail, tick)
        for w, proc, recv, ticks in children:
            try:
                kind, payload = recv.recv()
            except EOFError:
                kind, payload = "died", None
            proc.join()
            if kind != "ok":  # the states of a worker that failed are rendered here
                results += render_some(*args, deal[w], *tail, tick)
            else:
                results += payload
    results.sort(key=lambda r: r["s"])
    out = Renders(frames={n: [] for n in range(len(cameras))}, files={},
                   visibility=np.zeros((len(states), P, n_cols), dtype=bool), cloud_points=[], cloud_colors=[],
                   adapted_column=first_adapted)
    for r in results:
        for n, rgb in enumerate(r["frames"]):
            out.frames[n].append(rgb)
        out.files.update(r["files"])
        out.visibility[r["s"]] = r["visibility"]
        for p, c in r["cloud"]:
            out.cloud_points.append(p)
            out.cloud_colors.append(c)
    return out


def render_child(send, ticks, args, picks, tail) -> None:
    """A render worker: render ``picks`` in the world inherited from the parent, send ("ok", results) or
    ("error", message), counting views on ``ticks``. Ctrl-C and SIGTERM are the parent's to handle (it cleans up
    and ends its daemon workers): the worker ignores Ctrl-C and dies quietly on SIGTERM or SIGHUP."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    try:
        send.send(("ok", render_some(*args, picks, *tail, lambda: ticks.put(1))))
    except Exception as e:  # the parent renders these states itself
        send.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        send.close()


def fuse_cloud(points: list[np.ndarray], colors: list[np.ndarray], voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """The cameras' points (n, 3) float metres and colours (n, 3) uint8 as one cloud, down-sampled to ``voxel``
    metres with Open3D: ((m, 3) float64, (m, 3) uint8)."""
    o3d = import_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.concatenate(points) if points else np.zeros((0, 3)))
    pcd.colors = o3d.utility.Vector3dVector((np.concatenate(colors) / 255.0) if colors else np.zeros((0, 3)))
    pcd = pcd.voxel_down_sample(voxel)
    return np.asarray(pcd.points), np.clip(np.round(np.asarray(pcd.colors) * 255), 0, 255).astype(np.uint8)
