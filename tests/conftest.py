"""Shared fixtures: the repository root, a typer CliRunner, the CLI app, and the two runs the suite shares.

``case_study`` runs the case study through every stage but adapt and simulate once per
session; ``small_run`` runs a one-frame version of it through run-all, simulate
included. Tests read them and never write into them (copy a run first to change it).
"""

import os
from pathlib import Path
from types import SimpleNamespace

import pytest

REPO = Path(__file__).resolve().parents[1]

# The suite runs two pytest workers on the machine's two cores, so a command's ops run one after another here
# (run-all's --jobs default; the subprocesses the tests start inherit it) unless a test passes --jobs itself.
os.environ.setdefault("VIEWSEL_JOBS", "1")


SUBPROCESS_TIMEOUT = 900.0
"""Seconds a child process of a test may take when the test gives no timeout of its own: a hang fails the test
(``subprocess.TimeoutExpired``) instead of holding CI forever. Every ``subprocess.run``, ``Popen.wait`` and
``Popen.communicate`` of the suite gets it."""


def _bounded_children() -> None:
    import subprocess

    run, wait, communicate = subprocess.run, subprocess.Popen.wait, subprocess.Popen.communicate
    if getattr(run, "_viewsel_bounded", False):
        return

    def bounded_run(*args, timeout=None, **kwargs):
        return run(*args, timeout=SUBPROCESS_TIMEOUT if timeout is None else timeout, **kwargs)

    def bounded_wait(self, timeout=None):
        return wait(self, timeout=SUBPROCESS_TIMEOUT if timeout is None else timeout)

    def bounded_communicate(self, input=None, timeout=None):
        return communicate(self, input=input, timeout=SUBPROCESS_TIMEOUT if timeout is None else timeout)

    bounded_run._viewsel_bounded = True
    subprocess.run = bounded_run
    subprocess.Popen.wait = bounded_wait
    subprocess.Popen.communicate = bounded_communicate


_bounded_children()


SHARED_RUNS = ("case_study", "small_run")

PIPELINE_FIXTURES = frozenset(SHARED_RUNS) | {
    "mixed",                             # test_mixed_fleet: the mixed case study
    "planned",                           # test_plan: a site planned
    "all_solutions_run",                 # test_simulate: every solution of the small run replayed
    "local_sweep",                       # test_sweep
    "fuzz_run", "fuzz_scene",            # test_fuzz: the small run's artifacts, its scene extracted
    "exported",                          # test_export: the small run exported
}
"""Fixtures that run a pipeline: a test using one is marked ``slow`` (docs/testing.md)."""


def pytest_collection_modifyitems(items):
    """Tests that run a pipeline are marked ``slow`` (``make test-fast`` leaves them out): those that use a
    pipeline fixture, and those marked so in their module. Under pytest-xdist (`make test` runs two workers,
    --dist loadgroup) the tests of one shared run go to one worker, so each run is made once."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        if fixtures & PIPELINE_FIXTURES and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)
        for name in SHARED_RUNS:
            if name in fixtures:
                item.add_marker(pytest.mark.xdist_group(name))
                break


def interruptible() -> None:
    """A ``preexec_fn`` for a child a test sends Ctrl-C: it starts with SIGINT at its default, as a terminal starts
    a command, even where pytest itself runs with SIGINT ignored (a background job of a non-interactive shell
    ignores it, and a child inherits that; Python then installs no KeyboardInterrupt handler)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def repo_root() -> Path:
    return REPO


@pytest.fixture
def cli_runner():
    from typer.testing import CliRunner

    return CliRunner()


@pytest.fixture
def cli_app():
    from viewsel.cli.main import app

    return app


@pytest.fixture(scope="session")
def case_study(tmp_path_factory):
    """src/viewsel/examples/case_study.yaml through extract-bim .. allocate (every stage but adapt and simulate) in one run folder.

    Attributes: ``cfg``, ``run_dir``, ``ops`` (the op folders in order) and ``messages`` (each stage's first
    line, by "<op>: <stage>" or the run-level stage's name).
    """
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config
    from viewsel.run.runner import Runner, run_stages
    from viewsel.run.registry import STAGES

    cfg = load_config(REPO / "src" / "viewsel" / "examples" / "case_study.yaml")
    run_dir = tmp_path_factory.mktemp("case_study") / "run"
    messages: dict[str, str] = {}
    runner = Runner(cfg, report=lambda label, seconds, first: messages.__setitem__(label, first))
    run_stages(cfg, run_dir, [s.name for s in STAGES if s.name not in ("simulate", "adapt")], runner=runner)
    return SimpleNamespace(cfg=cfg, run_dir=run_dir, ops=op_dirs(run_dir), messages=messages)


SMALL_SIMULATE = {"max_frames": 3, "scale": 0.25}
"""simulate's settings in the small run: three rendered states, 320 pixels wide."""
SMALL_RUN = {"simulate": SMALL_SIMULATE, "summarize": {"pictures": True}}
"""The small run's config changes: a short replay, and the report's pictures (the report, view and export tests
read them)."""


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """The small scene (synthetic.make_small_config: T1 from M1, two ops) through `viewsel run-all`.

    Attributes: ``config`` (its path), ``run_dir``, ``output`` (what run-all printed).
    """
    from typer.testing import CliRunner

    from synthetic import make_small_config
    from viewsel.cli.main import app

    tmp = tmp_path_factory.mktemp("small")
    config = make_small_config(tmp, SMALL_RUN)
    run_dir = tmp / "run"
    res = CliRunner().invoke(app, ["run-all", str(config), "--out", str(run_dir)])
    assert res.exit_code == 0, res.output
    return SimpleNamespace(config=config, run_dir=run_dir, output=res.output)
