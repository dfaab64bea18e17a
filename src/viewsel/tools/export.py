"""`viewsel export RUN --format csv|json|ros|rhino|gltf --out PATH`: a run's chosen viewpoints for the tools
users live in (docs/formats.md §4).

Every format carries, per op and supervising robot, the camera pose the robot goes to (its optical frame: x
right, y down, z forward, in the world frame), the base pose (x, y, yaw), the arm's joints, the path length and
the op's metrics, read from each op's ``assignment.json`` (the one record of the final viewpoints). A robot that
stays where it is in an op (no viewpoint) is a row with empty pose fields in the CSV and is left out of the
other formats. The export only reads the run; it never changes it, and its own files are written atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from viewsel.geometry.transforms import make_transform, matrix_to_quat, rot_z
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes
from viewsel.planning.site import site_during
from viewsel.records.docs import Control
from viewsel.records.op import Op
from viewsel.run.folders import op_dirs

FORMATS = ("csv", "json", "ros", "rhino", "gltf")
FRUSTUM_DEPTH = 1.0
"""Metres: how deep the drawn frusta (rhino, gltf) reach; the coverage frustum itself reaches camera.far."""
WORLD_FRAME = "world"
"""The frame id of every exported pose (the BIM's frame, z up, metres)."""


@dataclass
class Viewpoint:
    """One robot's viewpoint in one op."""

    op: str
    kind: str
    target: str
    robot: str
    camera: Optional[int]
    cam2world: Optional[np.ndarray]
    base: Optional[list[float]]
    arm: Optional[list[float]]
    path: list[list[float]]
    path_length: float
    metrics: dict
    joints: Optional[dict] = None
    """the joint targets by name, from control.json where allocate wrote one (a drone's altitude and gimbal)"""

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        return matrix_to_quat(self.cam2world[:3, :3])


def viewpoints(run_dir: Path) -> list[Viewpoint]:
    """Every op's robots and their viewpoints, in op order (the ops must be allocated)."""
    run_dir = Path(run_dir)
    ops = op_dirs(run_dir)
    if not ops:
        raise ViewselError(f"{run_dir}: no op folders; pass a run folder after `viewsel run-all` (or plan .. "
                           "allocate)")
    out = []
    for d in ops:
        op = Op(d)
        info, asg = op.info, op.assignment
        ctl = {}
        if op.path("control.json").exists():
            ctl = {r["robot"]: r["joints"] for r in Control.load(op.path("control.json")).robots}
        for a in asg.assignments:
            cam = asg.viewpoints[a["camera"]] if a["camera"] is not None else None
            out.append(Viewpoint(d.name, info.kind, str(info["target"]), a["robot"], a["camera"],
                                 np.asarray(cam["cam2world"], dtype=np.float64) if cam else None,
                                 list(cam["base"]) if cam else None, list(cam["arm"]) if cam else None,
                                 a["path"], float(a["path_length"]), dict(asg.metrics), ctl.get(a["robot"]) or None))
    return out


# --------------------------------------------------------------------------- csv, json (compas frames), ros


CSV_COLUMNS = ["op", "kind", "target", "robot", "viewpoint", "cam_x", "cam_y", "cam_z", "cam_qw", "cam_qx", "cam_qy",
               "cam_qz", "base_x", "base_y", "base_yaw_deg", "arm_joint1", "arm_joint2", "arm_joint3",
               "arm_joint4", "path_length_m", "op_coverage", "op_distance_m", "op_avg_visibility"]
"""The CSV's header: positions in metres, the camera's quaternion in (w, x, y, z) order, arm joints in radians."""


def _r(x: float, n: int = 6) -> float:
    return round(float(x), n)


def to_csv(vps: list[Viewpoint]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for v in vps:
        m = v.metrics
        row = [v.op, v.kind, v.target, v.robot, "" if v.camera is None else v.camera + 1]
        if v.cam2world is not None:
            row += [_r(x) for x in v.cam2world[:3, 3]] + [_r(x) for x in v.quaternion_wxyz]
            row += [_r(v.base[0]), _r(v.base[1]), _r(math.degrees(v.base[2]), 3)] + [_r(q) for q in v.arm[:4]]
            row += [""] * (4 - len(v.arm[:4]))
        else:
            row += [""] * 14
        row += [_r(v.path_length, 4)] + ["" if m.get(k) is None else _r(m[k], 4)
                                         for k in ("coverage", "distance", "avg_visibility")]
        w.writerow(row)
    return buf.getvalue().encode("utf-8")


def _frame(T: np.ndarray) -> dict:
    """A compas ``Frame`` as data: point, xaxis, yaxis (``compas.geometry.Frame(point, xaxis, yaxis)``)."""
    return {"point": [_r(x) for x in T[:3, 3]], "xaxis": [_r(x) for x in T[:3, 0]], "yaxis": [_r(x) for x in T[:3, 1]]}


def _base_T(base: list[float]) -> np.ndarray:
    """The base's footprint frame at [x, y, yaw] on the floor plane z = 0."""
    x, y, yaw = base
    return make_transform(rot_z(yaw), [x, y, 0.0])


def to_json(vps: list[Viewpoint]) -> bytes:
    ops: dict[str, dict] = {}
    for v in vps:
        entry = ops.setdefault(v.op, {"op": v.op, "kind": v.kind, "target": v.target, "metrics": v.metrics,
                                      "robots": []})
        if v.cam2world is None:
            continue
        entry["robots"].append({"robot": v.robot, "viewpoint": v.camera + 1, "camera_frame": _frame(v.cam2world),
                                "base_frame": _frame(_base_T(v.base)),
                                "base": {"x": _r(v.base[0]), "y": _r(v.base[1]), "yaw_rad": _r(v.base[2])},
                                "arm_joints_rad": [_r(q) for q in v.arm], "path_length_m": _r(v.path_length, 4)})
    doc = {"format": "viewsel viewpoints", "units": "m",
           "frames": "compas Frame data (point, xaxis, yaxis) in the world frame; camera_frame is the optical frame "
                     "(x right, y down, z = xaxis x yaxis forward); base_frame is the robot's footprint (x forward)",
           "ops": list(ops.values())}
    return (json.dumps(doc, indent=2) + "\n").encode("utf-8")


def _pose_stamped(T: np.ndarray, frame_id: str) -> dict:
    w, x, y, z = matrix_to_quat(T[:3, :3])
    p = T[:3, 3]
    return {"header": {"frame_id": frame_id},
            "pose": {"position": {"x": _r(p[0]), "y": _r(p[1]), "z": _r(p[2])},
                     "orientation": {"x": _r(x), "y": _r(y), "z": _r(z), "w": _r(w)}}}


def to_ros(vps: list[Viewpoint]) -> dict[str, bytes]:
    """One YAML file per robot: per op, the camera's and the base's poses as geometry_msgs/PoseStamped."""
    by_robot: dict[str, list] = {}
    for v in vps:
        if v.cam2world is None:
            continue
        by_robot.setdefault(v.robot, []).append({
            "op": v.op, "kind": v.kind, "target": v.target,
            "camera_pose": _pose_stamped(v.cam2world, WORLD_FRAME),
            "base_pose": _pose_stamped(_base_T(v.base), WORLD_FRAME),
            "arm_joints": ({k: _r(q) for k, q in v.joints.items()} if v.joints
                           else {f"joint{i + 1}": _r(q) for i, q in enumerate(v.arm)}),
            "path_length": _r(v.path_length, 4)})
    head = ("# viewsel viewpoints for one supervising robot: per op, geometry_msgs/PoseStamped of its camera's "
            "optical frame\n# (camera_optical_frame: x right, y down, z forward) and of its base (base_footprint), "
            f"in frame '{WORLD_FRAME}'; metres, quaternions x y z w.\n")
    return {f"{robot}.yaml": (head + yaml.safe_dump({"robot": robot, "viewpoints": items}, sort_keys=False)).encode()
            for robot, items in by_robot.items()}


# --------------------------------------------------------------------------- the geometry formats


def frustum_lines(T: np.ndarray, fov_h: float, fov_v: float, depth: float = FRUSTUM_DEPTH) -> np.ndarray:
    """The frustum's 8 edges (apex to the four far corners, and the far rectangle) as (8, 2, 3) world points."""
    x, y = math.tan(fov_h / 2) * depth, math.tan(fov_v / 2) * depth
    local = np.array([[-x, -y, depth], [x, -y, depth], [x, y, depth], [-x, y, depth]])
    far = local @ T[:3, :3].T + T[:3, 3]
    apex = T[:3, 3]
    return np.array([[apex, c] for c in far] + [[far[i], far[(i + 1) % 4]] for i in range(4)])


def _element_path(op: Op) -> Optional[np.ndarray]:
    tr = op.trajectory
    return tr.object2world[:, :3, 3] if tr.holds_element else None


def to_rhino(run_dir: Path, vps: list[Viewpoint]) -> bytes:
    """A .3dm: a layer per op (a sub-layer each for frusta, bases and the element's path)."""
    import rhino3dm as r3

    model = r3.File3dm()
    model.Settings.ModelUnitSystem = r3.UnitSystem.Meters

    def layer(name: str, parent=None, color=(0, 0, 0, 255)) -> int:
        lay = r3.Layer()
        lay.Name, lay.Color = name, color
        if parent is not None:
            lay.ParentLayerId = model.Layers.FindIndex(parent).Id
        return model.Layers.Add(lay)

    def attrs(index: int, name: str):
        a = r3.ObjectAttributes()
        a.LayerIndex, a.Name = index, name
        return a

    for d in op_dirs(run_dir):
        op = Op(d)
        cam = op.info.get("camera") or {}
        top = layer(d.name)
        fr = layer("frusta", top, (30, 120, 220, 255))
        ba = layer("bases", top, (220, 120, 30, 255))
        for v in (v for v in vps if v.op == d.name and v.cam2world is not None):
            for a, b in frustum_lines(v.cam2world, cam.get("fov_h", 1.2), cam.get("fov_v", 0.74)):
                model.Objects.AddLine(r3.Point3d(*a), r3.Point3d(*b), attrs(fr, f"{v.robot} v{v.camera + 1}"))
            model.Objects.AddPoint(r3.Point3d(v.base[0], v.base[1], 0.0), attrs(ba, f"{v.robot} base"))
            heading = (v.base[0] + 0.3 * math.cos(v.base[2]), v.base[1] + 0.3 * math.sin(v.base[2]), 0.0)
            model.Objects.AddLine(r3.Point3d(v.base[0], v.base[1], 0.0), r3.Point3d(*heading),
                                  attrs(ba, f"{v.robot} heading"))
        path = _element_path(op)
        if path is not None:
            el = layer("element path", top, (40, 160, 60, 255))
            poly = r3.Polyline([r3.Point3d(*p) for p in path])
            model.Objects.AddPolyline(poly, attrs(el, f"{op.info['target']} path"))
    return _rhino_bytes(model)


def _rhino_bytes(model) -> bytes:
    """The .3dm's bytes (rhino3dm writes only to a path: a temporary file, read back and removed)."""
    fd, tmp = tempfile.mkstemp(suffix=".3dm")
    os.close(fd)
    try:
        if not model.Write(tmp, 7):
            raise ViewselError("rhino3dm could not write the .3dm")
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


def to_gltf(run_dir: Path, vps: list[Viewpoint], op_name: str, states: int = 5) -> bytes:
    """A binary glTF of one op: the site as it stands during the op, the construction robot's boxes and the held
    element at ``states`` states spread over the op, the element's path, the cameras' frusta (``FRUSTUM_DEPTH``
    deep) and the supervising robots' paths (2 cm above the floor)."""
    import trimesh

    op = Op(Path(run_dir) / "ops" / op_name)
    scene = trimesh.Scene()
    material, tr = str(op.info["material"]), op.trajectory
    # what stands while the op runs (earlier ops' elements installed, materials still stored), less the element
    # the robot carries
    held = material if tr.holds_element else None
    for name, V, F, T in site_during(op.scene, op.run_dir, op_name).static_objects(op.scene, without=held):
        mesh = trimesh.Trimesh(V, F, process=False)
        mesh.apply_transform(T)
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    element = next(o for o in op.scene.objects if o.name == material)
    for k in np.unique(np.linspace(0, tr.K - 1, states).round().astype(int)):
        for i, name in enumerate(tr.box_names):
            if i == int(tr.object_index):
                continue  # the element itself, as its mesh below
            box = trimesh.creation.box(extents=tr.box_extent[i])
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = tr.box_rotation[k, i], tr.box_center[k, i]
            box.apply_transform(T)
            box.visual.face_colors = [120, 120, 120, 90]
            scene.add_geometry(box, geom_name=f"state{k:03d}_{name}", node_name=f"state{k:03d}_{name}")
        if tr.holds_element:
            V, F = element.mesh_world(tr.object2world[k])
            mesh = trimesh.Trimesh(V, F, process=False)
            mesh.visual.face_colors = [255, 140, 0, 160]
            scene.add_geometry(mesh, geom_name=f"element_{k:03d}", node_name=f"element_{k:03d}")
    cam = op.info.get("camera") or {}
    for v in (v for v in vps if v.op == op_name and v.cam2world is not None):
        lines = frustum_lines(v.cam2world, cam.get("fov_h", 1.2), cam.get("fov_v", 0.74))
        scene.add_geometry(trimesh.load_path(lines), geom_name=f"{v.robot}_frustum", node_name=f"{v.robot}_frustum")
        path = np.column_stack([np.asarray(v.path, dtype=np.float64), np.full(len(v.path), 0.02)])
        if len(path) >= 2:
            scene.add_geometry(trimesh.load_path(path), geom_name=f"{v.robot}_path", node_name=f"{v.robot}_path")
    path = _element_path(op)
    if path is not None and len(path) >= 2:
        scene.add_geometry(trimesh.load_path(path), geom_name="element_path", node_name="element_path")
    return scene.export(file_type="glb")


def export(run_dir: Path | str, fmt: str, out: Path | str) -> list[Path]:
    """Write the run's viewpoints as ``fmt`` to ``out`` (a file for csv, json and rhino; a folder for ros, one
    YAML per robot, and gltf, one .glb per op); returns the files written."""
    run_dir, out = Path(run_dir), Path(out)
    if fmt not in FORMATS:
        raise ViewselError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    vps = viewpoints(run_dir)
    if fmt in ("ros", "gltf"):
        if out.exists() and not out.is_dir():
            raise ViewselError(f"{out}: --format {fmt} writes a folder (one file per {'robot' if fmt == 'ros' else 'op'})"
                               "; pass a folder")
        files = to_ros(vps) if fmt == "ros" else {f"{d.name}.glb": to_gltf(run_dir, vps, d.name)
                                                 for d in op_dirs(run_dir)}
        return [atomic_write_bytes(out / name, data) for name, data in files.items()]
    if out.is_dir():
        raise ViewselError(f"{out}: is a folder; --format {fmt} writes one file, pass its path")
    data = {"csv": lambda: to_csv(vps), "json": lambda: to_json(vps),
            "rhino": lambda: to_rhino(run_dir, vps)}[fmt]()
    return [atomic_write_bytes(out, data)]
