"""Benchmark: visibility ray casting (rays per second of each caster) and the visibility stage's time per case-study op.

The grid is case-study sized (12 x 10 x 4 m at 0.05 m: a floor slab, walls
around, stacked frames, a column); rays go from cameras 2-5 m away to points
on a wall frame held by a moving arm, as in the visibility stage. The mesh
model (`visibility.model: mesh`) casts the same rays at the same site as
triangles (the boxes the grid was sampled from), the arm's boxes by the slab
test and the frame's own mesh. The stage times come from the case study's ops
(the pipeline is run up to optimize in a temporary folder), with each model.
Prints figures only.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from viewsel.visibility import model

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "src" / "viewsel" / "examples" / "case_study.yaml"
FOV_H, FOV_V, NEAR, FAR, EPS = np.radians(87.0), np.radians(58.0), 0.28, 10.0, 0.10


SITE_BOXES = (((0.0, 4.8, 1.5), (12.0, 0.2, 3.0)), ((0.0, -4.8, 1.5), (12.0, 0.2, 3.0)),
              ((5.8, 0.0, 1.5), (0.2, 9.4, 3.0)), ((-3.0, -3.0, 0.6), (1.3, 0.5, 1.2)),
              ((3.0, -3.0, 1.25), (0.6, 0.6, 2.5)), ((-2.0, 3.0, 1.2), (0.09, 1.2, 2.4)))
"""(centre, extent) of the site's walls, stacked frames, column and a stored frame, metres (the floor apart)."""


def site():
    """The grid, a K-state trajectory of an arm holding a frame, P points on the frame, C cameras."""
    from viewsel.geometry import transforms, ogm

    sys.path.insert(0, str(REPO / "tests"))
    from synthetic import arm_boxes, look_at

    rng = np.random.default_rng(0)
    grid = ogm.empty_grid(np.array([-6.0, -5.0, -0.2]), np.array([6.0, 5.0, 3.8]), 0.05)
    grid.occupied[:, :, 2:4] = True  # floor slab, 0.1 m
    pts = [transforms.obb_surface_points(np.array(c, float), np.eye(3), np.array(e, float), 0.025) for c, e in SITE_BOXES]
    grid.mark_points(np.concatenate(pts))
    K, C, P = 150, 8, 500
    bc, br, be = arm_boxes(np.linspace(-0.6, 0.9, K), held=True)
    o2w = np.tile(np.eye(4), (K, 1, 1))
    o2w[:, :3, :3], o2w[:, :3, 3] = br[:, 4], bc[:, 4]
    local = (rng.random((P, 3)) - 0.5) * np.array([1.2, 0.089, 2.4])
    ang = rng.uniform(-np.pi, np.pi, C)
    r = rng.uniform(2.5, 4.5, C)
    eye = np.column_stack([r * np.cos(ang), r * np.sin(ang), rng.uniform(0.3, 0.6, C)])
    cams = look_at(eye, np.array([1.0, 0.5, 1.3]))
    return grid, (bc, br, be, o2w, local), cams


