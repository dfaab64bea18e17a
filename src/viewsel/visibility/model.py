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

``visibility.model: mesh`` judges Eq. 6 on the true geometry instead of a grid
(``mesh_visibility_masks``, ``points_visible_exact``): M(theta_i) is then the
as-built and material meshes standing during the op (one Open3D scene, built
once per op), the construction robot's link boxes at state i (solid OBBs, an
exact slab test) and the held element's own mesh at its pose (one scene in the
element's frame, built once; the rays are moved into it). A point is visible
when it is in view and the first surface on the segment from the camera centre
lies at a distance of at least |segment| - epsilon (within epsilon before the
point); a segment that meets nothing is visible. The mechanism is ``meshcast``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional, Sequence, TYPE_CHECKING

import numpy as np

from viewsel.geometry.ogm import Grid, obb_surface_voxel_indices
from viewsel.geometry.sampling import sample_surface
from viewsel.geometry.transforms import in_view, invert_transform, obb_surface_points, transform_points
from viewsel.io.errors import ViewselError
from viewsel.navigation.fleet import load_model, models
from viewsel.planning.site import earlier_op_dirs, site_during
from viewsel.robots import load_construction_robot, planar_base2world
from viewsel.selection.bits import popcount
from viewsel.visibility import fancast
from viewsel.visibility.meshcast import TriangleScene, move_rays, obb_occluded, segment_rays
from viewsel.visibility.raycast import VoxelBlock, VoxelCaster, make_caster

if TYPE_CHECKING:
    from viewsel.config.schema import RunConfig
    from viewsel.records.op import Op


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

    Each box's surface samples (``transforms.obb_surface_points`` at half the voxel size, as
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


# --------------------------------------------------------------------------- Eq. 6 on the true geometry


