"""The Python API (src/viewsel/__init__.py, the `viewsel` package): version, a light import that makes open3d importable,
run_all's typed result, one stage again, configs from a file, a dict or a RunConfig."""

import json
import shutil
import subprocess
import sys

import pytest


def test_version_and_a_light_import_that_lets_open3d_import():
    import viewsel
    from viewsel.version import __version__

    assert viewsel.__version__ == __version__
    code = ("import sys, viewsel; heavy = [m for m in ('open3d', 'pybullet', 'ompl', 'pymoo', 'matplotlib') "
            "if m in sys.modules]; print(','.join(heavy)); import open3d; print(open3d.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["open3d"]  # nothing heavy before, open3d itself after


@pytest.mark.slow
def test_run_all_returns_per_op_metrics_and_paths(small_run, tmp_path):
    import viewsel

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    result = viewsel.run_all(small_run.config, out=run)
    assert isinstance(result, viewsel.RunResult) and result.ran == [] and len(result.skipped) == 14
    assert [o.name for o in result.ops] == ["01_pick_T1", "02_place_T1"]
    place = result.ops[1]
    assert isinstance(place, viewsel.OpResult) and place.kind == "place" and place.target == "T1"
    assert place.metrics["coverage"] == result.summary["ops"][1]["coverage"]
    assert place.files["assignment.json"] == run / "ops" / "02_place_T1" / "assignment.json"
    assert place.files["sim"].is_dir()
    json.dumps(result.to_json())  # all JSON data
    # a dict config and a RunConfig with overrides
    cfg = viewsel.load_config(small_run.config, ["visibility.epsilon=0.2"])
    assert cfg.visibility.epsilon == 0.2
    assert viewsel.load_config(cfg, ["visibility.epsilon=0.3"]).visibility.epsilon == 0.3
    assert viewsel.load_config({"bim": "x.yaml"}, ["seed=3"]).seed == 3


def test_run_stage_again_with_another_setting(small_run, tmp_path):
    import viewsel

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    res = viewsel.run_stage("visibility", op, overrides=["visibility.epsilon=0.2"])
    assert isinstance(res, viewsel.StageResult) and res.stage == "visibility" and res.target == op
    assert (op / "selection.json").resolve() in res.outputs and res.message.startswith("visibility")
    assert json.loads((op / "selection.json").read_text())["visibility"]["epsilon"] == 0.2
    with pytest.raises(viewsel.ViewselError, match="no stage 'visibilty'; the stages are extract-bim, plan"):
        viewsel.run_stage("visibilty", op)
    with pytest.raises(viewsel.ViewselError, match="no run_config.yaml; pass config="):
        viewsel.run_stage("plan", tmp_path / "elsewhere")
    assert viewsel.stage_names()[0] == "extract-bim" and viewsel.stage_names()[-1] == "simulate"


def test_sweep_and_experiments_are_callable_and_say_bad_input_in_one_line(tmp_path):
    import viewsel
    from synthetic import make_small_config

    config = make_small_config(tmp_path)
    with pytest.raises(viewsel.ViewselError, match="--grid nope: no such config key"):
        viewsel.sweep(config, ["nope=1,2"], out=tmp_path / "sweep")
    with pytest.raises(viewsel.ViewselError, match="--only nowhere: no such experiment"):
        viewsel.experiments(out=tmp_path / "exp", only=["nowhere"])
    assert "sweep" in viewsel.__all__ and "experiments" in viewsel.__all__
