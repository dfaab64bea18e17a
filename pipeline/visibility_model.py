"""The visibility model of the paper (§4.1.4): Eq. 5 (the per-state grid M(theta_i)), Eq. 6, Eq. 7 and AvgVis (Eq. 4).

Eq. 5: M(theta_i) is M(E) plus the voxels on the surfaces of every box of the
construction robot at state i, the held element's box included
(``state_box_voxels`` is the definition, ``state_grid`` the whole grid;
``StateBoxVoxels`` the fast path that production runs, tested equal to it).

Eq. 6: a point p is visible from a camera when p is in the camera's view and
the first occupied voxel on the segment from the camera centre to p has its
centre within ``epsilon`` of p. A segment that meets no occupied voxel up to p's
own voxel ends in that voxel: p is visible when the centre of its own voxel is
within ``epsilon`` (always so for epsilon at least half the voxel diagonal).

Eq. 7: Vis of a combination at a state is the share of points visible from any
of its cameras; Eq. 4: AvgVis is its mean over the states. Visibility of a point
from a camera does not depend on the other cameras, so each camera is cast once
(``visibility_masks``) and combinations are ORs of bits.

The first occupied voxel on a segment is the ray casters' job (``raycast``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional

import numpy as np

from .geometry import in_view, obb_surface_points, transform_points
from .ogm import Grid, obb_surface_voxel_indices
from .raycast import VoxelBlock, VoxelCaster, make_caster
from .errors import ViewselError
from .selection.bits import popcount

if TYPE_CHECKING:
    from .config import RunConfig
    from .records import Op


# --------------------------------------------------------------------------- Eq. 5


def state_box_voxels(grid: Grid, box_center: np.ndarray, box_rotation: np.ndarray,
                         box_extent: np.ndarray) -> np.ndarray:
    """The voxels on the surfaces of every box at one state: the OBB part of M(theta_i), Eq. 5 (its definition).

    box_center : (L, 3), box_rotation : (L, 3, 3), box_extent : (L, 3), metres.
    returns : (n, 3) int64 voxel indices inside the grid; boxes that touch share voxels, which repeat (the
    casters treat the indices as a set).
    """
    parts = [obb_surface_voxel_indices(grid, c, R, e) for c, R, e in zip(box_center, box_rotation, box_extent)]
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros((0, 3), dtype=np.int64)


def state_grid(env: Grid, box_center: np.ndarray, box_rotation: np.ndarray, box_extent: np.ndarray) -> Grid:
    """M(theta_i) (Eq. 5): the environment grid M(E) plus the surface voxels of every box at one state.

    env : M(E); box_center : (L, 3), box_rotation : (L, 3, 3), box_extent : (L, 3), metres.
    returns : a new Grid with the same origin, shape and voxel size as ``env`` (``env`` is not changed).
    """
    out = env.copy()
    idx = state_box_voxels(env, np.asarray(box_center, dtype=np.float64).reshape(-1, 3),
                           np.asarray(box_rotation, dtype=np.float64).reshape(-1, 3, 3),
                           np.asarray(box_extent, dtype=np.float64).reshape(-1, 3))
    out.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return out


class StateBoxVoxels:
    """The surface voxels of a trajectory's boxes at one state (the OBB part of Eq. 5), quickly.

    Each box's surface samples (``geometry.obb_surface_points`` at half the voxel size, as
    ``ogm.obb_surface_voxel_indices`` takes them) are made once in the box's own frame, since the boxes keep
    their size along the trajectory; a state only moves them. Gives the voxels of ``state_box_voxels`` (the fast path of Eq. 5, tested equal to it)
    (and those outside the grid, which the casters drop) as a dense block.
    """

    def __init__(self, grid: Grid, box_extent: np.ndarray):
        self.grid = grid
        extent = np.asarray(box_extent, dtype=np.float64).reshape(-1, 3)
        self.local = [obb_surface_points(np.zeros(3), np.eye(3), e, spacing=grid.voxel_size / 2.0) for e in extent]
        self.half = extent / 2.0

    def block(self, box_center: np.ndarray, box_rotation: np.ndarray,
              points: Optional[np.ndarray] = None) -> VoxelBlock:
        """The voxels of every box at one state, and of ``points`` (n, 3) world if given, as one VoxelBlock.

        box_center : (L, 3), box_rotation : (L, 3, 3). The block spans all the samples (it may reach past the
        grid; casters crop it), so no sample is tested one by one.
        """
        g = self.grid
        parts = [g.world_to_index(p @ R.T + c) for p, R, c in zip(self.local, box_rotation, box_center)]
        # the block's bounds from the boxes' world bounds (a voxel of slack for rounding), not from the samples
        bounds = []
        if len(self.local):
            centre = np.asarray(box_center, dtype=np.float64).reshape(-1, 3)
            reach = np.einsum("lij,lj->li", np.abs(np.asarray(box_rotation, dtype=np.float64)), self.half)
            bounds += [g.world_to_index(centre - reach) - 1, g.world_to_index(centre + reach) + 1]
        if points is not None and len(points):
            q = g.world_to_index(points)
            parts.append(q)
            bounds += [q.min(axis=0, keepdims=True), q.max(axis=0, keepdims=True)]
        if not bounds:
            return VoxelBlock(np.zeros((0, 0, 0), dtype=bool), np.zeros(3, dtype=np.int64))
        lo = np.min(np.concatenate(bounds), axis=0)
        hi = np.max(np.concatenate(bounds), axis=0)
        block = np.zeros(tuple(hi - lo + 1), dtype=bool)
        for q in parts:
            q = q - lo
            block[q[:, 0], q[:, 1], q[:, 2]] = True
        return VoxelBlock(block, lo)


# --------------------------------------------------------------------------- Eq. 6, 7, 4


def points_visible(caster: VoxelCaster, origins: np.ndarray, points: np.ndarray, epsilon: float,
                   extra: Optional[np.ndarray] = None) -> np.ndarray:
    """Eq. 6 without the view test: is the first occupied voxel from origin to point within epsilon of the point?

    origins, points : (R, 3) world, metres; epsilon : metres; extra : (n, 3) int extra occupied voxels.
    returns : (R,) bool. Where the segment meets nothing, the point's own voxel is the one measured.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    hit, voxel = caster.first_hits(origins, points, extra)
    grid = caster.grid
    measured = np.where(hit[:, None], voxel, grid.world_to_index(points))
    return np.linalg.norm(points - grid.index_to_center(measured), axis=1) <= epsilon


