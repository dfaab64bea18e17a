"""`viewsel example` and the wheel: the shipped examples copy out and load, and a built wheel holds the API, the
CLI, the robots and every example's config and BIM (so `pip install viewsel && viewsel example case_study x &&
viewsel run-all x/case_study.yaml` needs nothing else; `make wheel-check` runs exactly that in a fresh venv)."""

import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_examples_list_and_copy_out(tmp_path, cli_runner, cli_app):
    from viewsel.config.load import load_config

    res = cli_runner.invoke(cli_app, ["example"])
    names = res.output.split()
    assert res.exit_code == 0 and names[0] == "case_study" and "Sp-1" in names and "D-1" in names and len(names) == 13
    res = cli_runner.invoke(cli_app, ["example", "Sp-1", str(tmp_path / "x")])
    assert res.exit_code == 0, res.output
    cfg = load_config(tmp_path / "x" / "Sp-1.yaml")
    assert cfg.bim_path == (tmp_path / "x" / "bim" / "Sp-1.3dm").resolve() or cfg.bim_path.samefile(
        tmp_path / "x" / "bim" / "Sp-1.3dm")
    assert (tmp_path / "x" / "bim" / "Sp-1.3dm").read_bytes() == (REPO / "src" / "viewsel" / "examples" / "bim" / "Sp-1.3dm").read_bytes()
    res = cli_runner.invoke(cli_app, ["example", "Sp-1", str(tmp_path / "x")])
    assert res.exit_code == 2 and "exists; pass --overwrite" in res.output
    assert cli_runner.invoke(cli_app, ["example", "Sp-1", str(tmp_path / "x"), "--overwrite"]).exit_code == 0
    res = cli_runner.invoke(cli_app, ["example", "Sp-9", str(tmp_path / "y")])
    assert res.exit_code == 2 and "no example 'Sp-9'; the examples are case_study, L-1" in res.output


def test_the_wheel_holds_the_api_the_robots_and_the_examples(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                          str(tmp_path), str(REPO)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    wheel = next(tmp_path.glob("viewsel-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    want = {"viewsel/__init__.py", "viewsel/cli/main.py", "viewsel/run/registry.py", "viewsel/visibility/fancast.py",
            "viewsel/robots/urdf/kr60_3_tracked.urdf", "viewsel/robots/urdf/turtlebot3_omx_d435.urdf",
            "viewsel/examples/case_study.yaml", "viewsel/examples/bim/case_study.3dm",
            "viewsel/examples/paper_tables.yaml", "viewsel/tools/experiments.py", "viewsel/tools/viewer.py"}
    want |= {f"viewsel/examples/scenarios/{p.name}" for p in (REPO / "src" / "viewsel" / "examples" / "scenarios").glob("*.yaml")}
    want |= {f"viewsel/examples/bim/{p.name}" for p in (REPO / "src" / "viewsel" / "examples" / "bim").glob("*.3dm")}
    want |= {f"viewsel/examples/adapt/{p.name}" for p in (REPO / "src" / "viewsel" / "examples" / "adapt").glob("*.yaml")}
    # every package of the source tree, each module of it
    want |= {p.relative_to(REPO / "src").as_posix() for p in (REPO / "src" / "viewsel").rglob("*.py")
             if "__pycache__" not in p.parts}
    assert want <= names, sorted(want - names)
    assert not [n for n in names if n.startswith(("tests/", "src/", "runs/"))]
