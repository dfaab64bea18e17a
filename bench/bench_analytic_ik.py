"""Benchmark: the closed-form IK of the KR60-3 (src/viewsel/robots/analytic_ik.py) against the numeric PyBullet path.

The analytic solver gets 2000 random reachable poses of ``gripper_tcp`` (FK of seeded random configurations
within the limits, the tracked base at a planar pose) and prints its mean time per pose, the solutions per pose,
their largest pose error under RobotModel's forward kinematics and how often the configuration the pose came
from is among them. For comparison, the numeric path plan.Planner.ik_solutions takes today: RobotHandle.solve_ik
(PyBullet IK iterated, then Newton steps) from the home configuration, per call, and a Planner-like search
(the reference, home and 22 random seeds, the plan config's defaults) per pose, on a few of the same poses.
Prints figures only; `VIEWSEL_BENCH_IK_POSES=N` sets the number of analytic poses, `VIEWSEL_BENCH_IK_NUMERIC=0`
skips the numeric part.
"""

from __future__ import annotations

import os
import time

import numpy as np
from scipy.spatial.transform import Rotation

from viewsel.robots import load_robot, planar_base2world
from viewsel.robots.analytic_ik import SphericalWristIK

FRAME = "gripper_tcp"
HOME = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])


def poses(model, n: int, seed: int, base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(configurations (n, 6) within the limits, their tool poses (n, 4, 4) in world)."""
    q = np.random.default_rng(seed).uniform(model.lower, model.upper, (n, model.n_joints))
    return q, model.frame_pose(FRAME, q, base)


def analytic(model, base: np.ndarray, n: int) -> None:
    t0 = time.perf_counter()
    ik = SphericalWristIK.for_model(model, FRAME)
    t_build = time.perf_counter() - t0
    qs, Ts = poses(model, n, 0, base)
    for T in Ts[:50]:  # warm up
        ik.solve(T, base)
    t0 = time.perf_counter()
    sols = [ik.solve(T, base) for T in Ts]
    dt = (time.perf_counter() - t0) / n
    counts = np.array([len(s) for s in sols])
    worst_p = worst_r = 0.0
    found = 0
    for q, T, S in zip(qs, Ts, sols):
        S = np.array(S)
        F = model.frame_pose(FRAME, S, base)
        worst_p = max(worst_p, float(np.linalg.norm(F[:, :3, 3] - T[:3, 3], axis=1).max()))
        worst_r = max(worst_r, float(Rotation.from_matrix(F[:, :3, :3] @ T[:3, :3].T).magnitude().max()))
        found += bool(np.min(np.max(np.abs(S - q), axis=1)) < 1e-7)
    branches = np.array([len({tuple(b) for b in ik.branch(np.array(S)).tolist()}) for S in sols])
    print(f"analytic IK (SphericalWristIK, {model.name} {FRAME}; built in {t_build * 1e3:.1f} ms, exact={ik.exact})")
    print(f"  {n} poses: {dt * 1e6:.0f} us per pose (mean), {1.0 / dt:.0f} poses/s")
    print(f"  solutions per pose: mean {counts.mean():.1f}, min {counts.min()}, max {counts.max()}; "
          f"branches within the limits: mean {branches.mean():.1f} of 8")
    print(f"  largest pose error over all solutions: {worst_p:.1e} m, {worst_r:.1e} rad; "
          f"the source configuration among them: {found}/{n}")


def numeric(model, base: np.ndarray, n_calls: int = 20, n_search: int = 3) -> None:
    from viewsel.config.sections import PlanConfig
    from viewsel.robots.pybullet_world import World

    pc = PlanConfig()
    ori_tol = np.radians(pc.ik_orientation_tolerance_deg)
    qs, Ts = poses(model, max(n_calls, n_search), 0, base)
    rng = np.random.default_rng(1)
    with World() as world:
        robot = world.add_robot(model, base)

        def call(T, seed):
            q, pe, oe = robot.solve_ik(FRAME, T, seed, pc.ik_iterations, pc.ik_position_tolerance, ori_tol)
            return q if pe <= pc.ik_position_tolerance and oe <= ori_tol and model.within_limits(q) else None

        t0 = time.perf_counter()
        ok = sum(call(T, HOME) is not None for T in Ts[:n_calls])
        dt_call = (time.perf_counter() - t0) / n_calls
        # Planner.ik_solutions' seeds: the reference (here home), home, then ik_seeds - 2 uniform draws
        t0 = time.perf_counter()
        found = []
        for T in Ts[:n_search]:
            seeds = [HOME, HOME] + list(rng.uniform(model.lower, model.upper, (max(pc.ik_seeds - 2, 0), 6)))
            sols = [q for q in (call(T, s) for s in seeds[: pc.ik_seeds]) if q is not None]
            distinct: list[np.ndarray] = []
            for q in sols:
                if not any(np.max(np.abs(np.remainder(q - o + np.pi, 2 * np.pi) - np.pi)) < 1e-3 for o in distinct):
                    distinct.append(q)
            found.append(len(distinct))
        dt_search = (time.perf_counter() - t0) / n_search
    print("numeric IK (PyBullet, RobotHandle.solve_ik, plan config defaults: "
          f"{pc.ik_iterations} iterations, {pc.ik_position_tolerance} m, {pc.ik_orientation_tolerance_deg} deg)")
    print(f"  one call from home: {dt_call * 1e3:.1f} ms per call, solved {ok}/{n_calls}")
    print(f"  {pc.ik_seeds} seeds per pose (as Planner.ik_solutions): {dt_search:.2f} s per pose, "
          f"solutions 1e-3 rad apart mod 2 pi: {found} (within 2 mm / 0.5 deg, so a branch can count twice)")


def main() -> None:
    model = load_robot("kr60_3_tracked")
    base = planar_base2world(1.5, -0.5, 0.4)[0]
    analytic(model, base, int(os.environ.get("VIEWSEL_BENCH_IK_POSES", "2000")))
    if os.environ.get("VIEWSEL_BENCH_IK_NUMERIC", "1") != "0":
        numeric(model, base)


if __name__ == "__main__":
    main()
