"""Pictures of a run: per op a top-down plan, the Pareto front, visibility over the trajectory and distances.

``make_report(run_dir, cfg) -> list[Path]`` writes ``RUN_DIR/report/NN_kind_target_plan.png``,
``..._pareto.png`` and, for a place, ``..._visibility.png`` and ``..._distances.png``,
from the files the stages wrote: it computes nothing the stages did not already
write, except the distances picture's per-state distances, which are Eq. 9's
terms recomputed from ``trajectory.npz`` and the assigned cameras
(``selection.coverage.object_state_distances``). Panels whose input is missing
are left out, so it can be run on a partial run.
"""

from __future__ import annotations

from pathlib import Path

from typing import Optional

import numpy as np

from . import geometry
from .artifacts import op_dirs
from .config import RunConfig
from .ogm import band_occupancy, load_grid
from .records import Assignment, Candidates, ParetoSet, Selection, Simulation, Trajectory
from .selection.coverage import object_state_distances


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """Save a figure atomically (render to memory, then rename)."""
    import io

    from .artifacts import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())


def _frustum_footprint(cam2world: np.ndarray, fov_h: float, far_draw: float) -> np.ndarray:
    """(4, 2) xy polygon of a camera's horizontal view wedge, drawn to far_draw metres."""
    th = np.tan(fov_h / 2)
    local = np.array([[0, 0, 0], [-th * far_draw, 0, far_draw], [th * far_draw, 0, far_draw], [0, 0, 0]])
    return geometry.transform_points(cam2world, local)[:, :2]


def plot_plan(op_dir: Path, cfg: RunConfig, out: Path) -> Path | None:
    """Top-down plan of one op: floor, obstacles (height band), envelope footprint, candidates, chosen frusta, paths."""
    plt = _mpl()
    run_dir = op_dir.parent.parent
    scene_p = run_dir / "bim" / "scene.json"
    traj_p = op_dir / "trajectory.npz"
    if not scene_p.exists() or not traj_p.exists():
        return None
    from .bim.scene import load_scene

    scene = load_scene(run_dir)
    traj = Trajectory.load(traj_p)
    fig, ax = plt.subplots(figsize=(8, 7))
    for poly in scene.floor_polygons:
        ext = np.asarray(poly.exterior.coords)
        ax.fill(ext[:, 0], ext[:, 1], color="#f1efe6", zorder=0)
        ax.plot(ext[:, 0], ext[:, 1], color="#8a8470", lw=1, zorder=1)
        for ring in poly.interiors:
            h = np.asarray(ring.coords)
            ax.fill(h[:, 0], h[:, 1], color="white", zorder=1)
            ax.plot(h[:, 0], h[:, 1], color="#8a8470", lw=1, zorder=1)
    grid_p = op_dir / "env_ogm.npz"
    if grid_p.exists():
        grid = load_grid(grid_p)
        occ2d = band_occupancy(grid, scene.floor_height, cfg.allocate.height_band)
        extent = (grid.origin[0], grid.upper[0], grid.origin[1], grid.upper[1])
        ax.imshow(np.where(occ2d.T, 1.0, np.nan), origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.4,
                  zorder=2, interpolation="nearest")
    env = traj.envelope
    ax.scatter(env[:, 0], env[:, 1], s=1, color="#3b6fb6", alpha=0.25, zorder=3, label="motion envelope G(s)")
    if traj.holds_element:
        c = traj.object_centroids
        ax.plot(c[:, 0], c[:, 1], color="#d1495b", lw=2, zorder=4, label="element centroid path")
    cand_p = op_dir / "candidates.npz"
    if cand_p.exists():
        cand = Candidates.load(cand_p)
        xy = cand.cam2world[:, :2, 3]
        ax.scatter(xy[:, 0], xy[:, 1], s=6, c=cand.coverage, cmap="viridis", vmin=0, vmax=1, zorder=5,
                   label="candidates (colour: C(v))")
    asg_p = op_dir / "assignment.json"
    asg = Assignment.load(asg_p) if asg_p.exists() else None
    if asg is not None:
        for i, cam in enumerate(asg.viewpoints):
            T = np.asarray(cam["cam2world"])
            wedge = _frustum_footprint(T, cfg.camera.fov_h, 2.5)
            ax.fill(wedge[:, 0], wedge[:, 1], color="#edae49", alpha=0.3, zorder=6)
            ax.plot(*T[:2, 3], marker="*", ms=14, color="#edae49", mec="k", zorder=7)
            ax.annotate(f"v{i + 1}", T[:2, 3], xytext=(6, 6), textcoords="offset points", zorder=8)
    if asg is not None:
        for a in asg.assignments:
            start = np.asarray(a["start"])
            ax.plot(*start, marker="o", color="#00798c", ms=7, zorder=7)
            if a.get("camera") is not None and a.get("path"):
                path = np.asarray(a["path"])
                ax.plot(path[:, 0], path[:, 1], color="#00798c", lw=1.8, zorder=7)
                ax.annotate(f"{a['robot']} ({a['path_length']:.2f} m)", start, xytext=(6, -12),
                            textcoords="offset points", color="#00798c", zorder=8)
    base = traj.base2world
    ax.plot(*base[:2, 3], marker="s", ms=10, color="#30343f", zorder=7, label="construction robot base")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{op_dir.name}: plan view")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, markerscale=2)
    path = _save(fig, out)
    plt.close(fig)
    return path


