"""`plan` (paper §3.3): grasp and install poses, IK, RRT-Connect, straight approaches; one folder per op.

For every target in installation order the construction robot picks a
material of the target's type (the nearest one left) and places it:

- pick: [retreat from the last install, back along that target's normal] +
  free motion to the pre-grasp pose + straight approach along the picking
  direction to the grasp;
- place: straight retreat from the grasp, carrying the element back against
  the picking direction + free motion to the pre-place pose + straight
  approach against the target's normal to the install pose.

The free motions are RRT-Connect paths (OMPL) with PyBullet as the validity
checker, simplified and interpolated to ``plan.max_joint_step``; nothing may
touch in them. In a straight segment only the intended contacts are allowed:
the gripper with the material it grasps, the held element with what it rests
on or stands against (the rack it leaves, the floor and neighbouring frames at
its target), the gripper with the frame it has just let go of. op.json lists
each segment's state range and allowed pairs.

Grasp (element-frame convention of the design): the tool's +z is the picking
direction, its contact point the material's centre less ``offset`` along it,
its x the material's height axis or its length axis (the four quarter turns
of the flat gripper about the picking direction; the first that works).
The element keeps its pose in the gripper, so the install pose of the tool is
target2world @ inv(material2world) @ grasp2world.

trajectory.npz (docs/formats.md): for a place the held element is the last box and
object2world follows the tool; for a pick nothing is held (object_index -1,
object_points_local (0, 3)) and object2world is the material's stored pose at
every state. op.json adds ``robot`` (URDF, tool frame) and ``segments``.

Collision clearance: the planner checks motions at states so close that no
point of the robot or the held element moves more than
``plan.collision_check_sweep`` between two, with their shapes grown by half of
that on top of ``plan.collision_margin`` (``robots.kinematics.clearances``), so
the whole motion keeps the margin, not only the checked states.
"""

from __future__ import annotations

import fnmatch
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from viewsel.bim.scene import GRID_FILE, SCENE_FILE, Scene, SceneObject, load_scene
from viewsel.config.schema import RunConfig
from viewsel.config.seeds import rng_for
from viewsel.geometry.ogm import Grid, save_grid
from viewsel.geometry.sampling import sample_uniform
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.planning.base_search import first_bases
from viewsel.planning.construction import AUTO, BasePose, base_of
from viewsel.planning.planner import Contacts, Planner, Segment, concat_segments, nearest_material, trajectory_arrays
from viewsel.planning.site import Site
from viewsel.planning.world import build_world
from viewsel.records.arrays import Trajectory
from viewsel.records.docs import OpInfo
from viewsel.run.provenance import Outcome


STAGE = "plan"


def op_name(index: int, kind: str, target: str) -> str:
    """``NN_kind_target`` with the target's name made safe for a folder."""
    return f"{index:02d}_{kind}_{re.sub(r'[^A-Za-z0-9_.-]+', '-', target)}"


class _OpProgress:
    """One rich progress line per op: name, IK time, planning time, states."""

    def __init__(self, console):
        self.progress = Progress(SpinnerColumn(finished_text="[green]✓"), TextColumn("{task.description}"),
                                 TimeElapsedColumn(), console=console or Console(stderr=True), transient=False)
        self.tasks: dict[str, int] = {}

    def __enter__(self):
        self.progress.start()
        return self

    def __exit__(self, *exc):
        self.progress.stop()

    def update(self, name: str, text: str, done: bool = False) -> None:
        if name not in self.tasks:
            self.tasks[name] = self.progress.add_task(name, total=1)
        self.progress.update(self.tasks[name], description=f"plan {name}: {text}", completed=1 if done else 0)


@dataclass
class _Planned:
    """One planned op, ready to write."""

    q: np.ndarray
    """(K, J) joint states (radians, metres for prismatic joints)."""
    segments: list[dict]
    """op.json's segment records."""
    checks: int
    """Collision checks of the free motion."""
    ik_s: float
    plan_s: float

    def stats(self, name: str, clearance: float) -> dict:
        """The op's record in plan.manifest.json (clearance in metres)."""
        return {"op": name, "K": int(len(self.q)), "ik_s": round(self.ik_s, 3), "plan_s": round(self.plan_s, 3),
                "checks": int(self.checks), "clearance": round(clearance, 4)}


