"""Stage `filter` (paper §4.3): view coverage (Eq. 11), target coverage (Eq. 12), collision; writes candidates.npz.

Reads the op's ``poses.npz`` (from sample-poses), ``trajectory.npz``,
``env_ogm.npz`` and ``op.json``. A pose survives when

1. its own coverage C(v) of the motion envelope G(s) (Eq. 3 with one view) is
   at least ``filter.c_single`` (Eq. 11);
2. for a place, its coverage of G(s, obj), the 8K corners of the held
   element's box, is at least ``filter.c_single_target`` (Eq. 12);
3. the supervising robot's bounding cylinder (``robots.supervising.radius``
   around the base, from ``floor_clearance`` to ``height`` above the floor,
   whose height poses.npz gives as ``floor_z``) holds no occupied voxel of M(E); and where that cylinder's box
   overlaps the axis-aligned box of G(s), no voxel of any per-state grid
   M(theta_i) (Eq. 5). Since M(theta_i) is M(E) plus the OBB-surface voxels of
   state i, and M(E) is already clear, only those surface voxels are tested.

Coverage masks are computed in batches of cameras so memory stays bounded
(about ``MAX_BATCH_ENTRIES`` point-camera pairs at a time) and stored
bit-packed, so later stages never recompute them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import geometry, ogm
from .artifacts import StagedOutputs, read_json, read_npz, require_op_dir, write_manifest, write_npz
from .config import RunConfig
from .errors import ViewselError

MAX_BATCH_ENTRIES = 1 << 21
"""Camera x envelope-point pairs per in-view batch (each costs about 50 bytes of temporaries)."""

FUNNEL_NAMES = ("sampled", "pre-filtered", "coverage", "target coverage", "collision-free")
"""The filter funnel (DESIGN §2.4); for a pick, "target coverage" passes every pose."""


# --------------------------------------------------------------------------- coverage


def coverage_masks(points: np.ndarray, cam2world: np.ndarray, fov_h: float, fov_v: float, near: float,
                   far: float, columns: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Packed in-view masks of every camera over the points, computed in bounded batches.

    points : (P, 3) world; cam2world : (M, 4, 4); fov_h, fov_v radians; near, far metres;
    columns : optional (Q,) int, a subset of the points whose mask is also returned.
    returns : (M, ceil(P / 8)) uint8 packed masks, and (M, ceil(Q / 8)) uint8 for ``columns`` (or None).
    """
    from .coverage import pack_masks

    P = len(points)
    M = len(cam2world)
    packed = np.zeros((M, -(-P // 8)), dtype=np.uint8)
    sub = None if columns is None else np.zeros((M, -(-len(columns) // 8)), dtype=np.uint8)
    # boxes that stand still repeat their corners at every state: test each distinct point once
    unique, inverse = np.unique(np.asarray(points, dtype=np.float64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    batch = max(1, MAX_BATCH_ENTRIES // max(len(unique), 1))
    for s in range(0, M, batch):
        mask = geometry.in_view(unique, cam2world[s:s + batch], fov_h, fov_v, near, far)[:, inverse]
        packed[s:s + batch] = pack_masks(mask)
        if sub is not None:
            sub[s:s + batch] = pack_masks(mask[:, columns])
    return packed, sub


def packed_fraction(packed: np.ndarray, n_points: int) -> np.ndarray:
    """Share of set bits per row: packed (M, B) uint8 over n_points -> (M,) float."""
    return np.bitwise_count(packed).sum(axis=1, dtype=np.int64) / max(n_points, 1)


def object_corner_columns(K: int, L: int, object_index: int) -> np.ndarray:
    """(8K,) int: the positions in G(s) (state-major, then box, then corner) of the corners of box ``object_index``."""
    return ((np.arange(K)[:, None] * L + object_index) * 8 + np.arange(8)[None, :]).reshape(-1)


# --------------------------------------------------------------------------- collision (§4.3.2)


def _band_columns(grid: ogm.Grid, z0: float, z1: float) -> np.ndarray:
    """(X, Y) bool: columns of the grid with an occupied voxel whose centre height lies in [z0, z1]."""
    k0 = max(int(np.ceil((z0 - grid.origin[2]) / grid.voxel_size - 0.5)), 0)
    k1 = min(int(np.floor((z1 - grid.origin[2]) / grid.voxel_size - 0.5)), grid.shape[2] - 1)
    if k1 < k0:
        return np.zeros(grid.shape[:2], dtype=bool)
    return grid.occupied[:, :, k0:k1 + 1].any(axis=2)


def _disk_hits(base_xy: np.ndarray, columns: np.ndarray, grid: ogm.Grid, radius: float) -> np.ndarray:
    """(M,) bool: which bases (M, 2) have the centre of a marked column within ``radius`` in the plane.

    columns : (X, Y) bool over the grid's x, y cells. Each base looks only at the cells around its own,
    then measures the exact distance to the marked ones.
    """
    M = len(base_xy)
    if M == 0 or not columns.any():
        return np.zeros(M, dtype=bool)
    vs = grid.voxel_size
    n = int(np.ceil(radius / vs)) + 1
    d = np.arange(-n, n + 1)
    off = np.stack(np.meshgrid(d, d, indexing="ij"), axis=-1).reshape(-1, 2)  # (O, 2)
    cell = np.floor((base_xy - grid.origin[:2]) / vs).astype(np.int64)
    hit = np.zeros(M, dtype=bool)
    for s in range(0, M, 2048):
        idx = cell[s:s + 2048, None, :] + off[None]  # (b, O, 2)
        inside = np.all((idx >= 0) & (idx < np.asarray(columns.shape)), axis=2)
        occ = np.zeros(inside.shape, dtype=bool)
        occ[inside] = columns[idx[inside][:, 0], idx[inside][:, 1]]
        b, o = np.nonzero(occ)
        centre = grid.origin[:2] + (idx[b, o] + 0.5) * vs
        near = np.linalg.norm(centre - base_xy[s + b], axis=1) <= radius * (1 + 1e-12)
        hit[s + np.unique(b[near])] = True
    return hit


def env_collision(base_xy: np.ndarray, env: ogm.Grid, radius: float, z0: float, z1: float) -> np.ndarray:
    """(M,) bool: the robot's bounding cylinder holds an occupied voxel of M(E).

    The cylinder: ``radius`` around each of base_xy (M, 2), heights [z0, z1].

    A voxel counts when its centre lies in the cylinder.
    """
    return _disk_hits(base_xy, _band_columns(env, z0, z1), env, radius)


def envelope_overlap(base_xy: np.ndarray, radius: float, z0: float, z1: float, envelope: np.ndarray) -> np.ndarray:
    """(M,) bool: the cylinder's bounding box overlaps the axis-aligned box of the envelope points (P, 3)."""
    lo, hi = geometry.aabb_of_points(envelope)
    xy_ok = np.all((base_xy - radius <= hi[:2]) & (base_xy + radius >= lo[:2]), axis=1)
    return xy_ok & (z0 <= hi[2]) & (z1 >= lo[2])


def robot_collision(base_xy: np.ndarray, env: ogm.Grid, box_center: np.ndarray, box_rotation: np.ndarray,
                    box_extent: np.ndarray, radius: float, z0: float, z1: float) -> np.ndarray:
    """(M,) bool: the cylinder holds an OBB-surface voxel of some state's grid M(theta_i) (Eq. 5).

    base_xy : (M, 2); box_center : (K, L, 3), box_rotation : (K, L, 3, 3), box_extent : (L, 3).
    Only boxes whose bounding box reaches some cylinder's bounding box are voxelised, and a box
    that stands still over several states (the same pose bit for bit) only once.
    """
    if len(base_xy) == 0:
        return np.zeros(0, dtype=bool)
    K, L = box_center.shape[:2]
    corners = geometry.obb_corners(box_center, box_rotation, np.broadcast_to(box_extent, (K, L, 3)))
    box_lo = corners.min(axis=2).reshape(-1, 3)  # (K L, 3)
    box_hi = corners.max(axis=2).reshape(-1, 3)
    pad = env.voxel_size
    cyl_lo = np.column_stack([base_xy - radius, np.full(len(base_xy), z0)]) - pad
    cyl_hi = np.column_stack([base_xy + radius, np.full(len(base_xy), z1)]) + pad
    near = np.zeros(K * L, dtype=bool)
    for s in range(0, len(base_xy), 1024):
        near |= np.any(np.all((box_hi[:, None] >= cyl_lo[None, s:s + 1024]) &
                              (box_lo[:, None] <= cyl_hi[None, s:s + 1024]), axis=2), axis=1)
    kj = np.argwhere(near.reshape(K, L))
    if len(kj):
        pose_rows = np.column_stack([kj[:, 1], box_center[kj[:, 0], kj[:, 1]],
                                     box_rotation[kj[:, 0], kj[:, 1]].reshape(-1, 9)])
        _, first = np.unique(pose_rows, axis=0, return_index=True)
        kj = kj[np.sort(first)]
    voxels = [ogm.obb_surface_voxel_indices(env, box_center[k, j], box_rotation[k, j], box_extent[j]) for k, j in kj]
    if not voxels:
        return np.zeros(len(base_xy), dtype=bool)
    surface = ogm.Grid(np.zeros(env.shape, dtype=bool), env.origin, env.voxel_size)
    idx = np.concatenate(voxels)
    surface.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return _disk_hits(base_xy, _band_columns(surface, z0, z1), env, radius)


# --------------------------------------------------------------------------- the stage


def _load(op_dir: Path):
    op = read_json(op_dir / "op.json", "op", required=("kind",), hint="re-run `viewsel plan`")
    tr = read_npz(op_dir / "trajectory.npz", "trajectory",
                  required=("box_center", "box_rotation", "box_extent", "object_index", "object2world",
                            "object_points_local"), hint="re-run `viewsel plan`")
    env = ogm.load_grid(op_dir / "env_ogm.npz")
    poses = read_npz(op_dir / "poses.npz", "poses", required=("cam2world", "base", "arm"),
                     hint=f"run `viewsel sample-poses {op_dir}` first")
    return op, tr, env, poses


def object_centroids(tr: dict) -> np.ndarray:
    """(K, 3): Centroid(P_obj, theta_i) for Eq. 9, the object's pose applied to the mean of its local points.

    Without sampled points the element frame's origin (the centre of its box) stands in.
    """
    local = np.asarray(tr["object_points_local"], dtype=np.float64).reshape(-1, 3)
    c_local = local.mean(axis=0) if len(local) else np.zeros(3)
    T = np.asarray(tr["object2world"], dtype=np.float64)
    return np.einsum("kij,j->ki", T[:, :3, :3], c_local) + T[:, :3, 3]


def run(op_dir: Path, cfg: RunConfig) -> str:
    """Filter the op's poses into candidates; write ``candidates.npz`` and ``filter.manifest.json``."""
    t0 = time.perf_counter()
    op_dir = require_op_dir(op_dir)
    op, tr, env, poses = _load(op_dir)
    fc, sup, cam = cfg.filter, cfg.robots.supervising, cfg.camera

    box_center = np.asarray(tr["box_center"], dtype=np.float64)
    box_rotation = np.asarray(tr["box_rotation"], dtype=np.float64)
    box_extent = np.asarray(tr["box_extent"], dtype=np.float64)
    K, L = box_center.shape[:2]
    envelope = geometry.envelope_points(box_center, box_rotation, box_extent)  # (8KL, 3)
    n_points = len(envelope)
    object_index = int(tr["object_index"])
    has_target = op["kind"] == "place" and 0 <= object_index < L

    cam2world = np.asarray(poses["cam2world"], dtype=np.float64)
    base = np.asarray(poses["base"], dtype=np.float64).reshape(-1, 3)
    M0 = len(cam2world)
    n_drawn = int(poses["n_drawn"]) if "n_drawn" in poses else M0

    target_cols = object_corner_columns(K, L, object_index) if has_target else None
    packed, target_packed = coverage_masks(envelope, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far, target_cols)
    coverage = packed_fraction(packed, n_points)
    ok_cov = coverage >= fc.c_single
    if has_target:
        target_coverage = packed_fraction(target_packed, len(target_cols))
        ok_target = ok_cov & (target_coverage >= fc.c_single_target)
    else:
        target_coverage = None
        ok_target = ok_cov

    floor_z = float(poses["floor_z"]) if "floor_z" in poses else 0.0
    z0, z1 = floor_z + sup.floor_clearance, floor_z + sup.height
    idx = np.flatnonzero(ok_target)
    xy = base[idx, :2]
    hit = env_collision(xy, env, sup.radius, z0, z1)
    overlap = ~hit & envelope_overlap(xy, sup.radius, z0, z1, envelope)
    hit[overlap] = robot_collision(xy[overlap], env, box_center, box_rotation, box_extent, sup.radius, z0, z1)
    keep = idx[~hit]

    counts = [n_drawn, M0, int(ok_cov.sum()), int(ok_target.sum()), len(keep)]
    funnel = " -> ".join(f"{n} {c}" for n, c in zip(FUNNEL_NAMES, counts))
    if len(keep) == 0:
        relax = _what_to_relax(counts, coverage, target_coverage, fc, has_target)
        raise ViewselError(f"{op_dir}: no candidate survives filtering ({funnel}); {relax}")

    centroid = envelope.mean(axis=0)
    cam_pos = cam2world[keep, :3, 3]
    arrays = dict(
        pose_index=keep.astype(np.int64), cam2world=cam2world[keep], coverage_mask=packed[keep],
        coverage=coverage[keep], d_envelope=np.linalg.norm(cam_pos - centroid, axis=1),
        funnel_names=np.array(FUNNEL_NAMES), funnel_counts=np.array(counts, dtype=np.int64),
    )
    if has_target:
        obj_c = object_centroids(tr)  # (K, 3)
        arrays.update(target_mask=target_packed[keep], target_coverage=target_coverage[keep],
                      d_object=np.linalg.norm(cam_pos[:, None, :] - obj_c[None], axis=2).mean(axis=1))
    with StagedOutputs(op_dir) as st:
        write_npz(st / "candidates.npz", "candidates", **arrays)
    wall = time.perf_counter() - t0
    inputs = [op_dir / n for n in ("op.json", "trajectory.npz", "env_ogm.npz", "poses.npz")]
    write_manifest(op_dir / "filter.manifest.json", "filter", cfg.section("filter"), inputs,
                   [op_dir / "candidates.npz"], wall, extra={"funnel": dict(zip(FUNNEL_NAMES, counts))})
    return f"filter {op_dir.name}: {funnel}; wrote candidates.npz ({wall:.2f} s)"


def _what_to_relax(counts: list[int], coverage: np.ndarray, target_coverage, fc, has_target: bool) -> str:
    """Which threshold or setting to relax, from the first funnel step that dropped to zero."""
    if counts[1] == 0:
        return "poses.npz is empty; re-run sample-poses with a larger sample_poses.max_draws"
    if counts[2] == 0:
        return (f"lower filter.c_single (now {fc.c_single}; the best single-view coverage is {coverage.max():.3f}) "
                "or widen the camera's view")
    if counts[3] == 0 and has_target:
        best = float(target_coverage[coverage >= fc.c_single].max())
        return f"lower filter.c_single_target (now {fc.c_single_target}; the best target coverage is {best:.3f})"
    return ("every remaining pose's bounding cylinder hits M(E) or the construction robot; lower "
            "robots.supervising.radius / height if they are too generous, or sample more poses (sample_poses.n_poses)")
