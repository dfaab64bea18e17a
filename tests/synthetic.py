"""Synthetic run folders for stage tests: a floor with a hole, a column, and a few boxes swinging like a robot arm.

``make_synthetic_op(tmp_path, kind)`` writes a complete run folder in the formats of
docs/formats.md (``bim/scene.json``, ``bim/env_ogm.npz``, and
``ops/01_<kind>_T1/{op.json, trajectory.npz, env_ogm.npz}``) without running
extract-bim or plan, so the viewpoint stages can be tested on their own.
``make_synthetic_poses`` adds a ``poses.npz`` of cameras looking at the
envelope, for testing filter without the supervising robot's kinematics, and
``write_config`` a run config for the CLI.

The "construction robot" stands at the origin: a fixed base, a column turning
about world Z, an upper arm and a forearm; during a place the held element
(1.2 x 0.089 x 2.4 m) hangs from the forearm as the last box. Over K states
the arm turns from ``yaw_start`` to ``yaw_end``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import yaml

from viewsel.geometry import transforms, ogm
from viewsel.io.files import write_json, write_npz, write_ply
from viewsel.run.provenance import run_stage as run_recorded_stage
from viewsel.run.registry import stage

FLOOR_HALF = 5.0
"""The floor is the square [-FLOOR_HALF, FLOOR_HALF]^2, metres."""
HOLE = ((-3.5, 2.5), (-2.5, 3.5))
"""(min corner, max corner) of the square hole in the floor."""
COLUMN = ((3.0, -3.0, 1.25), (0.6, 0.6, 2.5))
"""(centre, extent) of a column standing on the floor."""
ELEMENT_EXTENT = np.array([1.2, 0.089, 2.4])
"""A wall frame: length, thickness, height (element frame x, y, z)."""
BOX_NAMES = ("base", "column", "upper_arm", "forearm")
BOX_EXTENT = np.array([[0.8, 0.6, 0.8], [0.3, 0.3, 0.6], [1.2, 0.3, 0.3], [0.8, 0.25, 0.25]])


def _box_mesh(extent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of a box centred at the origin."""
    v = transforms.CORNER_SIGNS * (np.asarray(extent) / 2.0)
    # corners are indexed 4 sx + 2 sy + sz with s in {0: -, 1: +}
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads])
    return v, f


