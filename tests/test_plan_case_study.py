"""The case study (src/viewsel/examples/bim/case_study.3dm, src/viewsel/examples/case_study.yaml): its six planned ops (conftest's case_study)."""

import math

import numpy as np

from viewsel.run.folders import op_dirs
from viewsel.io.files import read_json, read_npz
from viewsel.geometry.transforms import rotation_angle


def test_case_study_plans_six_ops(case_study):
    from viewsel.bim.scene import load_scene

    run_dir, message = case_study.run_dir, case_study.messages["plan"]
    dirs = op_dirs(run_dir)
    scene = load_scene(run_dir)
    targets = scene.targets
    assert len(targets) == 3 and len(dirs) == 6
    assert [d.name for d in dirs] == [f"{2 * i + k + 1:02d}_{kind}_{t.name}" for i, t in enumerate(targets)
                                      for k, kind in enumerate(("pick", "place"))]
    last = None
    for d in dirs:
        op = read_json(d / "op.json", "op")
        tr = read_npz(d / "trajectory.npz", "trajectory")
        assert op["K"] == len(tr["q"]) > 1
        if last is not None:
            np.testing.assert_array_equal(last, tr["q"][0])
        last = tr["q"][-1]
        if op["kind"] == "place":
            t = scene.by_name(op["target"])
            obj = tr["object2world"][-1]
            assert np.linalg.norm(obj[:3, 3] - t.object2world[:3, 3]) < 5e-3
            assert rotation_angle(obj[:3, :3], t.object2world[:3, :3]) < math.radians(1)
    assert "6 ops for 3 target(s)" in message
