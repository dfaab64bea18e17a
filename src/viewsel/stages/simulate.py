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

With ``simulate.all_solutions`` a place op also renders the cameras of every
other Pareto solution (pareto.json) at the same states, depth and segmentation
only (no frames, GIFs or cloud), each solution with the supervising robots
moved to its own viewpoints (they hide what they would hide there), and
simulation.json's ``solutions`` compares each solution's rendered AvgVis with
its grid estimate: the Spearman correlation of the two rankings and whether
the solution the grid ranking chose is the one the render ranks first.

The renderer has square pixels, as the real sensor: the image keeps
``simulate.scale`` of the camera's width, f = (W/2) / tan(fov_h/2) = fx = fy,
and the height follows from the vertical FOV, H = round(2 f tan(fov_v/2)),
principal point at the image centre; so the rendered views and the grid
estimate judge the same view.
"""

from __future__ import annotations

import io
import math
import struct
import time
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.geometry import transforms
from viewsel.io.staged import StagedOutputs
from viewsel.io.files import atomic_write_bytes, write_json, write_ply
from viewsel.run.provenance import Outcome
from viewsel.bim.scene import Scene
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.records.docs import Assignment, OpInfo
from viewsel.records.op import Op
from viewsel.records.arrays import Trajectory, camera_entries
from viewsel.planning.site import Site, site_during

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
    """The render intrinsics of the configured camera at ``simulate.scale`` of its width, with square pixels.

    returns : Intrinsics, pixels: width W = round(scale x camera width) (at least 8), focal length
    f = (W/2) / tan(fov_h/2) = fx = fy, height H = round(2 f tan(fov_v/2)) (at least 8), principal point
    (W/2, H/2). The image then spans fov_h exactly and fov_v to within half a pixel; the camera's
    configured height is not used (its aspect would make fx != fy).
    """
    from viewsel.robots.pybullet_render import Intrinsics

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


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png(array: np.ndarray) -> bytes:
    """PNG bytes of an RGB image (H, W, 3) uint8 or a 16-bit grayscale image (H, W) uint16.

    zlib at level 1, RGB rows unfiltered and 16-bit rows with PNG's 'Up' filter (the smaller files for these
    flat-shaded frames and smooth depth maps). PIL's encoder tries every filter on every row, which made it
    3-4 times slower here for files of about the same size.
    """
    a = np.ascontiguousarray(array)
    h, w = a.shape[:2]
    if a.dtype == np.uint16 and a.ndim == 2:
        rows, depth_bits, colour_type, filt = a.astype(">u2").view(np.uint8).reshape(h, 2 * w), 16, 0, 2
    elif a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        rows, depth_bits, colour_type, filt = a.reshape(h, 3 * w), 8, 2, 0
    else:
        raise ValueError(f"_png takes (H, W, 3) uint8 or (H, W) uint16, not {a.shape} {a.dtype}")
    data = np.empty((h, rows.shape[1] + 1), dtype=np.uint8)
    data[:, 0] = filt
    data[:, 1:] = rows
    if filt == 2:
        data[1:, 1:] -= rows[:-1]  # Up: each byte minus the byte above it, modulo 256
    header = struct.pack(">IIBBBBB", w, h, depth_bits, colour_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header)
            + _png_chunk(b"IDAT", zlib.compress(data.tobytes(), 1)) + _png_chunk(b"IEND", b""))


def _depth_png(depth: np.ndarray) -> bytes:
    """A RealSense-style depth PNG of depth (H, W) metres along the optical axis: 16-bit millimetres, 0 where
    there is no return (inf), truncated to the millimetre, at most 65535."""
    mm = depth * 1000.0
    mm[~np.isfinite(mm)] = 0.0
    np.minimum(mm, 65535.0, out=mm)
    return _png(mm.astype(np.uint16))


def _gif_frame(rgb: np.ndarray):
    """An RGB frame (H, W, 3) uint8 as a GIF frame: a PIL palette image of its own 256 colours, by PIL's fast
    octree (the default median cut took most of the stage's encoding time). Made where the frame is rendered, so
    render workers quantise their own frames and send a third of the bytes."""
    from PIL import Image

    return Image.fromarray(rgb).quantize(256, method=Image.Quantize.FASTOCTREE)


def _gif(imgs: list, fps: float = 8.0) -> bytes:
    """A looping GIF of ``_gif_frame`` images at ``fps`` frames per second."""
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return buf.getvalue()


@dataclass
class _Renders:
    """What the cameras saw over the rendered states."""

    frames: dict[int, list]
    """assigned camera n -> its frames as GIF frames (``_gif_frame``), in state order"""
    files: dict[str, bytes]
    """sim/-relative path -> PNG bytes of every RGB and 16-bit depth frame"""
    visibility: np.ndarray
    """(S, max(P, 1), C) bool: target point p shown by camera c at rendered state s (all False for a pick);
    columns 0 .. N-1 are the assigned cameras, the rest the other cameras of the Pareto front"""
    cloud_points: list[np.ndarray]
    """per assigned camera, (n, 3) float world points, metres, of its depth at the cloud state"""
    cloud_colors: list[np.ndarray]
    """per assigned camera, (n, 3) uint8 colours of those points"""


@dataclass
class FrontCameras:
    """The cameras of every Pareto solution as ``simulate.all_solutions`` renders them: the assigned solution's
    with the frames, every other solution's on their own, its supervising robots standing at its viewpoints."""

    candidates: list[list[int]]
    """per Pareto solution j, its candidates (indices into candidates.npz)"""
    columns: list[list[int]]
    """per solution j, its cameras' columns in ``_Renders.visibility``: the assigned solution's are the assigned
    cameras' columns 0 .. N-1 (assignment.json's ``viewpoints`` order), every other solution's its own columns
    N, N+1, ... in solution order"""
    groups: list[list[dict]]
    """per solution other than the assigned one, in column order, its cameras (``records.camera_entries``: each
    with ``cam2world``, ``base`` (x, y, yaw) and ``arm``): rendered together, the supervising robots moved to
    these viewpoints first"""

    @property
    def extra(self) -> list[np.ndarray]:
        """(4, 4) cam2world of every group's cameras, column N onwards."""
        return [np.asarray(c["cam2world"], dtype=np.float64) for g in self.groups for c in g]


def front_cameras(combos: list[list[int]], entries: list[list[dict]], viewpoints: list[dict]) -> FrontCameras:
    """Map every Pareto solution's cameras to render columns.

    combos : per solution its candidates; entries : per solution ``records.camera_entries`` of them (each with
    ``candidate``, ``cam2world`` (4, 4) metres, ``base``, ``arm``); viewpoints : assignment.json's. The assigned
    solution is the one whose cameras are exactly the viewpoints (the same candidates at the same poses); its
    cameras are the assigned ones, rendered once with the frames. Every other solution's cameras get columns of
    their own, since its robots stand elsewhere and hide other things.
    """
    column: dict[int, int] = {}
    for n, v in enumerate(viewpoints):
        if v.get("candidate") is not None:
            column.setdefault(int(v["candidate"]), n)
    poses = {c: np.asarray(viewpoints[n]["cam2world"], dtype=np.float64) for c, n in column.items()}

    def assigned(cams: list[dict]) -> bool:
        return len(cams) == len(viewpoints) and len({int(c["candidate"]) for c in cams}) == len(cams) and all(
            int(c["candidate"]) in column and np.allclose(poses[int(c["candidate"])], c["cam2world"], atol=1e-9)
            for c in cams)

    columns, groups, nxt = [], [], len(viewpoints)
    for cams in entries:
        if assigned(cams):
            columns.append([column[int(c["candidate"])] for c in cams])
            continue
        columns.append(list(range(nxt, nxt + len(cams))))
        groups.append(list(cams))
        nxt += len(cams)
    return FrontCameras([list(map(int, c)) for c in combos], columns, groups)


def _add_site(world, scene: Scene, site: Site, op: OpInfo, traj: Trajectory, held: bool, states: np.ndarray,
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
    from viewsel.robots.pybullet_render import add_visual_mesh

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


def _add_robots(world, cfg: RunConfig, traj: Trajectory, asg: Assignment, viewpoints: list[dict], floor_z: float):
    """The construction robot at its trajectory's base and the supervising robots where the assignment puts them
    (at their viewpoint, or left where they stand), on the floor at height ``floor_z`` metres; returns the
    construction robot's handle, the handles of the robots with a viewpoint, the viewpoints they stand at (in the
    assignment's order) and ``floor_z``. A mixed fleet's robots are each loaded from their own model (a handle's
    ``fleet_model`` names it; None for a fleet of one model)."""
    from viewsel.navigation.fleet import load_model, models
    from viewsel.robots import load_construction_robot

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
        handle = world.add_robot(sup_model, _on_floor(x, y, yaw, floor_z), name=f"supervisor_{a['robot']}")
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


def _on_floor(x: float, y: float, yaw: float, floor_z: float) -> np.ndarray:
    """(4, 4) base2world of a supervising robot at (x, y, yaw) on the floor at height floor_z, metres, radians."""
    from viewsel.robots import planar_base2world

    T = planar_base2world(x, y, yaw)[0]
    T[2, 3] = floor_z
    return T


def _stand(robots: list, cams: list[dict], floor_z: float) -> None:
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
        handle.set_base_pose(_on_floor(x, y, yaw, floor_z))
        handle.set_q(np.asarray(c["arm"], dtype=np.float64))


def _render_some(world, robot, element: Optional[int], traj: Trajectory, states: np.ndarray, picks: list[int],
                 cameras: list[np.ndarray], front: Optional[FrontCameras], cloud_pick: int, K, cfg: RunConfig,
                 tick) -> list[dict]:
    """Render the rendered states ``picks`` (indices into ``states``): per state a dict of its RGB frames, PNG
    files, visibility columns (P, C) and, at ``cloud_pick``, the back-projected cloud. ``tick()`` after each view.
    ``robot`` is (the construction robot's handle, the placed supervising robots' handles, their viewpoints, the
    floor's height)."""
    from viewsel.robots import pybullet_render

    cam = cfg.camera
    held = element is not None
    points_local = np.asarray(traj.object_points_local, dtype=np.float64)
    robot, supervisors, viewpoints, floor_z = robot
    groups = _groups(front, held)
    n_cols = len(cameras) + sum(len(g) for g in groups)
    out = []
    for s in picks:
        i = states[s]
        robot.set_q(traj.q[i])
        if held:
            world.set_body_pose(element, traj.object2world[i])
        pts_world = transforms.transform_points(traj.object2world[i], points_local) if held else None
        got = {"s": s, "frames": [], "files": {}, "cloud": [],
               "visibility": np.zeros((max(len(points_local), 1), n_cols), dtype=bool)}
        for n, T in enumerate(cameras):
            r = pybullet_render.render_view(world, T, K, cam.near, cam.far, rgb=True, link=False)
            got["frames"].append(_gif_frame(r.rgb))
            stem = f"frames/cam{n + 1}_{int(i):03d}"
            got["files"][f"{stem}.png"] = _png(r.rgb)
            got["files"][f"{stem}_depth.png"] = _depth_png(r.depth)
            if held:
                got["visibility"][:, n] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
            if s == cloud_pick:
                got["cloud"].append(backproject(r.depth, r.rgb, T, K, cam.far))
            tick()
        col = len(cameras)
        for group in groups:  # another solution: its robots at its viewpoints, depth and segmentation only
            _stand(supervisors, group, floor_z)
            for c in group:
                T = np.asarray(c["cam2world"], dtype=np.float64)
                r = pybullet_render.render_view(world, T, K, cam.near, cam.far, rgb=False, link=False)
                got["visibility"][:, col] = render_visibility(pts_world, T, r.depth, r.body, element, K, cfg)
                col += 1
                tick()
        if groups:
            _stand(supervisors, viewpoints, floor_z)
        out.append(got)
    return out


def _groups(front: Optional[FrontCameras], held: bool) -> list[list[dict]]:
    """The other solutions' camera groups rendered at each state: none without ``all_solutions`` or in a pick."""
    return front.groups if (front is not None and held) else []


def render_workers(cfg: RunConfig, n_states: int) -> int:
    """How many processes render: ``simulate.workers``, no more than the cores this process may use or the
    states to render (in a pool worker of ``--jobs N``: its share of the cores, ``executor.default_cores``); one
    in a daemonic process (a Dask worker's), which may not start processes of its own."""
    import multiprocessing

    from viewsel.run.executor import default_cores

    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(cfg.simulate.workers, default_cores(), n_states))


def _render_states(world, robot, element: Optional[int], traj: Trajectory, states: np.ndarray, cameras: list[np.ndarray],
                   front: Optional[FrontCameras], cloud_pick: int, K, cfg: RunConfig, label: str, console) -> _Renders:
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
    import multiprocessing

    from rich.progress import Progress

    held = element is not None
    n_cols = len(cameras) + sum(len(g) for g in _groups(front, held))
    P = max(len(traj.object_points_local), 1)
    W = render_workers(cfg, len(states))
    deal = [list(range(w, len(states), W)) for w in range(W)]
    args = (world, robot, element, traj, states)
    tail = (cameras, front, cloud_pick, K, cfg)
    results: list[dict] = []
    with Progress(transient=True, console=console) as progress:
        task = progress.add_task(label, total=len(states) * n_cols)
        ctx = multiprocessing.get_context("fork") if W > 1 else None
        children = []
        for w in range(1, W):
            ticks = ctx.Queue()
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_render_child, args=(send, ticks, args, deal[w], tail), daemon=True)
            proc.start()
            send.close()
            children.append((w, proc, recv, ticks))

        def tick():
            progress.advance(task)
            for _, _, _, q in children:
                while not q.empty():
                    progress.advance(task, q.get_nowait())

        results += _render_some(*args, deal[0], *tail, tick)
        for w, proc, recv, ticks in children:
            try:
                kind, payload = recv.recv()
            except EOFError:
                kind, payload = "died", None
            proc.join()
            if kind != "ok":  # the states of a worker that failed are rendered here
                results += _render_some(*args, deal[w], *tail, tick)
            else:
                results += payload
    results.sort(key=lambda r: r["s"])
    out = _Renders(frames={n: [] for n in range(len(cameras))}, files={},
                   visibility=np.zeros((len(states), P, n_cols), dtype=bool), cloud_points=[], cloud_colors=[])
    for r in results:
        for n, rgb in enumerate(r["frames"]):
            out.frames[n].append(rgb)
        out.files.update(r["files"])
        out.visibility[r["s"]] = r["visibility"]
        for p, c in r["cloud"]:
            out.cloud_points.append(p)
            out.cloud_colors.append(c)
    return out


