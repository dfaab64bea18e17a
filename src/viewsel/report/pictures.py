"""Pictures of a run, and the page that shows it at a glance.

``make_report(run_dir, cfg) -> list[Path]`` writes, per op, ``RUN_DIR/report/NN_kind_target_plan``,
``..._pareto``, ``..._funnel`` and, for a place, ``..._visibility`` and ``..._distances``, each as PNG (150 dpi)
and SVG; where `simulate` ran, false-colour views of its depth frames (``..._camN_SSS_depth.png``); and
``index.html``, one static page (no network needed) with Table 3, every picture, the allocation pictures and the
rendered frames with captions. It computes nothing the stages did not already write, except the distances
picture's per-state distances (Eq. 9's terms, ``selection.coverage.object_state_distances``) and the Pareto
picture's cloud of random combinations (their C(V) and d(V), Eq. 3 and 8/9, ``ViewSelectionProblem``). Panels
whose input is missing are left out, so it can be run on a partial run.

An op's pictures are drawn again only when something they could show has changed: ``report/.pictures.json``
keeps, per op, a key (sha256 of viewsel's code, matplotlib's and Pillow's versions, the run config,
bim/scene.json and every file of the op's folder but its manifests, which hold times; not where the run or the
BIM file lie) and the files drawn under it. An op whose key is the one recorded, with all its files in report/,
has them copied instead (so re-running summarize or run-all on an unchanged run, or after a change to one op,
redraws only what changed).
"""

from __future__ import annotations

import hashlib
import io
import html
import json
import shutil
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.bim.scene import load_scene
from viewsel.config.schema import RunConfig
from viewsel.geometry import transforms
from viewsel.geometry.ogm import band_occupancy, load_grid
from viewsel.io.files import atomic_write_bytes
from viewsel.records.arrays import Candidates, Trajectory
from viewsel.records.docs import Assignment, OpInfo, ParetoSet, Selection, Simulation
from viewsel.run.folders import op_dirs
from viewsel.run.provenance import code_version
from viewsel.selection.coverage import object_state_distances
from viewsel.selection.problem import ViewSelectionProblem
from viewsel.report.adaptation import CAPTION as ADAPTATION_CAPTION, plot_adaptation
from viewsel.report.figures import mpl, save_figure
from viewsel.version import __version__


def _frustum_footprint(cam2world: np.ndarray, fov_h: float, far_draw: float) -> np.ndarray:
    """(4, 2) xy polygon of a camera's horizontal view wedge, drawn to far_draw metres."""
    th = np.tan(fov_h / 2)
    local = np.array([[0, 0, 0], [-th * far_draw, 0, far_draw], [th * far_draw, 0, far_draw], [0, 0, 0]])
    return transforms.transform_points(cam2world, local)[:, :2]


