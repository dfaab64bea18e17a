"""``robots.construction.base_position: auto``: where the tracked base stands for a target, searched on the floor.

For each target (its pick and its place share the base: the robot carries the
element without driving) the search lays a grid of ``auto_base_spacing`` over
the floor polygons and eight headings at each point, and keeps the poses that

1. put the material's grasp and the target's install pose within the arm's
   reach of its A1 axis (measured from A1's origin), neither nearer than
   ``AUTO_BASE_MIN_RADIUS`` to the axis, A1 at least ``FACE_CLEARANCE`` in
   front of the target's face plane (on its normal's side) and of the material's
   (on the side the gripper comes from);
2. let the whole robot stand at home clear of the site (every collision box,
   grown by the planner's clearance and half a voxel, against the occupied
   voxels of the op's M(E) above the floor);
3. give the grasp and the install of one grasp option IK solutions within the
   joint limits (the closed-form IK where the arm has a spherical wrist) whose
   arm, the gripper aside, keeps clear of the site's voxels (at the install,
   of the element in its place too).

The previous target's base comes first when it still qualifies (the base
drives only when it must); the others follow by how far each of the two poses
is from a comfortable reach (two thirds of the reach), then by how far the
base would drive. ``plan`` tries them in that order, at most
``auto_base_tries``, until one plans.
"""

from __future__ import annotations

import math
from typing import Iterator

import numpy as np

from viewsel.geometry.sampling import sample_surface
from viewsel.geometry.transforms import invert_transform, make_transform, rot_z
from viewsel.planning.construction import grasp_poses

AUTO_BASE_MIN_RADIUS = 0.7
"""Metres: nearer than this to A1 the arm folds into itself or the element (the KR60-3's A1 housing is about
0.8 x 0.6 m)."""
FACE_CLEARANCE = 1.0
"""Metres: A1 stands at least this far in front of the target's and the material's face planes (the A1 housing
reaches 0.48 m behind the axis and turns; a long element's ends come no nearer than its face)."""
HEADINGS_DEG = tuple(range(0, 360, 45))
COMFORT = 2.0 / 3.0
"""Share of the reach the grasp and install are preferred at."""


def _robot_clear(model, q_home: np.ndarray, base2world: np.ndarray, occ_world: np.ndarray, margin: float,
                 skip: frozenset = frozenset()) -> bool:
    """Whether every collision box of the robot at q_home (but the links in ``skip``) keeps ``margin`` from every
    occupied voxel centre (n, 3)."""
    names, C, R, E = model.collision_boxes(q_home[None], base2world)
    C, R = C[0], R[0]
    for name, c, r, e in zip(names, C, R, E):
        if name in skip:
            continue
        half = e / 2.0 + margin
        reach = float(np.linalg.norm(half))
        near = occ_world[np.all(np.abs(occ_world - c) <= reach, axis=1)]
        if len(near) and np.any(np.all(np.abs((near - c) @ r) <= half, axis=1)):
            return False
    return True


