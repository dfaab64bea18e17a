"""Visibility with intrusions (src/viewsel/adapt/masks.py): the op's masks less what an intrusion hides equal the
masks of the site with the intrusion built in, and an intrusion hides nothing outside its window."""

import numpy as np

from test_visibility import _cfg as visibility_cfg
from test_visibility_mesh import place_op  # noqa: F401  (the fixture: a synthetic place op with a front)
from viewsel.adapt import intrusions, masks
from viewsel.bim.shapes import box_mesh
from viewsel.geometry.transforms import make_transform, rot_z
from viewsel.records.op import Op
from viewsel.visibility import model

WINDOW = [4, 7]


def _pallet(op: Op, cams: np.ndarray) -> dict:
    """A box half-way between the cameras and the element, turned 20 degrees: it hides part of the element."""
    element = op.trajectory.object_points(WINDOW[0]).mean(axis=0)
    between = 0.5 * (cams[:, :3, 3].mean(axis=0) + element)
    return {"kind": "box", "id": "pallet", "center": [float(between[0]), float(between[1]), 0.9],
            "size": [0.5, 0.7, 1.8], "yaw_deg": 20.0, "states": WINDOW}


def _scene(place_op):
    """The op, the mesh model's config, its trajectory, eight candidate cameras, the target points (K, P, 3) and
    the cameras' masks before any intrusion."""
    op = Op(place_op)
    cfg = visibility_cfg(place_op, model="mesh")
    tr = op.trajectory
    cams = op.candidates.cam2world[:8]
    points = np.stack([tr.object_points(k) for k in range(tr.K)])
    before, _ = model.op_visibility(op, cfg, cams)
    return op, cfg, tr, cams, points, before


def _built_in(monkeypatch, vertices: np.ndarray, faces: np.ndarray) -> None:
    """The site with a shape standing in it at every state: its triangles (world) among the op's static ones."""
    real = model.op_static_mesh

    def with_shape(op):
        V, F, parts, files = real(op)
        return (np.concatenate([V, vertices]), np.concatenate([F, np.asarray(faces, dtype=np.int64) + len(V)]),
                np.concatenate([parts, [parts[-1] + len(faces)]]), files)

    monkeypatch.setattr(model, "op_static_mesh", with_shape)


def test_a_box_intrusion_hides_exactly_what_the_box_built_into_the_site_hides(place_op, monkeypatch):
    op, cfg, tr, cams, points, before = _scene(place_op)
    spec = _pallet(op, cams)
    pallet = intrusions.parse_intrusion(spec, "test")
    after = masks.visible_with(before, [pallet], cams, points, tr.t, cfg.visibility.epsilon)
    _built_in(monkeypatch, *box_mesh(spec["size"], make_transform(rot_z(np.radians(spec["yaw_deg"])), spec["center"])))
    built, _ = model.op_visibility(Op(place_op), cfg, cams)
    inside = np.zeros(tr.K, dtype=bool)
    inside[WINDOW[0]:WINDOW[1] + 1] = True
    assert np.array_equal(after[:, inside], built[:, inside])      # the same masks while it stands there
    assert np.array_equal(after[:, ~inside], before[:, ~inside])   # and the op's own elsewhere
    hid = (before & ~after)[:, inside].sum()
    assert hid > 50 and after[:, inside].sum() > 50, (hid, after[:, inside].sum())  # it hides some, not all


def test_hidden_by_leaves_short_segments_and_points_in_front_of_the_shape_seen():
    # a camera at the origin looking along +x; points before, inside-epsilon-of and behind a wall at x = 2
    cam = make_transform(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float).T, [0.0, 0.0, 1.0])
    pts = np.array([[[1.5, 0.0, 1.0], [2.0, 0.0, 1.0], [2.2, 0.0, 1.0], [3.0, 0.0, 1.0], [3.0, 2.0, 1.0]]])
    wall = intrusions.parse_intrusion({"kind": "box", "id": "w", "center": [2.0, 0.0, 1.0], "size": [0.1, 2.0, 2.0]},
                                      "test")
    hidden = masks.hidden_by([wall], cam[None], pts, np.array([0.0]), epsilon=0.1)
    # before the wall: seen; inside it, its near face (x = 1.95) 0.05 m before the point, within epsilon 0.1: seen
    # (Eq. 6); 0.25 m behind its face: hidden; behind it: hidden; the line to (3, 2) passes x = 2 at y = 1.33,
    # beyond the wall's 1 m half width: seen
    assert hidden[0, 0].tolist() == [False, False, True, True, False]
    assert not masks.hidden_by([], cam[None], pts, np.array([0.0]), 0.1).any()