def plot_pareto(op_dir: Path, out: Path) -> Path | None:
    """The Pareto front of coverage against distance, the selected solution marked; for a place the
    solutions are coloured by their AvgVis (Eq. 4), by which the selection ranked them."""
    plt = _mpl()
    par_p = op_dir / "pareto.json"
    if not par_p.exists():
        return None
    par = ParetoSet.load(par_p)
    sols = par.get("solutions", [])
    if not sols:
        return None
    fig, ax = plt.subplots(figsize=(6, 4.5))
    cov = np.array([s["coverage"] for s in sols])
    dist = np.array([s["distance"] for s in sols])
    order = np.argsort(dist)
    ax.step(dist[order], cov[order], where="post", color="#3b6fb6", alpha=0.5)
    sel_p = op_dir / "selection.json"
    sel = Selection.load(sel_p) if sel_p.exists() else None
    avg = None
    if sel is not None and sel.get("ranking_avg_visibility") and sel["ranking_avg_visibility"][0] is not None \
            and len(sel.get("ranking", [])) == len(sols):
        avg = np.full(len(sols), np.nan)
        avg[np.asarray(sel["ranking"], dtype=np.int64)] = sel["ranking_avg_visibility"]
    if avg is not None:
        pts = ax.scatter(dist, cov, c=avg, cmap="viridis", zorder=3, edgecolor="black", lw=0.4,
                         label=f"front ({par.get('method')})")
        fig.colorbar(pts, ax=ax, label="AvgVis(V)")
    else:
        ax.scatter(dist, cov, color="#3b6fb6", zorder=3, label=f"front ({par.get('method')})")
    for key, colour in (("nsga2_solutions", "#d1495b"), ("exact_solutions", "#30343f")):
        other = par.get(key)
        if other:
            ax.scatter([s["distance"] for s in other], [s["coverage"] for s in other], marker="x", color=colour,
                       label=key.replace("_solutions", ""), zorder=4)
    asg_p = op_dir / "assignment.json"
    if asg_p.exists():
        m = Assignment.load(asg_p).metrics
        ax.scatter([m["distance"]], [m["coverage"]], s=160, facecolor="none", edgecolor="#edae49", lw=2.5,
                   zorder=5, label="selected")
    ax.set_xlabel("distance d(V) (m)")
    ax.set_ylabel("coverage C(V)")
    ax.set_title(f"{op_dir.name}: Pareto front")
    ax.legend(fontsize=8)
    path = _save(fig, out)
    plt.close(fig)
    return path