def candidate_bases(planner, scene, site, target, material, previous, spacing: float,
                    grid) -> Iterator[tuple[tuple[float, float, float], float]]:
    """Base poses ((x, y, z), yaw degrees) for a target, best first (see the module docstring); lazily checked.

    planner : a ``planning.planner.Planner`` (its model, tool, home, reach, closed-form IK); grid : the op's M(E).
    previous : the previous target's BasePose or None.
    """
    from shapely import contains_xy
    from shapely.ops import unary_union

    model, home = planner.model, planner.home
    floor_z = float(scene.floor_height)
    polys = unary_union([p.buffer(0) for p in scene.floor_polygons])
    lo, hi = np.asarray(polys.bounds[:2]), np.asarray(polys.bounds[2:])
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    pts = pts[contains_xy(polys, pts[:, 0], pts[:, 1])]
    # the A1 origin in the base's frame (at home), so a heading moves it about the footprint centre
    a1_local = planner.reach_origin_local
    grasps = grasp_poses(material)
    installs = [target.object2world @ invert_transform(material.object2world) @ T for T in grasps]
    p_g, p_i = grasps[0][:3, 3], installs[0][:3, 3]
    n = np.asarray(target.normal, dtype=np.float64)[:2]
    d = np.asarray(material.pick_direction, dtype=np.float64)[:2]
    reach = planner.reach
    rows = []
    for yaw in HEADINGS_DEG:
        Rz = rot_z(math.radians(yaw))
        a1 = pts + (Rz[:2, :2] @ a1_local[:2])
        az = floor_z + a1_local[2]
        dg = np.sqrt(np.sum((a1 - p_g[:2]) ** 2, axis=1) + (az - p_g[2]) ** 2)
        di = np.sqrt(np.sum((a1 - p_i[:2]) ** 2, axis=1) + (az - p_i[2]) ** 2)
        hg = np.linalg.norm(a1 - p_g[:2], axis=1)
        hi_ = np.linalg.norm(a1 - p_i[:2], axis=1)
        # in front of the target's face and on the side the gripper comes to the material from
        front = (((a1 - p_i[:2]) @ n > FACE_CLEARANCE * np.linalg.norm(n))
                 & ((a1 - p_g[:2]) @ -d >= FACE_CLEARANCE * np.linalg.norm(d)))
        ok = (dg < 0.97 * reach) & (di < 0.97 * reach) & (hg > AUTO_BASE_MIN_RADIUS) & (hi_ > AUTO_BASE_MIN_RADIUS) & front
        score = np.abs(dg - COMFORT * reach) + np.abs(di - COMFORT * reach)
        for j in np.flatnonzero(ok):
            rows.append((float(score[j]), float(pts[j, 0]), float(pts[j, 1]), float(yaw)))
    prev_xy = None if previous is None else np.asarray(previous.position[:2], dtype=np.float64)
    if prev_xy is not None:
        rows.sort(key=lambda r: (round(r[0], 1), float(np.hypot(r[1] - prev_xy[0], r[2] - prev_xy[1])), r[3]))
    else:
        rows.sort(key=lambda r: (round(r[0], 3), r[1], r[2], r[3]))
    order = [(previous.position, previous.yaw_deg)] if previous is not None else []
    order += [((x, y, floor_z), yaw) for _, x, y, yaw in rows]
    occ = grid.occupied_centers()
    occ = occ[occ[:, 2] > floor_z + planner.cfg.robots.supervising.floor_clearance]
    placed = sample_surface(*target.mesh_world(), float(grid.voxel_size))
    occ_install = np.concatenate([occ, placed])
    # the planner's clearance while carrying, and half a voxel: the voxels are the surface to within that
    margin = planner.clear_pick.pad + planner.pc.collision_margin + float(grid.voxel_size) / 2.0
    seen = set()
    for pos, yaw in order:
        key = (round(pos[0], 6), round(pos[1], 6), round(yaw, 6))
        if key in seen:
            continue
        seen.add(key)
        base2world = make_transform(rot_z(math.radians(yaw)), np.asarray(pos, dtype=np.float64))
        if not _robot_clear(model, home, base2world, occ, margin):
            continue
        if _has_ik(planner, grasps, installs, base2world, occ, occ_install, margin):
            yield (float(pos[0]), float(pos[1]), float(pos[2])), float(yaw)


def _has_ik(planner, grasps, installs, base2world, occ, occ_install, margin) -> bool:
    """Whether one grasp option has, for its grasp and for its install, an IK solution within the limits whose arm
    (all but the gripper, which touches the element by design) keeps clear of the site: at the grasp of what
    stands (the material too), at the install of that and of the element in its place."""
    ik = planner.analytic
    if ik is None:
        return True  # the numeric solver is too slow to screen with: plan finds out
    skip = frozenset(planner.tool_links)
    model = planner.model

    def clear(sols, cloud):
        return any(_robot_clear(model, q, base2world, cloud, margin, skip) for q in sols)

    for Tg, Ti in zip(grasps, installs):
        if clear(ik.solve(Tg, base2world), occ) and clear(ik.solve(Ti, base2world), occ_install):
            return True
    return False


def first_bases(planner, scene, site, target, material, previous, spacing: float, grid, n: int) -> list:
    """The first ``n`` of ``candidate_bases``."""
    out = []
    for c in candidate_bases(planner, scene, site, target, material, previous, spacing, grid):
        out.append(c)
        if len(out) >= n:
            break
    return out