def _render_child(send, ticks, args, picks, tail) -> None:
    """A render worker: render ``picks`` in the world inherited from the parent, send ("ok", results) or
    ("error", message), counting views on ``ticks``. Ctrl-C and SIGTERM are the parent's to handle (it cleans up
    and ends its daemon workers): the worker ignores Ctrl-C and dies quietly on SIGTERM or SIGHUP."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    try:
        send.send(("ok", _render_some(*args, picks, *tail, lambda: ticks.put(1))))
    except Exception as e:  # the parent renders these states itself
        send.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        send.close()


def _fuse_cloud(points: list[np.ndarray], colors: list[np.ndarray], voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """The cameras' points (n, 3) float metres and colours (n, 3) uint8 as one cloud, down-sampled to ``voxel``
    metres with Open3D: ((m, 3) float64, (m, 3) uint8)."""
    from viewsel.io.open3d_lib import import_open3d

    o3d = import_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.concatenate(points) if points else np.zeros((0, 3)))
    pcd.colors = o3d.utility.Vector3dVector((np.concatenate(colors) / 255.0) if colors else np.zeros((0, 3)))
    pcd = pcd.voxel_down_sample(voxel)
    return np.asarray(pcd.points), np.clip(np.round(np.asarray(pcd.colors) * 255), 0, 255).astype(np.uint8)


def spearman(grid: np.ndarray, rendered: np.ndarray) -> Optional[float]:
    """Spearman's rank correlation of two scores of the same solutions (scipy.stats.spearmanr, ties ranked by
    their mean rank); None for fewer than two solutions or where either score is constant (no ranking).

    grid, rendered : (J,) the solutions' AvgVis, shares of points in [0, 1].
    """
    from scipy.stats import spearmanr

    grid, rendered = np.asarray(grid, dtype=np.float64), np.asarray(rendered, dtype=np.float64)
    if len(grid) < 2 or np.ptp(grid) == 0 or np.ptp(rendered) == 0:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rho = float(spearmanr(grid, rendered).statistic)
    return rho if np.isfinite(rho) else None


def compare_solutions(front: FrontCameras, rendered_vis: np.ndarray, grid_per_state: np.ndarray,
                      states: np.ndarray, ranking: list[int], chosen: int) -> dict:
    """simulation.json's ``solutions``: every Pareto solution's rendered AvgVis beside its grid estimate.

    rendered_vis : (S, P, C) bool, target point p shown by render column c at rendered state s;
    grid_per_state : (J, K) float, visibility.npz's ``solution_vis_per_state`` (Eq. 7, shares in [0, 1]);
    states : (S,) the rendered trajectory states; ranking : selection.json's ranking (best first);
    chosen : selection.json's ``solution``, the one the grid ranking chose.
    Each row has the grid AvgVis at the rendered states (like for like with the render) and over all K states
    (Eq. 4, what the visibility stage ranked by); ``spearman_rho`` correlates the first with the rendered
    AvgVis, ``spearman_rho_all_states`` the second. The render's best is the solution with the highest
    rendered AvgVis, ties going to the earliest in ``ranking``; ``gap`` is its rendered AvgVis minus the
    chosen solution's (0 when they are the same).
    """
    grid_all = np.asarray(grid_per_state, dtype=np.float64)
    grid, full = grid_all[:, states].mean(axis=1), grid_all.mean(axis=1)
    rendered = np.array([rendered_vis[:, :, cols].any(axis=2).mean(axis=1).mean() for cols in front.columns])
    rows = [{"solution": j, "candidates": front.candidates[j], "grid_avg": round(float(grid[j]), 6),
             "grid_avg_all_states": round(float(full[j]), 6), "rendered_avg": round(float(rendered[j]), 6),
             "difference": round(float(rendered[j] - grid[j]), 6)}
            for j in range(len(front.columns))]
    order = [j for j in ranking if 0 <= j < len(rows)] + [j for j in range(len(rows)) if j not in ranking]
    best = max(order, key=lambda j: (rows[j]["rendered_avg"], -order.index(j)))
    rho, rho_all = spearman(grid, rendered), spearman(full, rendered)
    return {
        "n_solutions": len(rows),
        "n_cameras": int(rendered_vis.shape[2]),
        "rows": rows,
        "spearman_rho": None if rho is None else round(rho, 6),
        "spearman_rho_all_states": None if rho_all is None else round(rho_all, 6),
        "grid_choice": int(chosen),
        "grid_choice_rendered_avg": rows[chosen]["rendered_avg"],
        "render_best": int(best),
        "render_best_rendered_avg": rows[best]["rendered_avg"],
        "gap": round(rows[best]["rendered_avg"] - rows[chosen]["rendered_avg"], 6),
    }


def _result(op_dir: Path, op: dict, cfg: RunConfig, K, solution, states: np.ndarray, cameras: list[np.ndarray],
            cloud_state: int, n_cloud: int, rendered_vis: Optional[np.ndarray], grid_vis) -> dict:
    """simulation.json's content; rendered_vis (S, P, N) bool of the assigned cameras is None for a pick, which
    holds no element; grid_vis (K,) the assigned solution's Vis per state (Eq. 7) or None."""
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


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) OpenCV cam2world (x right, y down, z forward) at ``eye`` looking at ``target``, world z up."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


