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

A mixed fleet's poses are filtered each with its own model's settings
(``robots.supervising.models``); a drone's (an aerial model) third check is
instead its body sphere (``body_radius`` around the body centre) holding no
occupied voxel of M(E) and keeping ``envelope_margin`` from every box of G(s),
the construction robot and the held element at every state of the op.
candidates.npz then carries each candidate's ``model``.

With ``adapt.plan_ahead``, the op's known intrusions (``adapt.intrusions``) stand in the site while they are
there: the envelope points one hides from a camera leave its coverage (``adapt.masks.envelope_hidden``), and a
pose whose robot would meet one is dropped with the collisions (``adapt.masks.robots_collide``).

Coverage masks (``selection.coverage``) are computed in batches of cameras so
memory stays bounded and stored bit-packed, so later stages never recompute them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from viewsel.adapt.intrusions import planned_intrusions
from viewsel.adapt.masks import envelope_hidden, robots_collide
from viewsel.config.schema import RunConfig
from viewsel.geometry import ogm, transforms
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.navigation.fleet import models as fleet_models
from viewsel.records.arrays import Candidates
from viewsel.records.op import Op
from viewsel.run.provenance import Outcome
from viewsel.selection.bits import pack_masks, unpack_masks
from viewsel.selection.coverage import (coverage_masks, envelope_distance, object_corner_columns, object_distance,
                                        single_view_coverage)
from viewsel.visibility.model import state_box_voxels

FUNNEL_NAMES = ("sampled", "pre-filtered", "coverage", "target coverage", "collision-free")
"""The filter funnel (docs/method.md); for a pick, "target coverage" passes every pose."""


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
    lo, hi = transforms.aabb_of_points(envelope)
    xy_ok = np.all((base_xy - radius <= hi[:2]) & (base_xy + radius >= lo[:2]), axis=1)
    return xy_ok & (z0 <= hi[2]) & (z1 >= lo[2])


def robot_collision(base_xy: np.ndarray, env: ogm.Grid, box_center: np.ndarray, box_rotation: np.ndarray,
                    box_extent: np.ndarray, radius: float, z0: float, z1: float) -> np.ndarray:
    """(M,) bool: the cylinder holds an OBB-surface voxel of some state's grid M(theta_i) (Eq. 5, ``state_box_voxels``).

    base_xy : (M, 2); box_center : (K, L, 3), box_rotation : (K, L, 3, 3), box_extent : (L, 3).
    Only boxes whose bounding box reaches some cylinder's bounding box are voxelised, and a box
    that stands still over several states (the same pose bit for bit) only once.
    """
    if len(base_xy) == 0:
        return np.zeros(0, dtype=bool)
    K, L = box_center.shape[:2]
    corners = transforms.obb_corners(box_center, box_rotation, np.broadcast_to(box_extent, (K, L, 3)))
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
    if len(kj) == 0:
        return np.zeros(len(base_xy), dtype=bool)
    idx = state_box_voxels(env, box_center[kj[:, 0], kj[:, 1]], box_rotation[kj[:, 0], kj[:, 1]], box_extent[kj[:, 1]])
    surface = ogm.Grid(np.zeros(env.shape, dtype=bool), env.origin, env.voxel_size)
    surface.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return _disk_hits(base_xy, _band_columns(surface, z0, z1), env, radius)


# --------------------------------------------------------------------------- a drone's collision (aerial models)


def sphere_hits_grid(centers: np.ndarray, grid: ogm.Grid, radius: float) -> np.ndarray:
    """(M,) bool: a sphere of ``radius`` around each of centers (M, 3) holds the centre of an occupied voxel, or
    reaches outside the grid (where nothing is known)."""
    M = len(centers)
    if M == 0:
        return np.zeros(0, dtype=bool)
    vs = grid.voxel_size
    lo, hi = grid.origin, grid.origin + np.asarray(grid.shape) * vs
    out = np.any((centers - radius < lo) | (centers + radius > hi), axis=1)
    n = int(np.ceil(radius / vs)) + 1
    d = np.arange(-n, n + 1)
    off = np.stack(np.meshgrid(d, d, d, indexing="ij"), axis=-1).reshape(-1, 3)
    cell = np.floor((centers - grid.origin) / vs).astype(np.int64)
    hit = out.copy()
    shape = np.asarray(grid.shape)
    for s in range(0, M, 256):
        idx = cell[s:s + 256, None, :] + off[None]  # (b, O, 3)
        inside = np.all((idx >= 0) & (idx < shape), axis=2)
        occ = np.zeros(inside.shape, dtype=bool)
        sel = idx[inside]
        occ[inside] = grid.occupied[sel[:, 0], sel[:, 1], sel[:, 2]]
        b, o = np.nonzero(occ)
        centre = grid.origin + (idx[b, o] + 0.5) * vs
        near = np.linalg.norm(centre - centers[s + b], axis=1) <= radius * (1 + 1e-12)
        hit[s + np.unique(b[near])] = True
    return hit