def arm_boxes(yaw: np.ndarray, held: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boxes of the synthetic robot at each state.

    yaw : (K,) radians, the turn of the column about world Z.
    returns : box_center (K, L, 3), box_rotation (K, L, 3, 3), box_extent (L, 3), L = 4 (+1 when held).
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    K = len(yaw)
    R = np.stack([transforms.rot_z(a) for a in yaw])  # (K, 3, 3)
    fwd = R[:, :, 0]
    radial = np.array([0.0, 0.8, 1.6])
    heights = np.array([1.1, 1.4, 1.4])
    L = 5 if held else 4
    center = np.zeros((K, L, 3))
    rotation = np.zeros((K, L, 3, 3))
    center[:, 0] = [0.0, 0.0, 0.4]
    rotation[:, 0] = np.eye(3)
    for j in range(3):
        center[:, j + 1] = fwd * radial[j] + [0.0, 0.0, heights[j]]
        rotation[:, j + 1] = R
    extent = BOX_EXTENT
    if held:
        center[:, 4] = fwd * 2.0 + [0.0, 0.0, 1.45]
        # the element's face normal points along the arm, its length across it
        rotation[:, 4] = np.einsum("kij,jl->kil", R, transforms.frame_from_normal([1.0, 0.0, 0.0]))
        extent = np.vstack([BOX_EXTENT, ELEMENT_EXTENT])
    return center, rotation, extent


def _env_grid(voxel_size: float, material_pose: np.ndarray | None) -> ogm.Grid:
    """M(E): the floor slab (z in [-2 voxels, 0)), the column and, if given, the stored material."""
    lo = np.array([-FLOOR_HALF - 0.5, -FLOOR_HALF - 0.5, -2 * voxel_size])
    hi = np.array([FLOOR_HALF + 0.5, FLOOR_HALF + 0.5, 3.5])
    grid = ogm.empty_grid(lo, hi, voxel_size)
    centers = grid.index_to_center(np.argwhere(np.ones(grid.shape, dtype=bool)))
    x, y, z = centers.T
    in_floor = (np.abs(x) <= FLOOR_HALF) & (np.abs(y) <= FLOOR_HALF) & (z < 0)
    in_hole = (x > HOLE[0][0]) & (x < HOLE[1][0]) & (y > HOLE[0][1]) & (y < HOLE[1][1])
    c, e = np.asarray(COLUMN[0]), np.asarray(COLUMN[1])
    in_column = np.all(np.abs(centers - c) <= e / 2, axis=1)
    occupied = in_floor & ~in_hole | in_column
    if material_pose is not None:
        local = transforms.transform_points(transforms.invert_transform(material_pose), centers)
        # a thin frame (0.089 m) may pass between voxel centres; count every voxel it reaches into
        occupied |= np.all(np.abs(local) <= ELEMENT_EXTENT / 2 + voxel_size / 2, axis=1)
    grid.occupied[...] = occupied.reshape(grid.shape)
    return grid


def make_synthetic_op(tmp_path: Path, kind: str = "place", K: int = 30, voxel_size: float = 0.1,
                      yaw_start: float = -0.6, yaw_end: float = 0.9, n_object_points: int = 200,
                      seed: int = 0) -> Path:
    """Write a run folder with one op and return the op folder (``tmp_path/run/ops/01_<kind>_T1``).

    kind : "place" (the element is held: L = 5, object_index 4, object points) or "pick" (L = 4, no element).
    """
    if kind not in ("place", "pick"):
        raise ValueError(f"kind must be 'place' or 'pick', got {kind!r}")
    run = Path(tmp_path) / "run"
    bim = run / "bim"
    op_dir = run / "ops" / f"01_{kind}_T1"
    op_dir.mkdir(parents=True, exist_ok=True)
    (bim / "meshes").mkdir(parents=True, exist_ok=True)

    yaw = np.linspace(yaw_start, yaw_end, K)
    held = kind == "place"
    box_center, box_rotation, box_extent = arm_boxes(yaw, held)
    L = box_center.shape[1]

    material_pose = transforms.make_transform(transforms.frame_from_normal([0.0, 1.0, 0.0]), [-1.5, -3.0, 1.2])
    target_pose = transforms.make_transform(transforms.frame_from_normal([1.0, 0.0, 0.0]), [1.0, 3.5, 1.2])

    objects = []
    for name, layer, role, extent, pose, extra in (
        ("floor", "as_built", "floor", (2 * FLOOR_HALF, 2 * FLOOR_HALF, 0.2),
         transforms.make_transform(None, [0, 0, -0.1]), {}),
        ("column", "as_built", "", COLUMN[1], transforms.make_transform(None, COLUMN[0]), {}),
        ("M1", "material", "", ELEMENT_EXTENT, material_pose, {"pick_direction": [0.0, 1.0, 0.0], "offset": 0.0445}),
        ("T1", "target", "", ELEMENT_EXTENT, target_pose,
         {"position": target_pose[:3, 3].tolist(), "normal": [1.0, 0.0, 0.0], "order": 1}),
    ):
        v, f = _box_mesh(np.asarray(extent, dtype=np.float64))
        write_ply(bim / "meshes" / f"{name}.ply", v, f)
        objects.append({"name": name, "layer": layer, "type": "frame" if layer != "as_built" else "",
                        "role": role, "mesh": f"meshes/{name}.ply", "object2world": pose.tolist(), **extra})
    h = FLOOR_HALF
    exterior = [[-h, -h], [h, -h], [h, h], [-h, h]]
    (hx0, hy0), (hx1, hy1) = HOLE
    hole = [[hx0, hy0], [hx0, hy1], [hx1, hy1], [hx1, hy0]]
    write_json(bim / "scene.json", "scene", {
        "source": {"file": "synthetic", "format": "yaml", "units": "m"},
        "objects": objects,
        "floor_polygons": [{"exterior": exterior, "holes": [hole]}],
    })
    ogm.save_grid(bim / "env_ogm.npz", _env_grid(voxel_size, material_pose))
    ogm.save_grid(op_dir / "env_ogm.npz", _env_grid(voxel_size, None if held else material_pose))

    J = 3
    q = np.column_stack([yaw, np.zeros(K), np.zeros(K)])
    if held:
        object2world = np.tile(np.eye(4), (K, 1, 1))
        object2world[:, :3, :3] = box_rotation[:, 4]
        object2world[:, :3, 3] = box_center[:, 4]
        rng = np.random.default_rng(seed)
        object_points_local = (rng.random((n_object_points, 3)) - 0.5) * ELEMENT_EXTENT
        object_index = 4
    else:
        object2world = np.tile(material_pose, (K, 1, 1))
        object_points_local = np.zeros((0, 3))
        object_index = -1
    names = list(BOX_NAMES) + (["element"] if held else [])
    write_npz(op_dir / "trajectory.npz", "trajectory",
              joint_names=np.array([f"j{i + 1}" for i in range(J)]), q=q, t=np.linspace(0.0, 0.1 * (K - 1), K),
              base2world=np.eye(4), box_names=np.array(names), box_center=box_center, box_rotation=box_rotation,
              box_extent=box_extent, object_index=np.int64(object_index), object2world=object2world,
              object_points_local=object_points_local)
    write_json(op_dir / "op.json", "op", {
        "kind": kind, "target": "T1", "material": "M1", "order": 1, "K": K, "L": L,
        "camera": {"fov_h": float(np.radians(87.0)), "fov_v": float(np.radians(58.0)), "near": 0.28, "far": 10.0},
        "files": {"trajectory": "trajectory.npz", "env_ogm": "env_ogm.npz"},
    })
    return op_dir


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(M, 4, 4) OpenCV camera poses at eye (M, 3) whose optical axis (+z) points at target (3,) or (M, 3)."""
    eye = np.atleast_2d(np.asarray(eye, dtype=np.float64))
    z = np.broadcast_to(np.asarray(target, dtype=np.float64), eye.shape) - eye
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    T = np.tile(np.eye(4), (len(eye), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, eye
    return T


def make_synthetic_poses(op_dir: Path, n: int = 300, seed: int = 1, radius: tuple[float, float] = (1.0, 4.8),
                         height: tuple[float, float] = (0.3, 0.55), aim_jitter: float = 0.6) -> Path:
    """Write ``poses.npz`` for an op: cameras on the floor square looking roughly at the envelope centroid.

    Some bases land on the column, in the hole or under the arm, so every filter step has work to do.
    The arm values are zeros for 4 joints (the stand-in pose of an arm that filter never reads).
    """
    from viewsel.io.files import read_npz

    tr = read_npz(Path(op_dir) / "trajectory.npz", "trajectory")
    centroid = transforms.envelope_points(tr["box_center"], tr["box_rotation"], tr["box_extent"]).mean(axis=0)
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(*radius, n)
    xy = np.clip(np.column_stack([r * np.cos(ang), r * np.sin(ang)]), -FLOOR_HALF + 0.1, FLOOR_HALF - 0.1)
    eye = np.column_stack([xy, rng.uniform(*height, n)])
    aim = centroid + rng.normal(0.0, aim_jitter, (n, 3))
    cam2world = look_at(eye, aim)
    yaw = np.arctan2(aim[:, 1] - eye[:, 1], aim[:, 0] - eye[:, 0])
    base = np.column_stack([xy - 0.15 * np.column_stack([np.cos(yaw), np.sin(yaw)]), yaw])
    return write_npz(Path(op_dir) / "poses.npz", "poses", cam2world=cam2world, base=base, arm=np.zeros((n, 4)),
                     n_drawn=np.int64(3 * n), joint_names=np.array(["joint1", "joint2", "joint3", "joint4"]),
                     floor_z=np.float64(0.0))


def write_config(run_dir: Path, overrides: dict | None = None) -> Path:
    """Write ``run_dir/config.yaml``: defaults plus ``overrides`` (nested dicts merged per section)."""
    data: dict = {"bim": "scene.yaml", "seed": 7}
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    path = Path(run_dir) / "config.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


REPO = Path(__file__).resolve().parents[1]
SMALL_DROP = {"T2", "T3", "M2", "M3", "rack_M2", "rack_M3"}


def make_small_config(tmp_path: Path, extra: dict | None = None) -> Path:
    """A one-frame version of the case study (T1 from M1: two ops) with fewer poses, as a YAML scene in tmp_path.

    Its summarize draws no report/ pictures (most of a small run-all's time) unless ``extra`` asks for them
    (``{"summarize": {"pictures": True}}``): only the tests that look at the report or at every file a run writes
    need them. Returns the config's path; its run name is ``small``.
    """
    scene_dir = tmp_path / "scene"
    shutil.copytree(REPO / "src" / "viewsel" / "examples" / "bim" / "meshes", scene_dir / "meshes")
    scene = yaml.safe_load((REPO / "src" / "viewsel" / "examples" / "bim" / "case_study.yaml").read_text())
    scene["objects"] = [o for o in scene["objects"] if o["name"] not in SMALL_DROP]
    (scene_dir / "small.yaml").write_text(yaml.safe_dump(scene, sort_keys=False))
    cfg = yaml.safe_load((REPO / "src" / "viewsel" / "examples" / "case_study.yaml").read_text())
    cfg.update(name="small", bim="scene/small.yaml")
    cfg["sample_poses"] = {**cfg.get("sample_poses", {}), "n_poses": 200}
    cfg["optimize"] = {**cfg.get("optimize", {}), "population": 40, "generations": 10}
    cfg["summarize"] = {**cfg.get("summarize", {}), "pictures": False}
    for key, value in (extra or {}).items():
        cfg[key] = {**cfg.get(key, {}), **value} if isinstance(value, dict) else value
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def run_stage(name: str, target: Path, cfg, console=None) -> str:
    """Stage ``name`` on ``target`` as the CLI and run-all run it (``provenance.run_stage``: the runner writes its
    manifest and keeps the run's config); returns its message."""
    return run_recorded_stage(stage(name), target, cfg, console)
