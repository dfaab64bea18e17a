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

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.planning import motion
from viewsel.io.staged import StagedOutputs
from viewsel.config.seeds import rng_for
from viewsel.run.provenance import Outcome
from viewsel.bim.scene import GRID_FILE, SCENE_FILE, Scene, SceneObject, load_scene
from viewsel.config.schema import RunConfig
from viewsel.planning.construction import AUTO, BasePose, base_of, grasp_poses
from viewsel.io.errors import ViewselError
from viewsel.geometry.transforms import invert_transform, make_transform, rot_z, transform_points
from viewsel.geometry.ogm import Grid, save_grid
from viewsel.records.docs import OpInfo
from viewsel.records.arrays import Trajectory
from viewsel.geometry.sampling import sample_uniform
from viewsel.planning.site import Site

STAGE = "plan"
UP = np.array([0.0, 0.0, 1.0])
OVERLAP_PRECISION = 0.003
"""Overlaps up to this beyond ``plan.install_clearance`` are Bullet's contact precision on convex hulls (an
element standing on the floor reads as sunk by about 2 mm), not the model's, metres."""

Pairs = frozenset
"""Allowed contacts: (robot link or held element, static body) name pairs."""


# --------------------------------------------------------------------------- worlds


@dataclass
class Clearance:
    """How the planner's shapes are grown for one kind of op (``robots.kinematics.clearances``)."""

    pad: float
    """Growth of robot and held element against the static world, metres."""
    pairs: dict
    """{(link a, link b): growth of each} for the self-collision pairs."""
    radii: np.ndarray
    """(J,) sweep radii that space the motion checks."""


@dataclass
class OpWorld:
    """A PyBullet world for one op: the robot at its base, the static site, the held element if any."""

    world: object
    checker: object
    radii: np.ndarray
    """(J,) sweep radii of the robot (with what it carries)."""

    def close(self) -> None:
        self.world.close()


def build_world(model, base2world: np.ndarray, scene: Scene, site: Site, held: Optional[SceneObject] = None,
                object_in_tool: Optional[np.ndarray] = None, tool_frame: str = "gripper_tcp",
                clearance: Optional[Clearance] = None, margin: float = 0.0) -> OpWorld:
    """The collision world of an op.

    clearance given: the planner's ContactChecker (shapes grown as it says);
    None: the exact DistanceChecker at ``margin``. A held material is left out
    of the static site and carried at ``tool_frame`` with its pose
    ``object_in_tool`` (4, 4).
    """
    from viewsel.robots.pybullet_world import Attached, Carried, ContactChecker, DistanceChecker, World

    world = World()
    try:
        static = [world.add_object(name, V, F, T) for name, V, F, T in
                  site.static_objects(scene, without=held.name if held is not None else None)]
        pairs = model.self_collision_pairs()
        ignore = frozenset(tool_links(model, tool_frame))
        if clearance is None:
            robot = world.add_robot(model, base2world)
            checker = DistanceChecker(world, robot, static, pairs, margin=margin)
            radii = model.sweep_radii()
            if held is not None:
                V, F = held.mesh_local()
                body = world.add_object(held.name, V, F, held.object2world, movable=True)
                checker.attach(Attached(body, tool_frame, np.asarray(object_in_tool, dtype=np.float64), ignore))
        else:
            carried = None
            if held is not None:
                carried = Carried(held.name, tool_frame, held.mesh_local()[0],
                                  np.asarray(object_in_tool, dtype=np.float64), ignore)
            checker = ContactChecker(world, model, base2world, static, pairs, clearance.pad, clearance.pairs,
                                     carried=carried)
            radii = clearance.radii
        return OpWorld(world, checker, radii)
    except BaseException:
        world.close()
        raise


def tool_links(model, tool_frame: str) -> list[str]:
    """The links with collision boxes that are rigidly fixed to the tool frame (the gripper and the flange)."""
    groups = model.rigid_groups()
    return [n for n in model.box_names if groups[n] == groups[tool_frame]]


# --------------------------------------------------------------------------- poses