def ray_rates(grid, traj, cams) -> None:
    from viewsel.geometry import transforms
    from viewsel.visibility import raycast

    bc, br, be, o2w, local = traj
    print(f"grid {grid.shape} ({grid.occupied.size / 1e6:.1f} M voxels, {int(grid.occupied.sum())} occupied)")
    i = len(o2w) // 2
    points = transforms.transform_points(o2w[i], local)
    origins = np.repeat(cams[:, :3, 3], len(points), axis=0)
    targets = np.tile(points, (len(cams), 1))
    extra = model.state_box_voxels(grid, bc[i], br[i], be)
    t0 = time.perf_counter()
    fast = raycast.make_caster("open3d", grid)
    fast.first_hits(origins[:10], targets[:10])
    print(f"open3d: scene of M(E) built in {time.perf_counter() - t0:.2f} s (Open3D import included)")
    reps = 20
    big_o, big_t = np.tile(origins, (reps, 1)), np.tile(targets, (reps, 1))
    t0 = time.perf_counter()
    fast.first_hits(big_o, big_t)
    dt = time.perf_counter() - t0
    print(f"open3d: {len(big_o) / dt / 1e6:.2f} M rays/s against M(E) alone ({len(big_o)} rays)")
    t0 = time.perf_counter()
    for _ in range(reps):
        fast.first_hits(origins, targets, extra)
    dt = time.perf_counter() - t0
    print(f"open3d: {reps * len(origins) / dt / 1e6:.2f} M rays/s with one state's OBB voxels "
          f"({len(origins)} rays per call, the state's scene rebuilt each call)")
    n = 20_000
    t0 = time.perf_counter()
    raycast.make_caster("voxel", grid).first_hits(origins[:n], targets[:n], extra)
    print(f"voxel (numpy): {n / (time.perf_counter() - t0) / 1e6:.3f} M rays/s ({n} rays)")
    n = 2_000
    t0 = time.perf_counter()
    ref_hit, ref_vox = raycast.ReferenceCaster(grid).first_hits(origins[:n], targets[:n], extra)
    print(f"reference (python): {n / (time.perf_counter() - t0) / 1e3:.1f} k rays/s ({n} rays)")
    hit, vox = fast.first_hits(origins[:n], targets[:n], extra)
    same = np.mean((hit == ref_hit) & np.all(vox == ref_vox, axis=1))
    print(f"open3d vs reference: {same:.4%} of {n} first hits identical")
    K, P = len(o2w), len(local)
    for c2w in (cams, _more_cameras(cams, 64)):
        t0 = time.perf_counter()
        vis = model.visibility_masks(grid, bc, br, be, o2w, local, c2w, FOV_H, FOV_V, NEAR, FAR, EPS, caster=fast)
        dt = time.perf_counter() - t0
        rays = sum(int(transforms.in_view(transforms.transform_points(o2w[k], local), c2w, FOV_H, FOV_V, NEAR, FAR).sum())
                   for k in range(K))
        print(f"visibility_masks: {len(c2w)} cameras x {K} states x {P} points in {dt:.2f} s: "
              f"{rays / dt / 1e6:.2f} M rays/s ({rays} in-view rays cast), {dt / K * 1e3:.1f} ms per state, "
              f"mean Vis {vis.mean():.3f}")


def _box_mesh(center, extent) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of an axis-aligned box, metres."""
    from viewsel.geometry import transforms

    v = transforms.CORNER_SIGNS * (np.asarray(extent, dtype=float) / 2.0) + np.asarray(center, dtype=float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads])


def mesh_rates(grid, traj, cams) -> None:
    """The mesh model's ray rate on the same site, trajectory and cameras, beside the voxel model's (one Open3D
    caster built on M(E) for both runs of visibility_masks, as the stage builds it)."""
    from viewsel.geometry import transforms
    from viewsel.visibility import meshcast, raycast

    bc, br, be, o2w, local = traj
    parts = [_box_mesh((0.0, 0.0, -0.05), (12.0, 10.0, 0.1))] + [_box_mesh(c, e) for c, e in SITE_BOXES]
    V = np.concatenate([v for v, _ in parts])
    F = np.concatenate([f + 8 * n for n, (_, f) in enumerate(parts)])
    t0 = time.perf_counter()
    static = meshcast.TriangleScene(V, F, np.arange(0, len(F) + 1, 12))  # one part per box, as objects are
    element = meshcast.TriangleScene(*_box_mesh(np.zeros(3), (1.2, 0.089, 2.4)))
    print(f"mesh: static scene ({len(F)} triangles) and element scene built in {time.perf_counter() - t0:.3f} s")
    caster = raycast.make_caster("open3d", grid)
    K, P = len(o2w), len(local)
    links = (bc[:, :4], br[:, :4], be[:4])  # the arm's boxes; the frame (box 4) is the element's own mesh
    from viewsel.visibility import fancast

    fancast.warm()  # compiled (or loaded from the cache) before the clock starts
    for c2w in (cams[:5], cams, _more_cameras(cams, 12), _more_cameras(cams, 64)):
        rays = sum(int(transforms.in_view(transforms.transform_points(o2w[k], local), c2w, FOV_H, FOV_V, NEAR, FAR).sum())
                   for k in range(K))
        runs = {}
        for name in ("voxel", "mesh", "mesh", "voxel", "mesh"):  # interleaved, best of each, so load falls on both
            t0 = time.perf_counter()
            if name == "voxel":
                vis = model.visibility_masks(grid, bc, br, be, o2w, local, c2w, FOV_H, FOV_V, NEAR, FAR,
                                                        EPS, caster=caster)
            else:
                vis = model.mesh_visibility_masks(static, *links, o2w, local, c2w, FOV_H, FOV_V, NEAR,
                                                             FAR, EPS, element=element)
            dt = time.perf_counter() - t0
            runs[name] = (min(dt, runs.get(name, (np.inf,))[0]), float(vis.mean()))
        print(f"{len(c2w)} cameras x {K} states x {P} points, {rays} in-view rays: voxel model "
              f"{rays / runs['voxel'][0] / 1e6:.2f} M rays/s (mean Vis {runs['voxel'][1]:.3f}), mesh model "
              f"{rays / runs['mesh'][0] / 1e6:.2f} M rays/s (mean Vis {runs['mesh'][1]:.3f})")


def _more_cameras(cams: np.ndarray, n: int) -> np.ndarray:
    """n cameras: the given ones and copies moved up to 0.5 m sideways, still looking the same way."""
    rng = np.random.default_rng(1)
    out = np.repeat(cams, -(-n // len(cams)), axis=0)[:n].copy()
    out[len(cams):, :3, 3] += rng.uniform(-0.5, 0.5, (n - len(cams), 3)) * np.array([1.0, 1.0, 0.2])
    return out


def _case_study_ops(tmp: Path) -> list[Path]:
    """The case study's op folders, after running extract-bim .. optimize in ``tmp``."""
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config
    from viewsel.run.runner import run_stages

    run_dir = tmp / "run"
    run_stages(load_config(CONFIG), run_dir, ("extract-bim", "plan", "sample-poses", "filter", "optimize"))
    return op_dirs(run_dir)