class _OpWriter:
    """Writes the op folders of a run (op.json, trajectory.npz, the op's M(E)) into one staging folder of ops/
    (``staged``), so every op lands together or none does, and keeps the list of files they will be."""

    def __init__(self, planner: Planner, scene: Scene, bim_grid: Grid, cfg: RunConfig, ops_dir: Path,
                 staged: StagedOutputs):
        self.planner, self.scene, self.bim_grid, self.ops_dir = planner, scene, bim_grid, ops_dir
        self.staged = staged
        self.spacing = cfg.extract_bim.sample_spacing
        self.camera = {"fov_h": cfg.camera.fov_h, "fov_v": cfg.camera.fov_v, "near": cfg.camera.near,
                       "far": cfg.camera.far}
        self.written: list[Path] = []

    def write(self, name: str, kind: str, target: SceneObject, material: SceneObject, planned: _Planned, site: Site,
              object_in_tool: Optional[np.ndarray] = None, points: Optional[np.ndarray] = None) -> None:
        """Write op ``name``; site is the site the op starts from, points (P, 3) the target points of a place."""
        planner, q = self.planner, planned.q
        model = planner.model
        grid = site.grid(self.scene, self.bim_grid, self.spacing)
        arrays = trajectory_arrays(model, planner.base2world, planner.tool, q, material, kind == "place",
                                   object_in_tool, points)
        op = {"kind": kind, "target": target.name, "material": material.name, "order": int(target.order),
              "K": int(len(q)), "L": int(len(arrays["box_names"])), "camera": self.camera,
              "files": {"trajectory": "trajectory.npz", "env_ogm": GRID_FILE},
              "robot": {"urdf": model.urdf_path.name, "tool_frame": planner.tool},
              "base": {"position": [float(v) for v in planner.base.position], "yaw_deg": float(planner.base.yaw_deg),
                       "from": planner.base.key},
              "segments": planned.segments}
        st = self.staged
        OpInfo(op, st / f"{name}/op.json").save(st / f"{name}/op.json")
        Trajectory(**arrays).save(st / f"{name}/trajectory.npz")
        save_grid(st / f"{name}/{GRID_FILE}", grid)
        self.written.extend(self.ops_dir / name / f for f in ("op.json", "trajectory.npz", GRID_FILE))


def _plan_pick(planner: Planner, name: str, target: SceneObject, material: SceneObject, site: Site,
               q_now: np.ndarray, last: Optional[tuple[SceneObject, Contacts]], rng: np.random.Generator,
               prog: _OpProgress) -> tuple[_Planned, Contacts]:
    """The pick: back off the last install (if any), free motion to the pre-grasp, approach to the grasp; with
    the contacts its place goes on from."""
    prog.update(name, "IK ...")
    t_ik = time.perf_counter()
    pick = build_world(planner.model, planner.base2world, planner.scene, site, clearance=planner.clear_pick)
    try:
        segments: list[Segment] = []
        q_free = q_now
        if last is not None:
            prev_target, prev = last
            # the gripper has just let go of the previous element: it may touch it while it backs off
            allowed = frozenset((link, prev_target.name) for link in planner.tool_links)
            planner.start_check(name, pick, q_now, allowed)
            back, msg = planner._line(pick, q_now, prev.T_install, prev.T_pre_place, allowed)
            if back is None:
                raise ViewselError(f"op {name}: backing off target '{prev_target.name}' is {msg}; shorten "
                                   "plan.place_approach_distance or clear the way")
            segments.append(Segment("retreat", back, allowed))
            q_free = back[-1]
        else:
            planner.start_check(name, pick, q_now, frozenset())
        c = planner.contacts(name, target, material, site, q_free, rng)
        ik_s = time.perf_counter() - t_ik
        prog.update(name, f"IK {ik_s:.2f} s, planning ...")
        t_plan = time.perf_counter()
        free, checks = planner.free_motion(name, pick, q_free, c.approach_pick[0], rng)
        segments += [Segment("free", free, frozenset()), Segment("approach", c.approach_pick, c.allowed_pick)]
    finally:
        pick.close()
    q, segs = concat_segments(segments)
    return _Planned(q, segs, checks, ik_s, time.perf_counter() - t_plan), c


def _plan_place(planner: Planner, name: str, material: SceneObject, site: Site, c: Contacts,
                rng: np.random.Generator, prog: _OpProgress) -> _Planned:
    """The place: lift the element off its rack, free motion to the pre-place, approach to the install pose."""
    prog.update(name, "planning ...")
    t_plan = time.perf_counter()
    place = build_world(planner.model, planner.base2world, planner.scene, site, held=material,
                        object_in_tool=c.object_in_tool, tool_frame=planner.tool, clearance=c.carry)
    try:
        free, checks = planner.free_motion(name, place, c.retreat_place[-1], c.approach_place[0], rng)
    finally:
        place.close()
    segments = [Segment("retreat", c.retreat_place, c.allowed_leave), Segment("free", free, frozenset()),
                Segment("approach", c.approach_place, c.allowed_install)]
    q, segs = concat_segments(segments)
    return _Planned(q, segs, checks, 0.0, time.perf_counter() - t_plan)