def shifted(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """T moved by a world offset (3,)."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] += offset
    return out


def op_name(index: int, kind: str, target: str) -> str:
    """``NN_kind_target`` with the target's name made safe for a folder."""
    return f"{index:02d}_{kind}_{re.sub(r'[^A-Za-z0-9_.-]+', '-', target)}"


# --------------------------------------------------------------------------- the planner


@dataclass
class Segment:
    kind: str
    """``retreat``, ``free`` or ``approach``."""
    q: np.ndarray
    """(n, J) its states, the first one shared with the segment before."""
    allowed: Pairs


@dataclass
class Contacts:
    """The poses and configurations that join a pick and its place."""

    q_grasp: np.ndarray
    approach_pick: np.ndarray
    """(n, J) pre-grasp -> grasp."""
    retreat_place: np.ndarray
    """(n, J) grasp -> backed off with the element."""
    q_install: np.ndarray
    approach_place: np.ndarray
    """(n, J) pre-place -> install."""
    T_grasp: np.ndarray
    T_install: np.ndarray
    T_pre_place: np.ndarray
    object_in_tool: np.ndarray
    allowed_pick: Pairs
    allowed_leave: Pairs
    allowed_install: Pairs
    carry: Clearance
    """How shapes are grown while the element is carried."""


@dataclass
class _GraspOption:
    """The tool poses (4, 4) around one grasp, and the contacts the element may make along its straight lines."""

    T_grasp: np.ndarray
    T_pre_grasp: np.ndarray
    T_leave: np.ndarray
    """backed off from the grasp with the element"""
    T_install: np.ndarray
    T_pre_place: np.ndarray
    object_in_tool: np.ndarray
    allowed_leave: Pairs
    allowed_install: Pairs


class Planner:
    """Plans the ops of one run (see the module docstring)."""

    def __init__(self, cfg: RunConfig, scene: Scene, base: Optional["BasePose"] = None):
        from viewsel.robots import load_construction_robot
        from viewsel.robots.kinematics import clearances

        self.cfg, self.scene = cfg, scene
        pc, rc = cfg.plan, cfg.robots.construction
        self.pc = pc
        self.model = load_construction_robot(cfg)
        self.tool = rc.tool_frame
        J = self.model.n_joints
        if len(rc.home_q_deg) != J:
            raise ViewselError(f"robots.construction.home_q_deg has {len(rc.home_q_deg)} values, but the robot "
                               f"{self.model.name} has {J} joints ({', '.join(self.model.joint_names)}); give one each")
        self.home = np.radians(np.asarray(rc.home_q_deg, dtype=np.float64))
        if not self.model.within_limits(self.home):
            bad = [n for n, v, lo, hi in zip(self.model.joint_names, self.home, self.model.lower, self.model.upper)
                   if not lo - 1e-9 <= v <= hi + 1e-9]
            raise ViewselError(f"robots.construction.home_q_deg: joint(s) {', '.join(bad)} outside their limits; "
                               "give a start configuration within the URDF's limits")
        if base is None:
            base = BasePose((0.0, 0.0, 0.0), 0.0, AUTO) if rc.base_position == "auto" else \
                BasePose(tuple(rc.base_position), rc.base_yaw_deg, "robots.construction.base_position")
        self.base = base
        self.base2world = make_transform(rot_z(np.radians(self.base.yaw_deg)), np.asarray(self.base.position, float))
        self.tool_links = tool_links(self.model, self.tool)
        self.clear_pick = Clearance(*clearances(self.model, pc.collision_margin, pc.collision_check_sweep))
        self._clearances = clearances
        first, self.reach = self.model.reach(self.tool)
        self.reach_origin = self.model.frame_pose(self.model.joint_origin_link(first), self.home,
                                                  self.base2world)[0][:3, 3]
        self.reach_joint = first
        self.reach_origin_local = self.model.frame_pose(self.model.joint_origin_link(first), self.home)[0][:3, 3]
        """A1's origin in the base's footprint frame (metres), which the reach is measured from."""
        self.ori_tol = np.radians(pc.ik_orientation_tolerance_deg)
        from viewsel.robots.analytic_ik import SphericalWristIK

        self.analytic = SphericalWristIK.for_model(self.model, self.tool)
        """The closed-form IK where the arm has a spherical wrist (every branch, under a millisecond), else None:
        the numeric solver's seeds then."""

    # ------------------------------------------------------------------ IK

    def _fk(self, q: np.ndarray) -> np.ndarray:
        return self.model.frame_pose(self.tool, q, self.base2world)[0]

    def _ik_line(self, robot):
        pc = self.pc

        def ik(T, seed):
            q, pe, oe = robot.solve_ik(self.tool, T, seed, pc.ik_iterations, pc.ik_position_tolerance, self.ori_tol)
            ok = pe <= pc.ik_position_tolerance and oe <= self.ori_tol and self.model.within_limits(q)
            return q if ok else None

        return ik

    def ik_solutions(self, robot, T: np.ndarray, reference: np.ndarray, rng: np.random.Generator) -> tuple[list, tuple]:
        """Distinct IK solutions within the limits for tool pose T, the fastest to reach from ``reference`` first.

        An arm with a spherical wrist (the KR60-3) gets every branch in closed form (``robots.analytic_ik``). Other
        arms, and a pose the closed form finds out of reach (for the closest miss in the message), get the numeric
        solver's seeds: the reference, home, then ``plan.ik_seeds`` - 2 uniform draws.
        returns : (solutions [(J,)], (best position error, best orientation error) over all seeds)
        """
        pc, m = self.pc, self.model
        if self.analytic is not None:
            sols = self.analytic.solve(T, self.base2world)
            if sols:
                return self._distinct(sols, reference), (0.0, 0.0)
        seeds = [reference, self.home] + list(rng.uniform(m.lower, m.upper, (max(pc.ik_seeds - 2, 0), m.n_joints)))
        seeds = seeds[: max(pc.ik_seeds, 1)]
        sols: list[np.ndarray] = []
        best = (np.inf, np.inf)

        def solve(seed):
            nonlocal best
            q, pe, oe = robot.solve_ik(self.tool, T, seed, pc.ik_iterations, pc.ik_position_tolerance, self.ori_tol)
            if pe + oe < sum(best):
                best = (pe, oe)
            ok = pe <= pc.ik_position_tolerance and oe <= self.ori_tol and m.within_limits(q)
            if ok:
                sols.append(q)
            return ok

        for s in seeds:
            solve(s)
        # One more seed per arm posture found: its first half of joints with the reference's second half
        # (a 6-axis arm's wrist), so the wrist need not flip between a pick and its place.
        half = m.n_joints // 2
        postures = {tuple(np.round(q[:half], 3)): q for q in sols}
        for q in postures.values():
            solve(np.concatenate([q[:half], reference[half:]]))
        return self._distinct(sols, reference), best

    def _distinct(self, sols: list, reference: np.ndarray) -> list:
        """IK solutions nearest the reference first; configurations a whole turn apart are one pose of the robot:
        the one nearest the reference is kept."""
        m = self.model
        sols = sorted(sols, key=lambda q: self.travel(reference, q))
        rev = np.array([t != "prismatic" for t in m.joint_types])

        def apart(a, b):
            d = a - b
            return float(np.max(np.abs(np.where(rev, np.remainder(d + np.pi, 2 * np.pi) - np.pi, d))))

        distinct: list[np.ndarray] = []
        for q in sols:
            if not any(apart(q, o) < 1e-3 for o in distinct):
                distinct.append(q)
        return distinct

    def travel(self, a: np.ndarray, b: np.ndarray) -> float:
        """How far apart two configurations are: the norm of the joint changes, each in seconds at full speed."""
        return float(np.linalg.norm((np.asarray(b) - np.asarray(a)) / self.model.max_velocity))

    def _line(self, ow: OpWorld, q_from: np.ndarray, T_from: np.ndarray, T_to: np.ndarray,
              allowed: Pairs) -> tuple[Optional[np.ndarray], str]:
        """A checked straight tool line from q_from (at T_from) to T_to; (states, '') or (None, why not)."""
        pc = self.pc
        states = motion.straight_line(self._ik_line(ow.checker.robot), self._fk, T_from, T_to, q_from,
                                      pc.max_joint_step, 2 * pc.ik_position_tolerance)
        if states is None:
            return None, "not possible: the tool cannot follow its straight line (IK lost it)"
        k = motion.check_path(lambda q: ow.checker.is_free(q, allowed), states, ow.radii, pc.collision_check_sweep)
        if k is not None:
            hit = ow.checker.contacts(states[min(k + 1, len(states) - 1)], allowed)
            return None, "blocked: " + (hit[0].describe() if hit else "a collision between checked states")
        return states, ""

    def _describe_free(self, ow: OpWorld, q: np.ndarray, allowed: Pairs = frozenset()) -> str:
        hits = ow.checker.contacts(q, allowed)
        return hits[0].describe() if hits else ""

    # ------------------------------------------------------------------ contact poses

    def _check_reach(self, name: str, what: str, T: np.ndarray) -> None:
        d = float(np.linalg.norm(T[:3, 3] - self.reach_origin))
        if d > self.reach:
            raise ViewselError(f"op {name}: {what} is out of reach: the tool must get to {d:.2f} m from the "
                               f"arm's {self.reach_joint} axis, the robot reaches {self.reach:.2f} m; move it or "
                               "robots.construction.base_position")

    def _check_sides(self, name: str, target: SceneObject, material: SceneObject, T_grasp: np.ndarray) -> None:
        """Before any IK: the gripper comes to the material along its picking direction and to the target against
        its normal, so the arm's A1 axis must stand on those sides of both (in plan)."""
        a = self.reach_origin[:2]
        d = np.asarray(material.pick_direction, dtype=np.float64)[:2]
        n = np.asarray(target.normal, dtype=np.float64)[:2]
        p_g = T_grasp[:3, 3][:2]
        p_i = (target.object2world @ invert_transform(material.object2world) @ T_grasp)[:3, 3][:2]
        if np.linalg.norm(d) > 0.5 and (a - p_g) @ -d < -0.1:
            raise ViewselError(f"op {name}: the gripper would have to come to material '{material.name}' from its far "
                               "side (its picking direction points towards the robot); turn the material (its "
                               "rotation, or site.materials.from_targets.yaw_deg by 180) or flip its pick_direction")
        if np.linalg.norm(n) > 0.5 and (a - p_i) @ n < -0.1:
            raise ViewselError(f"op {name}: the gripper would have to come from the far side of target "
                               f"'{target.name}' (its normal points away from the robot at {self.base.key}); flip its "
                               "normal (site.targets[].normal) or the material's rotation, or move the base to the "
                               "other side")

    def contacts(self, name: str, target: SceneObject, material: SceneObject, site: Site, q_now: np.ndarray,
                 rng: np.random.Generator) -> Contacts:
        """Choose grasp and install configurations that work together: reachable, collision-free, with clear approaches."""
        options = grasp_poses(material)
        self._check_sides(name, target, material, options[0])
        self._check_reach(name, f"the grasp of material '{material.name}'", options[0])
        self._check_reach(name, f"target '{target.name}'",
                          target.object2world @ invert_transform(material.object2world) @ options[0])
        carry = self._carry_clearance(material, options[0])
        pick = build_world(self.model, self.base2world, self.scene, site, clearance=self.clear_pick)
        place = None
        failures: list[tuple[int, str]] = []  # (how far the attempt got, why it stopped)
        try:
            allowed_pick = frozenset((link, material.name) for link in self.tool_links)
            for T_grasp in options:
                object_in_tool = invert_transform(T_grasp) @ material.object2world
                if place is not None:
                    place.close()
                place = build_world(self.model, self.base2world, self.scene, site, held=material,
                                    object_in_tool=object_in_tool, tool_frame=self.tool, clearance=carry)
                g = self._grasp_option(name, place, target, material, T_grasp, object_in_tool, carry.pad)
                found = self._contacts_with(pick, place, g, allowed_pick, carry, q_now, rng, failures)
                if found is not None:
                    return found
        finally:
            pick.close()
            if place is not None:
                place.close()
        raise self._contacts_error(name, target, material, carry, failures)

    def _carry_clearance(self, material: SceneObject, T_grasp: np.ndarray) -> Clearance:
        """How shapes are grown while the material is carried as the tool pose T_grasp (4, 4) holds it."""
        pc = self.pc
        object_in_tool = invert_transform(T_grasp) @ material.object2world
        V, _ = material.mesh_local()
        radius = float(np.max(np.linalg.norm(transform_points(object_in_tool, V), axis=1)))
        return Clearance(*self._clearances(self.model, pc.collision_margin, pc.collision_check_sweep, self.tool,
                                           radius))

    def _grasp_option(self, name: str, place: OpWorld, target: SceneObject, material: SceneObject,
                      T_grasp: np.ndarray, object_in_tool: np.ndarray, pad: float) -> _GraspOption:
        """The poses around grasp T_grasp and the contacts the element may make where it is lifted and set down.

        At its installed pose the element may touch its neighbours (as grown by ``pad``, the carry clearance)
        and overlap them by up to ``plan.install_clearance``; the pre-place pose is backed off along the normal,
        moved sideways off the neighbours it would still touch there and, if it still touches something, lifted.
        """
        pc = self.pc
        d = np.asarray(material.pick_direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        n = np.asarray(target.normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        pick_back = pc.approach_distance if pc.pick_approach_distance is None else pc.pick_approach_distance
        place_back = pc.approach_distance if pc.place_approach_distance is None else pc.place_approach_distance
        T_install = target.object2world @ invert_transform(material.object2world) @ T_grasp
        held = place.checker
        allowed_leave = frozenset((material.name, b) for b in held.held_contacts(material.object2world))
        touching = held.held_touching(target.object2world)
        for body, (_, _, overlap) in touching.items():
            if overlap > pc.install_clearance + OVERLAP_PRECISION:
                raise ViewselError(
                    f"op {name}: target '{target.name}' at its installed pose overlaps '{body}' by "
                    f"{overlap * 1000:.0f} mm, more than plan.install_clearance = {pc.install_clearance * 1000:.0f} mm:"
                    f" the model has them intersect; leave '{body}' out until the target is in (site.exclude) or "
                    "raise plan.install_clearance")
        allowed_install = frozenset((material.name, b) for b in touching)
        # an element still touching something once backed off straight would scrape along it: lift it clear too
        back_grasp = -pick_back * d
        if held.held_contacts(shifted(material.object2world, back_grasp)):
            back_grasp = back_grasp + pc.approach_lift * UP
        back_place = place_back * n
        still = held.held_touching(shifted(target.object2world, back_place))
        # walls meeting at a corner: come in from beside the neighbour, off it sideways (what the element stands
        # on pushes up: the lift below deals with that)
        side = np.zeros(3)
        for deep, u, _ in still.values():
            u = u - (u @ n) * n - (u @ UP) * UP
            if np.linalg.norm(u) > 0.5:
                side = side + (-deep + 1e-3) * u / np.linalg.norm(u)
        back_place = back_place + side
        if held.held_contacts(shifted(target.object2world, back_place)):
            back_place = back_place + pc.approach_lift * UP
        return _GraspOption(T_grasp, shifted(T_grasp, -pick_back * d), shifted(T_grasp, back_grasp),
                            T_install, shifted(T_install, back_place), object_in_tool, allowed_leave,
                            allowed_install)

    def _contacts_with(self, pick: OpWorld, place: OpWorld, g: _GraspOption, allowed_pick: Pairs, carry: Clearance,
                       q_now: np.ndarray, rng: np.random.Generator,
                       failures: list[tuple[int, str]]) -> Optional[Contacts]:
        """The first grasp and install configurations of grasp option g that work together, else None (with why
        each attempt stopped added to failures)."""
        pc = self.pc
        grasps, best = self.ik_solutions(pick.checker.robot, g.T_grasp, q_now, rng)
        if not grasps:
            failures.append((0, f"no IK solution for the grasp within the joint limits ({pc.ik_seeds} "
                                f"seeds; closest {best[0] * 1000:.0f} mm / {np.degrees(best[1]):.1f} deg)"))
        installs: Optional[list] = None
        install_lines: dict[int, tuple] = {}
        for q_g in grasps:
            back, leave, rank, msg = self._grasp_lines(pick, place, q_g, g, allowed_pick)
            if back is None:
                failures.append((rank, msg))
                continue
            if installs is None:
                installs, best = self.ik_solutions(place.checker.robot, g.T_install, q_g, rng)
                if not installs:
                    failures.append((6, f"no IK solution for the install pose within the joint limits "
                                        f"({pc.ik_seeds} seeds; closest {best[0] * 1000:.0f} mm / "
                                        f"{np.degrees(best[1]):.1f} deg)"))
            for k in sorted(range(len(installs)), key=lambda k: self.travel(q_g, installs[k])):
                if k not in install_lines:
                    install_lines[k] = self._install_line(place, installs[k], g.T_install, g.T_pre_place,
                                                          g.allowed_install)
                back_i, rank, msg = install_lines[k]
                if back_i is None:
                    failures.append((rank, msg))
                    continue
                return Contacts(q_g, back[::-1], leave, installs[k], back_i[::-1], g.T_grasp, g.T_install,
                                g.T_pre_place, g.object_in_tool, allowed_pick, g.allowed_leave, g.allowed_install,
                                carry)
        return None

    def _grasp_lines(self, pick: OpWorld, place: OpWorld, q_g: np.ndarray, g: _GraspOption,
                     allowed: Pairs) -> tuple[Optional[np.ndarray], Optional[np.ndarray], int, str]:
        """The checked lines grasp -> pre-grasp (empty-handed) and grasp -> backed off (with the element) from q_g:
        (states, states, rank, '') or (None, None, how far it got, why)."""
        if not pick.checker.is_free(q_g, allowed):
            return None, None, 1, f"the gripper at the grasp collides: {self._describe_free(pick, q_g, allowed)}"
        back, msg = self._line(pick, q_g, g.T_grasp, g.T_pre_grasp, allowed)
        if back is None:
            return None, None, 2, f"the approach to the grasp is {msg}"
        if not pick.checker.is_free(back[-1]):
            return None, None, 3, f"the pre-grasp pose collides: {self._describe_free(pick, back[-1])}"
        leave, msg = self._line(place, q_g, g.T_grasp, g.T_leave, g.allowed_leave)
        if leave is None:
            return None, None, 4, f"lifting the element off its support is {msg}"
        if not place.checker.is_free(leave[-1]):
            return None, None, 5, f"backed off with the element, it collides: {self._describe_free(place, leave[-1])}"
        return back, leave, 10, ""

    def _contacts_error(self, name: str, target: SceneObject, material: SceneObject, carry: Clearance,
                        failures: list[tuple[int, str]]) -> ViewselError:
        """Why no grasp worked: the attempt that got farthest, with a hint where the arm folds into itself."""
        reason = max(failures, key=lambda f: f[0])[1] if failures else "no grasp pose"
        # the robot's body is named "robot" in these worlds (build_world)
        folded = "robot/" in reason and ("and robot/" in reason or f" and {material.name} " in reason
                                         or f"{material.name} and robot/" in reason)
        if folded:
            hint = ("; the arm folds into itself or the element: it stands too close to the robot, move it (or the "
                    f"base, {self.base.key}) farther away")
        elif "IK" in reason:
            hint = (f"; the robot cannot reach it from {self.base.key}: move the base or the material (its position; "
                    "site.materials.from_targets)")
        elif "pre-place" in reason or "approach to the target" in reason:
            hint = ("; give the element room to come in: plan.place_approach_distance, plan.install_clearance, or "
                    "leave out what is built after it (site.exclude)")
        else:
            hint = f"; move the base ({self.base.key}) or the material, or lower plan.collision_margin"
        return ViewselError(f"op {name}: cannot pick material '{material.name}' and install it at target "
                            f"'{target.name}': {reason} (clearance {carry.pad * 100:.1f} cm){hint}")

    def _install_line(self, ow: OpWorld, q_i: np.ndarray, T_install: np.ndarray, T_pre_place: np.ndarray,
                      allowed: Pairs) -> tuple[Optional[np.ndarray], int, str]:
        """The checked line install -> pre-place from q_i: (states, rank, '') or (None, how far it got, why)."""
        if not ow.checker.is_free(q_i, allowed):
            return None, 7, f"the install pose collides: {self._describe_free(ow, q_i, allowed)}"
        back, msg = self._line(ow, q_i, T_install, T_pre_place, allowed)
        if back is None:
            return None, 8, f"the approach to the target is {msg}"
        if not ow.checker.is_free(back[-1]):
            return None, 9, f"the pre-place pose collides: {self._describe_free(ow, back[-1])}"
        return back, 10, ""

    # ------------------------------------------------------------------ one op

    def free_motion(self, name: str, ow: OpWorld, q_from: np.ndarray, q_to: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, int]:
        """RRT-Connect from q_from to q_to (both free), simplified and interpolated; ((K, J), checks)."""
        pc = self.pc
        if np.max(np.abs(q_to - q_from)) < 1e-9:
            return np.array([q_from, q_to]), 0
        # the straight joint-space line, where it is free, is what the search and its simplification would end at
        n = len(motion.motion_states(q_from, q_to, ow.radii, pc.collision_check_sweep))
        if motion.motion_is_free(ow.checker.is_free, q_from, q_to, ow.radii, pc.collision_check_sweep):
            return motion.interpolate(np.array([q_from, q_to]), pc.max_joint_step), n
        try:
            res = motion.rrt_connect(ow.checker.is_free, q_from, q_to, self.model.lower, self.model.upper,
                                     ow.radii, pc.collision_check_sweep, pc.time_limit_s,
                                     int(rng.integers(1, 2**31 - 1)))
        except motion.PlanningFailed:
            raise ViewselError(f"op {name}: RRT-Connect found no collision-free path within plan.time_limit_s = "
                               f"{pc.time_limit_s:g} s; raise the limit or clear the way") from None
        return motion.interpolate(res.path, pc.max_joint_step), n + res.checks

    def start_check(self, name: str, ow: OpWorld, q: np.ndarray, allowed: Pairs) -> None:
        if not ow.checker.is_free(q, allowed):
            raise ViewselError(f"op {name}: the start configuration is in collision: "
                               f"{self._describe_free(ow, q, allowed)} (closer than the planner's clearance); "
                               "check robots.construction.home_q_deg and base_position")

    def base_check(self, site: Site) -> None:
        """The tracked base must not stand inside anything (it does not move, so it is checked once)."""
        ow = build_world(self.model, self.base2world, self.scene, site, margin=self.pc.collision_margin)
        try:
            deep = ow.checker.base_overlaps(self.pc.collision_margin)
        finally:
            ow.close()
        if deep:
            c = deep[0]
            raise ViewselError(f"plan: the robot's base ({c.link_a}) overlaps '{c.body_b}' by "
                               f"{-c.distance * 1000:.0f} mm at {self.base.key} {list(self.base.position)}; move "
                               "the base or the object")


def _concat(segments: list[Segment]) -> tuple[np.ndarray, list[dict]]:
    """(K, J) states and op.json's segment records (inclusive state ranges, allowed pairs)."""
    qs, recs = [], []
    k = 0
    for i, s in enumerate(segments):
        part = s.q if i == 0 else s.q[1:]
        start = k if i == 0 else k - 1
        qs.append(part)
        k += len(part)
        recs.append({"kind": s.kind, "start": int(start), "end": int(k - 1),
                     "allowed_contacts": [list(p) for p in sorted(s.allowed)]})
    return np.concatenate(qs), recs


def trajectory_arrays(model, base2world: np.ndarray, tool: str, q: np.ndarray, material: SceneObject,
                      held: bool, object_in_tool: Optional[np.ndarray], points: np.ndarray) -> dict:
    """trajectory.npz's arrays (docs/formats.md), in the order of ``records.Trajectory``; the held element is the last box during a place."""
    t = motion.time_stamps(q, model.max_velocity)
    names, center, rotation, extent = model.collision_boxes(q, base2world)
    names = list(names)
    K = len(q)
    if held:
        object2world = model.frame_pose(tool, q, base2world) @ object_in_tool
        V, _ = material.mesh_local()
        lo, hi = V.min(axis=0), V.max(axis=0)
        c_local = (lo + hi) / 2
        R = object2world[:, :3, :3]
        center = np.concatenate([center, (np.einsum("kij,j->ki", R, c_local) + object2world[:, :3, 3])[:, None]], 1)
        rotation = np.concatenate([rotation, R[:, None]], axis=1)
        extent = np.concatenate([extent, (hi - lo)[None]], axis=0)
        names.append(material.name)
        object_index = len(names) - 1
    else:
        # a pick holds nothing: object2world is the material's stored pose at every state
        object2world = np.broadcast_to(material.object2world, (K, 4, 4)).copy()
        object_index = -1
        points = np.zeros((0, 3))
    return {"joint_names": np.array(model.joint_names), "q": q, "t": t, "base2world": base2world,
            "box_names": np.array(names), "box_center": center, "box_rotation": rotation, "box_extent": extent,
            "object_index": np.int64(object_index), "object2world": object2world,
            "object_points_local": np.asarray(points, dtype=np.float64).reshape(-1, 3)}


def nearest_material(target: SceneObject, remaining: list[SceneObject]) -> Optional[SceneObject]:
    """The stored material of the target's type closest to it (ties by name), or None."""
    same = [m for m in remaining if m.type == target.type]
    if not same:
        return None
    return min(same, key=lambda m: (round(float(np.linalg.norm(m.object2world[:3, 3] - target.object2world[:3, 3])), 9),
                                    m.name))


class _OpProgress:
    """One rich progress line per op: name, IK time, planning time, states."""

    def __init__(self, console):
        from rich.console import Console
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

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
    q, segs = _concat(segments)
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
    q, segs = _concat(segments)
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
    from viewsel.planning.base_search import first_bases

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
    import fnmatch

    names = [t.name for t in targets]
    for i, st in enumerate(cfg.robots.construction.stations):
        for pat in st.targets:
            if not fnmatch.filter(names, pat):
                raise ViewselError(f"robots.construction.stations[{i}].targets: '{pat}' names no target of the "
                                   f"scene (its targets: {', '.join(names[:8])}{', ...' if len(names) > 8 else ''})")


def run(run_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Plan every op of the run: ``ops/NN_kind_target/{op.json, trajectory.npz, env_ogm.npz}`` and ops/plan.manifest.json."""
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    scene = load_scene(run_dir)
    targets = scene.targets
    if not targets:
        raise ViewselError(f"{run_dir / 'bim' / SCENE_FILE}: no targets, nothing to plan; add objects to the "
                           "BIM's Targets layer")
    bim_grid = scene.env_grid()
    _check_stations(cfg, targets)
    planners: dict[BasePose, Planner] = {}
    ops_dir = run_dir / "ops"
    site = Site.initial(scene)

    def planner_at(base: Optional[BasePose]) -> Planner:
        key = base if base is not None else BasePose((0.0, 0.0, 0.0), 0.0, AUTO)
        if key not in planners:
            planners[key] = Planner(cfg, scene, key)
        return planners[key]

    planner = planner_at(base_of(cfg, targets[0].name))
    q_now = planner.home.copy()
    last: Optional[tuple[SceneObject, Contacts]] = None
    stats: list[dict] = []
    checked: set[BasePose] = set()
    # every op is staged until the last is planned: an op that fails leaves the ops of the run before as they were;
    # the op folders of an earlier, longer plan go in the same step
    with StagedOutputs(ops_dir, replaces=["[0-9][0-9]*"]) as staged, _OpProgress(console) as prog:
        writer = _OpWriter(planner, scene, bim_grid, cfg, ops_dir, staged)
        for i, target in enumerate(targets):
            fixed = base_of(cfg, target.name)
            if fixed is not None:
                xy = np.asarray(fixed.position[:2], dtype=np.float64)
                if np.any(xy < bim_grid.origin[:2]) or np.any(xy > bim_grid.upper[:2]):
                    raise ViewselError(f"op {op_name(2 * i + 1, 'pick', target.name)}: the base at {fixed.key} "
                                       f"{list(fixed.position)} lies outside M(E) ({np.round(bim_grid.origin[:2], 2).tolist()}"
                                       f" .. {np.round(bim_grid.upper[:2], 2).tolist()}), which covers the model and "
                                       "extract_bim.reach_radius around it; raise that or move the base")
                tries = [fixed]
            else:
                tries = _searched_bases(planner_at(None), cfg, scene, site, bim_grid, target, i,
                                        planner.base if planner.base.key == AUTO else None, prog)
            failures: list[str] = []
            for base in tries:
                nxt = planner_at(base)
                if base not in checked:
                    try:
                        nxt.base_check(site)
                    except ViewselError as e:
                        if fixed is not None:
                            raise
                        failures.append(str(e))
                        continue
                    checked.add(base)
                if base != planner.base:  # the base drives to another place with its arm at home
                    q_now, last = nxt.home.copy(), None
                planner = writer.planner = nxt
                try:
                    site_after, q_after, c, target_stats = _plan_target(planner, writer, prog, cfg.seed, i, target,
                                                                        site, q_now, last)
                except ViewselError as e:
                    if fixed is not None:
                        raise
                    failures.append(f"from ({base.position[0]:.2f}, {base.position[1]:.2f}) heading "
                                    f"{base.yaw_deg:.0f} deg: {e}")
                    continue
                break
            else:
                why = f"; the best tried: {failures[0]}" if failures else ""
                raise ViewselError(f"op {op_name(2 * i + 1, 'pick', target.name)}: {AUTO} found no base pose for "
                                   f"target '{target.name}' that plans ({len(tries)} tried){why}; place the base "
                                   "(robots.construction.stations or base_position) or raise "
                                   "robots.construction.auto_base_tries")
            site, q_now = site_after, q_after
            stats += target_stats
            last = (target, c)

    wall = time.perf_counter() - t0
    bim = run_dir / "bim"
    meshes = sorted({bim / o.mesh for o in scene.objects})
    ks = ", ".join(str(s["K"]) for s in stats)
    return Outcome(f"plan: {len(stats)} ops for {len(targets)} target(s) -> {ops_dir} (K = {ks}; {wall:.1f} s)",
                   inputs=[bim / SCENE_FILE, bim / GRID_FILE, *meshes, planner.model.urdf_path],
                   outputs=writer.written, extra={"ops": stats})