def plot_plan(op_dir: Path, cfg: RunConfig, out: Path) -> Path | None:
    """Top-down plan of one op: floor, obstacles (height band), envelope footprint, candidates, chosen frusta, paths."""
    plt = mpl()
    run_dir = op_dir.parent.parent
    scene_p = run_dir / "bim" / "scene.json"
    traj_p = op_dir / "trajectory.npz"
    if not scene_p.exists() or not traj_p.exists():
        return None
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
    # rasterized: in the SVG the envelope's thousands of points are one embedded image (the PNG is unchanged),
    # a third of the picture's drawing time and most of its SVG's size
    ax.scatter(env[:, 0], env[:, 1], s=1, color="#3b6fb6", alpha=0.25, zorder=3, label="motion envelope G(s)",
               rasterized=True)
    if traj.holds_element:
        c = traj.object_centroids
        ax.plot(c[:, 0], c[:, 1], color="#d1495b", lw=2, zorder=4, label="element centroid path")
    cand_p = op_dir / "candidates.npz"
    if cand_p.exists():
        cand = Candidates.load(cand_p)
        xy = cand.cam2world[:, :2, 3]
        pts = ax.scatter(xy[:, 0], xy[:, 1], s=6, c=cand.coverage, cmap="viridis", vmin=0, vmax=1, zorder=5,
                         label="candidate camera positions")
        fig.colorbar(pts, ax=ax, location="bottom", shrink=0.5, pad=0.09, aspect=30,
                     label="C(v) of one candidate (Eq. 11)")
    asg_p = op_dir / "assignment.json"
    asg = Assignment.load(asg_p) if asg_p.exists() else None
    if asg is not None:
        for i, cam in enumerate(asg.viewpoints):
            T = np.asarray(cam["cam2world"])
            wedge = _frustum_footprint(T, cfg.camera.fov_h, 2.5)
            ax.fill(wedge[:, 0], wedge[:, 1], color="#edae49", alpha=0.3, zorder=6,
                    label="chosen cameras' view (2.5 m of it)" if i == 0 else None)
            ax.plot(*T[:2, 3], marker="*", ms=14, color="#edae49", mec="k", zorder=7, ls="none",
                    label="chosen viewpoints v1, v2, ..." if i == 0 else None)
            ax.annotate(f"v{i + 1}", T[:2, 3], xytext=(8, 8), textcoords="offset points", zorder=8,
                        fontweight="bold", bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                                                 "alpha": 0.8})
        labelled = set()
        for n, a in enumerate(asg.assignments):
            start = np.asarray(a["start"])
            flying = a.get("flight_path") is not None
            col = "#8f2d56" if flying else "#00798c"
            key = "drone" if flying else "ground"
            ax.plot(*start, marker="^" if flying else "o", color=col, ms=8 if flying else 7, zorder=7, ls="none",
                    label=(("drones' starts" if flying else "supervising robots' starts")
                           if key not in labelled else None))
            if a.get("camera") is not None and a.get("path"):
                path = np.asarray(a["path"])
                ax.plot(path[:, 0], path[:, 1], color=col, lw=1.8, zorder=7, ls="--" if flying else "-",
                        label=(("their flights, seen from above" if flying else "their paths (allocate)")
                               if key not in labelled else None))
            labelled.add(key)
            alt = f", at {a['altitude']:.1f} m" if flying and a.get("camera") is not None else ""
            ax.annotate(f"{a['robot']} ({a['path_length']:.2f} m{alt})", start, xytext=(8, -14),
                        textcoords="offset points", color=col, zorder=8,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
    base = traj.base2world
    ax.plot(*base[:2, 3], marker="s", ms=10, color="#30343f", zorder=7, label="construction robot base")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{op_dir.name}: plan view")
    from matplotlib.patches import Patch

    handles, _ = ax.get_legend_handles_labels()
    if grid_p.exists():
        handles.append(Patch(color="#8c8c8c", label="obstacles in the robots' height band"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, markerscale=1.0)
    path = save_figure(fig, out)
    plt.close(fig)
    return path


def plot_pareto(op_dir: Path, out: Path) -> Path | None:
    """The Pareto front of coverage against distance, the selected solution marked; for a place the
    solutions are coloured by their AvgVis (Eq. 4), by which the selection ranked them."""
    plt = mpl()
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
    cloud = _random_combinations(op_dir, len(sols[0]["candidates"]))
    if cloud is not None:
        ax.scatter(cloud[1], cloud[0], s=4, color="#b8b8b8", alpha=0.5, zorder=1, lw=0, rasterized=True,
                   label=f"{len(cloud[0])} random combinations (dominated)")  # one image in the SVG, as G(s)
    threshold = par.get("coverage_threshold")
    if threshold is not None:
        ax.axhline(threshold, color="#d1495b", ls=":", lw=1.2, zorder=2,
                   label=f"coverage threshold {threshold:g} (optimize.coverage_threshold)")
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
    path = save_figure(fig, out)
    plt.close(fig)
    return path


def _random_combinations(op_dir: Path, n_cameras: int, n: int = 2000, seed: int = 0):
    """(C(V), d(V)) of ``n`` random combinations of ``n_cameras`` distinct candidates (the cloud the front
    bounds), or None without candidates.npz."""
    cand_p = op_dir / "candidates.npz"
    if not cand_p.exists():
        return None
    cand = Candidates.load(cand_p)
    info = OpInfo.load(op_dir / "op.json")
    if cand.M < n_cameras:
        return None
    problem = ViewSelectionProblem(cand.coverage_mask, 8 * int(info["K"]) * int(info["L"]), cand.distance,
                                   n_cameras)
    rng = np.random.default_rng(seed)
    combos = np.argsort(rng.random((n, cand.M)), axis=1)[:, :n_cameras]
    return problem.coverage(combos), problem.distance(combos)


def plot_funnel(op_dir: Path, out: Path) -> Path | None:
    """The filter funnel (candidates.npz's funnel): how many poses each step of sample-poses and filter kept."""
    plt = mpl()
    cand_p = op_dir / "candidates.npz"
    if not cand_p.exists():
        return None
    funnel = Candidates.load(cand_p).funnel()
    if not funnel:
        return None
    names, counts = list(funnel), np.array(list(funnel.values()))
    fig, ax = plt.subplots(figsize=(6.5, 0.5 + 0.42 * len(names)))
    y = np.arange(len(names))[::-1]
    ax.barh(y, np.maximum(counts, 0.8), color="#3b6fb6")
    for yi, c in zip(y, counts):
        ax.annotate(f"{c:,}", (c, yi), xytext=(4, 0), textcoords="offset points", va="center", fontsize=8)
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("poses kept (log scale)")
    ax.set_xlim(0.8, max(1, counts.max()) * 3)
    ax.set_title(f"{op_dir.name}: filter funnel", fontsize=10)
    path = save_figure(fig, out)
    plt.close(fig)
    return path


def depth_view(depth_png: Path, out: Path, far: float) -> Path:
    """A false-colour view of a 16-bit depth frame (millimetres along the optical axis, 0 = no hit): turbo from
    0 to ``far`` metres, no hit black, with a colour bar."""
    from PIL import Image

    plt = mpl()
    d = np.asarray(Image.open(io.BytesIO(depth_png.read_bytes())), dtype=np.float64) / 1000.0
    fig, ax = plt.subplots(figsize=(5, 5 * d.shape[0] / max(1, d.shape[1]) + 0.3))
    cmap = plt.get_cmap("turbo").with_extremes(bad="black")
    im = ax.imshow(np.where(d > 0, d, np.nan), cmap=cmap, vmin=0, vmax=far, interpolation="nearest")
    ax.set_axis_off()
    fig.colorbar(im, ax=ax, shrink=0.8, label="depth along the optical axis (m)")
    path = save_figure(fig, out, dpi=100, svg=False)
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
    plt = mpl()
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
    path = save_figure(fig, out)
    plt.close(fig)
    return path


def plot_distances(op_dir: Path, out: Path) -> Path | None:
    """Place only: boxplots of the distance from each assigned camera to the element's centroid at every state
    (the paper's §6 figure "Box plot of distances to target object during each operation").

    Camera n's box holds d_n,i = ||Centroid(P_obj, theta_i) - (x_n, y_n, z_n)||, i = 1..K (Eq. 9's terms,
    metres), its mean marked (d(obj, v_n), Eq. 9 for camera n alone) and its standard deviation in the label.
    """
    plt = mpl()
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
    path = save_figure(fig, out)
    plt.close(fig)
    return path


def make_report(run_dir: Path | str, cfg: RunConfig, out_dir: Optional[Path] = None,
                table: Optional[tuple[list[str], list[list[str]]]] = None) -> list[Path]:
    """Write every picture of the run and ``index.html`` into ``out_dir`` (default RUN_DIR/report/; summarize
    gives its staging folder, so the pictures land with the summary; ``table``: Table 3's header and rows for
    the page); returns the files written."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "report" if out_dir is None else Path(out_dir)
    previous = _drawn(run_dir / "report")
    record: dict[str, dict] = {}
    written: list[Path] = []
    sections = []
    for op in op_dirs(run_dir):
        key = _op_key(run_dir, op, cfg)
        old = previous.get(op.name)
        if old is not None and old["key"] == key and _reuse(run_dir / "report", out_dir, old["files"]):
            pictures = [tuple(p) for p in old["pictures"]]
            frames = [tuple(f) for f in old["frames"]]
            files = list(old["files"])
        else:
            pictures = []
            for fn, suffix in ((lambda o, p: plot_plan(o, cfg, p), "plan"), (plot_pareto, "pareto"),
                               (plot_funnel, "funnel"), (plot_visibility, "visibility"),
                               (plot_distances, "distances"), (plot_adaptation, "adaptation")):
                p = fn(op, out_dir / f"{op.name}_{suffix}.png")
                if p is not None:
                    pictures.append((p.name, _CAPTIONS[suffix]))
            frames = _frames(run_dir, op, out_dir, cfg.camera.far)
            files = [n for name, _ in pictures for n in (name, Path(name).with_suffix(".svg").name)]
            files += [f for f, _, _ in frames if not f.startswith("../")]
        written += [out_dir / f for f in files]
        record[op.name] = {"key": key, "files": files, "pictures": pictures, "frames": frames}
        sections.append((op, pictures, frames))
    written.append(_index(cfg.run_name, out_dir, sections, table))
    atomic_write_bytes(out_dir / DRAWN, (json.dumps(record, indent=1, sort_keys=True) + "\n").encode("utf-8"))
    return written


DRAWN = ".pictures.json"
"""report/'s record of what each op's pictures were drawn from (see the module docstring)."""


def _op_key(run_dir: Path, op: Path, cfg: RunConfig) -> str:
    """sha256 of everything an op's pictures can show: viewsel's code, matplotlib's and Pillow's versions, the run
    config, bim/scene.json and every file of the op's folder but its manifests (hex str)."""
    import matplotlib
    import PIL

    h = hashlib.sha256()
    h.update(f"{code_version()}\0{matplotlib.__version__}\0{PIL.__version__}\0".encode())
    # where the run and the BIM file lie is no part of a picture: the config without its bim path, scene.json
    # without its source file (the BIM's content reaches the pictures through scene.json and the op's files)
    h.update(json.dumps(cfg.model_dump(mode="json", exclude={"bim"}), sort_keys=True).encode())
    scene = run_dir / "bim" / "scene.json"
    if scene.is_file():
        try:
            doc = json.loads(scene.read_text(encoding="utf-8"))
            doc.get("source", {}).pop("file", None)
            h.update(json.dumps(doc, sort_keys=True).encode())
        except (ValueError, AttributeError):
            h.update(scene.read_bytes())
    for p in sorted(op.rglob("*")):
        if p.is_file() and not p.name.endswith(".manifest.json") and ".staging." not in p.as_posix():
            h.update(f"\0{p.relative_to(op).as_posix()}\0".encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _drawn(report_dir: Path) -> dict:
    """report/.pictures.json of the report there is, or {} (none, or not one this code can read)."""
    try:
        doc = json.loads((report_dir / DRAWN).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}

    def strings(items, n: int) -> bool:
        return isinstance(items, list) and all(
            isinstance(i, list) and len(i) == n and all(isinstance(x, str) for x in i) for i in items)

    def entry(v) -> bool:
        return (isinstance(v, dict) and isinstance(v.get("key"), str) and isinstance(v.get("files"), list)
                and all(isinstance(f, str) for f in v["files"]) and strings(v.get("pictures"), 2)
                and strings(v.get("frames"), 3) and all(name in v["files"] for name, _ in v["pictures"]))

    return doc if isinstance(doc, dict) and all(entry(v) for v in doc.values()) else {}


def _reuse(report_dir: Path, out_dir: Path, files: list) -> bool:
    """Copy ``files`` (names in report/) into ``out_dir``; False, copying nothing, unless every one is there."""
    if not all(isinstance(f, str) and "/" not in f and (report_dir / f).is_file() for f in files):
        return False
    if report_dir.resolve() != out_dir.resolve():
        out_dir.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copyfile(report_dir / f, out_dir / f)
    return True


_CAPTIONS = {"plan": "plan view: floor, obstacles, the motion envelope, candidates, the chosen cameras and the robots' "
                     "paths",
             "pareto": "the Pareto front of coverage against distance, the selected solution ringed",
             "funnel": "how many poses each step of sample-poses and filter kept",
             "visibility": "the element's visibility state by state (grid estimate, and the render where simulate ran)",
             "distances": "each camera's distance to the element over the op",
             "adaptation": ADAPTATION_CAPTION}


def _frames(run_dir: Path, op: Path, out_dir: Path, far: float) -> list[tuple[str, str, str]]:
    """The op's rendered frames for the page, (src relative to report/, caption, kind): per camera its GIF and
    its first, middle and last states' colour frames and false-colour depth views (written into out_dir)."""
    sim_p = op / "sim" / "simulation.json"
    if not sim_p.exists():
        return []
    sim = Simulation.load(sim_p)
    states = sim["states"]
    if not states:
        return []
    picks = sorted({states[0], states[len(states) // 2], states[-1]})
    rel = f"../ops/{op.name}/sim"
    out = []
    for cam in sim["cameras"]:
        n = cam["index"] + 1
        if cam.get("animation") and (op / "sim" / cam["animation"]).exists():
            out.append((f"{rel}/{cam['animation']}", f"v{n}: the op from camera {n}, every rendered state", "gif"))
        for s in picks:
            colour = op / "sim" / "frames" / f"cam{n}_{s:03d}.png"
            depth = op / "sim" / "frames" / f"cam{n}_{s:03d}_depth.png"
            if colour.exists():
                out.append((f"{rel}/frames/{colour.name}", f"v{n}, state {s}: colour", "frame"))
            if depth.exists():
                name = f"{op.name}_cam{n}_{s:03d}_depth.png"
                depth_view(depth, out_dir / name, far)
                out.append((name, f"v{n}, state {s}: depth (0-{far:g} m; black: no hit)", "frame"))
    return out


def _index(run_name: str, out_dir: Path, sections, table) -> Path:
    """report/index.html: Table 3, then per op its pictures, the allocation picture and the rendered frames."""

    esc = html.escape
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>viewsel: {esc(run_name)}</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}td:first-child{text-align:left}"
             "figure{display:inline-block;margin:6px;vertical-align:top;max-width:46%}figure img{max-width:100%}"
             "figure.frame{max-width:23%}figcaption{font-size:0.85em;color:#444}"
             "nav a{margin-right:1em}</style></head><body>",
             f"<h1>viewsel run {esc(run_name)}</h1>",
             f"<p>viewsel {esc(__version__)}; every picture also as SVG (the same name, .svg).</p>",
             "<nav>" + "".join(f"<a href='#{esc(op.name)}'>{esc(op.name)}</a>" for op, _, _ in sections) + "</nav>"]
    if table is not None:
        header, rows = table
        parts.append("<h2>Table 3: distance (m) and coverage / visibility</h2><table><tr>"
                     + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>"
                     + "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
                     + "</table>")
    for op, pictures, frames in sections:
        parts.append(f"<h2 id='{esc(op.name)}'>{esc(op.name)}</h2>")
        for name, caption in pictures:
            parts.append(f"<figure><a href='{esc(name)}'><img src='{esc(name)}' alt='{esc(caption)}'></a>"
                         f"<figcaption>{esc(caption)}</figcaption></figure>")
        if (op / "allocation.png").exists():
            src = f"../ops/{op.name}/allocation.png"
            parts.append(f"<figure><img src='{esc(src)}' alt='allocation'><figcaption>allocation: the 2D grid, "
                         "the robots' starts, paths and goals (allocate)</figcaption></figure>")
        if frames:
            parts.append("<h3>rendered views (simulate)</h3>")
            for src, caption, kind in frames:
                parts.append(f"<figure class='frame'><img src='{esc(src)}' alt='{esc(caption)}'>"
                             f"<figcaption>{esc(caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    return atomic_write_bytes(out_dir / "index.html", "\n".join(parts).encode("utf-8"))
