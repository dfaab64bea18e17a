"""Joint-space motion: RRT-Connect (OMPL) with a Python validity checker, straight tool-frame lines, interpolation, timing.

Everything here works on joint vectors q (J,) and paths (n, J), radians (metres
for prismatic joints). A state checker is any callable ``is_free(q) -> bool``.
A motion between two states is checked at states so close that no point of the
robot moves more than ``sweep`` metres from one to the next: the steps satisfy
sum_j |dq_j| radii_j <= sweep, radii (J,) from ``RobotModel.sweep_radii``. The
planner's shapes are grown so that this is safe in between (see
``robots.kinematics.clearances``); OMPL uses the same rule through a motion
validator written here.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np


StateCheck = Callable[[np.ndarray], bool]


class PlanningFailed(Exception):
    """No path within the limit (the stage turns it into a ViewselError that names the op)."""


# --------------------------------------------------------------------------- interpolation and timing


def interpolate(path: np.ndarray, max_step: float) -> np.ndarray:
    """Insert states so that no joint changes by more than ``max_step`` between neighbours; keeps every vertex.

    path : (n, J)  ->  (K, J), K >= n, with the same first and last state.
    """
    path = np.asarray(path, dtype=np.float64)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(int(np.ceil(np.max(np.abs(b - a)) / max_step - 1e-9)), 1)
        s = np.arange(1, n + 1)[:, None] / n
        out.append(a + s * (b - a))
    return np.concatenate(out)


def motion_states(a: np.ndarray, b: np.ndarray, radii: np.ndarray, sweep: float) -> np.ndarray:
    """The states checked on the straight joint-space line from a to b: (m, J), a excluded, b included.

    m = ceil(sum_j |b_j - a_j| radii_j / sweep), at least 1.
    """
    n = max(int(np.ceil(float(np.abs(b - a) @ radii) / sweep - 1e-9)), 1)
    s = np.arange(1, n + 1)[:, None] / n
    return a + s * (b - a)


def motion_is_free(is_free: StateCheck, a: np.ndarray, b: np.ndarray, radii: np.ndarray, sweep: float) -> bool:
    """True if every checked state of the line a -> b is free (a itself is taken as checked)."""
    return all(is_free(q) for q in motion_states(np.asarray(a, float), np.asarray(b, float), radii, sweep))


def time_stamps(q: np.ndarray, max_velocity: np.ndarray) -> np.ndarray:
    """(K,) seconds: each step takes as long as its slowest joint needs at full speed; t[0] = 0.

    q : (K, J); max_velocity : (J,) rad/s.
    """
    q = np.asarray(q, dtype=np.float64)
    if len(q) == 0:
        return np.zeros(0)
    dt = np.max(np.abs(np.diff(q, axis=0)) / np.asarray(max_velocity, dtype=np.float64), axis=1)
    return np.concatenate([[0.0], np.cumsum(dt)])


# --------------------------------------------------------------------------- RRT-Connect


@dataclass
class RRTResult:
    path: np.ndarray
    """(n, J) the simplified path, start and goal included."""
    raw_states: int
    """States of the path as found, before simplification."""
    checks: int
    """State validity checks during planning and simplification."""
    solve_s: float
    """OMPL's own planning time."""


SIMPLIFY: list[tuple] = [("reduceVertices",), ("collapseCloseVertices",), ("partialShortcutPath",)]
"""OMPL PathSimplifier steps, in order, each bounded by step counts (OMPL's defaults), never by time."""


def _quiet_ompl():
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)


def planning_bounds(start: np.ndarray, goal: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    window: float = np.pi) -> tuple[np.ndarray, np.ndarray]:
    """Joint bounds for the search: a joint that can turn more than a full turn (a KUKA wrist's +-350 deg) is held
    within ``window`` beyond its start and goal values, so the search does not wander through spins that
    reach no new pose; every other joint keeps its limits. returns : (lower (J,), upper (J,))."""
    lo = np.asarray(lower, dtype=np.float64).copy()
    hi = np.asarray(upper, dtype=np.float64).copy()
    wide = (hi - lo) > 2 * np.pi
    lo[wide] = np.maximum(lo[wide], np.minimum(start, goal)[wide] - window)
    hi[wide] = np.minimum(hi[wide], np.maximum(start, goal)[wide] + window)
    return lo, hi


def _motion_validator(si, is_free: StateCheck, J: int, radii: np.ndarray, sweep: float, count: list):
    """An OMPL MotionValidator that checks a motion at the states of ``motion_states``."""
    from ompl import base as ob

    class SweepMotionValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2, *last_valid):
            # RRT-Connect and the path simplifier call the two-state form only
            a = np.fromiter((s1[i] for i in range(J)), dtype=np.float64, count=J)
            b = np.fromiter((s2[i] for i in range(J)), dtype=np.float64, count=J)
            for q in motion_states(a, b, radii, sweep):
                count[0] += 1
                if not is_free(q):
                    return False
            return True

    return SweepMotionValidator(si)