def visibility_masks(env: Grid, box_center: np.ndarray, box_rotation: np.ndarray, box_extent: np.ndarray,
                     object2world: np.ndarray, object_points_local: np.ndarray, cam2world: np.ndarray,
                     fov_h: float, fov_v: float, near: float, far: float, epsilon: float,
                     raycaster: str = "open3d", caster: Optional[VoxelCaster] = None,
                     on_state: Optional[Callable[[int], None]] = None,
                     element_surface_local: Optional[np.ndarray] = None) -> np.ndarray:
    """Vis(p_k, v_n) (Eq. 6) of every target point at every state from every camera.

    env : M(E); box_center : (K, L, 3), box_rotation : (K, L, 3, 3), box_extent : (L, 3) (in Eq. 5 the held
    element is one of the boxes, so it is in M(theta_i)); object2world : (K, 4, 4); object_points_local : (P, 3);
    cam2world : (C, 4, 4) OpenCV frame; fov_h, fov_v radians; near, far, epsilon metres.
    ``caster`` reuses a caster already built on ``env`` (else one named ``raycaster`` is made);
    ``on_state(i)`` is called after each state (progress).
    element_surface_local : (Q, 3) points dense on the element's own surfaces in its frame (no farther apart
    than half a voxel); where given, the voxels holding them, moved by object2world[i], are occupied at state
    i too (``visibility.element_model: surface``; the caller then leaves the element's box out of the boxes).
    returns : (C, K, P) bool.
    """
    cam2world = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)
    box_center = np.asarray(box_center, dtype=np.float64)
    K = len(box_center)
    P = len(object_points_local)
    C = len(cam2world)
    visible = np.zeros((C, K, P), dtype=bool)
    if C == 0 or P == 0 or K == 0:
        return visible
    caster = caster if caster is not None else make_caster(raycaster, env)
    centres = cam2world[:, :3, 3]
    boxes = StateBoxVoxels(env, box_extent)
    box_rotation = np.asarray(box_rotation, dtype=np.float64)
    for i in range(K):
        points = transform_points(object2world[i], object_points_local)
        view = in_view(points, cam2world, fov_h, fov_v, near, far)
        cam_idx, pt_idx = np.nonzero(view)
        if len(cam_idx):
            element = None if element_surface_local is None else \
                transform_points(object2world[i], element_surface_local)
            extra = boxes.block(box_center[i], box_rotation[i], element)
            vis = points_visible(caster, centres[cam_idx], points[pt_idx], epsilon, extra)
            visible[cam_idx[vis], i, pt_idx[vis]] = True
        if on_state is not None:
            on_state(i)
    return visible