BoxSet = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Solid boxes standing still: (center (B, 3), rotation (B, 3, 3) axes as columns, extent (B, 3) full sides), metres."""


def points_visible_exact(static: TriangleScene, origins: np.ndarray, points: np.ndarray, epsilon: float,
                         box_center: Optional[np.ndarray] = None, box_rotation: Optional[np.ndarray] = None,
                         box_extent: Optional[np.ndarray] = None, element: Optional[TriangleScene] = None,
                         element_pose: Optional[np.ndarray] = None) -> np.ndarray:
    """Eq. 6 without the view test, on the true geometry of one state: is the first surface on the segment from
    origin to point at a distance of at least |segment| - epsilon?

    static : the world triangles standing during the op; origins, points : (R, 3) world, metres; epsilon : metres;
    box_center (L, 3), box_rotation (L, 3, 3), box_extent (L, 3): solid boxes at this state (the robot's links);
    element, element_pose (4, 4) object2world: the held element's mesh in its own frame and where it is.
    returns : (R,) bool; a segment that meets nothing is visible.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs, clear = segment_rays(origins, points, epsilon)
    hidden = static.occluded(origins, dirs)
    if element is not None and element_pose is not None:
        hidden |= element.occluded(*move_rays(invert_transform(element_pose), origins, dirs))
    if box_center is not None and len(box_center):
        hidden |= obb_occluded(origins, dirs, box_center, box_rotation, box_extent)
    return ~hidden | clear


def mesh_visibility_masks(static: TriangleScene, box_center: np.ndarray, box_rotation: np.ndarray,
                          box_extent: np.ndarray, object2world: np.ndarray, object_points_local: np.ndarray,
                          cam2world: np.ndarray, fov_h: float, fov_v: float, near: float, far: float, epsilon: float,
                          element: Optional[TriangleScene] = None,
                          on_state: Optional[Callable[[int], None]] = None, batch_rays: int = 1 << 22,
                          moving: Sequence[tuple[TriangleScene, np.ndarray]] = ()) -> np.ndarray:
    """Vis(p_k, v_n) (Eq. 6) of every target point at every state from every camera, on the true geometry
    (``visibility.model: mesh``).

    static : TriangleScene of the world triangles standing during the op (the held element not among them);
    box_center : (K, L, 3), box_rotation : (K, L, 3, 3), box_extent : (L, 3): the robot's solid link boxes at each
    state (the held element's box not among them); object2world : (K, 4, 4); object_points_local : (P, 3) metres in
    the element's frame; cam2world : (C, 4, 4) OpenCV frame; fov_h, fov_v radians; near, far, epsilon metres;
    element : TriangleScene of the held element's mesh in its own frame (rays are moved into it by
    inverse(object2world[i])); ``on_state(i)`` is called after each state; moving : (scene, world2scene (K, 4, 4))
    pairs, meshes that move from state to state (the robot's links whose URDF collision geometry is a mesh, in
    place of their boxes): every segment still visible after the rest is cast against each of them, moved into
    its frame at its own state.
    returns : (C, K, P) bool: p_k in view of camera n (the frustum of ``transforms.in_view``) and no surface on the
    segment from the camera centre to p_k more than epsilon before p_k (a segment no longer than epsilon is visible).

    States go in blocks of about ``batch_rays`` camera-point pairs. In a block one compiled pass
    (``fancast.classify``) tests the view, the short segments and the robot's boxes (the exact slab test), and
    which triangle scenes could hide each segment still open: the element's, where the segment enters the
    element's bounding box in its own frame, and the static one, where it meets a static part's bounding box
    (``TriangleScene.part_bounds``). A segment that could meet neither is visible. The others go as rays
    shortened by epsilon in one any-hit query to the element's scene (each ray moved into the element's frame at
    its own state), and those still clear in one query to the static scene (``fancast.segment_rays`` in either
    frame). No scene is built per state.
    """
    cam2world = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)
    object2world = np.asarray(object2world, dtype=np.float64)
    box_center = fancast.arr(box_center)
    box_rotation = fancast.arr(box_rotation)
    half = fancast.arr(np.asarray(box_extent, dtype=np.float64).reshape(-1, 3) / 2.0)
    local = fancast.arr(np.asarray(object_points_local, dtype=np.float64).reshape(-1, 3))
    K, P, C = len(object2world), len(local), len(cam2world)
    visible = np.zeros((C, K, P), dtype=bool)
    if C == 0 or P == 0 or K == 0:
        return visible
    centres = fancast.arr(cam2world[:, :3, 3])
    cam_rotation = fancast.arr(cam2world[:, :3, :3])
    inverse = fancast.arr(invert_transform(object2world))
    use_element = element is not None and element.n_triangles > 0
    # the element's bounding box, a hair larger than its float32 triangles
    element_box = (element.bounds[0] - 1e-5, element.bounds[1] + 1e-5) if use_element else (np.zeros(3),) * 2
    lo, hi = static.part_bounds
    parts = (fancast.arr((lo + hi) / 2.0), fancast.arr(np.broadcast_to(np.eye(3), (len(lo), 3, 3))),
             fancast.arr((hi - lo) / 2.0))
    eps = float(epsilon)
    tan_h, tan_v = float(np.tan(fov_h / 2.0)), float(np.tan(fov_v / 2.0))
    step = max(1, batch_rays // (C * P))
    identity = fancast.arr(np.broadcast_to(np.eye(4), (min(K, step), 4, 4)))  # world -> world, for the static rays
    for k0 in range(0, K, step):
        ks = slice(k0, min(K, k0 + step))
        T = object2world[ks]
        points = fancast.arr(np.matmul(local[None], np.swapaxes(T[:, :3, :3], 1, 2)) + T[:, None, :3, 3])  # (S, P, 3)
        code = fancast.classify(points, centres, cam_rotation, tan_h, tan_v, float(near), float(far), eps,
                                box_center[ks], box_rotation[ks], half, inverse[ks], local, *element_box,
                                use_element, *parts)
        flat_code = code.reshape(-1)
        S = len(points)
        cast = np.flatnonzero(flat_code >= fancast.TO_ELEMENT)
        flat = cast[(flat_code[cast] & fancast.TO_ELEMENT) != 0]
        if len(flat):  # segments that meet the element's own mesh are hidden
            meets = element.occluded_rays(fancast.segment_rays(flat, fancast.row_starts(flat, C, S, P), S, P,
                                                               inverse[ks], local[None], centres, eps,
                                                               element.offset))
            flat_code[flat[meets]] = fancast.HIDDEN
        flat = cast[(flat_code[cast] & fancast.TO_STATIC) != 0]  # those the element hid have no flag left
        if len(flat):  # and those that meet the static meshes
            meets = static.occluded_rays(fancast.segment_rays(flat, fancast.row_starts(flat, C, S, P), S, P,
                                                              identity[:S], points, centres, eps, static.offset))
            flat_code[flat[meets]] = fancast.HIDDEN
        for scene, world2scene in moving:  # the robot's mesh links: each still-visible segment in its frame
            flat = np.flatnonzero((flat_code == fancast.CLEAR) | (flat_code >= fancast.TO_ELEMENT))
            if not len(flat) or scene.n_triangles == 0:
                continue
            W = fancast.arr(world2scene[ks])
            targets = fancast.arr(np.einsum("sij,spj->spi", W[:, :3, :3], points) + W[:, None, :3, 3])
            meets = scene.occluded_rays(fancast.segment_rays(flat, fancast.row_starts(flat, C, S, P), S, P, W,
                                                             targets, centres, eps, scene.offset))
            flat_code[flat[meets]] = fancast.HIDDEN
        visible[:, ks] = (code == fancast.CLEAR) | (code >= fancast.TO_ELEMENT)
        if on_state is not None:
            for i in range(ks.start, ks.stop):
                on_state(i)
    return visible


def robots_hidden(visible: np.ndarray, cam2world: np.ndarray, object2world: np.ndarray,
                  object_points_local: np.ndarray, epsilon: float, robot_boxes: list[BoxSet],
                  pairs: list[tuple[int, int]], batch: int = 1 << 25) -> np.ndarray:
    """Which of each camera's visible points another supervising robot, standing still, hides (Eq. 6 with that
    robot's boxes in M(theta_i) too), for many (camera, robot) pairs in one compiled pass.

    visible : (C, K, P) bool, each camera's Vis(p_k, v_n) without the other robots; cam2world : (C, 4, 4);
    object2world : (K, 4, 4); object_points_local : (P, 3) metres; epsilon : metres; robot_boxes : per robot m,
    its solid collision boxes (center (B, 3), rotation (B, 3, 3), extent (B, 3)); pairs : (camera c, robot m).
    returns : (len(pairs), K, P) bool, True where a box of robot m meets the segment from camera c's centre more
    than epsilon before the point (only where ``visible[c]``). Pairs go in blocks of about ``batch`` answers.
    """
    visible = fancast.arr(np.asarray(visible, dtype=bool), bool)
    C, K, P = visible.shape
    out = np.zeros((len(pairs), K, P), dtype=bool)
    if not len(pairs) or not visible.any():
        return out
    cams = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)
    local = np.asarray(object_points_local, dtype=np.float64).reshape(-1, 3)
    W = np.asarray(object2world, dtype=np.float64)
    points = fancast.arr(np.matmul(local[None], np.swapaxes(W[:, :3, :3], 1, 2)) + W[:, None, :3, 3])  # (K, P, 3)
    sets = [tuple(np.asarray(x, dtype=np.float64) for x in b) for b in robot_boxes]
    start = np.concatenate([[0], np.cumsum([len(c) for c, _, _ in sets])]).astype(np.int64)
    box_c = fancast.arr(np.concatenate([c.reshape(-1, 3) for c, _, _ in sets]))
    box_R = fancast.arr(np.concatenate([r.reshape(-1, 3, 3) for _, r, _ in sets]))
    half = fancast.arr(np.concatenate([e.reshape(-1, 3) for _, _, e in sets]) / 2.0)
    pc = np.array([c for c, _ in pairs], dtype=np.int64)
    pm = np.array([m for _, m in pairs], dtype=np.int64)
    step = max(1, batch // max(1, K * P))
    for q0 in range(0, len(pairs), step):
        q = slice(q0, q0 + step)
        out[q] = fancast.pairs_occluded(fancast.arr(cams[:, :3, 3]), fancast.arr(cams[:, :3, :3]), points, visible,
                                        float(epsilon), pc[q], pm[q], start, box_c, box_R, half)
    return out


def combination_visibility_with_robots(visible: np.ndarray, combos: np.ndarray, cam2world: np.ndarray,
                                       object2world: np.ndarray, object_points_local: np.ndarray, epsilon: float,
                                       robot_boxes: list[BoxSet]) -> np.ndarray:
    """Vis (Eq. 7) of each combination at each state when the supervising robots standing at its other cameras'
    viewpoints hide points too (``visibility.occluding_robots``).

    visible : (C, K, P) bool per camera, each without the other robots; combos : (S, N) int rows of camera indices,
    -1 padding; cam2world : (C, 4, 4); object2world : (K, 4, 4); object_points_local : (P, 3) metres; epsilon :
    metres; robot_boxes : per camera, the collision boxes of the robot that carries it, at its viewpoint.
    returns : (S, K) float64: the share of points that some camera of the combination sees past the construction
    robot, the site and the combination's other robots. A camera's own robot never hides its points. Each
    (camera, other robot) pair of the front is cast once (``robots_hidden``).
    """
    visible = np.asarray(visible, dtype=bool)
    combos = np.atleast_2d(np.asarray(combos, dtype=np.int64))
    C, K, P = visible.shape
    if P == 0:
        return np.full((len(combos), K), np.nan)
    members = [[int(c) for c in row if c >= 0] for row in combos]
    pairs = sorted({(c, m) for row in members for c in row for m in row if m != c})
    index = {pair: q for q, pair in enumerate(pairs)}
    hidden = robots_hidden(visible, cam2world, object2world, object_points_local, epsilon, robot_boxes, pairs)
    out = np.empty((len(combos), K))
    for j, row in enumerate(members):
        union = np.zeros((K, P), dtype=bool)
        for c in row:
            seen = visible[c].copy()
            for m in row:
                if m != c:
                    seen &= ~hidden[index[(c, m)]]
            union |= seen
        out[j] = union.mean(axis=1)
    return out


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
    if cfg.visibility.element_model != "surface" or not op.trajectory.holds_element:
        return None, []
    V, F, files = op_element_mesh(op, "visibility.element_model: surface", "set element_model: obb")
    return sample_surface(V, F, op.grid.voxel_size / 2.0), files


def op_static_mesh(op: "Op") -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Path]]:
    """The world triangles standing during an op, as its M(E) holds them, and the files they came from.

    The as-built objects, the materials still on their racks and the elements earlier ops installed (``site``:
    the site before the op, from the earlier ops' op.json files), less the op's own material when it holds it
    (a place: the element being carried is not static).
    returns : vertices (n, 3) float64 world metres, triangles (m, 3) int64, where each object's triangles start
    ((objects + 1,) int64, ``TriangleScene``'s parts), files read beyond the op folder.
    """
    scene = op.scene
    site = site_during(scene, op.run_dir, op.name)
    material = op.info.get("material")
    held = str(material) if op.trajectory.holds_element and material else None
    V, F, n = [], [], 0
    for _, v, f, T in site.static_objects(scene, without=held):
        V.append(transform_points(T, v))
        F.append(np.asarray(f, dtype=np.int64).reshape(-1, 3) + n)
        n += len(v)
    names = {o.name for o in scene.as_built} | {m.name for m in site.remaining if m.name != held} | \
        {m.name for _, m in site.installed}
    files = [op.scene_path] + sorted({op.run_dir / "bim" / o.mesh for o in scene.objects if o.name in names}) + \
        [d / "op.json" for d in earlier_op_dirs(op.run_dir, op.name)]
    if not V:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(1, dtype=np.int64), files
    parts = np.concatenate([[0], np.cumsum([len(f) for f in F])]).astype(np.int64)
    return np.concatenate(V), np.concatenate(F), parts, files


