"""The case study (bim_samples/case_study.3dm, configs/case_study.yaml): extract-bim, then plan its six ops."""

import math

import numpy as np
import pytest

from viewsel.pipeline.artifacts import op_dirs, read_json, read_npz
from viewsel.pipeline.geometry import rotation_angle


@pytest.fixture(scope="session")
def case_study_run(tmp_path_factory, repo_root_session):
    from viewsel.pipeline import extract_bim, plan
    from viewsel.pipeline.config import load_config

    config = repo_root_session / "configs" / "case_study.yaml"
    if not config.exists():
        pytest.skip("configs/case_study.yaml does not exist yet")
    cfg = load_config(config)
    if not cfg.bim_path.exists():
        pytest.skip(f"{cfg.bim_path} does not exist yet")
    run_dir = tmp_path_factory.mktemp("case_study") / "run"
    extract_bim.run(run_dir, cfg)
    message = plan.run(run_dir, cfg)
    return run_dir, cfg, message


@pytest.fixture(scope="session")
def repo_root_session():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]


def test_case_study_plans_six_ops(case_study_run):
    from viewsel.pipeline.bim.scene import load_scene

    run_dir, cfg, message = case_study_run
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
