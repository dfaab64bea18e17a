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
