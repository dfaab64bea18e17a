"""Collision checks in a PyBullet world: what a robot may touch (contacts) or must keep clear of (distances), with an element attached to its tool or carried."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional, Sequence

import numpy as np

from viewsel.robots.kinematics import RobotModel
from viewsel.robots.pybullet_world import (CARRIED_LINK, Carried, Contact, GROUP_BASE, GROUP_HELD, GROUP_ROBOT,
                                           GROUP_STATIC, GROUP_TIER, PARKED, RobotHandle, World, pybullet_module)


_TOUCH = 1e-6
"""Query distance for "touching or overlapping": PyBullet returns no points at all for a distance of exactly 0."""


@dataclass
class Attached:
    """A body carried by a robot link: its pose is link2world @ object_in_link."""

    body: int
    link: str
    object_in_link: np.ndarray
    """(4, 4) the body's frame in the carrying link's frame."""
    ignore_links: frozenset[str] = field(default_factory=frozenset)
    """Robot links the body may touch (the ones holding it)."""


class Checker:
    """What both checkers share: the robot, the static bodies, the held body, names of allowed pairs."""

    def __init__(self, world: World, robot: RobotHandle, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]]):
        self.world = world
        self.robot = robot
        model = robot.model
        groups = model.rigid_groups()
        base_group = groups[model.root_link]
        self.base_links = [n for n in model.box_names if groups[n] == base_group]
        """Links that never move during an op (the root's rigid group)."""
        self.moving_links = [n for n in model.box_names if groups[n] != base_group]
        self.self_pairs = [tuple(p) for p in self_pairs]
        self.static: list[int] = []
        self._static_ids: set[int] = set()
        self.attached: Optional[Attached] = None
        for b in static_bodies:
            self.add_static(b)

    def add_static(self, body: int) -> None:
        """Check the robot (and a held body) against this static body too."""
        self.static.append(body)
        self._static_ids.add(body)

    def remove_static(self, body: int) -> None:
        self.static.remove(body)
        self._static_ids.discard(body)

    def attach(self, attached: Optional[Attached]) -> None:
        """Carry a body (or None to carry nothing)."""
        self.attached = attached

    def set_state(self, q: np.ndarray) -> None:
        """Move the robot (and the held body) to q (J,)."""
        self.robot.set_q(q)
        if self.attached is not None:
            T = self.robot.link_pose(self.attached.link) @ self.attached.object_in_link
            self.world.set_body_pose(self.attached.body, T)

    def is_free(self, q: np.ndarray, allowed: frozenset[tuple[str, str]] = frozenset()) -> bool:
        """True if nothing but the allowed pairs collides at q."""
        return not self.contacts(q, allowed, first_only=True)

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:  # pragma: no cover - abstract
        raise NotImplementedError


class ContactChecker(Checker):
    """The planner's checker: grown shapes, one Bullet contact pass per state (tens of microseconds).

    Robot against the world: the robot's boxes, grown by ``pad``, against the
    static bodies; a carried element is one more link of that robot (its
    convex hull grown alike), so it moves with the joints at no extra cost.
    "No contact" then means every moving point is at least ``pad`` from every
    static body (Bullet reports touching shapes as slightly penetrating, which
    errs on the safe side). Self-collision: each checked pair of links is grown
    by its own amount (``pair_inflation``, half the clearance it must keep), on
    extra copies of the robot, one per size tier, so that a wrist pair is not
    held to the clearance that the arm needs against its base. The base's own
    links, and the carried element against the arm, sit in the main copy,
    grown by ``pad``. Bullet's group masks keep the copies apart; pairs never
    checked are switched off in its collision filter.
    """

    def __init__(self, world: World, model: RobotModel, base2world: np.ndarray, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]], pad: float, pair_inflation: dict[tuple[str, str], float],
                 name: str = "robot", carried: Optional[Carried] = None, max_tiers: int = 3):
        p = pybullet_module()
        self._cid = world.client
        robot = world.add_robot(model, base2world, name, inflate=pad, carried=carried)
        super().__init__(world, robot, (), self_pairs)
        self.carried = carried
        base = set(self.base_links)
        idx = robot.link_index
        for link in model.box_names:
            group, mask = ((GROUP_BASE, GROUP_ROBOT | GROUP_HELD) if link in base
                           else (GROUP_ROBOT, GROUP_STATIC | GROUP_HELD | GROUP_BASE))
            p.setCollisionFilterGroupMask(robot.body, idx[link], group, mask, physicsClientId=self._cid)
        main_pairs = [pr for pr in self.self_pairs if pr[0] in base or pr[1] in base]
        arm_pairs = [pr for pr in self.self_pairs if pr[0] not in base and pr[1] not in base]
        extra: list[str] = []
        self._carried_index: Optional[int] = None
        if carried is not None:
            self._carried_index = idx[CARRIED_LINK]
            p.setCollisionFilterGroupMask(robot.body, idx[CARRIED_LINK], GROUP_ROBOT, GROUP_STATIC | GROUP_BASE | GROUP_ROBOT,
                                          physicsClientId=self._cid)
            main_pairs += [(CARRIED_LINK, n) for n in model.box_names if n not in carried.ignore_links]
            extra = [CARRIED_LINK]
            self._probe = world.add_object(f"{name}#probe:{carried.name}", carried.vertices, None, PARKED,
                                           movable=True, inflate=pad)
            self._exact = world.add_object(f"{name}#exact:{carried.name}", carried.vertices, None, PARKED,
                                           movable=True)
        self._switch_off_all_but(robot, main_pairs, extra)
        self._copies: list[RobotHandle] = []
        self.tier_sizes: list[float] = []
        """How much each self-collision copy of the robot is grown, metres."""
        for k, (size, pairs) in enumerate(_tiers(arm_pairs, pair_inflation, max_tiers)):
            copy = world.add_robot(model, base2world, f"{name}#self{k}", inflate=size)
            bit = GROUP_TIER << k
            for link in model.box_names:
                p.setCollisionFilterGroupMask(copy.body, idx[link], bit, bit, physicsClientId=self._cid)
            self._switch_off_all_but(copy, pairs, [])
            self._copies.append(copy)
            self.tier_sizes.append(size)
        self._bodies = [robot.body] + [c.body for c in self._copies]
        self._handles = {h.body: h for h in [robot] + self._copies}
        self._allowed_cache: dict[frozenset, set[tuple[int, int, int]]] = {}
        for b in static_bodies:
            self.add_static(b)

    def _switch_off_all_but(self, handle: RobotHandle, keep_pairs, extra_links: Sequence[str]) -> None:
        p = pybullet_module()
        idx = handle.link_index
        keep = {frozenset((idx[a], idx[b])) for a, b in keep_pairs}
        links = sorted(idx[n] for n in list(handle.model.box_names) + list(extra_links))
        for i, a in enumerate(links):
            for b in links[i + 1:]:
                if frozenset((a, b)) not in keep:
                    p.setCollisionFilterPair(handle.body, handle.body, a, b, 0, physicsClientId=self._cid)

    def attach(self, attached: Optional[Attached]) -> None:
        raise TypeError("ContactChecker carries its element as a link of its robot: pass carried= when making it")

    def _allowed_ids(self, allowed: frozenset[tuple[str, str]]) -> set[tuple[int, int, int]]:
        """(moving body, its link, static body) for every allowed pair of names."""
        if allowed not in self._allowed_cache:
            out = set()
            w, r = self.world, self.robot
            for a, b in allowed:
                if b not in w._by_name:
                    continue
                if self.carried is not None and a == self.carried.name:
                    out.add((r.body, self._carried_index, w.body(b)))
                elif a in r.link_index:
                    out.add((r.body, r.link_index[a], w.body(b)))
            self._allowed_cache[allowed] = out
        return self._allowed_cache[allowed]

    def _probe_contacts(self, object2world: np.ndarray) -> list[tuple[str, float, np.ndarray]]:
        """(static body's name, signed distance, contact normal on that body (3,)) of every contact point the
        carried element (as grown) makes when put at object2world, in Bullet's order."""
        p = pybullet_module()
        self.world.set_body_pose(self._probe, object2world)
        p.performCollisionDetection(physicsClientId=self._cid)
        out = [(self.world.body_name(cp[2]), float(cp[8]), np.asarray(cp[7], dtype=np.float64))
               for cp in p.getContactPoints(bodyA=self._probe, physicsClientId=self._cid)
               if cp[8] < 0.0 and cp[2] in self._static_ids]
        self.world.set_body_pose(self._probe, PARKED)
        return out

    def held_contacts(self, object2world: np.ndarray) -> list[str]:
        """Names of the static bodies the carried element (as grown) touches when put at object2world, sorted."""
        return sorted({name for name, _, _ in self._probe_contacts(object2world)})

    def held_touching(self, object2world: np.ndarray) -> dict[str, tuple[float, np.ndarray, float]]:
        """The static bodies the carried element (as grown) touches when put at object2world: name -> (its deepest
        signed distance to that body as grown, metres, negative inside; the unit direction (3,) world that moves
        the element out of it, the contacts' normals weighted by their depth; how deep the element itself, not
        grown, overlaps the body, metres, 0 where it only comes near)."""
        p = pybullet_module()
        out: dict[str, list] = {}
        for name, d, normal in self._probe_contacts(object2world):
            deep, push = out.setdefault(name, [0.0, np.zeros(3)])
            out[name] = [min(deep, d), push - d * normal]
        self.world.set_body_pose(self._exact, object2world)
        res = {}
        for name, (deep, push) in sorted(out.items()):
            norm = float(np.linalg.norm(push))
            pts = p.getClosestPoints(self._exact, self.world.body(name), 0.0, physicsClientId=self._cid)
            overlap = max([0.0] + [-float(pt[8]) for pt in pts])
            res[name] = (deep, push / norm if norm > 1e-12 else np.zeros(3), overlap)
        self.world.set_body_pose(self._exact, PARKED)
        return res

    def set_state(self, q: np.ndarray) -> None:
        p = pybullet_module()
        values = [[v] for v in self.robot.state_values(q)]
        joints = self.robot.state_indices
        for body in self._bodies:
            p.resetJointStatesMultiDof(body, joints, values, physicsClientId=self._cid)

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:
        p = pybullet_module()
        self.set_state(q)
        p.performCollisionDetection(physicsClientId=self._cid)
        skip = self._allowed_ids(allowed) if allowed else ()
        static = self._static_ids
        out = []
        for cp in p.getContactPoints(physicsClientId=self._cid):
            if cp[8] >= 0.0:
                continue
            if skip:
                if cp[2] in static and (cp[1], cp[3], cp[2]) in skip:
                    continue
                if cp[1] in static and (cp[2], cp[4], cp[1]) in skip:
                    continue
            out.append(self._describe((cp[1], cp[3], cp[2], cp[4]), cp[8]))
            if first_only:
                break
        return out

    def _describe(self, key: tuple[int, int, int, int], d: float) -> Contact:
        w, r = self.world, self.robot

        def name(body, link):
            h = self._handles.get(body)
            if h is None:
                return w.body_name(body), ""
            if self.carried is not None and body == r.body and link == self._carried_index:
                return self.carried.name, ""
            return r.name, h.link_name.get(link, str(link))

        return Contact(*name(key[0], key[1]), *name(key[2], key[3]), d)