def op_element_mesh(op: "Op", needed_by: str = "visibility.model: mesh",
                    alternative: str = "set visibility.model: voxel") -> tuple[np.ndarray, np.ndarray, list[Path]]:
    """The held element's own mesh in its own frame (the op's material, op.json ``material``) and its files.

    needed_by, alternative : the setting that needs the mesh and the other way out, for the error message.
    returns : vertices (n, 3) float64 metres in the element's frame, triangles (m, 3) int64, files read.
    """
    name = op.info.get("material")
    if not name:
        raise ViewselError(f"{op.path('op.json')}: no 'material' to take the held element's mesh from "
                           f"({needed_by}); re-run `viewsel plan`, or {alternative}")
    obj = op.scene.by_name(str(name))
    V, F = obj.mesh_local()
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), [op.scene_path, op.run_dir / "bim" / obj.mesh]


def _op_mesh_visibility(op: "Op", cfg: "RunConfig", cam2world: np.ndarray,
                        on_state: Optional[Callable[[int], None]]) -> tuple[np.ndarray, list[Path]]:
    """``op_visibility`` under ``visibility.model: mesh`` (Eq. 6 on the true geometry): (C, K, P) bool, files read."""
    tr, cam = op.trajectory, cfg.camera
    sV, sF, parts, files = op_static_mesh(op)
    element = None
    if tr.holds_element:
        eV, eF, efiles = op_element_mesh(op)
        element = TriangleScene(eV, eF)
        files += [f for f in efiles if f not in files]
    centre, rotation, extent, moving, urdfs = op_robot_meshes(op, cfg)
    files += [f for f in urdfs if f not in files]
    visible = mesh_visibility_masks(TriangleScene(sV, sF, parts), centre, rotation, extent, tr.object2world,
                                    tr.object_points_local, cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far,
                                    cfg.visibility.epsilon, element=element, on_state=on_state, moving=moving)
    return visible, files


