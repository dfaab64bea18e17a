"""The README and the manual: the README stays a short front door that starts with the two commands and names
every CLI command; the manual (mkdocs.yml, docs/) builds strictly, with every page in its navigation; and the
equation table of docs/architecture.md names functions whose docstrings name their equation."""

import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
MKDOCS = REPO / "mkdocs.yml"
DOCS = REPO / "docs"

README_MAX_LINES = 250
README_START = [
    "# viewsel",
    "",
    "```",
    "make run     # set up .venv and run the case study end to end (runs/case_study/, prints Table 3)",
    "make test    # set up .venv and run the whole test suite",
    "```",
]


def test_the_readme_is_short_and_starts_with_the_two_commands():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES}): " \
                                           "move the detail into a page of docs/"
    assert lines[:len(README_START)] == README_START, "README.md must start with its title and the two commands"


def test_the_manual_builds_strictly(tmp_path):
    # Material 9.8 prints an end-of-life banner whose last line names NO_MKDOCS_2_WARNING: silence it, so that
    # "WARNING" in the output means a build warning
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(MKDOCS),
                          "-d", str(tmp_path / "site")],
                         cwd=REPO, capture_output=True, text=True, env=env, timeout=300)
    output = res.stdout + res.stderr
    assert res.returncode == 0, f"mkdocs build --strict failed:\n{output}"
    assert "WARNING" not in output, f"mkdocs build warned:\n{output}"
    assert (tmp_path / "site" / "index.html").is_file()


def _nav_pages(entries) -> list[str]:
    """Every page file a mkdocs nav names, depth first."""
    pages = []
    for entry in entries:
        if isinstance(entry, str):
            pages.append(entry)
        elif isinstance(entry, dict):
            for value in entry.values():
                pages += _nav_pages(value) if isinstance(value, list) else [value]
    return pages


def _mkdocs_config() -> dict:
    # mkdocs.yml may hold !!python/name tags (Material's extensions); a loader that ignores unknown tags
    class Loader(yaml.SafeLoader):
        pass

    Loader.add_multi_constructor("", lambda loader, suffix, node: None)
    return yaml.load(MKDOCS.read_text(encoding="utf-8"), Loader=Loader)


def test_every_page_of_docs_is_in_the_nav():
    cfg = _mkdocs_config()
    assert cfg.get("docs_dir", "docs") == "docs"
    nav = _nav_pages(cfg["nav"])
    pages = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))
    missing = [p for p in pages if p not in nav]
    assert not missing, f"pages of docs/ not in mkdocs.yml's nav: {missing}"
    gone = [p for p in nav if not (DOCS / p).is_file()]
    assert not gone, f"mkdocs.yml's nav names pages docs/ does not have: {gone}"


def _equation_table() -> list[tuple[str, str]]:
    """(equation label, dotted function path) rows of docs/architecture.md's equation table."""
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Where each equation lives", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].startswith("Eq."):
            for ref in re.findall(r"`([a-z_.]+\.[A-Za-z_]+)`", cells[2]):
                rows.append((cells[0], ref))
    return rows


def _resolve(ref: str):
    """``visibility.model.combination_visibility`` (relative to the viewsel package) -> the object: the longest
    importable module prefix, then attributes (``records.arrays.Trajectory.envelope``: the module, the class, its
    attribute)."""
    parts = ref.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module("viewsel." + ".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for part in parts[cut:]:
            obj = getattr(obj, part)
        return obj
    raise AssertionError(f"{ref}: no module viewsel.{parts[0]}")


def test_the_readme_equation_table_names_functions_whose_docstrings_name_the_equation():
    rows = _equation_table()
    labels = {r[0] for r in rows}
    assert {f"Eq. {n}" for n in range(1, 13)} <= labels, sorted(labels)
    for label, ref in rows:
        obj = _resolve(ref)
        doc = inspect.getdoc(obj) or ""
        number = label.split()[1]
        assert re.search(rf"Eq\. ?(\d+[-, ]+)*{number}\b", doc) or f"Eq. {number}" in doc, \
            f"{ref}'s docstring does not name {label}"


def test_the_readme_names_every_cli_command():
    import typer.main

    from viewsel.cli.main import app

    text = README.read_text(encoding="utf-8")
    names = sorted(typer.main.get_command(app).commands)
    assert names
    missing = [n for n in names if not re.search(rf"viewsel {re.escape(n)}(?![\w-])", text)]
    assert not missing, f"README.md does not name these commands (as `viewsel NAME`): {missing}"


def test_the_experiments_block_is_in_the_page_the_makefile_rewrites():
    """`make experiments` rewrites the block of the page its --readme names; that page must hold the block."""
    m = re.search(r"viewsel experiments .*--readme (\S+)", (REPO / "Makefile").read_text(encoding="utf-8"))
    assert m, "the Makefile's experiments target passes no --readme"
    page = (REPO / m.group(1)).read_text(encoding="utf-8")
    assert "<!-- viewsel experiments: begin -->" in page and "<!-- viewsel experiments: end -->" in page


@pytest.mark.parametrize("path", ["README.md", "mkdocs.yml"])
def test_the_front_door_points_nowhere_outside_the_repository(path):
    text = (REPO / path).read_text(encoding="utf-8")
    assert not re.search(r"\.\./shared|shared/|DESIGN", text), f"{path} points outside the repository"
