"""The CLI's shell: fast start-up without heavy imports, help text from the config models, config-schema."""

import json
import subprocess
import sys

import pytest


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

    from viewsel.config.load import load_config
    from viewsel.geometry.ogm import load_grid

    repo = Path(__file__).resolve().parents[1]
    run = tmp_path / "run"
    res = cli_runner.invoke(cli_app, ["extract-bim", str(repo / "src" / "viewsel" / "examples" / "bim" / "case_study.yaml"), "--out", str(run),
                                      "--config", str(repo / "src" / "viewsel" / "examples" / "case_study.yaml"),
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


# --------------------------------------------------------------------------- results on stdout, logs on stderr


def _viewsel(*args, cwd=None) -> subprocess.CompletedProcess:
    """viewsel as a user runs it, its stdout and stderr piped apart."""
    return subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=900)


def test_version_and_completion(cli_runner, cli_app):
    from viewsel.version import __version__

    res = cli_runner.invoke(cli_app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"viewsel {__version__}"
    res = cli_runner.invoke(cli_app, ["--help"])
    assert "--install-completion" in res.output and "--show-completion" in res.output


@pytest.mark.slow
def test_a_stage_prints_its_result_on_stdout_and_json_on_request(small_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    res = _viewsel("optimize", op)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("optimize 02_place_T1:") and "pybullet build time" not in res.stdout
    # -v, -q and --json after the command as well as before it
    for args in (["optimize", op, "--json", "-q", "-v"], ["--json", "-q", "optimize", op]):
        res = _viewsel(*args)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        doc = json.loads(res.stdout)
        assert doc["ok"] and doc["command"] == "optimize" and doc["target"] == str(op.resolve())
        assert str((op / "pareto.json").resolve()) in doc["outputs"]
    res = _viewsel("filter", op / "nope", "--json")
    assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1
    assert json.loads(res.stdout) == {"ok": False, "error": res.stderr.strip()}


def test_run_all_table_on_stdout_progress_on_stderr_not_wrapped_when_piped(small_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    no_pictures = ("--set", "summarize.pictures=false")  # this test reads what is printed, not the report
    res = _viewsel("run-all", small_run.config, "--out", run, *no_pictures)
    assert res.returncode == 0, res.stderr
    assert "up to date, skipped" in res.stderr and "up to date, skipped" not in res.stdout
    assert "pybullet build time" not in res.stdout + res.stderr
    table = [line for line in res.stdout.splitlines() if line.strip().startswith("T1")]
    assert table and "..." not in table[0] and "…" not in table[0]  # a row whole, not cut at 80 columns
    assert any(len(line) > 80 for line in res.stdout.splitlines())
    res = _viewsel("run-all", small_run.config, "--out", run, "--quiet", "--json", *no_pictures)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    doc = json.loads(res.stdout)
    assert doc["ok"] and doc["command"] == "run-all" and doc["ran"] == [] and len(doc["ops"]) == 2
    assert doc["ops"][1]["name"] == "02_place_T1" and doc["ops"][1]["metrics"]["coverage"] == \
        doc["summary"]["ops"][1]["coverage"]
    assert doc["ops"][1]["files"]["assignment.json"] == str(run / "ops" / "02_place_T1" / "assignment.json")


def test_run_all_says_each_stage_and_op_once(small_run):
    import re

    for line in small_run.output.splitlines():
        m = re.match(r"(\S+): (\S+) \(\d+\.\d s\) (.*)", line)
        if m:
            op, stage, rest = m.groups()
            assert not rest.startswith(f"{stage} {op}:") and not rest.startswith(f"{stage}:"), line


def test_a_missing_op_folder_names_itself(tmp_path, cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["filter", str(tmp_path / "ops" / "07_pick_T9")])
    assert res.exit_code == 2 and str(tmp_path / "ops" / "07_pick_T9") in res.output
    assert "not an op folder" in res.output and "no config given" not in res.output


@pytest.mark.slow
def test_pybullets_banner_stays_off_stdout_when_a_stage_connects(small_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    res = _viewsel("simulate", run / "ops" / "01_pick_T1", "--set", "simulate.max_frames=1", "-q")
    assert res.returncode == 0, res.stderr
    assert "pybullet build time" not in res.stdout + res.stderr
    assert res.stdout.startswith("simulate 01_pick_T1:") and res.stderr == ""


@pytest.mark.parametrize("swallowed", [True, False])
def test_a_signal_a_library_swallowed_still_ends_the_command_as_that_signal(swallowed):
    # SIGTERM during an import that catches BaseException (trimesh's graph engines) came back later as an
    # ImportError, and the command ended in "internal error" with exit 1; the signal is what ended it
    import typer
    from typer.testing import CliRunner

    from viewsel.cli import main as m

    app = typer.Typer()

    @app.command()
    @m._guard
    def work():
        m._state["signal"] = 15
        if swallowed:
            raise ImportError("no graph engines available!")

    try:
        res = CliRunner().invoke(app, [])
    finally:
        m._state["signal"] = None
    assert res.exit_code == 143 and "terminated by SIGTERM" in res.output and "internal error" not in res.output


def test_example_without_a_folder_is_one_line(cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["example", "case_study"])
    assert res.exit_code == 2 and "give the folder to copy case_study into" in res.output
