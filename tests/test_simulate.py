"""simulate: the renderer agrees with viewsel's OpenCV camera model; rendered visibility follows Eq. 6."""

import numpy as np
import pytest

from viewsel.pipeline import geometry, simulate
from viewsel.pipeline.config import config_from_dict
from viewsel.pipeline.robots.pybullet_render import Intrinsics, add_visual_mesh, render_view, set_color
from viewsel.pipeline.robots.pybullet_world import World

# OpenCV camera at (1, 2, 0.5) looking along world +x (camera x = world -y, camera y = world -z).
CAM = geometry.make_transform(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [1.0, 2.0, 0.5])
K = Intrinsics(640, 360, 318.0, 300.0, 300.0, 170.0)


def _box(world, name, extent, pose):
    import trimesh

    m = trimesh.creation.box(extents=extent)
    return add_visual_mesh(world, name, m.vertices, m.faces, pose, (1, 0, 0, 1))


def _cfg(**camera):
    return config_from_dict({"bim": "x.yaml", "camera": camera})


@pytest.mark.parametrize("p_cam", [(0.6, -0.3, 4.0), (0.0, 0.5, 3.0), (-0.5, -0.6, 2.0)])
def test_render_projects_like_the_pinhole_model(p_cam):
    p_cam = np.array(p_cam)
    with World() as w:
        body = _box(w, "ball", np.full(3, 0.08), geometry.make_transform(None, geometry.transform_points(CAM, p_cam)))
        set_color(w, body, (1, 0, 0, 1))
        r = render_view(w, CAM, K, 0.28, 10.0)
    v, u = np.nonzero(r.body == body)
    assert len(u) > 10
    assert abs(u.mean() - (K.fx * p_cam[0] / p_cam[2] + K.cx)) < 0.6
    assert abs(v.mean() - (K.fy * p_cam[1] / p_cam[2] + K.cy)) < 0.6
    assert r.depth[v, u].min() == pytest.approx(p_cam[2] - 0.04, abs=0.01)
    px = r.rgb[v, u].astype(int)
    assert np.all(px[:, 0] > px[:, 1] + 60), "the red body is drawn red (shaded by the light)"
    assert np.isinf(r.depth[r.body < 0]).all()


def test_backprojected_depth_lands_on_the_surface():
    with World() as w:
        _box(w, "wall", np.array([0.1, 4.0, 3.0]), geometry.make_transform(None, [4.05, 2.0, 0.5]))
        r = render_view(w, CAM, K, 0.28, 10.0)
    pts, _ = simulate.backproject(r.depth, r.rgb, CAM, K, far=10.0)
    assert len(pts) > 0.5 * K.width * K.height
    assert np.allclose(pts[:, 0], 4.0, atol=0.01), "every return lies on the wall's front face at x = 4"


def test_rendered_visibility_wall_hides_open_view_sees():
    cfg = _cfg(fov_h_deg=90.0, fov_v_deg=60.0)
    elem_pose = geometry.make_transform(geometry.frame_from_normal([-1, 0, 0]), [4.0, 2.0, 0.5])
    rng = np.random.default_rng(0)
    local = np.column_stack([rng.uniform(-0.5, 0.5, 300), np.full(300, -0.02), rng.uniform(-0.5, 0.5, 300)])
    pts = geometry.transform_points(elem_pose, local)
    for wall, expect in ((False, 0.95), (True, 0.0)):
        with World() as w:
            elem = _box(w, "element", np.array([1.1, 0.04, 1.1]), elem_pose)
            if wall:
                _box(w, "wall", np.array([0.05, 3.0, 3.0]), geometry.make_transform(None, [2.5, 2.0, 0.5]))
            r = render_view(w, CAM, K, 0.28, 10.0)
        vis = simulate.render_visibility(pts, CAM, r.depth, r.body, elem, K, cfg)
        assert (vis.mean() >= expect) if not wall else (vis.mean() == 0.0)


def test_rendered_states_always_end_on_the_last_and_respect_the_cap():
    assert simulate.rendered_states(23, 5, 40).tolist() == [0, 5, 10, 15, 20, 22]
    s = simulate.rendered_states(1000, 1, 40)
    assert len(s) == 40 and s[0] == 0 and s[-1] == 999 and np.all(np.diff(s) > 0)


def test_intrinsics_match_the_configured_frustum():
    cfg = _cfg()
    K2 = simulate.intrinsics_for(cfg)
    assert (K2.width, K2.height) == (640, 360)
    assert 2 * np.arctan(K2.width / 2 / K2.fx) == pytest.approx(cfg.camera.fov_h)
    assert 2 * np.arctan(K2.height / 2 / K2.fy) == pytest.approx(cfg.camera.fov_v)


def test_the_site_before_an_op_follows_the_earlier_ops_op_json(tmp_path):
    """A pick takes its material off the rack, a place installs it at its target; simulate reads the ops' records
    from the op folders ahead of its own, plan follows the same records as it plans them."""
    from types import SimpleNamespace

    from viewsel.pipeline.artifacts import write_json
    from viewsel.pipeline.site import op_records, site_before

    objs = {n: SimpleNamespace(name=n) for n in ("M1", "M2", "T1", "T2")}
    scene = SimpleNamespace(materials=[objs["M1"], objs["M2"]], by_name=objs.__getitem__)
    ops = [("pick", "T1", "M2"), ("place", "T1", "M2"), ("pick", "T2", "M1"), ("place", "T2", "M1")]

    def names(site):
        return [m.name for m in site.remaining], [(t.name, m.name) for t, m in site.installed]

    assert names(site_before(scene, ops, 0)) == (["M1", "M2"], [])
    assert names(site_before(scene, ops, 1)) == (["M1"], [])
    assert names(site_before(scene, ops, 2)) == (["M1"], [("T1", "M2")])
    assert names(site_before(scene, ops, 4)) == ([], [("T1", "M2"), ("T2", "M1")])
    for k, (kind, target, material) in enumerate(ops):
        op_dir = tmp_path / "ops" / f"{k + 1:02d}_{kind}_{target}"
        op_dir.mkdir(parents=True)
        write_json(op_dir / "op.json", "op", {"kind": kind, "target": target, "material": material, "K": 2, "L": 1})
    assert op_records(tmp_path) == ops
    assert op_records(tmp_path, before="03_pick_T2") == ops[:2]
