"""Report pictures: a plan view and a Pareto front per op, drawn from the files the stages wrote."""

import numpy as np

from synthetic import make_synthetic_op, make_synthetic_poses, write_config, run_stage
from viewsel.report import pictures
from viewsel.config.load import load_config


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_report_draws_plan_and_front(tmp_path):

    op = make_synthetic_op(tmp_path, kind="place")
    make_synthetic_poses(op, n=300)
    cfg = load_config(write_config(op.parent.parent, {"optimize": {"allow_below_threshold": True}}))
    run_stage("filter", op, cfg)
    run_stage("optimize", op, cfg)
    written = pictures.make_report(op.parent.parent, cfg)
    names = sorted(p.name for p in written)
    assert names == ["01_place_T1_funnel.png", "01_place_T1_funnel.svg", "01_place_T1_pareto.png",
                     "01_place_T1_pareto.svg", "01_place_T1_plan.png", "01_place_T1_plan.svg", "index.html"]
    for p in written:
        if p.suffix == ".png":
            w, h = _png_size(p)
            assert w > 300 and h > 200


def test_report_skips_ops_without_inputs(tmp_path):
    op = make_synthetic_op(tmp_path, kind="pick")
    cfg = load_config(write_config(op.parent.parent))
    (op / "trajectory.npz").unlink()
    assert [p.name for p in pictures.make_report(op.parent.parent, cfg)] == ["index.html"]  # the page, no picture


def test_frustum_footprint_points_along_optical_axis():
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # optical axis along world +x
    wedge = pictures._frustum_footprint(T, np.radians(90), 2.0)
    assert np.allclose(wedge[0], [0, 0]) and np.allclose(sorted(wedge[1:3, 1]), [-2, 2])
    assert np.allclose(wedge[1:3, 0], 2.0)


def test_rendered_visibility_is_drawn_only_for_the_simulated_solution(tmp_path):
    from viewsel.io.files import write_json

    op = make_synthetic_op(tmp_path, kind="place", K=12)
    assert pictures.rendered_visibility(op, 0) is None  # not simulated
    (op / "sim").mkdir()
    write_json(op / "sim" / "simulation.json", "simulation",
               {"solution": 2, "states": [0, 5, 10], "cameras": [{"index": 0, "cam2world": np.eye(4).tolist()}],
                "visibility": {"rendered_per_state": [0.5, 0.75, 1.0], "rendered_per_camera": [[0.5, 0.75, 1.0]],
                               "rendered_avg": 0.75}})
    states, vis = pictures.rendered_visibility(op, 2)
    assert states.tolist() == [0, 5, 10] and vis.tolist() == [0.5, 0.75, 1.0]
    assert pictures.rendered_visibility(op, 0) is None  # another solution's cameras were rendered
    write_json(op / "assignment.json", "assignment",
               {"solution": 2, "viewpoints": [], "assignments": [], "total_cost": 0.0,
                "metrics": {"coverage": 1.0, "distance": 2.0, "avg_visibility": 0.6,
                            "visibility_per_state": [0.6] * 12}})
    w, h = _png_size(pictures.plot_visibility(op, tmp_path / "vis.png"))
    assert w > 300 and h > 200


def _write_assignment(op, cam2world):
    from viewsel.io.files import write_json

    cams = [{"candidate": n, "cam2world": T.tolist(), "base": [float(T[0, 3]), float(T[1, 3]), 0.0],
             "arm": [0.0] * 4, "d_envelope": 2.0} for n, T in enumerate(cam2world)]
    write_json(op / "assignment.json", "assignment",
               {"solution": 0, "viewpoints": cams, "assignments": [], "total_cost": 0.0,
                "metrics": {"coverage": 1.0, "distance": 2.0}})


def test_distances_picture_for_a_place_and_not_for_a_pick(tmp_path):
    from synthetic import look_at

    eyes = np.array([[3.0, -2.0, 0.4], [-2.5, 2.5, 0.5]])
    written = {}
    for kind in ("place", "pick"):
        op = make_synthetic_op(tmp_path / kind, kind=kind, K=12)
        _write_assignment(op, look_at(eyes, np.zeros(3)))
        cfg = load_config(write_config(op.parent.parent))
        written[kind] = sorted(p.name for p in pictures.make_report(op.parent.parent, cfg))
    assert "01_place_T1_distances.png" in written["place"]
    assert not any(name.endswith("_distances.png") for name in written["pick"])
    w, h = _png_size(tmp_path / "place" / "run" / "report" / "01_place_T1_distances.png")
    assert w > 200 and h > 200
    # without assigned cameras there is nothing to draw
    op = make_synthetic_op(tmp_path / "bare", kind="place", K=12)
    assert pictures.plot_distances(op, tmp_path / "d.png") is None