def _tiers(pairs: Sequence[tuple[str, str]], inflation: dict[tuple[str, str], float],
           max_tiers: int) -> list[tuple[float, list[tuple[str, str]]]]:
    """Group pairs into at most max_tiers sizes, each sqrt(2) below the last from the largest.

    A pair goes to the smallest size that covers its own growth.
    """
    if not pairs:
        return []
    top = max(inflation[pr] for pr in pairs)
    sizes = [top / 2 ** (k / 2) for k in range(max_tiers)][::-1]
    groups: dict[float, list] = {}
    for pr in pairs:
        size = next((s for s in sizes if s >= inflation[pr] - 1e-15), top)
        groups.setdefault(size, []).append(pr)
    return sorted(groups.items())


class DistanceChecker(Checker):
    """The exact checker: true shapes, a pair collides when closer than ``margin`` (getClosestPoints).

    About ten times slower than ContactChecker; it verifies trajectories and
    names the bodies when a state is in collision.
    """

    def __init__(self, world: World, robot: RobotHandle, static_bodies: Iterable[int],
                 self_pairs: Sequence[tuple[str, str]], margin: float):
        super().__init__(world, robot, static_bodies, self_pairs)
        self.margin = float(margin)
        idx = robot.link_index
        self._pairs_idx = [(idx[a], idx[b]) for a, b in self.self_pairs]
        self._moving_idx = {idx[n] for n in self.moving_links}

    def contacts(self, q, allowed=frozenset(), first_only=False) -> list[Contact]:
        m = self.margin
        self.set_state(q)
        w, r = self.world, self.robot
        out: list[Contact] = []

        def add(c: Contact) -> bool:
            out.append(c)
            return first_only

        for body in self.static:
            bname = w.body_name(body)
            for la, _, d in w.closest_points(r.body, body, m):
                lname = r.link_name.get(la, "")
                if la in self._moving_idx and (lname, bname) not in allowed:
                    if add(Contact(r.name, lname, bname, "", d)):
                        return out
        for la, lb in self._pairs_idx:
            pts = w.closest_points(r.body, r.body, m, la, lb)
            if pts and add(Contact(r.name, r.link_name[la], r.name, r.link_name[lb], min(d for *_, d in pts))):
                return out
        a = self.attached
        if a is not None:
            aname = w.body_name(a.body)
            for body in self.static:
                bname = w.body_name(body)
                pts = w.closest_points(a.body, body, m)
                if pts and (aname, bname) not in allowed:
                    if add(Contact(aname, "", bname, "", min(d for *_, d in pts))):
                        return out
            for _, lb, d in w.closest_points(a.body, r.body, m):
                lname = r.link_name.get(lb, "")
                if lname not in a.ignore_links and add(Contact(aname, "", r.name, lname, d)):
                    return out
        return out

    def base_overlaps(self, depth: float) -> list[Contact]:
        """Links of the robot's fixed base that penetrate a static body by more than ``depth`` metres."""
        w, r = self.world, self.robot
        base = {r.link_index[n] for n in self.base_links}
        out = []
        for body in self.static:
            for la, _, d in w.closest_points(r.body, body, _TOUCH):
                if la in base and d < -depth:
                    out.append(Contact(r.name, r.link_name[la], w.body_name(body), "", d))
        return out