def op_robot_meshes(op: "Op", cfg: "RunConfig"):
    """The construction robot as the exact visibility model sees it: (box_center (K, L', 3), box_rotation
    (K, L', 3, 3), box_extent (L', 3) of the links it keeps as boxes, the element's box left out; [(link mesh
    scene, world2link (K, 4, 4))] for the links whose URDF collision geometry is meshes (their poses from their
    boxes in trajectory.npz); the URDFs read). A robot of boxes (the built-in ones) has no mesh links and reads
    no URDF."""
    tr = op.trajectory
    centre, rotation, extent = tr.boxes(without_element=True)
    model = load_construction_robot(cfg)
    meshes = model.link_meshes()
    names = [str(n) for n in tr.box_names]
    mesh_links = [n for n in names if n in meshes]
    if not mesh_links:
        return centre, rotation, extent, [], []
    kept = [i for i, n in enumerate(names) if i != int(tr.object_index) and n not in meshes]
    idx = [names.index(n) for n in mesh_links]
    link2world = model.link_poses_from_boxes(mesh_links, tr.box_center[:, idx], tr.box_rotation[:, idx])
    moving = [(TriangleScene(*meshes[n]), invert_transform(link2world[:, j])) for j, n in enumerate(mesh_links)]
    return tr.box_center[:, kept], tr.box_rotation[:, kept], tr.box_extent[kept], moving, [model.urdf_path]