def test_the_index_page_shows_every_picture_and_frame_with_working_links(small_run, tmp_path, cli_runner, cli_app):
    import re
    import shutil

    from PIL import Image

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    res = cli_runner.invoke(cli_app, ["summarize", str(run)])
    assert res.exit_code == 0, res.output
    report = run / "report"
    page = (report / "index.html").read_text()
    links = re.findall(r"(?:src|href)='([^'#]+)'", page)
    assert links and all((report / link).resolve().is_file() for link in links), \
        [link for link in links if not (report / link).resolve().is_file()]
    pngs = sorted(p.name for p in report.glob("*.png") if "_cam" not in p.name)
    assert pngs and all(name in links for name in pngs)  # every picture on the page
    assert all((report / name).with_suffix(".svg").read_text().lstrip().startswith("<?xml") for name in pngs)
    assert "02_place_T1_funnel.png" in pngs and "<th>AvgVis(V)</th>" in page
    assert "../ops/02_place_T1/allocation.png" in links and "../ops/02_place_T1/sim/cam1.gif" in links
    depth = sorted(report.glob("02_place_T1_cam1_*_depth.png"))
    assert len(depth) == 3 and Image.open(depth[0]).mode in ("RGB", "RGBA")  # a false-colour view, not 16-bit
    assert re.search(r"v1, state \d+: depth \(0-10 m; black: no hit\)", page)


def test_an_unchanged_op_keeps_its_pictures_and_a_changed_one_is_drawn_again(tmp_path, monkeypatch):
    """report/.pictures.json: a second report of the same files copies every picture (nothing drawn, the same
    bytes); a changed op file, a missing picture, another config or a record that does not read redraw."""

    op = make_synthetic_op(tmp_path, kind="place")
    make_synthetic_poses(op, n=200)
    run_dir = op.parent.parent
    cfg = load_config(write_config(run_dir, {"optimize": {"allow_below_threshold": True}}))
    run_stage("filter", op, cfg)
    run_stage("optimize", op, cfg)
    first = {p.name: p.read_bytes() for p in pictures.make_report(run_dir, cfg)}
    drawn: list[str] = []
    real = pictures.plot_plan

    def counting(o, c, p):
        drawn.append(o.name)
        return real(o, c, p)

    monkeypatch.setattr(pictures, "plot_plan", counting)

    def again(config=cfg):
        staging = tmp_path / f"staging{len(drawn)}_{len(list(tmp_path.iterdir()))}"
        out = {p.name: p.read_bytes() for p in pictures.make_report(run_dir, config, staging)}
        for p in staging.iterdir():  # the staged report lands, as summarize's does
            p.replace(run_dir / "report" / p.name)
        return out

    assert again() == first and drawn == []
    # one of the op's files changes: its pictures are drawn again
    with np.load(op / "poses.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["n_drawn"] = np.int64(arrays["n_drawn"] + 1)
    np.savez(op / "poses.npz", **arrays)
    again()
    assert drawn == [op.name]
    assert again() and drawn == [op.name]  # and then kept again
    (run_dir / "report" / f"{op.name}_plan.svg").unlink()
    again()
    assert drawn == [op.name] * 2
    narrower = cfg.model_copy(update={"camera": cfg.camera.model_copy(update={"fov_h_deg": 60.0})})
    again(narrower)
    assert drawn == [op.name] * 3
    (run_dir / "report" / pictures.DRAWN).write_text("{not json")
    again(narrower)
    assert drawn == [op.name] * 4
    # a record of the right key whose entries are of the wrong shape is no record: drawn again, no crash
    import json

    record = json.loads((run_dir / "report" / pictures.DRAWN).read_text())
    for bad in ({"pictures": [1]}, {"frames": [["a", "b"]]}, {"files": "x"}, {"files": []}):
        (run_dir / "report" / pictures.DRAWN).write_text(json.dumps({op.name: {**record[op.name], **bad}}))
        again(narrower)
    assert drawn == [op.name] * 8

