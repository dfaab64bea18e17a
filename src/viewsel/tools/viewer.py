"""`viewsel view RUN [--op NAME] [--port 8080]`: a run in an interactive 3D viewer in the browser (viser).

The viewer shows the site (every object of bim/scene.json: as-built grey, materials brown, targets green and
translucent), and for the op chosen in its panel: the construction robot's collision boxes and the held element
at the state the slider picks (``Play`` steps through the states), the element's path over the op, the motion
envelope G(s) (Eq. 1) as points, and per supervising robot its camera frustum at its viewpoint, its base and the
path it drives there (from assignment.json; an op not yet allocated shows its selection's cameras). An op
intrusions entered (adapt/adapt.json) shows them too, each where it is at the slider's state and only while it is
there (a worker hi-vis orange, a box brown, a cloud magenta), and the adapted schedule's cameras: each viewpoint
set while it holds, the plan's before the first move. World frame, z up, metres. Nothing is written; the run is
only read.

``build(server, run_dir)`` puts all of it into a ``viser.ViserServer`` and returns the ``Viewer`` (its op and
state controls), for scripts and the tests; ``serve`` runs the server until Ctrl-C.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from viewsel.adapt.intrusions import parse_intrusion
from viewsel.bim.scene import load_scene
from viewsel.config.load import load_config
from viewsel.geometry.transforms import matrix_to_quat
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_json
from viewsel.records.arrays import Trajectory, camera_entries
from viewsel.records.docs import Selection
from viewsel.records.op import Op
from viewsel.run.folders import op_dirs, run_config_of

COLOURS = {"as_built": (170, 170, 170), "material": (176, 122, 70), "target": (80, 170, 90),
           "robot": (255, 140, 0), "element": (40, 110, 220), "path": (40, 110, 220), "envelope": (230, 80, 60)}
CAMERA_COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194)]


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    return tuple(float(v) for v in matrix_to_quat(R))


@dataclass
class Viewer:
    """What ``build`` made: the server, the run's ops, the handles per op, and the op / state shown."""

    server: Any
    run_dir: Path
    ops: list[str]
    nodes: dict[str, list[str]] = field(default_factory=dict)
    """per op, the names of its scene nodes (``/ops/<op>/...``); the site's under ``/site``"""
    op: str = ""
    state: int = 0
    _handles: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)
    _boxes: dict[str, Any] = field(default_factory=dict, repr=False)
    _adapt: dict[str, Any] = field(default_factory=dict, repr=False)
    """per adapted op: (its intrusions, the schedule's segments as (first, last, the handle keys of its cameras))"""

    def show_op(self, op: str) -> None:
        """Show ``op``'s nodes only, at its first state."""
        if op not in self.ops:
            raise ViewselError(f"{self.run_dir}: no op {op!r}; its ops are {', '.join(self.ops)}")
        for name, handles in self._handles.items():
            for h in handles.values():
                h.visible = name == op
        self.op = op
        self.show_state(0)

    def show_state(self, i: int) -> None:
        """Put the shown op's robot boxes and element at state ``i`` (clipped to the op's states)."""
        tr = self._boxes[self.op]
        i = int(np.clip(i, 0, tr.K - 1))
        handles = self._handles[self.op]
        for j in range(tr.L):
            h = handles[f"box{j}"]
            h.position = tuple(float(v) for v in tr.box_center[i, j])
            h.wxyz = _wxyz(tr.box_rotation[i, j])
        found, segments, floor_z = self._adapt.get(self.op, ([], [], 0.0))
        for intrusion in found:
            h = handles[f"intrusion:{intrusion.id}"]
            T = intrusion.pose(i, tr.t, floor_z)
            h.visible = T is not None
            if T is not None:
                h.position = tuple(float(v) for v in T[:3, 3])
                h.wxyz = _wxyz(T[:3, :3])
        for first, last, keys in segments:
            for key in keys:
                handles[key].visible = first <= i <= last
        self.state = i


def _site(server, scene) -> list[str]:
    names = []
    for o in scene.objects:
        v, f = o.mesh_world()
        name = f"/site/{o.layer}/{o.name}"
        server.scene.add_mesh_simple(name, vertices=np.asarray(v, np.float32), faces=np.asarray(f, np.uint32),
                                     color=COLOURS[o.layer], opacity=0.45 if o.layer == "target" else None,
                                     flat_shading=True)
        names.append(name)
    return names


def _bounds(scene) -> tuple[np.ndarray, np.ndarray]:
    """The site's world box, lo (3,) and hi (3,): where the viewer's camera first looks."""
    verts = np.concatenate([o.mesh_world()[0] for o in scene.objects])
    return verts.min(axis=0), verts.max(axis=0)