def op_robot_boxes(op: "Op", cfg: "RunConfig", candidates: np.ndarray) -> tuple[list[BoxSet], list[Path]]:
    """The collision boxes of the supervising robot standing at each candidate's viewpoint (its base and arm from
    poses.npz, forward kinematics of its model's URDF: ``robots.supervising.urdf`` or a mixed fleet's), and the
    URDFs read.

    candidates : (C,) int indices into candidates.npz. returns : per candidate (center (B, 3), rotation (B, 3, 3),
    extent (B, 3)) world metres; the URDF's path.
    """
    poses, cand = op.poses, op.candidates
    cand.check_poses(poses)
    pi = cand.pose_index[np.asarray(candidates, dtype=np.int64)]
    base = poses.base[pi]
    base2world = planar_base2world(base[:, 0], base[:, 1], base[:, 2])
    base2world[:, 2, 3] = float(poses.floor_z)
    fleet = models(cfg)
    model_of = np.zeros(len(pi), dtype=np.int64) if poses.model is None else np.asarray(poses.model)[pi]
    out: list = [None] * len(pi)
    urdfs: list[Path] = []
    for m in fleet:
        mine = np.flatnonzero(model_of == m.index)
        if len(mine) == 0:
            continue
        robot = load_model(cfg, m)
        urdfs.append(robot.urdf_path)
        J = robot.n_joints
        _, center, rotation, extent = robot.collision_boxes(poses.arm[pi[mine], :J], base2world[mine])
        for k, n in enumerate(mine):
            out[n] = (center[k], rotation[k], extent)
    if not urdfs:  # no candidate asked for: the fleet's first model, as before
        urdfs.append(load_model(cfg, fleet[0]).urdf_path)
    return out, list(dict.fromkeys(urdfs))


def op_visibility(op: "Op", cfg: "RunConfig", cam2world: np.ndarray,
                  on_state: Optional[Callable[[int], None]] = None) -> tuple[np.ndarray, list[Path]]:
    """Vis(p_k, v_n) (Eq. 6) of the op's target points from the given cameras at every state, under the
    config's visibility model; and the files read beyond the op folder (for a manifest).

    cam2world : (C, 4, 4).  returns : (C, K, P) bool (P = 0 for a pick).
    With ``visibility.element_model: surface`` the element's own mesh voxels stand in M(theta_i) for its box; with
    ``visibility.model: mesh`` the true geometry stands in for the grid (``mesh_visibility_masks``).
    """
    if cfg.visibility.model == "mesh":
        return _op_mesh_visibility(op, cfg, cam2world, on_state)
    cam = cfg.camera
    tr = op.trajectory
    surface, files = element_surface(op, cfg)
    centre, rotation, extent = tr.boxes(without_element=surface is not None)
    visible = visibility_masks(
        op.grid, centre, rotation, extent, tr.object2world, tr.object_points_local,
        cam2world, cam.fov_h, cam.fov_v, cam.near, cam.far, cfg.visibility.epsilon,
        raycaster=cfg.visibility.raycaster, on_state=on_state, element_surface_local=surface)
    return visible, files
