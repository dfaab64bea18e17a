"""Re-selecting an op's viewpoints when intrusions enter: the paper's §4.3-4.4 again, for the states that remain.

``Reselector(op_dir, cfg)`` opens an op once (its candidates, trajectory, coverage
masks and the mask cache of ``adapt.cache``); ``decide(intrusions, state, fleet)``
answers one event. For the states s..K-1 that remain:

1. Coverage (Eq. 2-3): each candidate's in-view masks of G(s) (candidates.npz),
   less the envelope points an active intrusion hides from it (``masks.hidden_groups``:
   Eq. 6's rule with the intrusion as the only occluder; the BIM never hides
   coverage, as in the paper).
2. Filter (Eq. 11, 12): a candidate stays when its single-view coverage of those
   states is at least ``filter.c_single`` (for a place, of the element's box corners
   at least ``filter.c_single_target``), and the supervising robot standing at it
   meets no intrusion while it is there (``Intrusion.collides``: its bounding cylinder,
   a drone's body sphere taken as a cylinder of its radius).
3. The front (§4.4.1): the op's objectives over those states (Eq. 9's distance,
   the extra objectives of ``optimize.objectives``), exact or NSGA-II as ``optimize``
   says (``solvers.solve_configured``); below the threshold the best combination
   found stands in, and the answer says so.
4. The ranking (§4.4.2): AvgVis (Eq. 4) over those states from the cached Vis masks
   less what the intrusions hide (``masks.hidden_by``), the supervising robots at the
   other viewpoints hiding points too where ``visibility.occluding_robots`` says.
5. The assignment (§3.5.2): the Hungarian method on path lengths from where the
   robots stand now, over the op's 2D grid with the intrusions' footprints at
   state s blocked; the next-ranked solution where one cannot be reached.

The robots move only when the new choice beats the viewpoints they hold by more
than ``adapt.min_gain`` (AvgVis over the remaining states; a pick: C(V)), or when
an intrusion stands where one of them does. Every answer is a plain dict (the
``adapt/NNN.json`` of docs/formats.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from viewsel.adapt import kernels
from viewsel.adapt.cache import load_or_build
from viewsel.adapt.intrusions import Intrusion
from viewsel.adapt.masks import group_balls, hidden_by, hidden_groups, point_groups, robots_collide
from viewsel.config.schema import RunConfig
from viewsel.config.seeds import rng_for, selection_seed
from viewsel.io.errors import ViewselError
from viewsel.navigation.fleet import RobotState, TravelFields, models
from viewsel.navigation import sightlines
from viewsel.navigation.grid2d import assign
from viewsel.navigation.ways import Ways
from viewsel.records.arrays import camera_entries
from viewsel.records.op import Op
from viewsel.selection.bits import pack_masks
from viewsel.selection.coverage import object_distance_variance
from viewsel.selection.problem import (ViewSelectionProblem, avg_visibility_objective, bounded_travel_objective,
                                       distance_variance_objective)
from viewsel.selection.ranking import rank_solutions
from viewsel.selection.solvers import count_combinations, solve_configured
from viewsel.visibility.model import combination_visibility, combination_visibility_with_robots, op_robot_boxes


@dataclass
class Fleet:
    """Where the supervising robots stand and which candidate each holds (None: none)."""

    robots: list[RobotState]
    holding: list[Optional[int]]

    @property
    def cameras(self) -> list[int]:
        return sorted(h for h in self.holding if h is not None)


def fleet_after_allocate(op: Op, cfg: RunConfig) -> Fleet:
    """The fleet as the op's assignment.json leaves it: each robot at its goal, holding its viewpoint's candidate."""
    sup = cfg.robots.supervising
    index = {m: i for i, m in enumerate(sup.model_names)}
    a = op.assignment
    by_id = {e["robot"]: e for e in a.assignments}
    ids = [r.id for r in sup.fleet]
    if sorted(by_id) != sorted(ids):
        raise ViewselError(f"{op.path('assignment.json')}: robots {sorted(by_id)} differ from "
                           f"robots.supervising.fleet {ids}; re-run allocate with this config")
    robots, holding = [], []
    for r in sup.fleet:
        e = by_id[r.id]
        gx, gy, gyaw = e["goal"]
        z = e.get("altitude")
        robots.append(RobotState(r.id, float(gx), float(gy), float(gyaw), index[sup.model_of(r)],
                                 None if z is None else float(z)))
        holding.append(None if e["camera"] is None else int(a["viewpoints"][e["camera"]]["candidate"]))
    return Fleet(robots, holding)


@dataclass
class _Front:
    """A re-selection's Pareto front over the remaining states, each solution in candidates.npz's indices."""

    method: str
    solutions: list[list[int]]
    coverage: np.ndarray
    distance: np.ndarray
    threshold_met: bool
    n_kept: int
    extras: dict = field(default_factory=dict)
    cov: Optional[np.ndarray] = None
    """(M, S, L, 8) bool: every candidate's in-view masks of the remaining states, less what intrusions hide"""
    kept: Optional[np.ndarray] = None
    """the candidates that passed the filter (indices into candidates.npz), ascending"""