def stage_times() -> None:
    from viewsel.run.provenance import run_stage
    from viewsel.run.registry import stage
    from viewsel.io.files import read_json
    from viewsel.config.load import load_config

    tmp = Path(tempfile.mkdtemp(prefix="viewsel-bench-raycast-"))
    try:
        ops = _case_study_ops(tmp)
        if not ops:
            return
        base = load_config(CONFIG)
        models = {m: base.model_copy(update={"visibility": base.visibility.model_copy(update={"model": m})})
                  for m in ("voxel", "mesh")}
        print(f"{'op':<28}{'model':>7}{'stage s':>9}{'cast s':>8}{'K':>6}{'P':>6}{'cams':>6}{'rays':>10}"
              f"{'M rays/s':>10}{'AvgVis':>8}")
        from rich.console import Console

        quiet = Console(stderr=True, quiet=True)
        for op in ops:
            for label, c in models.items():
                t0 = time.perf_counter()
                run_stage(stage("visibility"), op, c, console=quiet)  # no progress bar while timed
                dt = time.perf_counter() - t0
                sel = read_json(op / "selection.json", "selection")
                v = sel["visibility"]
                avg = sel["metrics"]["avg_visibility"]
                if avg is None:
                    print(f"{op.name:<28}{'both':>7}{dt:>9.2f}")
                    break  # a pick casts nothing under either model
                rays, cast = _cast_time(op, c)
                print(f"{op.name:<28}{label:>7}{dt:>9.2f}{cast:>8.3f}{v['n_states']:>6}{v['n_points']:>6}"
                      f"{v['n_cameras_cast']:>6}{rays:>10}{rays / cast / 1e6:>10.2f}{avg:>8.3f}")
        print("(stage s: the whole stage, inputs read and files written; cast s: op_visibility alone, the scenes "
              "built and every in-view camera-point segment cast, best of 3; rays: those segments)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _cast_time(op_dir: Path, cfg) -> tuple[int, float]:
    """(in-view camera-point segments, best of 3 seconds) of the visibility model casting an op's front cameras."""
    from viewsel.geometry import transforms
    from viewsel.records.op import Op

    op = Op(op_dir)
    tr, c = op.trajectory, cfg.camera
    cams = op.candidates.cam2world[op.visibility.camera_candidates]
    rays = sum(int(transforms.in_view(transforms.transform_points(T, tr.object_points_local), cams, c.fov_h, c.fov_v,
                                    c.near, c.far).sum()) for T in tr.object2world)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        model.op_visibility(op, cfg, cams)
        best = min(best, time.perf_counter() - t0)
    return rays, best


def main() -> None:
    grid, traj, cams = site()
    ray_rates(grid, traj, cams)
    mesh_rates(grid, traj, cams)
    stage_times()


if __name__ == "__main__":
    main()