def rrt_connect(is_free: StateCheck, start: np.ndarray, goal: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                radii: np.ndarray, sweep: float, time_limit: float, seed: int, simplify: bool = True) -> RRTResult:
    """Plan a path from start to goal with OMPL's RRT-Connect, then OMPL's path simplification.

    lower, upper : (J,) joint limits; radii, sweep : spacing of motion checks (``motion_states``);
    time_limit : seconds for the search; seed : OMPL's random seed (> 0).
    The search stops at its first solution, so the result depends only on the
    seed and the checker, not on timing, unless the limit cuts it short, which
    is a failure. The simplification (simplifyMax: vertex reduction,
    shortcuts, B-spline smoothing until no improvement) is bounded by
    iterations, not time, for the same reason.
    raises PlanningFailed when no exact path is found within time_limit.
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    J = len(start)
    _quiet_ompl()
    # Seeding resets OMPL's seed generator, which it reports as an error once sampling has started.
    ou.RNG.setSeed(int(seed))
    count = [0]

    def valid(state) -> bool:
        count[0] += 1
        return bool(is_free(np.fromiter((state[i] for i in range(J)), dtype=np.float64, count=J)))

    lo, hi = planning_bounds(start, goal, lower, upper)
    space = ob.RealVectorStateSpace(J)
    bounds = ob.RealVectorBounds(J)
    for i in range(J):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    validator = _motion_validator(si, is_free, J, np.asarray(radii, dtype=np.float64), float(sweep), count)
    si.setMotionValidator(validator)
    s0, s1 = space.allocState(), space.allocState()
    for i in range(J):
        s0[i] = float(start[i])
        s1[i] = float(goal[i])
    ss.setStartAndGoalStates(s0, s1)
    planner = og.RRTConnect(si)
    ss.setPlanner(planner)
    simplifier = path = None
    try:
        ss.solve(float(time_limit))
        if not ss.haveExactSolutionPath():
            raise PlanningFailed(f"no path within {time_limit:g} s")
        solve_s = float(ss.getLastPlanComputationTime())
        path = ss.getSolutionPath()
        raw = int(path.getStateCount())
        if simplify:
            simplifier = og.PathSimplifier(si)
            for step in SIMPLIFY:
                getattr(simplifier, step[0])(path, *step[1:])
        states = np.array([[path.getState(k)[i] for i in range(J)] for k in range(path.getStateCount())])
        states[0], states[-1] = start, goal
        return RRTResult(states, raw, count[0], solve_s)
    finally:
        # OMPL's nanobind objects report leaks at exit unless released before the interpreter ends.
        del simplifier, path, planner, ss, si, validator, space, bounds, s0, s1
        gc.collect()


# --------------------------------------------------------------------------- straight lines of the tool


IKStep = Callable[[np.ndarray, np.ndarray], Optional[np.ndarray]]
"""ik(target2world (4, 4), seed (J,)) -> q (J,) near the seed, or None."""
FramePose = Callable[[np.ndarray], np.ndarray]
"""fk(q (J,)) -> (4, 4) pose of the tool frame."""


def _lerp_pose(Ta: np.ndarray, Tb: np.ndarray, s: float) -> np.ndarray:
    """Pose at fraction s from Ta to Tb: position linear, rotation along the geodesic (axis-angle)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, 3] = (1 - s) * Ta[:3, 3] + s * Tb[:3, 3]
    rel = Rotation.from_matrix(Ta[:3, :3].T @ Tb[:3, :3]).as_rotvec()
    T[:3, :3] = Ta[:3, :3] @ Rotation.from_rotvec(s * rel).as_matrix()
    return T


def straight_line(ik: IKStep, fk: FramePose, T_from: np.ndarray, T_to: np.ndarray, q_from: np.ndarray,
                  max_joint_step: float, tolerance: float, max_depth: int = 8) -> Optional[np.ndarray]:
    """Joint states that move the tool on the straight line from T_from to T_to, starting at q_from (at T_from).

    Waypoints are solved by IK, each seeded with the one before; an interval is
    halved until no joint moves more than ``max_joint_step`` across it and the
    tool, at the joint-space midpoint, is within ``tolerance`` (metres) of the
    line's midpoint there. returns : (n, J) with q_from first, or None where IK
    fails or the line cannot be followed (a branch flip, a singularity).
    """
    q_from = np.asarray(q_from, dtype=np.float64)
    dist = float(np.linalg.norm(T_to[:3, 3] - T_from[:3, 3]))
    n0 = max(int(np.ceil(dist / 0.05)), 1)
    out = [q_from]

    def follow(sa: float, qa: np.ndarray, sb: float, depth: int) -> bool:
        qb = ik(_lerp_pose(T_from, T_to, sb), qa)
        if qb is None:
            return False
        mid = fk(0.5 * (qa + qb))[:3, 3]
        want = _lerp_pose(T_from, T_to, 0.5 * (sa + sb))[:3, 3]
        if np.max(np.abs(qb - qa)) <= max_joint_step and np.linalg.norm(mid - want) <= tolerance:
            out.append(qb)
            return True
        if depth >= max_depth:
            return False
        # closer waypoints give IK closer seeds, which keeps it on one branch
        sm = 0.5 * (sa + sb)
        return follow(sa, qa, sm, depth + 1) and follow(sm, out[-1], sb, depth + 1)

    s = np.linspace(0.0, 1.0, n0 + 1)
    for sa, sb in zip(s[:-1], s[1:]):
        if not follow(float(sa), out[-1], float(sb), 0):
            return None
    return np.array(out)


def check_path(is_free: StateCheck, path: np.ndarray, radii: np.ndarray, sweep: float) -> Optional[int]:
    """Index k of the first step path[k] -> path[k + 1] that is not free (path[0] included), or None."""
    if not is_free(path[0]):
        return 0
    for k in range(len(path) - 1):
        if not motion_is_free(is_free, path[k], path[k + 1], radii, sweep):
            return k
    return None