def _material_for(name: str, target: SceneObject, site: Site) -> SceneObject:
    """The stored material op ``name`` picks for target: the nearest of its type (``nearest_material``)."""
    material = nearest_material(target, site.remaining)
    if material is None:
        raise ViewselError(f"op {name}: no material of type '{target.type}' left for target "
                           f"'{target.name}'; add one to the BIM's Materials layer")
    return material


def _plan_target(planner: Planner, writer: _OpWriter, prog: _OpProgress, seed: int, i: int, target: SceneObject,
                 site: Site, q_now: np.ndarray,
                 last: Optional[tuple[SceneObject, Contacts]]) -> tuple[Site, np.ndarray, Contacts, list[dict]]:
    """Plan and write target i's pick and place from the site before them and the robot's state q_now (J,);
    returns (the site after them, the robot's state (J,) at the install, their contacts, their records for
    plan.manifest.json)."""
    pick_name = op_name(2 * i + 1, "pick", target.name)
    place_name = op_name(2 * i + 2, "place", target.name)
    material = _material_for(pick_name, target, site)
    rng_pick = rng_for(seed, STAGE, pick_name)
    rng_place = rng_for(seed, STAGE, place_name)

    pick, c = _plan_pick(planner, pick_name, target, material, site, q_now, last, rng_pick, prog)
    writer.write(pick_name, "pick", target, material, pick, site)
    prog.update(pick_name, f"IK {pick.ik_s:.2f} s, planning {pick.plan_s:.2f} s, {len(pick.q)} states", done=True)
    site = site.after("pick", target, material)

    place = _plan_place(planner, place_name, material, site, c, rng_place, prog)
    points = sample_uniform(*material.mesh_local(), planner.pc.object_points, rng_place)
    writer.write(place_name, "place", target, material, place, site, c.object_in_tool, points)
    prog.update(place_name, f"planning {place.plan_s:.2f} s, {len(place.q)} states", done=True)
    stats = [pick.stats(pick_name, planner.clear_pick.pad), place.stats(place_name, c.carry.pad)]
    return site.after("place", target, material), place.q[-1], c, stats


def _searched_bases(planner: Planner, cfg: RunConfig, scene: Scene, site: Site, bim_grid: Grid,
                    target: SceneObject, i: int, previous: Optional[BasePose], prog) -> list[BasePose]:
    """``robots.construction.auto_base_tries`` base poses for target i, best first (``base_search``)."""
    rc = cfg.robots.construction
    name = op_name(2 * i + 1, "pick", target.name)
    material = _material_for(name, target, site)
    prog.update(name, "searching a base pose")
    grid = site.grid(scene, bim_grid, cfg.extract_bim.sample_spacing)
    found = first_bases(planner, scene, site, target, material, previous, rc.auto_base_spacing, grid,
                        rc.auto_base_tries)
    if not found:
        raise ViewselError(f"op {name}: {AUTO} found no base pose on the floor from which the robot, clear of the "
                           f"site, reaches both the grasp of '{material.name}' and target '{target.name}'; move the "
                           "material nearer the target (site.materials) or place the base by hand "
                           "(robots.construction.base_position)")
    return [BasePose(pos, yaw, AUTO) for pos, yaw in found]


def _check_stations(cfg: RunConfig, targets: list[SceneObject]) -> None:
    """Every station names at least one target of the scene (a typo would silently plan from the default base)."""
    names = [t.name for t in targets]
    for i, st in enumerate(cfg.robots.construction.stations):
        for pat in st.targets:
            if not fnmatch.filter(names, pat):
                raise ViewselError(f"robots.construction.stations[{i}].targets: '{pat}' names no target of the "
                                   f"scene (its targets: {', '.join(names[:8])}{', ...' if len(names) > 8 else ''})")


def _check_fixed_base(fixed: BasePose, bim_grid: Grid, i: int, target: SceneObject) -> None:
    """A base the config places must stand inside M(E) (the model plus ``extract_bim.reach_radius``)."""
    xy = np.asarray(fixed.position[:2], dtype=np.float64)
    if np.any(xy < bim_grid.origin[:2]) or np.any(xy > bim_grid.upper[:2]):
        raise ViewselError(f"op {op_name(2 * i + 1, 'pick', target.name)}: the base at {fixed.key} "
                           f"{list(fixed.position)} lies outside M(E) ({np.round(bim_grid.origin[:2], 2).tolist()}"
                           f" .. {np.round(bim_grid.upper[:2], 2).tolist()}), which covers the model and "
                           "extract_bim.reach_radius around it; raise that or move the base")


