"""Stage `sample-poses` (paper §4.2): camera poses sampled in configuration space, Eq. 10 pre-filter; writes poses.npz.

Base positions come from an evenly spaced grid (``sample_poses.base_spacing``)
inside the floor polygons of ``bim/scene.json`` (holes excluded), or inside
``sample_poses.operable_area`` where that is set. Each draw takes a grid point
at random, a yaw uniform in 360 degrees and every arm joint uniform within its
limits; the camera pose follows by the supervising robot's forward
kinematics (no inverse kinematics). A draw is rejected when

- the camera is lower than ``sample_poses.min_camera_height`` above the floor,
  or a box of the moving arm reaches below the floor;
- Eq. 10: the optical axis is more than ``alpha_threshold_deg`` from the
  direction to the centroid of the motion envelope G(s) (the mean of its 8KL
  points);
- the arm passes through its own base: a box of a link that moves relative to
  the base by two joints or more (these include the camera) overlaps a box of
  the base body (the links fixed to the robot's root).

The box checks are the expensive ones, so they run only on draws that pass the
camera checks.

Draws are made in vectorised batches of ``batch_size`` until ``n_poses`` pass
or ``max_draws`` are spent, from ``rng_for(seed, "sample-poses", op name)``.
The floor's height is the top of the scene's floor meshes (0 without one); bases
stand on it. ``poses.npz`` holds the passing poses in draw order, with
``n_drawn`` (how many draws it took: the first entry of the filter funnel),
``joint_names`` (the arm's, the columns of ``arm``) and ``floor_z``.

A mixed fleet (``fleet``) samples each model in turn, ``n_poses`` each, with its
own limits (``robots.supervising.models.<model>.joint_limits_deg``). A drone
(an aerial model) draws its x, y over the op's grid M(E) (``body_radius``
inside its sides) rather than the floor, a yaw, its altitude within
``altitude`` and its gimbal within its limits; poses.npz then adds ``model``
and ``model_names``, and ``arm`` and ``joint_names`` are padded to the widest
model (docs/formats.md).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from viewsel.bim.scene import scene_from_json
from viewsel.config.schema import RunConfig
from viewsel.config.seeds import rng_for, selection_seed
from viewsel.geometry import transforms
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_json
from viewsel.io.staged import StagedOutputs
from viewsel.navigation.fleet import load_model, models as fleet_models, op_nav_grid, sampling_limits
from viewsel.records.arrays import Poses
from viewsel.records.op import Op
from viewsel.robots import planar_base2world
from viewsel.run.provenance import Outcome


# --------------------------------------------------------------------------- base grid


def floor_geometry(polygons: list[dict] | None, operable_area: list | None, where: str):
    """The area bases may stand in, as one shapely geometry.

    polygons : scene.json's ``floor_polygons`` ({exterior: [[x, y], ...], holes: [[[x, y], ...], ...]});
    operable_area : the config override, a list of polygons [[x, y], ...] without holes, or None.
    """
    import shapely

    if operable_area:
        rings = [(p, []) for p in operable_area]
        key = "sample_poses.operable_area"
    else:
        if not polygons:
            raise ViewselError(f"{where}: no floor_polygons; give the floor object the role 'floor' in the BIM, "
                               "or set sample_poses.operable_area")
        rings = [(p.get("exterior", []), p.get("holes", []) or []) for p in polygons]
        key = f"{where} floor_polygons"
    parts = []
    for i, (ext, holes) in enumerate(rings):
        if len(ext) < 3 or any(len(h) < 3 for h in holes):
            raise ViewselError(f"{key}[{i}]: a polygon (and each hole) needs at least 3 points [x, y]")
        poly = shapely.Polygon(np.asarray(ext, dtype=np.float64)[:, :2],
                               [np.asarray(h, dtype=np.float64)[:, :2] for h in holes])
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        if poly.area <= 0:
            raise ViewselError(f"{key}[{i}]: the polygon has no area; check its points")
        parts.append(poly)
    return shapely.union_all(parts)


def base_grid(area, spacing: float) -> np.ndarray:
    """(n, 2) points of an evenly spaced grid (``spacing`` metres) over the area's bounding box that lie inside it.

    The grid is centred in the bounding box; points on the boundary or in a hole are left out
    (``shapely.contains_xy``).
    """
    import shapely

    minx, miny, maxx, maxy = area.bounds
    axes = []
    for lo, hi in ((minx, maxx), (miny, maxy)):
        n = int(math.floor((hi - lo) / spacing + 1e-9)) + 1
        start = lo + ((hi - lo) - (n - 1) * spacing) / 2.0
        axes.append(start + spacing * np.arange(n))
    X, Y = np.meshgrid(axes[0], axes[1], indexing="ij")
    x, y = X.ravel(), Y.ravel()
    inside = shapely.contains_xy(area, x, y)
    return np.column_stack([x[inside], y[inside]])


# --------------------------------------------------------------------------- self-collision


def obb_overlap(c1: np.ndarray, R1: np.ndarray, e1: np.ndarray, c2: np.ndarray, R2: np.ndarray,
                e2: np.ndarray) -> np.ndarray:
    """Whether pairs of OBBs overlap, by the separating-axis test (15 axes).

    c : (..., 3) centres, R : (..., 3, 3) rotations (box axes as columns), e : (..., 3) full extents;
    the two sets broadcast against each other. returns : (...,) bool (touching counts as overlap).
    """
    a, b = np.asarray(e1) / 2.0, np.asarray(e2) / 2.0
    Rt = np.einsum("...ji,...jk->...ik", R1, R2)  # R2's axes in R1's frame
    t = np.einsum("...ji,...j->...i", R1, np.asarray(c2) - np.asarray(c1))
    absR = np.abs(Rt) + 1e-9
    sep = np.zeros(np.broadcast_shapes(t.shape[:-1], absR.shape[:-2]), dtype=bool)
    for i in range(3):  # axes of box 1
        sep |= np.abs(t[..., i]) > a[..., i] + np.einsum("...j,...j->...", b, absR[..., i, :])
    for j in range(3):  # axes of box 2
        sep |= np.abs(np.einsum("...i,...i->...", t, Rt[..., :, j])) > \
            np.einsum("...i,...i->...", a, absR[..., :, j]) + b[..., j]
    for i in range(3):  # cross products of one axis of each
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = a[..., i1] * absR[..., i2, j] + a[..., i2] * absR[..., i1, j]
            rb = b[..., j1] * absR[..., i, j2] + b[..., j2] * absR[..., i, j1]
            d = np.abs(t[..., i2] * Rt[..., i1, j] - t[..., i1] * Rt[..., i2, j])
            sep |= d > ra + rb
    return ~sep


def _arm_and_body_boxes(robot) -> tuple[np.ndarray, np.ndarray]:
    """Indices into ``robot.box_names``: the arm's boxes (two or more joints from the root), the base body's (fixed)."""
    groups = robot.rigid_groups()
    near = {b for a, b in robot.adjacent_groups() if a == 0} | {0}
    box_group = [groups[n] for n in robot.box_names]
    body = np.array([i for i, g in enumerate(box_group) if g == 0], dtype=np.int64)
    arm = np.array([i for i, g in enumerate(box_group) if g not in near], dtype=np.int64)
    return arm, body


def arm_box_checks(robot, arm_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame checks of arm configurations against the floor and the robot's own base.

    arm_q : (b, J) joint values. The base stands on the floor, so in the base frame the floor is z = 0.
    returns : below_floor (b,) bool (an arm box reaches below the floor) and
    self_hit (b,) bool (an arm box overlaps a base-body box, and the arm is not below the floor).
    """
    arm_i, body_i = _arm_and_body_boxes(robot)
    below = np.zeros(len(arm_q), dtype=bool)
    self_hit = np.zeros(len(arm_q), dtype=bool)
    if len(arm_i) == 0 or len(arm_q) == 0:
        return below, self_hit
    _, center, rotation, extent = robot.collision_boxes(arm_q)
    corners = transforms.obb_corners(center[:, arm_i], rotation[:, arm_i],
                                   np.broadcast_to(extent[arm_i], center[:, arm_i].shape))
    below = corners[..., 2].min(axis=(1, 2)) < 0.0
    if len(body_i):
        hit = obb_overlap(center[:, arm_i, None], rotation[:, arm_i, None], extent[arm_i][None, :, None],
                          center[:, None, body_i], rotation[:, None, body_i], extent[body_i][None, None, :])
        self_hit = hit.any(axis=(1, 2)) & ~below
    return below, self_hit