def _cameras(op: Path) -> list[dict[str, Any]]:
    """The op's final cameras: assignment.json's viewpoints with their robot and path, else selection.json's."""
    if (op / "assignment.json").exists():
        a = read_json(op / "assignment.json", "assignment")
        by_cam = {e["camera"]: e for e in a["assignments"] if e.get("camera") is not None}
        return [{"cam2world": np.asarray(v["cam2world"], float), "base": v["base"],
                 "robot": by_cam.get(i, {}).get("robot", f"v{i + 1}"), "path": by_cam.get(i, {}).get("path")}
                for i, v in enumerate(a["viewpoints"])]
    if (op / "selection.json").exists():
        sel = Selection.load(op / "selection.json")
        return [{"cam2world": np.asarray(c["cam2world"], float), "base": c["base"], "robot": f"v{i + 1}",
                 "path": None} for i, c in enumerate(sel.cameras())]
    return []


def _op_nodes(server, op: Path, cfg, floor_z: float) -> tuple[dict[str, Any], Any]:
    tr = Trajectory.load(op / "trajectory.npz")
    root = f"/ops/{op.name}"
    h: dict[str, Any] = {}
    for j in range(tr.L):
        held = tr.holds_element and j == int(tr.object_index)
        h[f"box{j}"] = server.scene.add_box(f"{root}/robot/{tr.box_names[j]}",
                                            color=COLOURS["element" if held else "robot"],
                                            dimensions=tuple(float(v) for v in tr.box_extent[j]),
                                            opacity=0.9 if held else 0.6)
    path = tr.object2world[:, :3, 3] if tr.holds_element else tr.box_center[:, -1]
    if len(path) > 1:
        seg = np.stack([path[:-1], path[1:]], axis=1).astype(np.float32)
        h["element_path"] = server.scene.add_line_segments(f"{root}/element_path", points=seg,
                                                           colors=COLOURS["path"], thickness=0.015)
    env = tr.envelope
    pick = np.random.default_rng(0).choice(len(env), size=min(len(env), 4000), replace=False)
    h["envelope"] = server.scene.add_point_cloud(f"{root}/envelope", points=env[pick].astype(np.float32),
                                                 colors=COLOURS["envelope"], point_size=0.015)
    for n, c in enumerate(_cameras(op)):
        colour = CAMERA_COLOURS[n % len(CAMERA_COLOURS)]
        T = c["cam2world"]
        h[f"camera{n}"] = server.scene.add_camera_frustum(
            f"{root}/cameras/{c['robot']}", fov=float(cfg.camera.fov_v), aspect=float(cfg.camera.fov_h /
                                                                                     cfg.camera.fov_v),
            scale=0.35, color=colour, wxyz=_wxyz(T[:3, :3]), position=tuple(float(v) for v in T[:3, 3]))
        x, y, yaw = (float(v) for v in c["base"])
        h[f"base{n}"] = server.scene.add_icosphere(f"{root}/bases/{c['robot']}", radius=0.12, color=colour,
                                                   position=(x, y, floor_z + 0.12))
        if c["path"] and len(c["path"]) > 1:
            p = np.array([[px, py, floor_z + 0.02] for px, py, *_ in c["path"]], dtype=np.float32)
            h[f"path{n}"] = server.scene.add_line_segments(f"{root}/paths/{c['robot']}",
                                                           points=np.stack([p[:-1], p[1:]], axis=1),
                                                           colors=colour, thickness=0.03)
    return h, tr


INTRUSION_COLOURS = {"person": (255, 115, 0), "box": (140, 102, 64), "points": (190, 50, 190)}


def _adaptation(server, op: Path, cfg, h: dict[str, Any], tr, floor_z: float):
    """An adapted op's intrusions and later viewpoint sets as nodes (``h`` gains them); returns what
    ``Viewer.show_state`` needs, or None for an op nothing entered."""
    path = op / "adapt" / "adapt.json"
    if not path.is_file():
        return None
    doc = read_json(path, "adaptation", ("intrusions", "schedule"))
    if not doc["intrusions"]:
        return None
    root = f"/ops/{op.name}"
    found = [parse_intrusion(spec, f"{path}, intrusion {n + 1}", path.parent) for n, spec in enumerate(doc["intrusions"])]
    for i in found:
        V, F = i.mesh_local()
        h[f"intrusion:{i.id}"] = server.scene.add_mesh_simple(
            f"{root}/intrusions/{i.id}", vertices=np.asarray(V, np.float32), faces=np.asarray(F, np.uint32),
            color=INTRUSION_COLOURS[i.kind], flat_shading=True)
    handle = Op(op)
    originals = [k for k in h if k.startswith("camera")]
    segments = []
    for k, seg in enumerate(doc["schedule"]):
        if k == 0:
            segments.append((int(seg["first"]), int(seg["last"]), originals))
            continue
        keys = []
        for n, c in enumerate(camera_entries(handle.candidates, handle.poses, seg["cameras"])):
            T = np.asarray(c["cam2world"], dtype=np.float64)
            key = f"adapted{k}_{n}"
            h[key] = server.scene.add_camera_frustum(
                f"{root}/adapted/{k}/v{n + 1}", fov=float(cfg.camera.fov_v),
                aspect=float(cfg.camera.fov_h / cfg.camera.fov_v), scale=0.35,
                color=CAMERA_COLOURS[n % len(CAMERA_COLOURS)], wxyz=_wxyz(T[:3, :3]),
                position=tuple(float(v) for v in T[:3, 3]))
            keys.append(key)
        segments.append((int(seg["first"]), int(seg["last"]), keys))
    return found, segments, floor_z


