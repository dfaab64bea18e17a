"""Ray casting over voxel grids and the visibility of points (Eq. 5-7), on hand-made grids."""

import itertools

import numpy as np
import pytest

from viewsel.geometry import transforms, ogm
from viewsel.visibility import raycast
from viewsel.visibility import model

FOV_H, FOV_V, NEAR, FAR = np.radians(87.0), np.radians(58.0), 0.28, 10.0
EPS = 0.10


# --------------------------------------------------------------------------- helpers


def entry_t(origin_u: np.ndarray, target_u: np.ndarray, voxel: np.ndarray) -> float:
    """Parameter t at which the segment (voxel units) enters the unit box of ``voxel`` (slab method)."""
    d = target_u - origin_u
    lo_t, hi_t = -np.inf, np.inf
    for a in range(3):
        if d[a] == 0:
            if not (voxel[a] <= origin_u[a] <= voxel[a] + 1):
                return np.inf
            continue
        t0, t1 = (voxel[a] - origin_u[a]) / d[a], (voxel[a] + 1 - origin_u[a]) / d[a]
        lo_t, hi_t = max(lo_t, min(t0, t1)), min(hi_t, max(t0, t1))
    return max(lo_t, 0.0) if lo_t <= hi_t + 1e-9 else np.inf


def camera_looking_along_x(position) -> np.ndarray:
    """cam2world of an OpenCV camera at ``position`` whose optical axis is world +x (image x = world -y, y = -z)."""
    R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return transforms.make_transform(R, np.asarray(position, dtype=float))


def box_surface_samples(extent, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform on the surface of a box of full ``extent`` in its own frame, and each one's face (axis, sign)."""
    e = np.asarray(extent, dtype=float)
    areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    face_p = np.repeat(areas / areas.sum() / 2, 2)
    faces = rng.choice(6, size=n, p=face_p)
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * e
    axis, sign = faces // 2, np.where(faces % 2 == 0, -1.0, 1.0)
    pts[np.arange(n), axis] = sign * e[axis] / 2
    return pts, faces


def one_state(center, rotation, extent):
    """A trajectory of one state whose only box is the element itself (so M(theta) holds its surface, Eq. 5)."""
    T = transforms.make_transform(rotation, center)
    return (np.asarray(center, float)[None, None], np.asarray(rotation, float)[None, None],
            np.asarray(extent, float)[None], T[None])


def site_grid() -> ogm.Grid:
    return ogm.empty_grid(np.array([-1.0, -3.0, -0.5]), np.array([5.0, 3.0, 3.5]), 0.05)


# --------------------------------------------------------------------------- the reference traversal


def test_reference_traversal_walks_axis_aligned_and_stops_in_the_target_voxel():
    path = raycast.traverse_reference(np.array([0.5, 0.5, 0.5]), np.array([3.2, 0.5, 0.5]))
    assert path == [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)]
    back = raycast.traverse_reference(np.array([3.2, 0.5, 0.5]), np.array([0.5, 0.5, 0.5]))
    assert back == path[::-1]
    assert raycast.traverse_reference(np.array([1.2, 1.3, 1.4]), np.array([1.7, 1.1, 1.9])) == [(1, 1, 1)]


def test_reference_traversal_is_six_connected_and_ordered_by_entry():
    rng = np.random.default_rng(3)
    for _ in range(50):
        o, t = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
        path = np.array(raycast.traverse_reference(o, t))
        assert np.array_equal(path[0], np.floor(o)) and np.array_equal(path[-1], np.floor(t))
        assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1)
        entries = [entry_t(o, t, v) for v in path]
        assert np.all(np.diff(entries) >= -1e-12) and entries[-1] <= 1.0


