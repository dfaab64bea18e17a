"""The structure the code keeps (the layers themselves: tests/test_layers.py; the equation table: tests/test_docs.py):
one registry drives the CLI, run-all and make, and the repository explains itself: nothing points outside it, every Markdown file its text names is in it."""

import importlib
import inspect
import re
from pathlib import Path

import pytest

from viewsel.run import registry

REPO = Path(__file__).resolve().parents[1]


def test_every_stage_module_has_the_one_run_signature():
    for s in registry.STAGES + (registry.SUMMARIZE,):
        mod = importlib.import_module(f"viewsel.stages.{s.module}")
        params = list(inspect.signature(mod.run).parameters.values())
        assert [p.name for p in params[:3]] == [params[0].name, "cfg", "console"], s.name
        assert params[2].default is None, s.name
        assert all(p.default is not inspect.Parameter.empty for p in params[2:]), s.name


def test_the_cli_has_one_command_per_stage_and_reads_the_registry(cli_app):
    import typer.main

    names = {c.name for c in typer.main.get_command(cli_app).commands.values()}
    assert {s.name for s in registry.STAGES} | {"summarize", "run-all", "config-schema"} <= names


def test_every_stage_section_is_in_the_config():
    from viewsel.config.schema import RunConfig

    for s in registry.STAGES:
        assert s.section in RunConfig.model_fields, s.name


def test_the_makefile_chain_gets_its_stages_from_the_registry(tmp_path):
    import sys

    sys.path.insert(0, str(REPO / "mk"))
    try:
        import config_stamps
    finally:
        sys.path.pop(0)
    from viewsel.config.load import config_from_dict

    cfg = config_from_dict({"bim": "x.yaml", "simulate": {"enabled": False}}, base_dir=tmp_path)
    text = config_stamps.make_vars(cfg, tmp_path / "x.yaml")
    enabled = [s.name for s in registry.OP_STAGES if s.name not in ("simulate", "adapt")]  # both off here
    assert f"OP_STAGES := {' '.join(enabled)}\n" in text
    for s in registry.OP_STAGES:
        assert f"OUT.{s.name} := {s.outputs[0]}\n" in text
    assert "PREV.allocate := assignment.json\n" in text
    assert "sample-poses" not in (REPO / "mk" / "run.mk").read_text().split("define stage_rule")[1]


@pytest.mark.parametrize("path", ["README.md", "docs", "src"])
def test_nothing_points_outside_the_repository(path):
    target = REPO / path
    files = [target] if target.is_file() else [p for p in target.rglob("*") if p.is_file()
                                                and p.suffix in (".md", ".py", ".yaml", ".mk", ".txt")]
    assert files
    for f in files:
        text = f.read_text(errors="replace")
        assert not re.search(r"\.\./shared|shared/|DESIGN", text), f"{f.relative_to(REPO)} points outside the repo"


DOC_ROOTS = ("README.md", "docs", "src", "tests", "bench", "mk", "Makefile")
"""The repository's own text: every file under these that is not binary, generated or an environment's."""
NOT_THE_REPO = {".git", ".venv", "runs", "__pycache__"}
MD_MENTION = re.compile(r"(?<![\w.-])(/?(?:[\w.-]+/)*[\w-]+\.md)\b")
"""A Markdown file's name in text: `method.md`, `docs/robots.md`, a relative or absolute path."""


def _repo_files(root: Path, roots=None) -> list[Path]:
    """The files under ``roots`` (all of ``root`` when None), without VCS, environments, runs and build leftovers."""
    tops = [root / r for r in roots] if roots is not None else [root]
    files = []
    for top in tops:
        for p in [top] if top.is_file() else sorted(top.rglob("*")):
            parts = p.relative_to(root).parts
            if p.is_file() and not (NOT_THE_REPO & set(parts)) and not any(x.endswith(".egg-info") for x in parts):
                files.append(p)
    return files


def _missing_md_mentions(root: Path, roots=DOC_ROOTS, written=()) -> list[str]:
    """``file: name`` for every Markdown file a text file under ``roots`` names that is not in the repository.

    A bare name must be some file's basename in the repository, or one of ``written`` (the names viewsel writes
    into a run folder); a name with a folder must resolve inside the repository from its root or from the
    mentioning file's folder (a Markdown link).
    """
    root = root.resolve()
    every = _repo_files(root)
    basenames = {p.name for p in every}
    missing = []
    for f in _repo_files(root, roots):
        data = f.read_bytes()
        if b"\0" in data:
            continue
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        for name in sorted(set(MD_MENTION.findall(text))):
            if "/" not in name:
                ok = name in basenames or name in written
            else:
                ok = any(c.is_file() and c.is_relative_to(root) and not (NOT_THE_REPO & set(c.relative_to(root).parts))
                         for c in ((root / name.lstrip("/")).resolve() if not name.startswith("/") else Path(name),
                                   (f.parent / name).resolve()))
            if not ok:
                missing.append(f"{f.relative_to(root)}: {name}")
    return missing


def test_every_markdown_file_the_repository_names_is_in_it():
    from viewsel.tools import experiments, sweep

    written = {Path(o).name for s in registry.STAGES + (registry.SUMMARIZE,) for o in s.outputs}
    written |= set(sweep.OUTPUTS) | set(experiments.OUTPUTS)  # what those commands write
    missing = _missing_md_mentions(REPO, written=written)
    assert not missing, "these files name a Markdown file the repository does not have:\n" + "\n".join(missing)


def test_the_markdown_mention_checker_resolves_names_as_the_repository_uses_them(tmp_path):
    # the test above is only as good as this reader of mentions
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "method.md").write_text("see [the formats](formats.md) and [the top](../README.md)\n")
    (tmp_path / "docs" / "formats.md").write_text("the run writes summary" ".md\n")
    (tmp_path / "README.md").write_text("docs/method.md, method.md's section, `docs/formats.md#3`\n")
    (tmp_path / "pipeline").mkdir()
    (tmp_path / "pipeline" / "a.py").write_text('"""Figures from GONE' '.md and ../elsewhere/notes' '.md."""\n')
    (tmp_path / "pipeline" / "b.yaml").write_text("near: 0.28  # (docs/gone" ".md), /abs/x" ".md\n")
    (tmp_path / "pipeline" / "c.bin").write_bytes(b"\0NOTHERE" b".md")
    (tmp_path / ".venv").mkdir()
    (tmp_path / ".venv" / ("only_here" ".md")).write_text("")
    (tmp_path / "pipeline" / "d.py").write_text("# only_here" ".md\n")
    missing = _missing_md_mentions(tmp_path, roots=("README.md", "docs", "pipeline"), written={"summary" ".md"})
    assert missing == ["pipeline/a.py: ../elsewhere/notes" ".md", "pipeline/a.py: GONE" ".md",
                       "pipeline/b.yaml: /abs/x" ".md", "pipeline/b.yaml: docs/gone" ".md",
                       "pipeline/d.py: only_here" ".md"]