def combination_visibility(visible: np.ndarray, combos: np.ndarray) -> np.ndarray:
    """Vis (Eq. 7) of each combination at each state: the share of points visible from any of its cameras.

    visible : (C, K, P) bool per camera; combos : (S, N) int rows of camera indices into ``visible``, -1 padding
    for combinations with fewer cameras.
    returns : (S, K) float64. AvgVis (Eq. 4) is its mean along axis 1. With P = 0 the result is NaN.
    """
    visible = np.asarray(visible, dtype=bool)
    combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
    C, K, P = visible.shape
    if P == 0:
        return np.full((len(combos), K), np.nan)
    packed = np.packbits(visible, axis=2)  # (C, K, ceil(P / 8))
    empty = np.zeros((1,) + packed.shape[1:], dtype=np.uint8)
    table = np.concatenate([packed, empty])  # index C (= -1 padding) is the empty camera
    rows = np.where(combos < 0, C, combos)
    out = np.empty((len(combos), K))
    step = max(1, (1 << 24) // max(1, K * packed.shape[2] * rows.shape[1]))
    for s in range(0, len(rows), step):
        union = np.bitwise_or.reduce(table[rows[s:s + step]], axis=1)  # (s, K, B)
        out[s:s + step] = popcount(union) / P
    return out


# --------------------------------------------------------------------------- an op's visibility


def element_surface(op: "Op", cfg: "RunConfig") -> tuple[Optional[np.ndarray], list[Path]]:
    """Points on the held element's mesh in its own frame, half a voxel apart, and the files they came from.

    (None, []) unless ``visibility.element_model`` is ``surface`` and the op holds an element. The element is the
    op's material (op.json ``material``), its mesh in RUN_DIR/bim/meshes/, sampled as extract-bim samples M(E)'s
    meshes, so the moving element occupies its voxels the way the materials on the rack do.
    """
    from .sampling import sample_surface

    if cfg.visibility.element_model != "surface" or not op.trajectory.holds_element:
        return None, []
    name = op.info.get("material")
    if not name:
        raise ViewselError(f"{op.path('op.json')}: no 'material' to take the element's mesh from "
                           "(visibility.element_model: surface); re-run `viewsel plan`, or set element_model: obb")
    obj = op.scene.by_name(str(name))
    V, F = obj.mesh_local()
    return sample_surface(V, F, op.grid.voxel_size / 2.0), [op.scene_path, op.run_dir / "bim" / obj.mesh]


def op_visibility(op: "Op", cfg: "RunConfig", cam2world: np.ndarray,
                  on_state: Optional[Callable[[int], None]] = None) -> tuple[np.ndarray, list[Path]]:
    """Vis(p_k, v_n) (Eq. 6) of the op's target points from the given cameras at every state, under the
    config's visibility model; and the files read beyond the op folder (for a manifest).

    cam2world : (C, 4, 4).  returns : (C, K, P) bool (P = 0 for a pick).
    With ``visibility.element_model: surface`` the element's own mesh voxels stand in M(theta_i) for its box.
    """
    cam = cfg.camera
    tr = op.trajectory
    surface, files = element_surface(op, cfg)
    centre, rotation, extent = tr.boxes(without_element=surface is not None)
    visible = visibility_masks(
        op.grid, centre, rotation, extent, tr.object2world, tr.object_points_local,
        cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far, cfg.visibility.epsilon,
        raycaster=cfg.visibility.raycaster, on_state=on_state, element_surface_local=surface)
    return visible, files