def test_first_hit_is_the_first_occupied_voxel_and_ignores_voxels_past_the_target():
    grid = ogm.empty_grid(np.zeros(3), np.ones(3), 0.1)
    grid.occupied[6, 5, 5] = True
    grid.occupied[8, 5, 5] = True
    o, far, near = np.array([[0.05, 0.55, 0.55]]), np.array([[0.95, 0.55, 0.55]]), np.array([[0.55, 0.55, 0.55]])
    for name in raycast.RAYCASTERS:
        caster = raycast.make_caster(name, grid)
        hit, voxel = caster.first_hits(o, far)
        assert hit[0] and voxel[0].tolist() == [6, 5, 5], name
        hit, voxel = caster.first_hits(o, near)
        assert not hit[0] and voxel[0].tolist() == [-1, -1, -1], name
        hit, voxel = caster.first_hits(o, near, extra=np.array([[3, 5, 5]]))
        assert hit[0] and voxel[0].tolist() == [3, 5, 5], name
        # A camera inside an occupied voxel sees that voxel first.
        hit, voxel = caster.first_hits(np.array([[0.85, 0.55, 0.55]]), o)
        assert hit[0] and voxel[0].tolist() == [8, 5, 5], name


# --------------------------------------------------------------------------- fast casters against the reference