def _along(points: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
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
    from viewsel.robots import pybullet_render
    from viewsel.robots.pybullet_render import Intrinsics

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
            p, d = _along(path, t)
            heading = goal[2] if t >= 1.0 or np.linalg.norm(d[:2]) < 1e-9 else math.atan2(d[1], d[0])
            if getattr(h, "aerial", False):
                yaw = goal[2] if t >= 1.0 else heading
                q = goal_arm.copy()
                q[0] = p[2] - floor_z
                q[1:] = h.start_arm[1:] + min(1.0, t / 0.8) * (goal_arm[1:] - h.start_arm[1:])
                h.set_base_pose(_on_floor(p[0], p[1], yaw, floor_z))
            else:
                u = min(1.0, max(0.0, (t - 0.8) / 0.2))
                q = h.start_arm + u * (goal_arm - h.start_arm)
                h.set_base_pose(_on_floor(p[0], p[1], heading, floor_z))
            h.set_q(q)
        r = pybullet_render.render_view(world, T, K, 0.05, 200.0, rgb=True, link=False)
        frames.append(r.rgb)
    return frames


def _write_sim(sim_dir: Path, renders: _Renders, cloud_xyz: np.ndarray, cloud_col: np.ndarray, result: dict,
               drive: Optional[list] = None) -> None:
    with StagedOutputs(sim_dir, replaces=["**/*"]) as st:  # sim/ holds one replay: the frames of a longer one go
        for rel, data in renders.files.items():
            atomic_write_bytes(st / rel, data)
        for n in renders.frames:
            atomic_write_bytes(st / f"cam{n + 1}.gif", _gif(renders.frames[n]))
        write_ply(st / "fused_cloud.ply", cloud_xyz, colors=cloud_col)
        if drive:
            atomic_write_bytes(st / "drive.gif", _gif([_gif_frame(f) for f in drive], fps=6.0))
            atomic_write_bytes(st / "overview.png", _png(drive[-1]))
        write_json(st / "simulation.json", "simulation", result)


def run(op_dir: Path | str, cfg: RunConfig, console=None) -> Outcome:
    """Replay one op in PyBullet, render the selected cameras and write ``sim/``; returns a one-line summary."""
    from viewsel.robots.pybullet_render import near_clip_box
    from viewsel.robots.pybullet_world import World

    t0 = time.perf_counter()
    handle = Op(op_dir)
    op_dir, run_dir = handle.dir, handle.run_dir
    op, traj, asg, scene = handle.info, handle.trajectory, handle.assignment, handle.scene
    site = site_during(scene, run_dir, op_dir.name)
    held = int(traj.object_index) >= 0 and op.is_place

    K = intrinsics_for(cfg)
    states = rendered_states(len(traj.q), cfg.simulate.every_nth_state, cfg.simulate.max_frames)
    # assignment.json is the one record of the cameras the robots actually went to
    viewpoints, solution = asg.viewpoints, asg["solution"]
    cameras = [np.asarray(c["cam2world"], dtype=np.float64) for c in viewpoints]
    cloud_pick = len(states) // 2 if cfg.simulate.cloud_state is None else int(
        np.argmin(np.abs(states - cfg.simulate.cloud_state)))
    inputs = [op_dir / "op.json", op_dir / "trajectory.npz", handle.path("assignment.json"), handle.scene_path]
    front = None
    if cfg.simulate.all_solutions and held:
        pareto, candidates, poses = handle.pareto, handle.candidates, handle.poses
        front = front_cameras(pareto.combos, [camera_entries(candidates, poses, c) for c in pareto.combos],
                              viewpoints)
        grid_per_state = handle.visibility.solution_vis_per_state
        chosen = int(handle.selection["solution"])
        if grid_per_state.shape != (len(pareto.combos), len(traj.q)) or not 0 <= chosen < len(pareto.combos):
            raise ViewselError(f"{handle.path('visibility.npz')}: {grid_per_state.shape[0]} solution(s) over "
                               f"{grid_per_state.shape[1]} states and selection.json's solution {chosen}, but "
                               f"pareto.json has {len(pareto.combos)} solution(s) and the trajectory {len(traj.q)} "
                               f"states; re-run `viewsel visibility {op_dir}`")
        inputs += [handle.path(n) for n in ("pareto.json", "candidates.npz", "poses.npz", "selection.json",
                                             "visibility.npz")]

    extra = front.extra if front else []
    clip_boxes = np.array([near_clip_box(T, K, cfg.camera.near) for T in cameras + extra]).reshape(-1, 2, 3)
    with World() as world:
        # the robots first: nearest the cameras
        robots = _add_robots(world, cfg, traj, asg, viewpoints, scene.floor_height)
        element = _add_site(world, scene, site, op, traj, held, states, clip_boxes)
        renders = _render_states(world, robots, element, traj, states, cameras, front, cloud_pick, K, cfg,
                                 f"simulate {op_dir.name}", console)
        robots[0].set_q(traj.q[0])
        if held:
            world.set_body_pose(element, traj.object2world[0])
        drive = drive_frames(world, robots[0], cfg, robots[3])
    cloud_xyz, cloud_col = _fuse_cloud(renders.cloud_points, renders.cloud_colors, cfg.simulate.cloud_voxel)
    result = _result(op_dir, op, cfg, K, solution, states, cameras, states[cloud_pick], len(cloud_xyz),
                     renders.visibility[:, :, :len(cameras)] if held else None,
                     asg.metrics.get("visibility_per_state"))
    if front is not None:
        result["solutions"] = compare_solutions(front, renders.visibility, grid_per_state, states,
                                                handle.selection.ranking, chosen)

    sim_dir = op_dir / "sim"
    if drive:
        result["drive"] = {"animation": "drive.gif", "overview": "overview.png", "frames": len(drive)}
    _write_sim(sim_dir, renders, cloud_xyz, cloud_col, result, drive)
    vis_txt = ""
    if held:
        vis_txt = f", rendered AvgVis {result['visibility']['rendered_avg']:.3f}"
        if "grid_avg_at_rendered_states" in result["visibility"]:
            vis_txt += f" (grid estimate {result['visibility']['grid_avg_at_rendered_states']:.3f})"
    if front is not None:
        sol = result["solutions"]
        rho = "–" if sol["spearman_rho"] is None else f"{sol['spearman_rho']:.2f}"
        vis_txt += (f"; {sol['n_solutions']} solutions over {sol['n_cameras']} cameras: Spearman rho {rho}, "
                    f"chosen {sol['grid_choice']} renders {sol['grid_choice_rendered_avg']:.3f}, "
                    f"render's best {sol['render_best']} {sol['render_best_rendered_avg']:.3f}")
    message = (f"simulate {op_dir.name}: {len(states)} states x {len(cameras)} camera(s) at {K.width}x{K.height}"
               f"{vis_txt}, fused cloud {len(cloud_xyz)} points; wrote sim/ ({time.perf_counter() - t0:.1f} s)")
    return Outcome(message, inputs=inputs, outputs=[sim_dir / "simulation.json", sim_dir / "fused_cloud.ply"])