def check_run(run_dir: Path | str, op: Optional[str] = None) -> list[Path]:
    """The run's op folders, or one line: not a run folder, no ops yet, or no op ``op`` (checked before a server
    starts)."""
    run_dir = Path(run_dir)
    if not (run_dir / "bim" / "scene.json").exists():
        raise ViewselError(f"{run_dir}: not a run folder (no bim/scene.json); pass a folder `viewsel run-all` "
                           "or `viewsel extract-bim` wrote")
    ops = op_dirs(run_dir)
    if not ops:
        raise ViewselError(f"{run_dir}: no ops yet; run `viewsel plan {run_dir}` first")
    if op is not None and op not in [o.name for o in ops]:
        raise ViewselError(f"--op {op}: {run_dir} has no such op; its ops are {', '.join(o.name for o in ops)}")
    return ops


def build(server, run_dir: Path | str, cfg=None, op: Optional[str] = None) -> Viewer:
    """Put the run into ``server`` (a ``viser.ViserServer``) with its op and state controls; returns the Viewer."""
    run_dir = Path(run_dir)
    ops = check_run(run_dir, op)
    if cfg is None:
        cfg = load_config(run_config_of(run_dir))
    server.scene.set_up_direction("+z")
    scene = load_scene(run_dir)
    floor = scene.floor_height
    v = Viewer(server, run_dir, [o.name for o in ops])
    v.nodes["site"] = _site(server, scene)
    lo, hi = _bounds(scene)
    centre, size = (lo + hi) / 2, float(np.max(hi - lo))
    server.initial_camera.look_at = tuple(float(c) for c in centre)
    server.initial_camera.position = (float(centre[0] - 0.55 * size), float(centre[1] - 0.75 * size),
                                      float(hi[2] + 0.55 * size))
    for o in ops:
        handles, tr = _op_nodes(server, o, cfg, floor)
        adapted = _adaptation(server, o, cfg, handles, tr, floor)
        if adapted is not None:
            v._adapt[o.name] = adapted
        v._handles[o.name], v._boxes[o.name] = handles, tr
        v.nodes[o.name] = [h.name for h in handles.values()]
    first = op or v.ops[0]
    gui = server.gui
    op_menu = gui.add_dropdown("op", options=tuple(v.ops), initial_value=first)
    slider = gui.add_slider("state", min=0, max=max(v._boxes[first].K - 1, 1), step=1, initial_value=0)
    playing = gui.add_checkbox("play", initial_value=False)

    @op_menu.on_update
    def _(_event) -> None:
        v.show_op(op_menu.value)
        slider.max = max(v._boxes[v.op].K - 1, 1)
        slider.value = 0

    @slider.on_update
    def _(_event) -> None:
        v.show_state(int(slider.value))

    def play() -> None:
        while not getattr(server, "_viewsel_stopped", False):
            if playing.value:
                slider.value = (int(slider.value) + 1) % (v._boxes[v.op].K)
            time.sleep(0.05)

    threading.Thread(target=play, daemon=True).start()
    v.show_op(first)
    return v


def serve(run_dir: Path | str, op: Optional[str] = None, host: str = "127.0.0.1", port: int = 8080,
          cfg=None, say=print) -> None:
    """`viewsel view`: check the run and ``op``, start the server, say its address, serve until Ctrl-C."""
    import viser

    check_run(run_dir, op)  # a bad folder or op is one line, before any server starts
    if cfg is None:
        cfg = load_config(run_config_of(run_dir))

    with contextlib.redirect_stdout(sys.stderr):  # viser's banner is a log line, not the command's result
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        except OSError as e:
            raise ViewselError(f"--port {port}: cannot serve on {host}:{port} ({e.strerror or e}); pass another "
                               "--port") from None
    try:
        build(server, run_dir, cfg, op)
        say(f"viewsel view {run_dir}: open http://{host}:{server.get_port()} in a browser (Ctrl-C stops)")
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:  # the way to stop a viewer: not an error
        pass
    finally:
        server._viewsel_stopped = True
        with contextlib.redirect_stdout(sys.stderr):
            server.stop()