def test_a_standing_worker_hides_what_a_fine_capsule_mesh_built_into_the_site_hides(place_op, monkeypatch):
    """The analytic capsule against a 64-sided capsule mesh standing in the site: the masks differ at most for
    segments passing within the mesh's deviation from the true surface."""
    import trimesh

    from viewsel.geometry.occluders import segment_segment_distance
    from viewsel.visibility.meshcast import segment_rays

    op, cfg, tr, cams, points, before = _scene(place_op)
    box = _pallet(op, cams)
    radius, height = 0.3, 1.8
    spec = {"kind": "person", "id": "w", "path": [box["center"][:2]], "radius": radius, "height": height,
            "states": WINDOW}
    worker = intrusions.parse_intrusion(spec, "test")
    after = masks.visible_with(before, [worker], cams, points, tr.t, cfg.visibility.epsilon)
    mesh = trimesh.creation.capsule(height=height - 2 * radius, radius=radius, count=[64, 64])
    v = np.asarray(mesh.vertices) + [box["center"][0], box["center"][1], height / 2]
    _built_in(monkeypatch, v, mesh.faces)
    built, _ = model.op_visibility(Op(place_op), cfg, cams)
    k0, k1 = WINDOW
    assert np.array_equal(after[:, :k0], before[:, :k0]) and np.array_equal(after[:, k1 + 1:], before[:, k1 + 1:])
    differ = np.argwhere(after[:, k0:k1 + 1] != built[:, k0:k1 + 1])
    deviation = radius * (1 - np.cos(np.pi / 64)) + 1e-6   # the inscribed mesh lies this close inside the surface
    p = np.array([box["center"][0], box["center"][1], radius])
    q = np.array([box["center"][0], box["center"][1], height - radius])
    for c, k, i in differ:
        dirs, _ = segment_rays(cams[c, :3, 3][None], points[k0 + k, i][None], cfg.visibility.epsilon)
        d = segment_segment_distance(cams[c, :3, 3][None], cams[c, :3, 3][None] + dirs, p, q)[0]
        assert radius - deviation <= d <= radius + 1e-9, (c, k, i, d)
    hid = (before & ~after)[:, k0:k1 + 1].sum()
    assert hid > 50 and len(differ) <= 0.02 * hid, (hid, len(differ))


def test_a_point_cloud_hides_what_its_balls_built_into_the_site_hide(place_op, monkeypatch, tmp_path):
    """A cloud of 0.12 m balls (what a depth sensor saw of a stack of boxes) against fine icospheres standing in
    the site: the masks differ at most for segments passing within the spheres' deviation from the true balls."""
    import trimesh

    from viewsel.visibility.meshcast import segment_rays

    op, cfg, tr, cams, points, before = _scene(place_op)
    centre = np.array(_pallet(op, cams)["center"])
    g = np.arange(-0.3, 0.31, 0.15)
    cloud = np.array([[centre[0] + x, centre[1] + y, z] for x in g for y in g for z in (0.4, 0.7, 1.0, 1.3)])
    np.save(tmp_path / "seen.npy", cloud)
    radius = 0.12
    found = intrusions.parse_intrusion({"kind": "points", "id": "stack", "file": "seen.npy", "radius": radius,
                                        "states": WINDOW}, "test", tmp_path)
    after = masks.visible_with(before, [found], cams, points, tr.t, cfg.visibility.epsilon)
    ball = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    V = np.concatenate([np.asarray(ball.vertices) + p for p in cloud])
    F = np.concatenate([np.asarray(ball.faces) + k * len(ball.vertices) for k in range(len(cloud))])
    _built_in(monkeypatch, V, F)
    built, _ = model.op_visibility(Op(place_op), cfg, cams)
    k0, k1 = WINDOW
    assert np.array_equal(after[:, :k0], before[:, :k0]) and np.array_equal(after[:, k1 + 1:], before[:, k1 + 1:])
    differ = np.argwhere(after[:, k0:k1 + 1] != built[:, k0:k1 + 1])
    # an icosphere of 4 subdivisions lies within 0.4% of its radius inside the ball
    edge = np.linalg.norm(ball.vertices[ball.faces[:, 0]] - ball.vertices[ball.faces[:, 1]], axis=1).max()
    deviation = radius - np.sqrt(radius**2 - (edge / np.sqrt(3)) ** 2) + 1e-6
    for c, k, i in differ:
        a = cams[c, :3, 3]
        dirs, _ = segment_rays(a[None], points[k0 + k, i][None], cfg.visibility.epsilon)
        b = a + dirs[0]
        t = np.clip(((cloud - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        d = np.linalg.norm(a + t[:, None] * (b - a) - cloud, axis=1).min()
        assert radius - deviation <= d <= radius + 1e-9, (c, k, i, d)
    hid = (before & ~after)[:, k0:k1 + 1].sum()
    assert hid > 50 and len(differ) <= 0.02 * hid, (hid, len(differ))