class Reselector:
    """One op, opened once, answering intrusion events (see the module docstring)."""

    def __init__(self, op_dir: Path | str, cfg: RunConfig, on_state: Optional[Callable[[int], None]] = None):
        self.op = op = Op(op_dir)
        self.cfg = cfg
        tr, cand, poses = op.trajectory, op.candidates, op.poses
        cand.check_poses(poses)
        self.tr, self.cand, self.poses = tr, cand, poses
        self.K, self.L, self.M = tr.K, tr.L, cand.M
        self.t = np.asarray(tr.t, dtype=np.float64)
        self.is_place = bool(tr.holds_element and cand.has_target)
        self.object_index = int(tr.object_index)
        self.floor_z = float(poses.floor_z)
        self.eps = float(cfg.visibility.epsilon)
        self.centres = np.asarray(cand.cam2world[:, :3, 3], dtype=np.float64)
        self.envelope = tr.envelope.reshape(self.K, self.L, 8, 3)
        self.coverage = np.unpackbits(cand.coverage_mask, axis=1, count=8 * self.K * self.L).astype(bool).reshape(
            self.M, self.K, self.L, 8)
        self.cache = load_or_build(op, cfg, on_state)
        self.visible = self.cache.visible
        self.points = np.stack([tr.object_points(k) for k in range(self.K)]) if self.is_place else \
            np.zeros((self.K, 0, 3))
        self.envelope_balls = group_balls(self.envelope)
        groups = point_groups(self.points[0]) if self.is_place else np.zeros((0, 0), dtype=np.int64)
        grouped = self.points[:, groups] if self.is_place else None
        self.grouped = (groups, grouped, group_balls(grouped)) if self.is_place else None
        self.model_of = np.zeros(self.M, dtype=np.int64) if cand.model is None else np.asarray(cand.model, np.int64)
        self.models = models(cfg)
        self._boxes: dict[int, tuple] = {}
        self._ways: Optional[Ways] = None
        self._plain: dict[tuple, tuple] = {}
        self._travel_grids: dict = {}
        self.last_front: Optional[_Front] = None
        """the front of the last decision (the tests compare its filter with a full run's)"""
        # optimize's own draw: NSGA-II from the start on the same site gives optimize's front
        self.seed = int(rng_for(selection_seed(cfg), "optimize", op.name).integers(0, 2**31 - 1))
        self._warm()

    def _warm(self) -> None:
        """Load the compiled kernels and build the ways now, so the first event is answered as fast as the rest."""
        kernels.warm()
        sightlines.warm()
        self._ways = Ways(self.op, self.cfg, [])

    # ------------------------------------------------------------------ the pieces

    def collides(self, intrusions: Sequence[Intrusion], states: np.ndarray) -> np.ndarray:
        """(M,) bool: the robot standing at candidate m meets an intrusion at one of ``states``."""
        pi = self.cand.pose_index
        return robots_collide(intrusions, self.poses.base[pi], self.poses.arm[pi], self.model_of, self.models,
                              self.floor_z, states, self.t)

    def visibility(self, intrusions: Sequence[Intrusion], cams: np.ndarray, states: np.ndarray) -> np.ndarray:
        """(C, S, P) bool: the cached Vis of candidates ``cams`` at ``states``, less what the intrusions hide."""
        cams = np.asarray(cams, dtype=np.int64)
        vis = self.visible[cams][:, states]
        if not intrusions or not self.is_place:
            return vis
        return vis & ~hidden_by(intrusions, self.cand.cam2world[cams], self.points, self.t, self.eps, self.floor_z,
                                states, visible=vis, grouped=self.grouped)

    def robot_boxes(self, cams: Sequence[int]) -> list:
        """The supervising robot's collision boxes at each of candidates ``cams`` (computed once per candidate)."""
        need = [int(c) for c in cams if int(c) not in self._boxes]
        if need:
            boxes, _ = op_robot_boxes(self.op, self.cfg, np.array(need, dtype=np.int64))
            self._boxes.update(zip(need, boxes))
        return [self._boxes[int(c)] for c in cams]

    def combination_vis(self, vis: np.ndarray, cams: np.ndarray, rows: np.ndarray, states: np.ndarray) -> np.ndarray:
        """(S', K') Vis (Eq. 7) of combinations ``rows`` (indices into ``cams``, -1 padding) from their masks
        ``vis`` (C, K', P), the other supervising robots hiding points where the config says."""
        vc = self.cfg.visibility
        if vc.model == "mesh" and vc.occluding_robots:
            return combination_visibility_with_robots(vis, rows, self.cand.cam2world[cams], self.tr.object2world[states],
                                                      self.tr.object_points_local, self.eps, self.robot_boxes(cams))
        return combination_visibility(vis, rows)

    def front(self, intrusions: Sequence[Intrusion], states: np.ndarray,
              robots: Optional[list[RobotState]] = None) -> _Front:
        """Steps 1-3 of the module docstring: the kept candidates' front over ``states``; with the `travel`
        objective, each robot's way from where it stands (``robots``) to each candidate."""
        cfg, fc, oc = self.cfg, self.cfg.filter, self.cfg.optimize
        S = len(states)
        cov = self.coverage[:, states]
        if intrusions:
            cov = cov & ~hidden_groups(intrusions, self.centres, self.envelope, self.t, states, self.eps,
                                       self.floor_z, want=cov.any(axis=3), balls=self.envelope_balls)
        flat = cov.reshape(self.M, -1)
        ok = flat.mean(axis=1) >= fc.c_single                                             # Eq. 11
        if self.is_place:
            ok &= cov[:, :, self.object_index].reshape(self.M, -1).mean(axis=1) >= fc.c_single_target  # Eq. 12
        ok &= ~self.collides(intrusions, states)
        keep = np.flatnonzero(ok)
        if not len(keep):
            return _Front("none", [], np.zeros(0), np.zeros(0), False, 0, cov=cov, kept=keep)
        centroids = self.tr.object_centroids[states]
        if self.is_place:
            distance = np.linalg.norm(self.centres[keep, None] - centroids[None], axis=2).mean(axis=1)   # Eq. 9
        else:
            distance = np.linalg.norm(self.centres[keep] - self.envelope[states].reshape(-1, 3).mean(axis=0), axis=1)
        extras = []
        wanted = [o for o in oc.objectives[2:] if self.is_place or o == "travel"]
        for name in wanted:
            if name == "travel":  # the ways from where the robots stand now, over the op's grids (optimize's)
                pi = self.cand.pose_index[keep]
                fields = TravelFields(self.op, cfg, robots, self._travel_grids)
                self._travel_grids = fields.grids
                cost = fields.cost(self.poses.base[pi], self.poses.arm[pi], self.model_of[keep])
                extras.append(("travel", bounded_travel_objective(
                    cost, np.array([r.model for r in robots], dtype=np.int64), self.model_of[keep])[0]))
            if name == "visibility":
                extras.append(("-avg_visibility", avg_visibility_objective(self.visibility(intrusions, keep, states))))
            elif name == "distance_variance":
                extras.append(("distance_variance",
                               distance_variance_objective(object_distance_variance(self.centres[keep], centroids))))
        sup = cfg.robots.supervising
        groups = {} if self.cand.model is None else {"groups": self.model_of[keep], "group_sizes": sup.group_sizes}
        problem = ViewSelectionProblem(pack_masks(flat[keep]), 8 * S * self.L, distance, sup.n_robots,
                                       extra_objectives=extras, **groups)
        n_comb = count_combinations(len(keep), sup.n_robots, **groups)
        method, runs = solve_configured(problem, oc, n_comb, self.seed, str(self.op.dir))
        res = runs[method]
        met = bool(res.combos)
        combos, F = (res.combos, res.F) if met else ([np.sort(res.best_combo)], res.best_F[None])
        sols = [sorted(int(keep[c]) for c in combo) for combo in combos]
        return _Front(method, sols, -F[:, 0], F[:, 1], met, len(keep), {"n_combinations": n_comb}, cov, keep)

    def plain(self, cams: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """A set's union of in-view masks of G(s) ((K, L, 8) bool) and its Vis per state ((K,); NaN for a pick)
        with nothing intruding, computed once per set (the held set's is asked at every event)."""
        key = tuple(int(c) for c in cams)
        if key not in self._plain:
            if not key:
                self._plain[key] = (np.zeros((self.K, self.L, 8), dtype=bool), np.zeros(self.K))
            else:
                idx = np.array(key, dtype=np.int64)
                per = self.combination_vis(self.visible[idx], idx, np.arange(len(idx))[None],
                                           np.arange(self.K))[0] if self.is_place else np.full(self.K, np.nan)
                self._plain[key] = (self.coverage[idx].any(axis=0), per)
        return self._plain[key]

    def set_metrics(self, intrusions: Sequence[Intrusion], cams: list[int], states: np.ndarray) -> dict:
        """C(V) and (a place) AvgVis and Vis per state of one set of candidates over ``states``."""
        if not cams:
            return {"cameras": [], "coverage": 0.0, "avg_visibility": 0.0 if self.is_place else None}
        cov = self.coverage[cams][:, states]
        if intrusions:
            cov = cov & ~hidden_groups(intrusions, self.centres[cams], self.envelope, self.t, states, self.eps,
                                       self.floor_z, want=cov.any(axis=3), balls=self.envelope_balls)
        out = {"cameras": [int(c) for c in cams], "coverage": float(cov.any(axis=0).mean())}
        if self.is_place:
            cams_a = np.array(cams, dtype=np.int64)
            per = self.combination_vis(self.visibility(intrusions, cams_a, states), cams_a,
                                       np.arange(len(cams))[None], states)[0]
            out["avg_visibility"] = float(per.mean())
            out["visibility_per_state"] = [round(float(v), 6) for v in per]
        else:
            out["avg_visibility"] = None
        return out

    # ------------------------------------------------------------------ one event

    def decide(self, intrusions: Sequence[Intrusion], state: int, fleet: Fleet,
               obstacles_for: Optional[Sequence[Intrusion]] = None, react: bool = True) -> tuple[dict, Fleet]:
        """Re-select for states ``state``..K-1 with ``intrusions`` known: (the answer, the fleet after it).

        ``obstacles_for``: the intrusions whose footprints block the ways (default: the active ones); ``react``:
        move only when the intrusions cost the held viewpoints more than ``adapt.min_gain`` (False, planning
        ahead: whenever the new set gains more than that)."""
        t0 = time.perf_counter()
        if not 0 <= state < self.K:
            raise ViewselError(f"{self.op.name}: state {state} lies outside the op's states 0..{self.K - 1}; give "
                               "`at` (or the window) within them")
        states = np.arange(state, self.K)
        active = [i for i in intrusions if len(i.states_in(self.t, states))]
        timings = {}
        tic = time.perf_counter()
        fr = self.front(active, states, fleet.robots)
        timings["front"] = time.perf_counter() - tic
        tic = time.perf_counter()
        current = fleet.cameras
        blocked_now = bool(current) and bool(self.collides(active, states)[current].any())
        # one ranking pass over the front's solutions and, last, the set the robots hold
        sets = fr.solutions + [current]
        cams = np.array(sorted({c for s in sets for c in s}), dtype=np.int64)
        row = {int(c): r for r, c in enumerate(cams)}
        rows = np.full((len(sets), max(1, max(len(s) for s in sets))), -1, dtype=np.int64)
        for j, st in enumerate(sets):
            rows[j, :len(st)] = [row[c] for c in st]
        cover = fr.cov[cams].reshape(len(cams), -1) if fr.cov is not None else None
        coverage = np.array([float(cover[rows[j][rows[j] >= 0]].any(axis=0).mean()) if st and cover is not None
                             else 0.0 for j, st in enumerate(sets)])
        if self.is_place and len(cams):
            per = self.combination_vis(self.visibility(active, cams, states), cams, rows, states)
        else:
            per = np.full((len(sets), len(states)), np.nan)
        avg = per.mean(axis=1)
        ranking = rank_solutions(self.is_place, fr.coverage, fr.distance, avg[:-1], fr.solutions) \
            if fr.solutions else []
        timings["ranking"] = time.perf_counter() - tic
        before = self._metrics(current, coverage[-1], per[-1])
        cov_plain, per_plain = self.plain(current)  # what the held set would give with nothing intruding
        before["planned_coverage"] = float(cov_plain[state:].mean()) if current else 0.0
        before["planned_avg_visibility"] = (float(per_plain[state:].mean()) if current else 0.0) \
            if self.is_place else None
        tic = time.perf_counter()
        chosen = self._choose(state, fleet, fr, ranking, avg, before, blocked_now,
                              obstacles_for if obstacles_for is not None else active, react)
        timings["assignment"] = time.perf_counter() - tic
        decision_ms = 1e3 * (time.perf_counter() - t0)
        j = chosen.pop("_solution")
        after = before if j is None else {**self._metrics(fr.solutions[j], coverage[j], per[j]), "solution": int(j),
                                          "distance": float(fr.distance[j])}
        self.last_front = fr
        answer = {"op": self.op.name, "state": int(state), "time_s": float(self.t[state]),
                  "states": [int(state), self.K - 1], "active": [i.id for i in active], "before": before,
                  "after": after, **chosen,
                  "front": {"method": fr.method, "n_candidates": fr.n_kept, "threshold_met": fr.threshold_met,
                            "solutions": [{"candidates": st, "coverage": float(fr.coverage[k]),
                                           "distance": float(fr.distance[k]),
                                           **({"avg_visibility": float(avg[k])} if self.is_place else {})}
                                          for k, st in enumerate(fr.solutions)],
                            "ranking": [int(k) for k in ranking]},
                  "timings_ms": {k: round(1e3 * v, 3) for k, v in timings.items()},
                  "decision_ms": round(decision_ms, 3)}
        return answer, answer.pop("_fleet")

    def _metrics(self, cams: list[int], coverage: float, per: np.ndarray) -> dict:
        out = {"cameras": [int(c) for c in cams], "coverage": float(coverage)}
        if self.is_place:
            out["avg_visibility"] = float(np.mean(per)) if len(cams) else 0.0
            out["visibility_per_state"] = [round(float(v), 6) for v in per] if len(cams) else []
        else:
            out["avg_visibility"] = None
        return out

    def _choose(self, state, fleet: Fleet, fr: _Front, ranking, avg, before: dict, blocked_now: bool,
                obstacles: Sequence[Intrusion], react: bool = True) -> dict:
        """Keep or move: the answer's ``selected``, ``moved``, ``reason``, ``moves``, the new fleet (``_fleet``)
        and the solution the robots take (``_solution``, None where they keep theirs)."""
        score = "avg_visibility" if self.is_place else "coverage"
        keep = {"moved": False, "moves": self._stay(fleet), "_fleet": fleet, "_solution": None}
        if not ranking:
            return {"selected": None, **keep,
                    "reason": "no candidate passes the filter for the remaining states with the intrusions; the "
                              "robots keep their viewpoints"}
        best = ranking[0]
        out: dict = {"selected": {"solution": int(best), "cameras": fr.solutions[best]}}
        new_score = float(avg[best]) if self.is_place else float(fr.coverage[best])
        gain = new_score - float(before[score])
        if fr.solutions[best] == fleet.cameras:
            return {**out, **keep, "reason": "the re-selection chooses the viewpoints the robots hold"}
        loss = float(before[f"planned_{score}"]) - float(before[score])
        floor = self.cfg.adapt.min_gain
        held = bool(fleet.cameras)  # robots that hold no viewpoint yet always take the choice
        if held and react and not blocked_now and loss <= floor:
            return {**out, **keep, "reason": f"the intrusions cost the held viewpoints {loss:.3f} in {score}, not "
                                             f"more than adapt.min_gain = {floor}; the robots keep their viewpoints"}
        if held and not blocked_now and gain <= floor:
            return {**out, **keep, "reason": f"the best set gains {gain:+.3f} in {score}, not more than "
                                             f"adapt.min_gain = {floor}; the robots keep their viewpoints"}
        band = self.cfg.allocate.height_band
        foot = [g for g in (i.footprint(np.array([state]), self.t, self.floor_z + band[0], self.floor_z + band[1],
                                        self.floor_z) for i in obstacles) if g is not None]
        ways = self._ways.moved(fleet.robots, foot)
        for j in ranking:
            entries = camera_entries(self.cand, self.poses, fr.solutions[j])
            if len(entries) > len(fleet.robots):
                continue
            table = ways.table(entries)
            pairs = assign(table.cost)
            if pairs is None:
                continue
            moves, new = self._moves(fleet, fr.solutions[j], entries, table, pairs)
            got = float(avg[j]) if self.is_place else float(fr.coverage[j])
            why = "an intrusion stands where a robot does" if blocked_now else \
                f"the intrusions cost the held viewpoints {loss:.3f} in {score}; the new set gains " \
                f"{got - float(before[score]):+.3f}"
            if j != best:
                why += f" (solution {best} cannot be reached; the next-ranked reachable one is {j})"
            return {**out, "moved": True, "moves": moves, "_fleet": new, "_solution": int(j), "reason": why}
        return {**out, **keep, "reason": "no solution of the new front can be reached from where the robots stand; "
                                         "they keep their viewpoints"}

    @staticmethod
    def _stay(fleet: Fleet) -> list[dict]:
        return [{"robot": r.id, "candidate": h, "from": [r.x, r.y, r.yaw], "to": [r.x, r.y, r.yaw],
                 "path": [[r.x, r.y]], "path_length": 0.0, "moves": False} for r, h in zip(fleet.robots, fleet.holding)]

    def _moves(self, fleet: Fleet, cams: list[int], entries: list[dict], table, pairs) -> tuple[list[dict], Fleet]:
        by_robot = dict(pairs)
        moves, robots, holding = [], [], []
        for r, (robot, held) in enumerate(zip(fleet.robots, fleet.holding)):
            v = by_robot.get(r)
            if v is None:
                moves.append({"robot": robot.id, "candidate": None, "from": [robot.x, robot.y, robot.yaw],
                              "to": [robot.x, robot.y, robot.yaw], "path": [[robot.x, robot.y]], "path_length": 0.0,
                              "moves": False})
                robots.append(robot)
                holding.append(None)
                continue
            base = [float(x) for x in entries[v]["base"]]
            m = self.models[robot.model]
            z = float(entries[v]["arm"][0]) if m.aerial else None
            length = float(table.cost[r, v])
            moved = cams[v] != held or length > 1e-9
            moves.append({"robot": robot.id, "candidate": int(cams[v]), "from": [robot.x, robot.y, robot.yaw],
                          "to": base, "path": np.asarray(table.paths[r][v]).tolist(), "path_length": length,
                          "moves": bool(moved)})
            robots.append(RobotState(robot.id, base[0], base[1], base[2], robot.model, z))
            holding.append(int(cams[v]))
        return moves, Fleet(robots, holding)