def point_box_distance(points: np.ndarray, center: np.ndarray, rotation: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """(P, B) distances from points (P, 3) to the solid oriented boxes (B, 3), (B, 3, 3), (B, 3) (0 inside)."""
    local = np.einsum("bji,pbj->pbi", rotation, points[:, None, :] - center[None])  # (P, B, 3)
    outside = np.maximum(np.abs(local) - extent[None] / 2.0, 0.0)
    return np.linalg.norm(outside, axis=2)


def envelope_clearance(centers: np.ndarray, box_center: np.ndarray, box_rotation: np.ndarray,
                       box_extent: np.ndarray) -> np.ndarray:
    """(M,) the smallest distance from each of centers (M, 3) to any box of any state, G(s) (K, L boxes), metres.

    Boxes that stand still over several states (the same pose bit for bit) count once."""
    K, L = box_center.shape[:2]
    c = box_center.reshape(-1, 3)
    R = box_rotation.reshape(-1, 3, 3)
    e = np.broadcast_to(box_extent, (K, L, 3)).reshape(-1, 3)
    rows = np.column_stack([np.tile(np.arange(L), K), c, R.reshape(-1, 9)])
    _, first = np.unique(rows, axis=0, return_index=True)
    c, R, e = c[first], R[first], e[first]
    out = np.full(len(centers), np.inf)
    step = max(1, (1 << 21) // max(1, len(c)))
    for s in range(0, len(centers), step):
        out[s:s + step] = point_box_distance(centers[s:s + step], c, R, e).min(axis=1)
    return out


def aerial_collision(centers: np.ndarray, env: ogm.Grid, tr, body_radius: float, margin: float) -> np.ndarray:
    """(M,) bool: a drone's body sphere (``body_radius`` around centers (M, 3)) holds an occupied voxel of M(E),
    or comes within ``margin`` of the construction robot's motion envelope G(s): a box of any state."""
    hit = sphere_hits_grid(centers, env, body_radius)
    rest = np.flatnonzero(~hit)
    clear = envelope_clearance(centers[rest], tr.box_center, tr.box_rotation, tr.box_extent)
    hit[rest[clear < body_radius + margin]] = True
    return hit


def body_centers(robot, base: np.ndarray, arm: np.ndarray, floor_z: float) -> np.ndarray:
    """(M, 3) a drone's body centre for poses (base (M, 3) x, y, yaw; arm (M, J), the altitude first)."""
    return np.column_stack([base[:, 0], base[:, 1], floor_z + arm[:, 0]])


# --------------------------------------------------------------------------- the stage


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Filter the op's poses into candidates; write ``candidates.npz`` (the runner writes the manifest)."""
    t0 = time.perf_counter()
    op = Op(op_dir)
    tr, env, poses = op.trajectory, op.grid, op.poses
    fc, cam = cfg.filter, cfg.camera

    K, L = tr.K, tr.L
    envelope = tr.envelope  # (8KL, 3), Eq. 1
    n_points = len(envelope)
    object_index = int(tr.object_index)
    has_target = op.info.is_place and 0 <= object_index < L

    cam2world = np.asarray(poses.cam2world, dtype=np.float64)
    base = np.asarray(poses.base, dtype=np.float64).reshape(-1, 3)
    M0 = len(cam2world)
    n_drawn = int(poses.n_drawn)

    target_cols = object_corner_columns(K, L, object_index) if has_target else None
    packed, target_packed = coverage_masks(envelope, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far, target_cols)
    ahead = planned_intrusions(cfg, op.name)
    if ahead:  # adapt.plan_ahead: what the known intrusions hide leaves the coverage (adapt.masks.envelope_hidden)
        in_view = unpack_masks(packed, n_points).reshape(M0, K, L, 8)
        in_view &= ~envelope_hidden(ahead, cam2world, envelope.reshape(K, L, 8, 3), in_view, tr.t, np.arange(K),
                                    cfg.visibility.epsilon, float(poses.floor_z))
        flat = in_view.reshape(M0, -1)
        packed = pack_masks(flat)
        target_packed = pack_masks(flat[:, target_cols]) if has_target else None
    coverage = single_view_coverage(packed, n_points)
    ok_cov = coverage >= fc.c_single  # Eq. 11
    if has_target:
        target_coverage = single_view_coverage(target_packed, len(target_cols))
        ok_target = ok_cov & (target_coverage >= fc.c_single_target)  # Eq. 12
    else:
        target_coverage = None
        ok_target = ok_cov

    floor_z = float(poses.floor_z)
    idx = np.flatnonzero(ok_target)
    hit = np.zeros(len(idx), dtype=bool)
    model_of = np.zeros(M0, dtype=np.int64) if poses.model is None else np.asarray(poses.model, dtype=np.int64)
    for m in fleet_models(cfg):
        mine = model_of[idx] == m.index
        if m.aerial:
            hit[mine] = aerial_collision(body_centers(None, base[idx[mine]], poses.arm[idx[mine]], floor_z), env, tr,
                                         m.body_radius, m.envelope_margin)
            continue
        z0, z1 = floor_z + m.floor_clearance, floor_z + m.height
        xy = base[idx[mine], :2]
        h = env_collision(xy, env, m.radius, z0, z1)
        overlap = ~h & envelope_overlap(xy, m.radius, z0, z1, envelope)
        h[overlap] = robot_collision(xy[overlap], env, tr.box_center, tr.box_rotation, tr.box_extent, m.radius, z0, z1)
        hit[mine] = h
    if ahead:  # and no robot stands where a known intrusion will be
        hit |= robots_collide(ahead, base[idx], poses.arm[idx], model_of[idx], fleet_models(cfg), floor_z,
                              np.arange(K), tr.t)
    keep = idx[~hit]

    counts = [n_drawn, M0, int(ok_cov.sum()), int(ok_target.sum()), len(keep)]
    funnel = " -> ".join(f"{n} {c}" for n, c in zip(FUNNEL_NAMES, counts))
    if len(keep) == 0:
        relax = _what_to_relax(counts, coverage, target_coverage, fc, has_target)
        raise ViewselError(f"{op.dir}: no candidate survives filtering ({funnel}); {relax}")

    cam_pos = cam2world[keep, :3, 3]
    candidates = Candidates(
        pose_index=keep.astype(np.int64), cam2world=cam2world[keep], coverage_mask=packed[keep],
        coverage=coverage[keep], d_envelope=envelope_distance(cam_pos, tr.envelope_centroid),
        funnel_names=np.array(FUNNEL_NAMES), funnel_counts=np.array(counts, dtype=np.int64))
    if poses.mixed:
        candidates.model = model_of[keep]
    if has_target:
        candidates.target_mask = target_packed[keep]
        candidates.target_coverage = target_coverage[keep]
        candidates.d_object = object_distance(cam_pos, tr.object_centroids)
    with StagedOutputs(op.dir) as st:
        candidates.save(st / "candidates.npz")
    wall = time.perf_counter() - t0
    inputs = [op.path(n) for n in ("op.json", "trajectory.npz", "env_ogm.npz", "poses.npz")]
    message = f"filter {op.name}: {funnel}; wrote candidates.npz ({wall:.2f} s)"
    return Outcome(message, inputs=inputs,
                   outputs=[op.path("candidates.npz")],
                   extra={"funnel": dict(zip(FUNNEL_NAMES, counts))})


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
            "robots.supervising.radius / height (a drone's robots.supervising.models.<model>.body_radius / "
            "envelope_margin) if they are too generous, or sample more poses (sample_poses.n_poses)")