def check_draws(robot, camera_frame: str, base2world: np.ndarray, arm_q: np.ndarray, centroid: np.ndarray,
                min_camera_height: float, alpha: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Camera poses of a batch of draws and why each one fails (if it does).

    base2world : (b, 4, 4), bases standing on the floor (the floor's height is their z);
    arm_q : (b, J); centroid : (3,) of G(s); alpha : Eq. 10 threshold, radians.
    returns : cam2world (b, 4, 4) and boolean (b,) masks ``too_low`` (camera below min_camera_height or an arm
    box below the floor), ``angle`` (Eq. 10 fails) and ``self`` (arm through its base); each draw is counted
    under the first check it fails, in that order, and the box checks run only on draws the cheap ones pass.
    """
    cam2world = base2world @ robot.frame_pose(camera_frame, arm_q)
    low = cam2world[:, 2, 3] - base2world[:, 2, 3] < min_camera_height
    angle = ~low & (transforms.angle_to_target(cam2world, centroid) > alpha)
    rest = np.flatnonzero(~low & ~angle)
    below, self_hit = arm_box_checks(robot, arm_q[rest])
    low[rest[below]] = True
    hit = np.zeros(len(arm_q), dtype=bool)
    hit[rest[self_hit]] = True
    return cam2world, {"too_low": low, "angle": angle, "self": hit}


# --------------------------------------------------------------------------- the stage


LONG_SAMPLING_BATCHES = 4
"""Show a progress bar once at least this many more batches look necessary (a short run stays quiet,
so it never draws over run-all's own progress display)."""


class _LazyProgress:
    """A rich progress bar on stderr that appears only for long sampling, and only on a terminal."""

    def __init__(self, total: int, console=None):
        self.total = total
        self.console = console
        self._progress = None
        self._task = None

    def update(self, kept: int, drawn: int, max_draws: int, batch: int) -> None:
        if self._progress is None:
            rate = kept / max(drawn, 1)
            left = (self.total - kept) / rate if rate > 0 else max_draws - drawn
            if min(left, max_draws - drawn) < LONG_SAMPLING_BATCHES * batch:
                return
            console = self.console if self.console is not None else Console(stderr=True)
            if not console.is_terminal:
                return
            self._progress = Progress(TextColumn("sample-poses"), BarColumn(), MofNCompleteColumn(),
                                      TimeElapsedColumn(), console=console, transient=True)
            self._progress.start()
            self._task = self._progress.add_task("sample", total=self.total)
        self._progress.update(self._task, completed=kept)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def _draw_poses(robot, cfg: RunConfig, grid: np.ndarray, floor_z: float, centroid: np.ndarray, rng, console,
                limits: tuple[np.ndarray, np.ndarray], camera_frame: str):
    """Draw batches until ``n_poses`` pass or ``max_draws`` are spent: (kept (cam2world, base, arm) per batch,
    how many kept, draws up to the last kept pose, rejections by reason). ``limits``: the joints' (lower,
    upper) (``fleet.sampling_limits``)."""
    sc = cfg.sample_poses
    lower, upper = limits
    alpha = math.radians(sc.alpha_threshold_deg)
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    n_kept = drawn = n_drawn = 0
    rejected = {"too_low": 0, "self": 0, "angle": 0}
    progress = _LazyProgress(sc.n_poses, console)
    try:
        while n_kept < sc.n_poses and drawn < sc.max_draws:
            b = min(sc.batch_size, sc.max_draws - drawn)
            pick = rng.integers(0, len(grid), size=b)
            yaw = rng.uniform(-np.pi, np.pi, size=b)
            arm = rng.uniform(lower, upper, size=(b, robot.n_joints))
            base2world = planar_base2world(grid[pick, 0], grid[pick, 1], yaw)
            base2world[:, 2, 3] = floor_z
            cam2world, fails = check_draws(robot, camera_frame, base2world, arm, centroid,
                                           sc.min_camera_height, alpha)
            ok = ~(fails["too_low"] | fails["angle"] | fails["self"])
            take = np.flatnonzero(ok)[: sc.n_poses - n_kept]
            # n_drawn counts the draws up to the last pose kept, whatever the batch size
            n_drawn = drawn + (int(take[-1]) + 1 if n_kept + len(take) >= sc.n_poses else b)
            for why_key, mask in fails.items():
                rejected[why_key] += int(mask[: n_drawn - drawn].sum())
            base = np.column_stack([grid[pick[take]], yaw[take]])
            kept.append((cam2world[take], base, arm[take]))
            n_kept += len(take)
            drawn += b
            progress.update(n_kept, drawn, sc.max_draws, sc.batch_size)
    finally:
        progress.close()
    return kept, n_kept, n_drawn, rejected


def flight_grid_xy(op: Op, spacing: float, margin: float) -> np.ndarray:
    """(n, 2) points of an evenly spaced grid (``spacing`` metres) over the op's grid M(E) in x and y, kept
    ``margin`` inside its sides: where a drone's body may be over the site (its collision filter does the rest)."""
    import shapely

    g = op.grid
    lo = g.origin[:2] + margin
    hi = g.origin[:2] + np.asarray(g.shape[:2]) * g.voxel_size - margin
    if np.any(hi <= lo):
        return np.zeros((0, 2))
    return base_grid(shapely.box(lo[0], lo[1], hi[0], hi[1]).buffer(1e-9), spacing)


def _sample_model(op: Op, cfg: RunConfig, model, floor_grid: np.ndarray, floor_z: float, console, mixed: bool):
    """One model's draws: (robot, kept batches, how many kept, draws, rejections, base-grid points)."""
    sc = cfg.sample_poses
    robot = load_model(cfg, model)
    ceiling = None
    if model.aerial:
        g = op.grid
        ceiling = g.origin[2] + g.shape[2] * g.voxel_size - floor_z - model.body_radius
    limits = sampling_limits(robot, model, ceiling)
    grid = flight_grid_xy(op, sc.base_spacing, model.body_radius) if model.aerial else floor_grid
    if model.aerial and model.region == "off_ground":
        ground = next((m for m in fleet_models(cfg) if not m.aerial), None)
        nav = op_nav_grid(op, cfg, ground)[0]
        grid = grid[~nav.is_free(grid)]
    if len(grid) == 0:
        off = model.region == "off_ground"
        raise ViewselError(f"{op.dir}: no point of the site's grid M(E) is {model.body_radius} m inside its sides "
                           f"for {model.name}{' where no ground robot can stand' if off else ''}; lower "
                           f"{model.key}.body_radius{f' or set {model.key}.region: site' if off else ''}")
    stream = (op.name,) if model.index == 0 else (op.name, model.name)
    rng = rng_for(selection_seed(cfg), "sample-poses", *stream)
    kept, n_kept, n_drawn, rejected = _draw_poses(robot, cfg, grid, floor_z, op.trajectory.envelope_centroid, rng,
                                                  console, limits, model.camera_frame)
    why = (f"{n_drawn} drawn: {rejected['too_low']} with the camera below sample_poses.min_camera_height = "
           f"{sc.min_camera_height} m or the arm below the floor, {rejected['self']} with the arm through its base, "
           f"{rejected['angle']} facing more than sample_poses.alpha_threshold_deg = {sc.alpha_threshold_deg} "
           "from the envelope centroid")
    if n_kept == 0:
        of = f" for {model.name}" if mixed else ""
        raise ViewselError(f"{op.dir}: no sampled pose{of} passes the pre-filter within the budget ({why}); raise "
                           "sample_poses.max_draws or sample_poses.alpha_threshold_deg")
    return robot, kept, n_kept, n_drawn, rejected, len(grid)


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Sample camera poses for the op; write ``poses.npz`` (the runner writes the manifest).

    A progress bar shows for long sampling on ``console`` (a rich Console; default: stderr); pass run-all's
    console so the bar nests in its display. A mixed fleet's models are sampled one after another, each until
    ``sample_poses.n_poses`` pass (a ground model over the floor, an aerial one over the site's grid), and
    poses.npz holds them all with their ``model``.
    """
    t0 = time.perf_counter()
    op = Op(op_dir)
    sc = cfg.sample_poses
    scene_path = op.scene_path
    scene = None
    floor_z = 0.0
    if scene_path.exists() or not sc.operable_area:
        scene = read_json(scene_path, "scene", required=("objects",), hint="run `viewsel extract-bim` first")
        floor_z = scene_from_json({**scene, "floor_polygons": []}, scene_path.parent).floor_height  # objects only
    area = floor_geometry(None if scene is None else scene.get("floor_polygons"), sc.operable_area, str(scene_path))
    grid = base_grid(area, sc.base_spacing)
    if len(grid) == 0:
        raise ViewselError(f"no base-grid point lies inside the floor area (sample_poses.base_spacing = "
                           f"{sc.base_spacing} m over bounds {tuple(round(v, 3) for v in area.bounds)}); lower "
                           "sample_poses.base_spacing or set sample_poses.operable_area")

    fleet = fleet_models(cfg)
    mixed = len(fleet) > 1
    runs = [_sample_model(op, cfg, m, grid, floor_z, console, mixed) for m in fleet]
    J = max(r[0].n_joints for r in runs)
    parts = {"cam2world": [], "base": [], "arm": [], "model": []}
    for m, (robot, kept, *_rest) in zip(fleet, runs):
        for cam, base, arm in kept:
            parts["cam2world"].append(cam)
            parts["base"].append(base)
            parts["arm"].append(np.pad(arm, ((0, 0), (0, J - arm.shape[1]))))
            parts["model"].append(np.full(len(cam), m.index, dtype=np.int64))
    n_drawn = sum(r[3] for r in runs)
    poses = Poses(cam2world=np.concatenate(parts["cam2world"]), base=np.concatenate(parts["base"]),
                  arm=np.concatenate(parts["arm"]), n_drawn=np.int64(n_drawn),
                  joint_names=np.array(runs[0][0].joint_names), floor_z=np.float64(floor_z))
    if mixed:
        poses.model = np.concatenate(parts["model"])
        poses.model_names = np.array([m.name for m in fleet])
        poses.joint_names = np.array([list(r[0].joint_names) + [""] * (J - r[0].n_joints) for r in runs])
    with StagedOutputs(op.dir) as st:
        poses.save(st / "poses.npz")
    wall = time.perf_counter() - t0
    inputs = [op.path("op.json"), op.path("trajectory.npz")] + list(dict.fromkeys(r[0].urdf_path for r in runs))
    if scene_path.exists():
        inputs.append(scene_path)
    if any(m.aerial for m in fleet):
        inputs.append(op.path("env_ogm.npz"))
    rejected = {k: sum(r[4][k] for r in runs) for k in runs[0][4]}
    extra = {"n_drawn": n_drawn, "rejected": rejected, "base_grid_points": int(len(grid))}
    if mixed:
        extra["models"] = {m.name: {"kept": r[2], "n_drawn": r[3], "rejected": r[4], "base_grid_points": r[5]}
                           for m, r in zip(fleet, runs)}
    notes = []
    for m, r in zip(fleet, runs):
        if r[2] < sc.n_poses:
            of = f" of {m.name}" if mixed else ""
            notes.append(f" (only {r[2]}{of} of sample_poses.n_poses = {sc.n_poses} passed within "
                         "sample_poses.max_draws; raise it for more)")
    n_kept = sum(r[2] for r in runs)
    per = "" if not mixed else " (" + ", ".join(f"{r[2]} {m.name}" for m, r in zip(fleet, runs)) + ")"
    message = (f"sample-poses {op.name}: {n_kept} poses{per} passed of {n_drawn} drawn from {len(grid)} base-grid "
               f"points{''.join(notes)}; wrote poses.npz ({wall:.2f} s)")
    return Outcome(message, inputs=inputs, outputs=[op.path("poses.npz")], extra=extra)
