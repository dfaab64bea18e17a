"""The construction robot's planner (paper §3.3): grasp and install poses, IK, RRT-Connect free motions and straight approaches, checked in the op's collision world; and the trajectory arrays it yields."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from viewsel.bim.scene import Scene, SceneObject
from viewsel.config.schema import RunConfig
from viewsel.geometry.transforms import invert_transform, make_transform, rot_z, transform_points
from viewsel.io.errors import ViewselError
from viewsel.planning import motion
from viewsel.planning.construction import AUTO, BasePose, grasp_poses
from viewsel.planning.site import Site
from viewsel.planning.world import Clearance, OpWorld, Pairs, build_world, shifted, tool_links
from viewsel.robots import load_construction_robot
from viewsel.robots.analytic_ik import SphericalWristIK
from viewsel.robots.kinematics import clearances


UP = np.array([0.0, 0.0, 1.0])


OVERLAP_PRECISION = 0.003
"""Overlaps up to this beyond ``plan.install_clearance`` are Bullet's contact precision on convex hulls (an
element standing on the floor reads as sunk by about 2 mm), not the model's, metres."""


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
            hint = "; the arm folds into itself or the element: " + self._too_close(material)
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

    def _too_close(self, material: SceneObject) -> str:
        """How far the material stands from the arm's first axis and which way is away, in numbers: the robot's
        grasps sit best near two thirds of its reach (the base search's preference)."""
        centre = np.asarray(material.mesh_world()[0], dtype=np.float64).mean(axis=0)
        d = centre[:2] - np.asarray(self.reach_origin[:2], dtype=np.float64)
        dist = float(np.linalg.norm(d))
        away = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
        want = 2.0 * float(self.reach) / 3.0
        more = max(want - dist, 0.1)
        return (f"it stands {dist:.2f} m from the arm's first axis in plan, too close for a reach of "
                f"{self.reach:.2f} m: move it (or the base, {self.base.key}) about {more:.2f} m farther, along "
                f"[{away[0]:+.2f}, {away[1]:+.2f}] (toward {want:.2f} m from the axis)")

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
            raise ViewselError(f"the robot's base ({c.link_a}) overlaps '{c.body_b}' by "
                               f"{-c.distance * 1000:.0f} mm at {self.base.key} {list(self.base.position)}; move "
                               "the base or the object")


def concat_segments(segments: list[Segment]) -> tuple[np.ndarray, list[dict]]:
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
    """trajectory.npz's arrays (docs/formats.md), in the order of ``records.arrays.Trajectory``; the held element is the last box during a place."""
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
