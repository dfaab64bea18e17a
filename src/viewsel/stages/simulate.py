"""Stage `simulate` (paper §5): replay an op in PyBullet and render what the selected cameras see.

The site is rebuilt as it stands during the op (as-built, the materials still
on the rack, the elements installed by earlier ops at their targets), the
construction robot follows the trajectory with the element attached during a
place, and the supervising robots stand at their assigned configurations
(robots without a viewpoint where they are). Every ``simulate.every_nth_state``
state (at most ``simulate.max_frames``) each selected camera renders RGB, depth
and segmentation. Writes into ``OP_DIR/sim/``:

- ``frames/cam<n>_<state>.png`` (RGB) and ``frames/cam<n>_<state>_depth.png``
  (16-bit depth in millimetres, 0 = no return, as a RealSense writes it);
- ``cam<n>.gif``: the frames of camera n as an animation;
- ``fused_cloud.ply``: the registered depth of all cameras at one state, in
  world coordinates with colours (Fig. 13), down-sampled with Open3D;
- ``simulation.json``: the rendered visibility of the target points state by
  state (a point counts when it projects inside the image and in the view, the
  segmentation there shows the element, and the rendered depth is no more than
  ``visibility.epsilon`` in front of it: Eq. 6 with the renderer as the ray
  caster), next to the grid estimate of the visibility stage (§2.6).

With ``simulate.all_solutions`` a place op also renders the cameras of every
other Pareto solution (pareto.json) at the same states, depth and segmentation
only (no frames, GIFs or cloud), each solution with the supervising robots
moved to its own viewpoints (they hide what they would hide there), and
simulation.json's ``solutions`` compares each solution's rendered AvgVis with
its grid estimate: the Spearman correlation of the two rankings and whether
the solution the grid ranking chose is the one the render ranks first.

The renderer has square pixels, as the real sensor: the image keeps
``simulate.scale`` of the camera's width, f = (W/2) / tan(fov_h/2) = fx = fy,
and the height follows from the vertical FOV, H = round(2 f tan(fov_v/2)),
principal point at the image centre; so the rendered views and the grid
estimate judge the same view.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.adapt.intrusions import parse_intrusion
from viewsel.config.schema import RunConfig
from viewsel.io import media
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, read_json, write_json, write_ply
from viewsel.io.staged import StagedOutputs
from viewsel.planning.site import site_during
from viewsel.records.arrays import camera_entries
from viewsel.records.op import Op
from viewsel.robots.pybullet_render import near_clip_box
from viewsel.robots.pybullet_world import World
from viewsel.run.provenance import Outcome
from viewsel.simulation.compare import compare_solutions, front_cameras
from viewsel.simulation.drive import drive_frames
from viewsel.simulation.render import (Extras, Renders, fuse_cloud, intrinsics_for, render_states,
                                       rendered_states)
from viewsel.simulation.scene import Shape, add_intrusions, add_robots, add_site


STAGE = "simulate"


def adaptation(op: Op, states: np.ndarray, floor_z: float):
    """What adapt/adapt.json adds to the replay, or None without it (or without intrusions): (the intrusions as
    ``scene.Shape``, the schedule's later sets as (first, last, camera entries), the summary)."""
    path = op.path("adapt/adapt.json")
    if not path.is_file():
        return None
    summary = read_json(path, "adaptation", ("intrusions", "schedule"))
    if not summary["intrusions"]:
        return None
    t = op.trajectory.t
    found = [parse_intrusion(spec, f"{path}, intrusion {n + 1}", path.parent)
             for n, spec in enumerate(summary["intrusions"])]
    shapes = []
    for i in found:
        V, F = i.mesh_local()
        poses = np.full((len(states), 4, 4), np.nan)
        for s, k in enumerate(states):
            T = i.pose(int(k), t, floor_z)
            if T is not None:
                poses[s] = T
        shapes.append(Shape(i.id, i.kind, V, F, poses))
    later = [(int(seg["first"]), int(seg["last"]), camera_entries(op.candidates, op.poses, seg["cameras"]))
             for seg in summary["schedule"][1:]]
    return shapes, later, summary


def compare_adaptation(renders: Renders, states: np.ndarray, n_assigned: int, later: list, summary: dict) -> dict:
    """simulation.json's ``adaptation``: from the first move on, the rendered AvgVis of the plan's cameras (the
    intrusions in the scene) and of the adapted sets', each beside its estimate (adapt.json's ``kept`` and
    ``adapted`` Vis per state at the rendered states)."""
    first = min((f for f, _, _ in later), default=None)
    picks = np.flatnonzero(states >= first) if first is not None else np.zeros(0, dtype=np.int64)
    vis = renders.visibility
    old = vis[picks][:, :, :n_assigned].any(axis=2).mean(axis=1)
    new = vis[picks][:, :, renders.adapted_column:].any(axis=2).mean(axis=1)
    kept = np.asarray(summary["kept"].get("visibility_per_state") or [np.nan] * (int(states.max()) + 1))
    est = np.asarray(summary["adapted"].get("visibility_per_state") or [np.nan] * (int(states.max()) + 1))
    ks = states[picks]

    def side(rendered, estimate):
        return {"rendered_avg": round(float(rendered.mean()), 6) if len(rendered) else None,
                "estimate_avg": round(float(estimate.mean()), 6) if len(estimate) else None,
                "rendered_per_state": rendered.round(6).tolist(), "estimate_per_state": estimate.round(6).tolist()}

    return {"states": ks.tolist(), "moves_at": [f for f, _, _ in later], "old": side(old, kept[ks]),
            "new": side(new, est[ks])}


def _result(op_dir: Path, op: dict, cfg: RunConfig, K, solution, states: np.ndarray, cameras: list[np.ndarray],
            cloud_state: int, n_cloud: int, rendered_vis: Optional[np.ndarray], grid_vis) -> dict:
    """simulation.json's content; rendered_vis (S, P, N) bool of the assigned cameras is None for a pick, which
    holds no element; grid_vis (K,) the assigned solution's Vis per state (Eq. 7) or None."""
    cam = cfg.camera
    result = {
        "op": op_dir.name,
        "kind": op["kind"],
        "image": {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy,
                  "near": cam.near, "far": cam.far},
        "solution": solution,
        "states": states.tolist(),
        "cameras": [{"index": n, "cam2world": T.tolist(), "animation": f"cam{n + 1}.gif"} for n, T in enumerate(cameras)],
        "cloud_state": int(cloud_state),
        "cloud_points": int(n_cloud),
        "cloud_voxel": cfg.simulate.cloud_voxel,
    }
    if rendered_vis is None:
        return result
    per_state = rendered_vis.any(axis=2).mean(axis=1)
    result["visibility"] = {
        "epsilon": cfg.visibility.epsilon,
        "rendered_per_state": per_state.round(6).tolist(),
        "rendered_per_camera": rendered_vis.mean(axis=1).T.round(6).tolist(),
        "rendered_avg": round(float(per_state.mean()), 6),
    }
    if grid_vis is not None:
        g = np.asarray(grid_vis, dtype=np.float64)[states]
        result["visibility"].update({
            "grid_per_state": g.round(6).tolist(),
            "grid_avg_at_rendered_states": round(float(g.mean()), 6),
            "mean_abs_difference": round(float(np.abs(g - per_state).mean()), 6),
        })
    return result


def _write_sim(sim_dir: Path, renders: Renders, cloud_xyz: np.ndarray, cloud_col: np.ndarray, result: dict,
               drive: Optional[list] = None) -> None:
    with StagedOutputs(sim_dir, replaces=["**/*"]) as st:  # sim/ holds one replay: the frames of a longer one go
        for rel, data in renders.files.items():
            atomic_write_bytes(st / rel, data)
        for n in renders.frames:
            atomic_write_bytes(st / f"cam{n + 1}.gif", media.gif(renders.frames[n]))
        write_ply(st / "fused_cloud.ply", cloud_xyz, colors=cloud_col)
        if drive:
            atomic_write_bytes(st / "drive.gif", media.gif([media.gif_frame(f) for f in drive], fps=6.0))
            atomic_write_bytes(st / "overview.png", media.png(drive[-1]))
        write_json(st / "simulation.json", "simulation", result)


def run(op_dir: Path | str, cfg: RunConfig, console=None) -> Outcome:
    """Replay one op in PyBullet, render the selected cameras and write ``sim/``; returns a one-line summary."""
    t0 = time.perf_counter()
    handle = Op(op_dir)
    op_dir, run_dir = handle.dir, handle.run_dir
    op, traj, asg, scene = handle.info, handle.trajectory, handle.assignment, handle.scene
    site = site_during(scene, run_dir, op_dir.name)
    held = int(traj.object_index) >= 0 and op.is_place

    K = intrinsics_for(cfg)
    states = rendered_states(len(traj.q), cfg.simulate.every_nth_state, cfg.simulate.max_frames)
    # assignment.json is the one record of the cameras the robots actually went to
    viewpoints, solution = asg.viewpoints, asg["solution"]
    cameras = [np.asarray(c["cam2world"], dtype=np.float64) for c in viewpoints]
    cloud_pick = len(states) // 2 if cfg.simulate.cloud_state is None else int(
        np.argmin(np.abs(states - cfg.simulate.cloud_state)))
    inputs = [op_dir / "op.json", op_dir / "trajectory.npz", handle.path("assignment.json"), handle.scene_path]
    front = None
    if cfg.simulate.all_solutions and held:
        pareto, candidates, poses = handle.pareto, handle.candidates, handle.poses
        front = front_cameras(pareto.combos, [camera_entries(candidates, poses, c) for c in pareto.combos],
                              viewpoints)
        grid_per_state = handle.visibility.solution_vis_per_state
        chosen = int(handle.selection["solution"])
        if grid_per_state.shape != (len(pareto.combos), len(traj.q)) or not 0 <= chosen < len(pareto.combos):
            raise ViewselError(f"{handle.path('visibility.npz')}: {grid_per_state.shape[0]} solution(s) over "
                               f"{grid_per_state.shape[1]} states and selection.json's solution {chosen}, but "
                               f"pareto.json has {len(pareto.combos)} solution(s) and the trajectory {len(traj.q)} "
                               f"states; re-run `viewsel visibility {op_dir}`")
        inputs += [handle.path(n) for n in ("pareto.json", "candidates.npz", "poses.npz", "selection.json",
                                             "visibility.npz")]

    adapted = adaptation(handle, states, scene.floor_height)
    if adapted is not None:
        inputs.append(handle.path("adapt/adapt.json"))
    extra = (front.extra if front else []) + ([np.asarray(c["cam2world"], dtype=np.float64) for _, _, cams in
                                                adapted[1] for c in cams] if adapted else [])
    clip_boxes = np.array([near_clip_box(T, K, cfg.camera.near) for T in cameras + extra]).reshape(-1, 2, 3)
    with World() as world:
        # the robots first: nearest the cameras
        robots = add_robots(world, cfg, traj, asg, viewpoints, scene.floor_height)
        element = add_site(world, scene, site, op, traj, held, states, clip_boxes)
        extras = Extras(add_intrusions(world, adapted[0]), adapted[1]) if adapted else None
        renders = render_states(world, robots, element, traj, states, cameras, front, cloud_pick, K, cfg,
                                 f"simulate {op_dir.name}", console, extras)
        robots[0].set_q(traj.q[0])
        if held:
            world.set_body_pose(element, traj.object2world[0])
        drive = drive_frames(world, robots[0], cfg, robots[3])
    cloud_xyz, cloud_col = fuse_cloud(renders.cloud_points, renders.cloud_colors, cfg.simulate.cloud_voxel)
    result = _result(op_dir, op, cfg, K, solution, states, cameras, states[cloud_pick], len(cloud_xyz),
                     renders.visibility[:, :, :len(cameras)] if held else None,
                     asg.metrics.get("visibility_per_state"))
    if front is not None:
        result["solutions"] = compare_solutions(front, renders.visibility, grid_per_state, states,
                                                handle.selection.ranking, chosen)

    if adapted is not None and held:
        result["adaptation"] = compare_adaptation(renders, states, len(cameras), adapted[1], adapted[2])
    sim_dir = op_dir / "sim"
    if drive:
        result["drive"] = {"animation": "drive.gif", "overview": "overview.png", "frames": len(drive)}
    _write_sim(sim_dir, renders, cloud_xyz, cloud_col, result, drive)
    vis_txt = ""
    if held:
        vis_txt = f", rendered AvgVis {result['visibility']['rendered_avg']:.3f}"
        if "grid_avg_at_rendered_states" in result["visibility"]:
            vis_txt += f" (grid estimate {result['visibility']['grid_avg_at_rendered_states']:.3f})"
    if front is not None:
        sol = result["solutions"]
        rho = "–" if sol["spearman_rho"] is None else f"{sol['spearman_rho']:.2f}"
        vis_txt += (f"; {sol['n_solutions']} solutions over {sol['n_cameras']} cameras: Spearman rho {rho}, "
                    f"chosen {sol['grid_choice']} renders {sol['grid_choice_rendered_avg']:.3f}, "
                    f"render's best {sol['render_best']} {sol['render_best_rendered_avg']:.3f}")
    if "adaptation" in result and result["adaptation"]["states"]:
        ad = result["adaptation"]
        vis_txt += (f"; adapted from state {ad['states'][0]}: rendered AvgVis {ad['new']['rendered_avg']:.3f} "
                    f"(estimate {ad['new']['estimate_avg']:.3f}) against the plan kept {ad['old']['rendered_avg']:.3f}")
    message = (f"simulate {op_dir.name}: {len(states)} states x {len(cameras)} camera(s) at {K.width}x{K.height}"
               f"{vis_txt}, fused cloud {len(cloud_xyz)} points; wrote sim/ ({time.perf_counter() - t0:.1f} s)")
    return Outcome(message, inputs=inputs, outputs=[sim_dir / "simulation.json", sim_dir / "fused_cloud.ply"])