def rendered_visibility(op_dir: Path, solution: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(states, Vis) that `simulate` rendered for this solution's cameras, or None where it did not."""
    p = op_dir / "sim" / "simulation.json"
    if not p.exists():
        return None
    sim = Simulation.load(p)
    vis = sim.get("visibility") or {}
    if sim.get("solution") != solution or "rendered_per_state" not in vis:
        return None
    return np.asarray(sim["states"], dtype=np.int64), np.asarray(vis["rendered_per_state"], dtype=np.float64)


def plot_visibility(op_dir: Path, out: Path) -> Path | None:
    """Vis(G_obj, V) (Eq. 7) state by state for the assigned solution, its mean AvgVis (Eq. 4), and where
    `simulate` ran, the visibility it rendered at its states."""
    plt = _mpl()
    asg_p = op_dir / "assignment.json"
    if not asg_p.exists():
        return None
    asg = Assignment.load(asg_p)
    m = asg.metrics
    vis = m.get("visibility_per_state")
    if not vis:
        return None
    vis = np.asarray(vis)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(np.arange(len(vis)), vis, color="#00798c", label="grid (Eq. 5-7)")
    ax.axhline(m["avg_visibility"], color="#d1495b", ls="--", label=f"AvgVis = {m['avg_visibility']:.3f}")
    rendered = rendered_visibility(op_dir, asg.get("solution"))
    if rendered is not None:
        ax.plot(*rendered, "o", color="#edae49", mec="black", ms=5,
                label=f"rendered (simulate), mean {rendered[1].mean():.3f}")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("trajectory state i")
    ax.set_ylabel("Vis(G_obj, V)")
    ax.set_title(f"{op_dir.name}: visibility of the element")
    ax.legend(fontsize=8, loc="best")
    path = _save(fig, out)
    plt.close(fig)
    return path


def plot_distances(op_dir: Path, out: Path) -> Path | None:
    """Place only: boxplots of the distance from each assigned camera to the element's centroid at every state
    (the paper's §6 figure "Box plot of distances to target object during each operation").

    Camera n's box holds d_n,i = ||Centroid(P_obj, theta_i) - (x_n, y_n, z_n)||, i = 1..K (Eq. 9's terms,
    metres), its mean marked (d(obj, v_n), Eq. 9 for camera n alone) and its standard deviation in the label.
    """
    plt = _mpl()
    traj_p, asg_p = op_dir / "trajectory.npz", op_dir / "assignment.json"
    if not traj_p.exists() or not asg_p.exists():
        return None
    traj = Trajectory.load(traj_p)
    cams = Assignment.load(asg_p).viewpoints
    if not traj.holds_element or not cams:
        return None
    pos = np.array([np.asarray(c["cam2world"], dtype=np.float64)[:3, 3] for c in cams])
    d = object_state_distances(pos, traj.object_centroids)  # (N, K)
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(cams), 4.2))
    labels = [f"v{n + 1}\nsd {row.std():.2f} m" for n, row in enumerate(d)]
    ax.boxplot(list(d), showmeans=True, widths=0.5,
               meanprops={"marker": "D", "markerfacecolor": "#d1495b", "markeredgecolor": "black"},
               medianprops={"color": "#00798c"})
    ax.set_xticks(np.arange(1, len(cams) + 1), labels)
    ax.set_ylabel("distance to the element's centroid (m)")
    ax.set_title(f"{op_dir.name}: distances over {traj.K} states\n(diamond: mean, d(obj, v_n) of Eq. 9)",
                 fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    path = _save(fig, out)
    plt.close(fig)
    return path


def make_report(run_dir: Path | str, cfg: RunConfig, out_dir: Optional[Path] = None) -> list[Path]:
    """Write every picture of the run into ``out_dir`` (default RUN_DIR/report/; summarize gives its staging
    folder, so the pictures land with the summary); returns the files written."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "report" if out_dir is None else Path(out_dir)
    written: list[Path] = []
    for op in op_dirs(run_dir):
        for fn, suffix in ((lambda o, p: plot_plan(o, cfg, p), "plan"), (plot_pareto, "pareto"),
                           (plot_visibility, "visibility"), (plot_distances, "distances")):
            p = fn(op, out_dir / f"{op.name}_{suffix}.png")
            if p is not None:
                written.append(p)
    return written
