"""The CLI's shell: fast start-up without heavy imports, help text from the config models, config-schema."""

import json
import subprocess
import sys


def test_startup_imports_no_heavy_modules():
    code = (
        "import sys, viewsel.cli.main as m; "
        "m.app; heavy = [x for x in ('open3d', 'pybullet', 'ompl', 'pymoo', 'trimesh', 'rhino3dm', 'ifcopenshell', 'matplotlib') "
        "if x in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_help_lists_stages_and_config_keys(cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["--help"])
    assert res.exit_code == 0
    for cmd in ("extract-bim", "plan", "sample-poses", "filter", "optimize", "visibility", "allocate", "run-all"):
        assert cmd in res.output
    res = cli_runner.invoke(cli_app, ["filter", "--help"])
    assert res.exit_code == 0 and "filter.c_single" in res.output


def test_config_schema_is_json_with_descriptions(cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["config-schema"])
    assert res.exit_code == 0
    schema = json.loads(res.output)
    plan = schema["$defs"]["PlanConfig"]["properties"]["max_joint_step"]
    assert "joint" in plan["description"] and plan["default"] == 0.05


def test_missing_config_is_one_line_exit_2(cli_runner, cli_app, tmp_path):
    res = cli_runner.invoke(cli_app, ["plan", str(tmp_path), "--config", str(tmp_path / "nope.yaml")])
    assert res.exit_code == 2
    assert "config file not found" in res.output and "Traceback" not in res.output


def test_set_overrides_a_key_of_the_config_or_of_the_run_folders(cli_runner, cli_app, tmp_path):
    from pathlib import Path

    from viewsel.pipeline.config import load_config
    from viewsel.pipeline.ogm import load_grid

    repo = Path(__file__).resolve().parents[1]
    run = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["extract-bim", str(repo / "bim_samples" / "case_study.yaml"), "--out", str(run),
                                      "--config", str(repo / "configs" / "case_study.yaml"),
                                      "--set", "extract_bim.voxel_size=0.1", "-s", "visibility.epsilon=0.2",
                                      "-s", "robots.construction.base_position=[0.0, 0.0, 0.0]"])
    assert res.exit_code == 0, res.output
    assert load_grid(run / "bim" / "env_ogm.npz").voxel_size == 0.1
    written = load_config(run / "run_config.yaml")  # the resolved config keeps the overrides
    assert written.extract_bim.voxel_size == 0.1 and written.visibility.epsilon == 0.2
    # a stage on the run folder: its run_config.yaml, then --set on top; a bad key is one line and exit 2
    res = cli_runner.invoke(cli_app, ["plan", str(run), "--set", "plan.max_joint_stp=0.1"])
    assert res.exit_code == 2 and "run_config.yaml with --set plan.max_joint_stp=0.1: unknown key" in res.output
    assert "did you mean 'max_joint_step'" in res.output and "Traceback" not in res.output
    res = cli_runner.invoke(cli_app, ["plan", str(run), "--set", "plan.max_joint_step"])
    assert res.exit_code == 2 and "expected KEY=VALUE" in res.output
    res = cli_runner.invoke(cli_app, ["plan", str(run), "--set", "plan.max_joint_step=[1"])
    assert res.exit_code == 2 and "not valid YAML" in res.output
