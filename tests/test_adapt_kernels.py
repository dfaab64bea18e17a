"""The compiled intrusion tests (src/viewsel/adapt/kernels.py) answer as the numpy ones of geometry/occluders.py,
Eq. 6's epsilon rule included, and the quick test never drops a pair the exact one would hide."""

import numpy as np
import pytest

from viewsel.adapt import intrusions, kernels, masks
from viewsel.geometry import occluders
from viewsel.visibility.meshcast import segment_rays

T = np.linspace(0.0, 4.9, 50)
SHAPES = {
    "person": {"kind": "person", "id": "w", "path": [[1.0, -1.0], [1.2, 1.5]], "radius": 0.3, "height": 1.8,
               "states": [5, 40]},
    "box": {"kind": "box", "id": "b", "center": [1.0, 0.2, 0.6], "size": [0.8, 1.2, 1.2], "yaw_deg": 25.0},
    "points": {"kind": "points", "id": "p", "file": "cloud.npy", "radius": 0.1},
}


def _intrusion(kind, tmp_path):
    rng = np.random.default_rng(3)
    np.save(tmp_path / "cloud.npy", rng.uniform([0.5, -0.6, 0.2], [1.5, 0.6, 1.6], (300, 3)))
    return intrusions.parse_intrusion(SHAPES[kind], "test", tmp_path)


def _reference(intrusion, origins, targets, states, eps):
    """Every (camera, state, point) through the numpy tests, one state at a time."""
    C, (S, G, Q) = len(origins), targets.shape[:3]
    out = np.zeros((C, S, G, Q), dtype=bool)
    for s, k in enumerate(states):
        a = np.repeat(origins, G * Q, axis=0)
        b = np.tile(targets[s].reshape(-1, 3), (C, 1))
        dirs, clear = segment_rays(a, b, eps)
        out[:, s] = (intrusion.blocks(a, a + dirs, int(k), T) & ~clear).reshape(C, G, Q)
    return out


@pytest.mark.parametrize("kind", sorted(SHAPES))
def test_the_compiled_pass_answers_as_the_numpy_tests(kind, tmp_path):
    rng = np.random.default_rng(11)
    intrusion = _intrusion(kind, tmp_path)
    origins = rng.uniform([-1.5, -2.0, 0.2], [-0.5, 2.0, 1.5], (7, 3))
    states = np.arange(0, 50, 3)
    centres = rng.uniform([2.0, -1.0, 0.3], [3.0, 1.0, 1.8], (len(states), 5, 1, 3))
    targets = centres + rng.normal(0.0, 0.25, (len(states), 5, 6, 3))        # (S, G, Q, 3) groups of points
    full = np.zeros((50,) + targets.shape[1:])
    full[states] = targets
    got = masks.hidden_groups([intrusion], origins, full, T, states, 0.1)
    want = _reference(intrusion, origins, targets, states, 0.1)
    assert np.array_equal(got, want)
    assert 0 < want.sum() < want.size  # it hides some, not all


def test_a_segment_no_longer_than_epsilon_is_never_hidden():
    box = intrusions.parse_intrusion(SHAPES["box"], "test")
    kind, rows, cloud = box.shape_rows(np.array([0]), T)
    target = np.array([[[[1.0, 0.2, 0.6]]]])                                  # inside the box
    near = np.array([[1.0, 0.2, 0.55]])                                       # 5 cm from it
    far = np.array([[-1.0, 0.2, 0.6]])
    one = np.zeros(1, dtype=np.int64)
    hit = [kernels.hidden_pairs(o, target, target[:, :, 0], np.zeros((1, 1)), one, one, one, kind, rows, cloud, 0.1)
           for o in (near, far)]
    assert not hit[0][0, 0] and hit[1][0, 0]


def test_a_capsule_per_segment_equals_one_capsule_at_a_time():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    p, q = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    q[:20] = p[:20]                                                           # some axes that are points
    many = occluders.segment_segment_distance(a, b, p, q)
    one = np.array([occluders.segment_segment_distance(a[i:i + 1], b[i:i + 1], p[i], q[i])[0] for i in range(200)])
    assert np.array_equal(many, one)