@dataclass
class _Where:
    """Where the planning of the run stands between targets: the planner of the current base (one per base,
    made once), the robot's joints, the last install (the next pick starts by retreating from it) and the site."""

    cfg: RunConfig
    scene: Scene
    site: Site
    planners: dict = field(default_factory=dict)
    checked: set = field(default_factory=set)
    planner: Optional[Planner] = None
    q_now: Optional[np.ndarray] = None
    last: Optional[tuple[SceneObject, Contacts]] = None

    def planner_at(self, base: Optional[BasePose]) -> Planner:
        key = base if base is not None else BasePose((0.0, 0.0, 0.0), 0.0, AUTO)
        if key not in self.planners:
            self.planners[key] = Planner(self.cfg, self.scene, key)
        return self.planners[key]


def _plan_from_a_base(where: _Where, writer: _OpWriter, prog: _OpProgress, i: int, target: SceneObject,
                      tries: list[BasePose], fixed: Optional[BasePose]) -> list[dict]:
    """Plan target ``i`` from the first base of ``tries`` that passes the base check and plans (a fixed base:
    the only one, its errors raised as they are); ``where`` moves on to after its place. Returns its ops' stats."""
    failures: list[str] = []
    for base in tries:
        nxt = where.planner_at(base)
        if base not in where.checked:
            try:
                nxt.base_check(where.site)
            except ViewselError as e:
                if fixed is not None:
                    raise
                failures.append(str(e))
                continue
            where.checked.add(base)
        if base != where.planner.base:  # the base drives to another place with its arm at home
            where.q_now, where.last = nxt.home.copy(), None
        where.planner = writer.planner = nxt
        try:
            site_after, q_after, c, stats = _plan_target(where.planner, writer, prog, where.cfg.seed, i, target,
                                                         where.site, where.q_now, where.last)
        except ViewselError as e:
            if fixed is not None:
                raise
            failures.append(f"from ({base.position[0]:.2f}, {base.position[1]:.2f}) heading "
                            f"{base.yaw_deg:.0f} deg: {e}")
            continue
        where.site, where.q_now, where.last = site_after, q_after, (target, c)
        return stats
    why = f"; the best tried: {failures[0]}" if failures else ""
    ops = f"{op_name(2 * i + 1, 'pick', target.name)}, {op_name(2 * i + 2, 'place', target.name)}"
    raise ViewselError(f"target '{target.name}' (ops {ops}): {AUTO} found no base pose from which both its "
                       f"ops plan ({len(tries)} tried){why}; place the base "
                       "(robots.construction.stations or base_position) or raise "
                       "robots.construction.auto_base_tries")


def run(run_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Plan every op of the run: ``ops/NN_kind_target/{op.json, trajectory.npz, env_ogm.npz}``."""
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    scene = load_scene(run_dir)
    targets = scene.targets
    if not targets:
        raise ViewselError(f"{run_dir / 'bim' / SCENE_FILE}: no targets, nothing to plan; add objects to the "
                           "BIM's Targets layer")
    bim_grid = scene.env_grid()
    _check_stations(cfg, targets)
    ops_dir = run_dir / "ops"
    where = _Where(cfg, scene, Site.initial(scene))
    where.planner = where.planner_at(base_of(cfg, targets[0].name))
    where.q_now = where.planner.home.copy()
    stats: list[dict] = []
    # every op is staged until the last is planned: an op that fails leaves the ops of the run before as they were;
    # the op folders of an earlier, longer plan go in the same step
    with StagedOutputs(ops_dir, replaces=["[0-9][0-9]*"]) as staged, _OpProgress(console) as prog:
        writer = _OpWriter(where.planner, scene, bim_grid, cfg, ops_dir, staged)
        for i, target in enumerate(targets):
            fixed = base_of(cfg, target.name)
            if fixed is not None:
                _check_fixed_base(fixed, bim_grid, i, target)
                tries = [fixed]
            else:
                tries = _searched_bases(where.planner_at(None), cfg, scene, where.site, bim_grid, target, i,
                                        where.planner.base if where.planner.base.key == AUTO else None, prog)
            stats += _plan_from_a_base(where, writer, prog, i, target, tries, fixed)

    wall = time.perf_counter() - t0
    bim = run_dir / "bim"
    meshes = sorted({bim / o.mesh for o in scene.objects})
    ks = ", ".join(str(s["K"]) for s in stats)
    return Outcome(f"plan: {len(stats)} ops for {len(targets)} target(s) -> {ops_dir} (K = {ks}; {wall:.1f} s)",
                   inputs=[bim / SCENE_FILE, bim / GRID_FILE, *meshes, where.planner.model.urdf_path],
                   outputs=writer.written, extra={"ops": stats})