@pytest.mark.parametrize("name", ["open3d", "voxel"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_casters_match_the_reference_on_random_grids(name, seed):
    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(12, 30, 3))
    grid = ogm.Grid(rng.random(shape) < rng.uniform(0.01, 0.06), rng.uniform(-2, 2, 3), float(rng.uniform(0.04, 0.2)))
    extra = np.argwhere(rng.random(shape) < 0.01)
    # Rays start and end inside and outside the grid, some in occupied voxels.
    lo, hi = grid.origin - 0.3 * (grid.upper - grid.origin), grid.upper + 0.3 * (grid.upper - grid.origin)
    n = 2500
    origins, targets = rng.uniform(lo, hi, (n, 3)), rng.uniform(lo, hi, (n, 3))
    ref_hit, ref_vox = raycast.ReferenceCaster(grid).first_hits(origins, targets, extra)
    hit, vox = raycast.make_caster(name, grid).first_hits(origins, targets, extra)
    assert 0.2 < ref_hit.mean() < 0.95, "the random grid should block some rays and not others"
    differ = np.flatnonzero((hit != ref_hit) | np.any(vox != ref_vox, axis=1))
    uo = (origins - grid.origin) / grid.voxel_size
    ut = (targets - grid.origin) / grid.voxel_size
    for r in differ:
        # Only exact ties may differ: both voxels entered at the same t (an edge or corner), or a hit at t ~ 1
        # (the target on the boundary of its voxel) that one caster counts and the other does not.
        t_ref = entry_t(uo[r], ut[r], ref_vox[r]) if ref_hit[r] else 1.0
        t_fast = entry_t(uo[r], ut[r], vox[r]) if hit[r] else 1.0
        assert abs(t_ref - t_fast) < 1e-5, (r, ref_vox[r], vox[r], t_ref, t_fast)
    assert len(differ) <= 0.002 * n


@pytest.mark.parametrize("name", ["open3d", "voxel"])
def test_fast_casters_match_the_reference_on_floors_walls_and_box_shells(name):
    rng = np.random.default_rng(7)
    grid = ogm.empty_grid(np.array([-1.0, -1.0, -0.2]), np.array([3.0, 2.0, 1.5]), 0.05)
    grid.occupied[:, :, 3:5] = True  # a two-voxel floor slab: long runs of faces
    grid.occupied[40:42, 5:50, 4:25] = True  # a wall
    grid.occupied[70:75, 20:25, 4:] = True  # a column through the top of the grid
    shells = np.concatenate([
        ogm.obb_surface_voxel_indices(grid, np.array([0.6, 0.4, 0.6]), transforms.rot_z(0.5) @ transforms.rot_x(0.3),
                                      np.array([0.8, 0.3, 0.5])),
        ogm.obb_surface_voxel_indices(grid, np.array([2.2, 1.2, 0.9]), transforms.rot_y(0.7), np.array([0.5, 0.5, 0.5]))])
    n = 3000
    # Cameras anywhere (some inside the shells and the wall), targets near the shells' surfaces.
    origins = rng.uniform(grid.origin, grid.upper, (n, 3))
    centres = np.array([[0.6, 0.4, 0.6], [2.2, 1.2, 0.9]])[rng.integers(0, 2, n)]
    targets = centres + rng.normal(0.0, 0.3, (n, 3))
    ref_hit, ref_vox = raycast.ReferenceCaster(grid).first_hits(origins, targets, shells)
    hit, vox = raycast.make_caster(name, grid).first_hits(origins, targets, shells)
    assert 0.3 < ref_hit.mean() < 0.98
    differ = (hit != ref_hit) | np.any(vox != ref_vox, axis=1)
    assert differ.sum() <= 0.002 * n


# --------------------------------------------------------------------------- visibility (Eq. 6, 7)


def test_points_visible_measures_the_own_voxel_when_nothing_is_hit():
    grid = ogm.empty_grid(np.zeros(3), np.ones(3), 0.1)
    caster = raycast.make_caster("reference", grid)
    o = np.array([[0.05, 0.05, 0.05]])
    p = np.array([[0.81, 0.81, 0.81]])  # own voxel centre 0.85: 0.069 away
    assert model.points_visible(caster, o, p, epsilon=0.1)[0]
    assert not model.points_visible(caster, o, p, epsilon=0.05)[0]
    grid.occupied[4, 4, 4] = True  # on the diagonal, far from the point
    assert not model.points_visible(caster, o, p, epsilon=0.1)[0]


def test_wall_between_camera_and_element_gives_visibility_zero():
    env = site_grid()
    wall = transforms.obb_surface_points(np.array([1.5, 0.0, 1.5]), np.eye(3), np.array([0.1, 6.0, 4.0]), 0.02)
    env.mark_points(wall)
    R = transforms.frame_from_normal([-1.0, 0.0, 0.0])
    bc, br, be, o2w = one_state([3.5, 0.0, 1.2], R, [1.2, 0.089, 2.4])
    local, _ = box_surface_samples([1.2, 0.089, 2.4], 400, np.random.default_rng(0))
    cam = camera_looking_along_x([0.0, 0.0, 1.2])[None]
    vis = model.visibility_masks(env, bc, br, be, o2w, local, cam, FOV_H, FOV_V, NEAR, FAR, EPS)
    points = transforms.transform_points(o2w[0], local)
    assert transforms.in_view(points, cam[0], FOV_H, FOV_V, NEAR, FAR).mean() > 0.8
    assert vis.sum() == 0
    assert np.all(model.combination_visibility(vis, np.array([[0]])) == 0.0)


@pytest.mark.parametrize("name", raycast.RAYCASTERS)
def test_open_view_of_a_frame_thinner_than_epsilon_sees_nearly_all_points_in_view(name):
    env = site_grid()
    extent = [1.2, 0.03, 2.4]
    R = transforms.frame_from_normal([-1.0, 0.0, 0.0])
    bc, br, be, o2w = one_state([3.0, 0.2, 1.3], R, extent)
    local, _ = box_surface_samples(extent, 500, np.random.default_rng(1))
    cam = camera_looking_along_x([0.0, 0.0, 1.2])[None]
    vis = model.visibility_masks(env, bc, br, be, o2w, local, cam, FOV_H, FOV_V, NEAR, FAR, EPS, raycaster=name)
    view = transforms.in_view(transforms.transform_points(o2w[0], local), cam[0], FOV_H, FOV_V, NEAR, FAR)
    assert view.sum() > 300
    assert not np.any(vis[0, 0] & ~view)
    assert vis[0, 0][view].mean() >= 0.95


def test_box_thicker_than_epsilon_shows_its_front_face_and_hides_its_back_face():
    env = site_grid()
    extent = np.array([0.5, 0.8, 0.8])  # 0.5 m deep along the optical axis
    bc, br, be, o2w = one_state([3.0, 0.0, 1.2], np.eye(3), extent)
    local, faces = box_surface_samples(extent, 600, np.random.default_rng(2))
    cam = camera_looking_along_x([0.0, 0.0, 1.2])[None]
    vis = model.visibility_masks(env, bc, br, be, o2w, local, cam, FOV_H, FOV_V, NEAR, FAR, EPS)[0, 0]
    front, back = faces == 0, faces == 1  # the -x face looks at the camera, the +x face away
    assert front.sum() > 50 and back.sum() > 50
    assert vis[front].all()
    assert not vis[back].any()


def test_state_box_voxels_are_the_state_surface_voxels():
    grid = site_grid()
    rng = np.random.default_rng(11)
    extent = rng.uniform(0.05, 1.5, (6, 3))
    boxes = model.StateBoxVoxels(grid, extent)
    for _ in range(4):
        centre = rng.uniform([-1.5, -3.5, -0.8], [5.5, 3.5, 3.8], (6, 3))  # some boxes reach past the grid
        rot = np.stack([transforms.rot_z(a) @ transforms.rot_x(b) for a, b in rng.uniform(-np.pi, np.pi, (6, 2))])
        fast = {tuple(v) for v in boxes.block(centre, rot).cropped(grid).indices()}
        assert fast == {tuple(v) for v in model.state_box_voxels(grid, centre, rot, extent)}
    # the casters take a block where they take indices
    origins = np.tile([[0.0, 0.0, 1.2]], (300, 1))
    targets = rng.uniform([-1.0, -3.0, -0.5], [5.0, 3.0, 3.5], (300, 3))
    block = boxes.block(centre, rot)
    for name in ("reference", "voxel", "open3d"):
        caster = raycast.make_caster(name, grid)
        a, b = caster.first_hits(origins, targets, block), caster.first_hits(origins, targets, block.indices())
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_surface_element_model_sees_through_the_empty_part_of_the_elements_box():
    # an element of two plates 0.38 m apart along the optical axis: a small one in front, a large one behind
    env = site_grid()
    centre = np.array([3.2, 0.0, 1.2])
    plates = [(np.array([-0.19, 0.0, 0.0]), np.array([0.02, 0.2, 0.2])),
              (np.array([0.19, 0.0, 0.0]), np.array([0.02, 1.0, 1.0]))]
    surface = np.concatenate([transforms.obb_surface_points(c, np.eye(3), e, spacing=env.voxel_size / 2)
                              for c, e in plates])
    bc, br, be, o2w = one_state(centre, np.eye(3), [0.4, 1.0, 1.0])  # the element's box (Eq. 5)
    rng = np.random.default_rng(5)
    yz = rng.uniform(-0.45, 0.45, (400, 2))
    local = np.column_stack([np.full(len(yz), 0.18), yz])  # the big plate's face towards the camera
    clear = np.abs(yz).max(axis=1) > 0.2  # outside the small plate's shadow (it spans |y|, |z| < 0.113 there)
    shadow = np.abs(yz).max(axis=1) < 0.08
    cam = camera_looking_along_x([0.0, 0.0, 1.2])[None]
    args = (o2w, local, cam, FOV_H, FOV_V, NEAR, FAR, EPS)
    obb = model.visibility_masks(env, bc, br, be, *args)[0, 0]
    surf = model.visibility_masks(env, bc[:, :0], br[:, :0], be[:0], *args, element_surface_local=surface)[0, 0]
    assert clear.sum() > 100 and shadow.sum() > 5
    assert not obb.any()  # the box's front face is 0.38 m before every point
    assert surf[clear].all() and not surf[shadow].any()


def test_point_outside_the_frustum_is_invisible_even_with_a_clear_ray():
    env = site_grid()
    cam = camera_looking_along_x([0.0, 0.0, 1.2])
    points = np.array([[0.1, 0.0, 1.2],    # in front but nearer than `near`
                       [2.0, 2.9, 1.2],    # 55 deg to the side, beyond fov_h / 2
                       [-0.5, 0.0, 1.2],   # behind the camera
                       [2.0, 0.0, 1.2]])   # in view, as a control
    caster = raycast.make_caster("open3d", env)
    clear = model.points_visible(caster, np.repeat(cam[None, :3, 3], 4, axis=0), points, EPS)
    assert clear.all()
    local = points  # identity pose: the points are their own local coordinates
    bc = np.zeros((1, 0, 3)); br = np.zeros((1, 0, 3, 3)); be = np.zeros((0, 3))
    vis = model.visibility_masks(env, bc, br, be, np.eye(4)[None], local, cam[None], FOV_H, FOV_V, NEAR, FAR, EPS)
    assert vis[0, 0].tolist() == [False, False, False, True]


def test_or_of_per_camera_visibility_equals_the_combination_point_by_point():
    rng = np.random.default_rng(4)
    env = site_grid()
    env.mark_points(transforms.obb_surface_points(np.array([1.6, -0.6, 0.8]), np.eye(3), np.array([0.3, 0.6, 1.6]), 0.02))
    extent = np.array([1.2, 0.089, 2.4])
    K = 3
    centers = np.array([[3.0, 0.0, 1.3], [3.1, 0.1, 1.3], [3.2, 0.2, 1.25]])
    rots = np.stack([transforms.frame_from_normal([-np.cos(a), -np.sin(a), 0.0]) for a in (0.0, 0.2, 0.4)])
    o2w = np.stack([transforms.make_transform(r, c) for r, c in zip(rots, centers)])
    local, _ = box_surface_samples(extent, 300, rng)
    cams = np.stack([camera_looking_along_x([0.0, -0.4, 1.0]), camera_looking_along_x([0.3, 0.9, 1.5])])
    args = (centers[:, None], rots[:, None], extent[None], o2w, local)
    both = model.visibility_masks(env, *args, cams, FOV_H, FOV_V, NEAR, FAR, EPS)
    for c in range(2):
        alone = model.visibility_masks(env, *args, cams[c:c + 1], FOV_H, FOV_V, NEAR, FAR, EPS)
        assert np.array_equal(alone[0], both[c])
    ref = raycast.ReferenceCaster(env)
    expected = np.zeros((K, len(local)), dtype=bool)
    for i in range(K):
        extra = model.state_box_voxels(env, centers[i:i + 1], rots[i:i + 1], extent[None])
        for k, p in enumerate(transforms.transform_points(o2w[i], local)):
            for cam in cams:
                if transforms.in_view(p[None], cam, FOV_H, FOV_V, NEAR, FAR)[0] and \
                        model.points_visible(ref, cam[None, :3, 3], p[None], EPS, extra)[0]:
                    expected[i, k] = True
                    break
    assert np.array_equal(both[0] | both[1], expected)
    assert 0.05 < expected.mean() < 0.95, "the scene should hide some points and show others"
    per_state = model.combination_visibility(both, np.array([[0, 1], [1, -1]]))
    assert np.allclose(per_state[0], expected.mean(axis=1))
    assert np.allclose(per_state[1], both[1].mean(axis=1))


def test_combination_visibility_of_no_points_is_nan():
    out = model.combination_visibility(np.zeros((2, 4, 0), dtype=bool), np.array([[0, 1]]))
    assert out.shape == (1, 4) and np.isnan(out).all()


def test_unknown_caster_is_a_clear_error():
    from viewsel.io.errors import ViewselError

    with pytest.raises(ViewselError, match="visibility.raycaster"):
        raycast.make_caster("magic", site_grid())


def test_avg_visibility_objective_is_minus_avg_vis_and_plugs_into_the_exact_solver():
    from viewsel.selection.problem import ViewSelectionProblem, avg_visibility_objective
    from viewsel.selection import solvers
    rng = np.random.default_rng(5)
    M, K, P = 7, 5, 37
    visible = rng.random((M, K, P)) < rng.uniform(0.1, 0.7, (M, 1, 1))
    objective = avg_visibility_objective(visible)
    combos = np.array(list(itertools.combinations(range(M), 2)))
    expected = model.combination_visibility(visible, combos).mean(axis=1)
    assert np.allclose(objective(combos), -expected, atol=1e-12)
    assert np.allclose(objective(np.arange(M)[:, None]), -visible.mean(axis=(1, 2)), atol=1e-12)
    mask = rng.random((M, 40)) < 0.6
    problem = ViewSelectionProblem(np.packbits(mask, axis=1), 40, rng.uniform(1, 3, M), 2,
                                            extra_objective=objective, extra_name="-avg_visibility")
    result = solvers.solve_exact(problem, coverage_threshold=0.0)
    assert result.F.shape[1] == 3
    every = [np.array(c) for n in (1, 2) for c in itertools.combinations(range(M), n)]
    best_vis = max(-objective(c[None])[0] for c in every)
    assert -result.F[:, 2].min() == pytest.approx(best_vis)
