"""Stage `visibility`: selection by AvgVis / coverage, the files it writes, its errors, and an independent recomputation."""

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest

from synthetic import make_synthetic_op, make_synthetic_poses, write_config, run_stage
from viewsel.geometry import transforms, ogm
from viewsel.visibility import raycast
from viewsel.io.files import read_json, read_npz, write_json, write_npz
from viewsel.config.load import config_from_dict, load_config
from viewsel.io.errors import ViewselError
from viewsel.records.op import Op
from viewsel.visibility import model
from viewsel.selection.problem import avg_visibility_objective

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- a hand-made filter + optimize


def write_candidates_and_front(op_dir: Path, n_candidates: int = 12, n_solutions: int = 8) -> None:
    """candidates.npz from the op's poses (Eq. 3, 8, 9, target coverage by in_view) and a pareto.json of pairs.

    Stands in for `filter` and `optimize`: the best- and some of the worst-covering poses become candidates
    and the front holds pairs of them and a single view, so the stage can be tested without those stages.
    """
    tr = read_npz(op_dir / "trajectory.npz", "trajectory")
    poses = read_npz(op_dir / "poses.npz", "poses")
    fov_h, fov_v = np.radians(87.0), np.radians(58.0)
    env_pts = transforms.envelope_points(tr["box_center"], tr["box_rotation"], tr["box_extent"])
    view = transforms.in_view(env_pts, poses["cam2world"], fov_h, fov_v, 0.28, 10.0)
    order = np.argsort(-view.mean(axis=1), kind="stable")
    seen = order[view.mean(axis=1)[order] > 0]
    pose_index = np.sort(np.concatenate([seen[: n_candidates - n_candidates // 3], seen[-(n_candidates // 3):]]))
    c2w = poses["cam2world"][pose_index]
    mask = view[pose_index]
    pos = c2w[:, :3, 3]
    d_env = np.linalg.norm(pos - env_pts.mean(axis=0), axis=1)
    arrays = dict(pose_index=pose_index, cam2world=c2w, coverage_mask=np.packbits(mask, axis=1),
                  coverage=mask.mean(axis=1), d_envelope=d_env,
                  funnel_names=np.array(["sampled", "collision-free"]), funnel_counts=np.array([len(view), len(pose_index)]))
    place = int(tr["object_index"]) >= 0
    if place:
        obj = int(tr["object_index"])
        corners = transforms.obb_corners(tr["box_center"][:, obj], tr["box_rotation"][:, obj],
                                       np.broadcast_to(tr["box_extent"][obj], (len(tr["box_center"]), 3))).reshape(-1, 3)
        tmask = transforms.in_view(corners, c2w, fov_h, fov_v, 0.28, 10.0)
        centroids = np.einsum("kij,j->ki", tr["object2world"][:, :3, :3], tr["object_points_local"].mean(axis=0)) \
            + tr["object2world"][:, :3, 3]
        arrays.update(target_mask=np.packbits(tmask, axis=1), target_coverage=tmask.mean(axis=1),
                      d_object=np.linalg.norm(pos[:, None] - centroids[None], axis=2).mean(axis=1))
    write_npz(op_dir / "candidates.npz", "candidates", **arrays)
    dist = arrays["d_object"] if place else d_env
    combos = [(0,)] + list(itertools.combinations(range(len(pose_index)), 2))[: n_solutions - 1]
    sols = [{"candidates": list(c), "coverage": float(np.any(mask[list(c)], axis=0).mean()),
             "distance": float(dist[list(c)].mean())} for c in combos]
    write_json(op_dir / "pareto.json", "pareto", {"method": "exact", "solutions": sols, "hypervolume": 0.0,
                                                  "hv_reference": [0.0, 10.0]})


@pytest.fixture
def place_op(tmp_path):
    op = make_synthetic_op(tmp_path, kind="place", K=12, n_object_points=150)
    make_synthetic_poses(op, n=200)
    write_candidates_and_front(op)
    return op


@pytest.fixture
def pick_op(tmp_path):
    op = make_synthetic_op(tmp_path, kind="pick", K=12)
    make_synthetic_poses(op, n=200)
    write_candidates_and_front(op)
    return op


def _cfg(op_dir, **vis):
    """The config of the synthetic ops: their candidates were chosen in the depth camera's view."""
    return config_from_dict({"bim": "scene.yaml", "seed": 7, "camera": {"sensor": "depth"}, "visibility": vis},
                            base_dir=op_dir.parent.parent)


# --------------------------------------------------------------------------- independent recomputation


def check_against_the_equations(op_dir: Path, cfg, n_states: int = 3, n_points: int = 120, seed: int = 0) -> None:
    """Recompute selection.json's numbers from the op's files by Eq. 3, 8, 9, 5-7 and 4, without the stage's code paths.

    Coverage, distances and the cameras' poses are recomputed exactly; visibility with ``visibility.model.state_grid`` (a full
    M(theta_i)) and the plain reference traversal on a subsample of states and points, which must agree with
    the stage's per-point masks up to ties; AvgVis must be the mean of the per-state Vis.
    """
    sel = read_json(op_dir / "selection.json", "selection")
    tr = read_npz(op_dir / "trajectory.npz", "trajectory")
    poses = read_npz(op_dir / "poses.npz", "poses")
    cand = read_npz(op_dir / "candidates.npz", "candidates")
    env = ogm.load_grid(op_dir / "env_ogm.npz")
    cam = cfg.camera
    cams = sel["cameras"]
    c2w = np.array([c["cam2world"] for c in cams])
    pos = c2w[:, :3, 3]
    for c in cams:
        pi = int(cand["pose_index"][c["candidate"]])
        assert np.allclose(c["cam2world"], poses["cam2world"][pi]) and np.allclose(c["base"], poses["base"][pi])
        assert np.allclose(c["arm"], poses["arm"][pi])
    # Eq. 1-3: coverage of the motion envelope by the union of the views
    env_pts = transforms.envelope_points(tr["box_center"], tr["box_rotation"], tr["box_extent"])
    covered = transforms.in_view(env_pts, c2w, cam.fov_h, cam.fov_v, cam.near, cam.far).any(axis=0)
    assert sel["metrics"]["coverage"] == pytest.approx(covered.sum() / len(env_pts), abs=1e-12)
    # Eq. 8: each camera's distance to the envelope centroid
    d_env = np.linalg.norm(pos - env_pts.mean(axis=0), axis=1)
    assert [c["d_envelope"] for c in cams] == pytest.approx(d_env.tolist(), abs=1e-9)
    place = int(tr["object_index"]) >= 0 and len(tr["object_points_local"]) > 0
    if not place:
        assert sel["metrics"]["distance"] == pytest.approx(d_env.mean(), abs=1e-9)
        assert sel["metrics"]["avg_visibility"] is None
        return
    # Eq. 9: mean over states of the distance to the element's point centroid
    local = tr["object_points_local"]
    o2w = tr["object2world"]
    centroids = np.array([transforms.transform_points(T, local).mean(axis=0) for T in o2w])
    d_obj = np.linalg.norm(pos[:, None] - centroids[None], axis=2).mean(axis=1)
    assert [c["d_object"] for c in cams] == pytest.approx(d_obj.tolist(), abs=1e-9)
    assert sel["metrics"]["distance"] == pytest.approx(d_obj.mean(), abs=1e-9)
    # Eq. 4: AvgVis is the mean of the per-state Vis
    vps = np.array(sel["metrics"]["visibility_per_state"])
    assert len(vps) == len(o2w)
    assert sel["metrics"]["avg_visibility"] == pytest.approx(vps.mean(), abs=1e-12)
    npz = read_npz(op_dir / "visibility.npz", "visibility")
    if cfg.visibility.model == "mesh":
        _check_mesh_visibility(op_dir, cfg, sel, npz, cams, c2w, vps, n_states, n_points, seed)
        return
    # Eq. 5-7 on a subsample, with a full per-state grid and the reference traversal
    rows = [int(np.flatnonzero(npz["camera_candidates"] == c["candidate"])[0]) for c in cams]
    stage_vis = npz["visible"][rows].any(axis=0)  # (K, P)
    rng = np.random.default_rng(seed)
    states = rng.choice(len(o2w), size=min(n_states, len(o2w)), replace=False)
    pts_idx = rng.choice(len(local), size=min(n_points, len(local)), replace=False)
    eps = sel["visibility"]["epsilon"]
    agree = total = 0
    for i in states:
        grid_i = model.state_grid(env, tr["box_center"][i], tr["box_rotation"][i], tr["box_extent"])
        ref = raycast.ReferenceCaster(grid_i)
        pts = transforms.transform_points(o2w[i], local[pts_idx])
        mine = np.zeros(len(pts), dtype=bool)
        for T in c2w:
            view = transforms.in_view(pts, T, cam.fov_h, cam.fov_v, cam.near, cam.far)
            hit, vox = ref.first_hits(np.repeat(T[None, :3, 3], len(pts), axis=0), pts)
            measured = np.where(hit[:, None], vox, grid_i.world_to_index(pts))
            d = np.linalg.norm(pts - grid_i.index_to_center(measured), axis=1)
            mine |= view & (d <= eps)
        agree += int(np.sum(mine == stage_vis[i, pts_idx]))
        total += len(pts)
        assert vps[i] == pytest.approx(stage_vis[i].mean(), abs=1e-12)
    assert agree >= 0.99 * total, f"only {agree} of {total} points agree with the reference"


def _check_mesh_visibility(op_dir: Path, cfg, sel: dict, npz: dict, cams: list, c2w: np.ndarray, vps: np.ndarray,
                           n_states: int, n_points: int, seed: int) -> None:
    """Eq. 6-7 on the true geometry (``visibility.model: mesh``), one segment at a time: every standing triangle
    and the held element's triangles by Moller-Trumbore, the robot's link boxes and, with ``occluding_robots``,
    the other selected robots' collision boxes by the slab test. The stage's per-camera masks must match on a
    subsample of states and points, and its per-state Vis of the chosen solution on every point of those states."""
    from references import slab_reference, visible_by_hand

    op = Op(op_dir)
    tr, cam, eps = op.trajectory, cfg.camera, cfg.visibility.epsilon
    sV, sF, _, _ = model.op_static_mesh(op)
    eV, eF, _ = model.op_element_mesh(op)
    centre, rotation, extent = tr.boxes(without_element=True)
    rows = [int(np.flatnonzero(npz["camera_candidates"] == c["candidate"])[0]) for c in cams]
    robots = [[]] * len(cams)
    if sel["visibility"].get("occluding_robots"):
        robots, _ = model.op_robot_boxes(op, cfg, [c["candidate"] for c in cams])
    rng = np.random.default_rng(seed)
    states = rng.choice(tr.K, size=min(n_states, tr.K), replace=False)
    checked = 0
    for i in states:
        pts = tr.object_points(i)
        element = (transforms.transform_points(tr.object2world[i], eV), eF)
        boxes = list(zip(centre[i], rotation[i], extent))
        union = np.zeros(len(pts), dtype=bool)
        for n, T in enumerate(c2w):
            o = T[:3, 3]
            view = transforms.in_view(pts, T, cam.fov_h, cam.fov_v, cam.near, cam.far)
            stage = npz["visible"][rows[n], i]
            assert not stage[~view].any()
            for k in rng.choice(np.flatnonzero(view), size=min(n_points, int(view.sum())), replace=False):
                assert stage[k] == visible_by_hand(o, pts[k], eps, meshes=[(sV, sF), element], boxes=boxes), (i, n, k)
                checked += 1
            seen = stage.copy()
            for m, other in enumerate(robots):  # the other robots standing at their viewpoints
                if m == n or not len(other[0]):
                    continue
                for k in np.flatnonzero(seen):
                    d = pts[k] - o
                    t = min(slab_reference(o, d, c, R, e) for c, R, e in zip(*other))
                    seen[k] = t * np.linalg.norm(d) >= np.linalg.norm(d) - eps
            union |= seen
        assert vps[i] == pytest.approx(union.mean(), abs=1e-12), i
    assert checked > 0


# --------------------------------------------------------------------------- the stage


def test_place_selects_the_solution_with_the_best_avg_visibility_through_the_cli(place_op, cli_runner, cli_app):
    cfg_path = write_config(place_op.parent.parent)
    res = cli_runner.invoke(cli_app, ["visibility", str(place_op), "--config", str(cfg_path)])
    assert res.exit_code == 0, res.output
    assert "AvgVis" in res.output
    sel = read_json(place_op / "selection.json", "selection")
    npz = read_npz(place_op / "visibility.npz", "visibility")
    pareto = read_json(place_op / "pareto.json", "pareto")
    S = len(pareto["solutions"])
    assert npz["visible"].shape == (len(npz["camera_candidates"]), 12, 150)
    assert npz["solution_avg_visibility"].shape == (S,) and npz["solution_vis_per_state"].shape == (S, 12)
    avg = npz["solution_avg_visibility"]
    assert 0.0 < avg.max() <= 1.0 and avg.min() < avg.max(), "the front should differ in visibility"
    assert sel["solution"] == sel["ranking"][0]
    assert sorted(sel["ranking"]) == list(range(S))
    assert avg[sel["solution"]] == avg.max()
    assert sel["ranking_avg_visibility"] == pytest.approx(avg[sel["ranking"]].tolist())
    assert np.all(np.diff(avg[sel["ranking"]]) <= 0)
    assert sel["metrics"]["avg_visibility"] == pytest.approx(avg.max())
    assert [c["candidate"] for c in sel["cameras"]] == pareto["solutions"][sel["solution"]]["candidates"]
    assert sel["visibility"]["epsilon"] == 0.1 and sel["visibility"]["voxel_size"] == pytest.approx(0.1)
    assert 0.0 <= sel["metrics"]["target_coverage"] <= 1.0
    manifest = read_json(place_op / "visibility.manifest.json", "manifest")
    assert manifest["stage"] == "visibility" and manifest["wall_s"] > 0
    assert {Path(o["path"]).name for o in manifest["outputs"]} == {"selection.json", "visibility.npz"}
    check_against_the_equations(place_op, load_config(cfg_path), n_states=3, n_points=150)


def test_pick_selects_the_best_coverage_with_ties_to_smaller_distance_then_indices(pick_op):
    cand = read_npz(pick_op / "candidates.npz", "candidates")
    mask = np.unpackbits(cand["coverage_mask"], axis=1, count=8 * 12 * 4).astype(bool)
    # Three solutions of equal coverage (the same pair in two orders, and a pair with a larger distance) and a worse one.
    pairs = list(itertools.combinations(range(len(mask)), 2))
    cov = {p: np.any(mask[list(p)], axis=0).mean() for p in pairs}
    best = max(cov.values())
    tied = [p for p in pairs if cov[p] == best]
    low = min(pairs, key=lambda p: cov[p])
    d = cand["d_envelope"]
    near = min(tied, key=lambda p: (d[list(p)].mean(), p))
    sols = [list(low), list(near[::-1]), list(near)] + [list(p) for p in tied if p != near][:2]
    write_json(pick_op / "pareto.json", "pareto", {"method": "exact", "solutions": [
        {"candidates": s, "coverage": float(cov[tuple(sorted(s))]), "distance": float(d[s].mean())} for s in sols]})
    msg = run_stage("visibility", pick_op, _cfg(pick_op))
    sel = read_json(pick_op / "selection.json", "selection")
    assert "AvgVis" not in msg
    # Solutions 1 and 2 tie on coverage and distance; their sorted indices tie too, so the earlier one wins.
    assert sel["solution"] == 1 and sel["ranking"][:2] == [1, 2] and sel["ranking"][-1] == 0
    assert sel["selected_by"] == "coverage" and sel["metrics"]["avg_visibility"] is None
    assert "visibility_per_state" not in sel["metrics"] and "d_object" not in sel["cameras"][0]
    assert sel["ranking_avg_visibility"] == [None] * len(sols)
    npz = read_npz(pick_op / "visibility.npz", "visibility")
    assert npz["visible"].shape[2] == 0 and np.isnan(npz["solution_avg_visibility"]).all()
    check_against_the_equations(pick_op, _cfg(pick_op))


def test_same_seed_gives_byte_identical_selection(place_op, tmp_path):
    other = tmp_path / "copy" / "run"
    shutil.copytree(place_op.parent.parent, other)
    other_op = other / "ops" / place_op.name
    run_stage("visibility", place_op, _cfg(place_op))
    run_stage("visibility", other_op, _cfg(other_op))
    first = (place_op / "selection.json").read_bytes()
    assert first == (other_op / "selection.json").read_bytes()
    run_stage("visibility", place_op, _cfg(place_op))
    assert (place_op / "selection.json").read_bytes() == first
    a = read_npz(place_op / "visibility.npz", "visibility")
    b = read_npz(other_op / "visibility.npz", "visibility")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def test_casters_agree_on_the_selection(place_op):
    run_stage("visibility", place_op, _cfg(place_op, model="voxel", raycaster="open3d"))
    fast = read_npz(place_op / "visibility.npz", "visibility")["visible"]
    run_stage("visibility", place_op, _cfg(place_op, model="voxel", raycaster="voxel"))
    exact = read_npz(place_op / "visibility.npz", "visibility")["visible"]
    assert np.mean(fast == exact) > 0.999


def test_candidate_visibility_and_the_avg_visibility_objective_match_the_stage(place_op):
    cfg = _cfg(place_op, occluding_robots=False)  # the objective scores the cameras alone
    run_stage("visibility", place_op, cfg)
    npz = read_npz(place_op / "visibility.npz", "visibility")
    cams = npz["camera_candidates"]
    cand = read_npz(place_op / "candidates.npz", "candidates")
    masks, _ = model.op_visibility(Op(place_op), cfg, cand["cam2world"][cams])
    assert np.array_equal(masks, npz["visible"])
    objective = avg_visibility_objective(masks)
    combos = npz["solution_cameras"][:, :2].copy()
    single = combos[:, 1] < 0
    combos[single, 1] = combos[single, 0]  # a single view is the pair of itself
    assert objective(combos) == pytest.approx(-npz["solution_avg_visibility"], abs=1e-12)


def test_surface_element_model_moves_the_elements_mesh_voxels_instead_of_its_box(place_op):
    from viewsel.bim.scene import load_scene
    from viewsel.geometry.sampling import sample_surface

    cfg = _cfg(place_op, model="voxel", element_model="surface")
    run_stage("visibility", place_op, _cfg(place_op, model="voxel"))
    obb = read_npz(place_op / "visibility.npz", "visibility")["visible"]
    run_stage("visibility", place_op, cfg)
    npz = read_npz(place_op / "visibility.npz", "visibility")
    surf = npz["visible"]
    assert read_json(place_op / "selection.json", "selection")["visibility"]["element_model"] == "surface"
    manifest = read_json(place_op / "visibility.manifest.json", "manifest")
    assert any(i["path"].endswith("meshes/M1.ply") for i in manifest["inputs"])
    # recomputed: the arm's boxes without the element's, and the material's mesh sampled at half a voxel
    tr = read_npz(place_op / "trajectory.npz", "trajectory")
    env = ogm.load_grid(place_op / "env_ogm.npz")
    V, F = load_scene(place_op.parent.parent).by_name("M1").mesh_local()
    keep = np.arange(len(tr["box_extent"])) != int(tr["object_index"])
    cams = read_npz(place_op / "candidates.npz", "candidates")["cam2world"][npz["camera_candidates"]]
    again = model.visibility_masks(env, tr["box_center"][:, keep], tr["box_rotation"][:, keep],
                                     tr["box_extent"][keep], tr["object2world"], tr["object_points_local"], cams,
                                     np.radians(87.0), np.radians(58.0), 0.28, 10.0, 0.10,
                                     element_surface_local=sample_surface(V, F, env.voxel_size / 2))
    assert np.array_equal(again, surf)
    cand = read_npz(place_op / "candidates.npz", "candidates")
    assert np.array_equal(model.op_visibility(Op(place_op), cfg, cand["cam2world"][npz["camera_candidates"]])[0],
                          surf)
    # the synthetic element's mesh is its box: the two models differ only where a slab 0.089 m thick falls
    # into one 0.1 m voxel layer or two
    assert obb.any() and np.mean(obb == surf) > 0.9


def test_surface_element_model_without_a_material_is_a_clear_error(place_op):
    op = read_json(place_op / "op.json", "op")
    op.pop("material")
    write_json(place_op / "op.json", "op", op)
    with pytest.raises(ViewselError, match="element_model"):
        run_stage("visibility", place_op, _cfg(place_op, model="voxel", element_model="surface"))


@pytest.mark.parametrize("kind", ["place", "pick"])
def test_after_the_real_filter_and_optimize_through_the_cli(tmp_path, cli_runner, cli_app, kind):
    op = make_synthetic_op(tmp_path, kind=kind, K=16, n_object_points=160)
    make_synthetic_poses(op, n=250)
    cfg_path = write_config(op.parent.parent)
    for stage in ("filter", "optimize", "visibility"):
        res = cli_runner.invoke(cli_app, [stage, str(op), "--config", str(cfg_path)])
        assert res.exit_code == 0, f"{stage}: {res.output}"
    sel = read_json(op / "selection.json", "selection")
    sol = read_json(op / "pareto.json", "pareto")["solutions"][sel["solution"]]
    assert sel["metrics"]["coverage"] == pytest.approx(sol["coverage"], abs=1e-12)
    assert sel["metrics"]["distance"] == pytest.approx(sol["distance"], abs=1e-9)
    check_against_the_equations(op, load_config(cfg_path), n_states=3, n_points=160)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("missing, stage", [("pareto.json", "optimize"), ("candidates.npz", "filter")])
def test_missing_inputs_name_the_stage_to_run(place_op, cli_runner, cli_app, missing, stage):
    cfg_path = write_config(place_op.parent.parent)
    (place_op / missing).unlink()
    res = cli_runner.invoke(cli_app, ["visibility", str(place_op), "--config", str(cfg_path)])
    assert res.exit_code == 2
    out = res.output.strip().splitlines()
    assert len(out) == 1 and f"viewsel {stage}" in out[0] and missing in out[0]
    assert not (place_op / "selection.json").exists()


def test_empty_front_is_a_clear_error(place_op, cli_runner, cli_app):
    cfg_path = write_config(place_op.parent.parent)
    write_json(place_op / "pareto.json", "pareto", {"method": "exact", "solutions": []})
    res = cli_runner.invoke(cli_app, ["visibility", str(place_op), "--config", str(cfg_path)])
    assert res.exit_code == 2 and "empty" in res.output and "optimize" in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_a_front_naming_unknown_candidates_is_a_clear_error(place_op):
    write_json(place_op / "pareto.json", "pareto", {"method": "exact", "solutions": [
        {"candidates": [0, 999], "coverage": 1.0, "distance": 2.0}]})
    with pytest.raises(ViewselError, match=r"solution 0 has candidates \[0, 999\], expected indices into "
                                           r"candidates.npz's \d+ candidates"):
        run_stage("visibility", place_op, _cfg(place_op))


# --------------------------------------------------------------------------- the case study, end to end


def test_case_study_selections_agree_with_an_independent_recomputation(case_study):
    cfg, ops = case_study.cfg, case_study.ops
    assert ops, "the case study should have ops"
    kinds = set()
    for op in ops:
        kinds.add(read_json(op / "op.json", "op")["kind"])
        check_against_the_equations(op, cfg, n_states=3, n_points=100)
    assert kinds == {"pick", "place"}
