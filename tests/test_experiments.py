"""`viewsel experiments`: two scenarios write both tables and every picture; docs/results.md's tables are the
committed output of the command, and its case-study rows are what this code computes."""

import subprocess
import sys
from pathlib import Path

import pytest

from viewsel.tools import experiments

pytestmark = pytest.mark.slow  # the experiments runner on scenarios

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "docs" / "experiments" / "experiments.csv"


def test_experiments_on_two_scenarios_write_both_tables_and_every_picture(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# a page\n\nbefore\n\n{experiments.BEGIN}\nold\n{experiments.END}\n\nafter\n")
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", "experiments",
                          "--only", "Sp-1,L-1", "--out", str(out), "--readme", str(readme), "--jobs", "2",
                          "--set", "simulate.enabled=false", "--set", "summarize.pictures=false"],
                         capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-3000:]
    md = (out / "experiments.md").read_text()
    assert "**Table 4: Space constraints experiment results**" in md
    assert "**Table 6: Environmental complexity experiment results**" in md
    assert "Table 3" not in md and "Table 5" not in md
    for label in ("| Sp-1 |", "| paper Sp-1 |", "| L-1 |", "| paper L-1 |"):
        assert label in md
    assert "| paper Sp-1 | 1.000 | 1.99 | 2.37 | 1.000 | 3.34 | 3.61 | 2.68 | 2.72 | 0.86 |" in md
    rows = experiments.read_csv(out / "experiments.csv")
    assert [(r["run"], r["source"]) for r in rows] == [("Sp-1", "ours"), ("Sp-1", "paper"), ("L-1", "ours"),
                                                       ("L-1", "paper")]
    ours = rows[0]
    assert ours["pick_coverage"] > 0.95 and 0 < ours["place_avg_visibility"] <= 1
    for p in experiments.PICTURES:
        for ext in (".png", ".svg"):
            assert (out / f"{p}{ext}").stat().st_size > 1000, p
    text = readme.read_text()
    assert text.startswith("# a page\n\nbefore\n\n") and text.endswith("\n\nafter\n") and "\nold\n" not in text
    assert "| paper L-1 |" in text and "](out/coverage.png)" in text
    assert (out / "runs" / "Sp-1" / "summary.json").exists()


def test_the_readmes_tables_are_the_committed_experiments():
    rows = experiments.read_csv(COMMITTED)
    want = experiments.readme_block(rows, "experiments/")
    text = (REPO / "docs" / "results.md").read_text()
    a, b = experiments._readme_block(text, "docs/results.md")
    assert text[a:b] == want, "docs/results.md's tables are not docs/experiments/experiments.csv's: run make experiments"
    assert {r["run"] for r in rows} == set(experiments.experiment_names())  # every run of the paper's tables
    for p in experiments.PICTURES:
        assert (COMMITTED.parent / f"{p}.png").is_file()


def test_the_committed_case_study_rows_are_what_this_code_computes(case_study):
    from viewsel.stages.summarize import build_summary

    ops = build_summary(case_study.run_dir, case_study.cfg)["ops"]
    fresh = [r for r in experiments.table_rows({"case_study": ops}, ["case_study"]) if r["source"] == "ours"]
    committed = [r for r in experiments.read_csv(COMMITTED) if r["run"] == "case_study" and r["source"] == "ours"]
    assert len(fresh) == len(committed) == 3
    for f, c in zip(fresh, committed):
        for col in experiments.COLUMNS[4:-1]:  # the rendered AvgVis needs simulate, which the fixture leaves out
            assert f[col] == pytest.approx(c[col], abs=1e-12), (f["target"], col)


def test_paper_values_are_the_papers_tables():
    tables = {t["number"]: t for t in experiments.paper_tables()}
    assert sorted(tables) == [3, 4, 5, 6]
    se = {r["run"]: r for r in tables[4]["rows"]}
    assert se["Se-1"]["place"][0] == 0.986 and se["Se-2"]["place"][0] == 0.995  # the table's order, noted
    assert "two ways" in tables[4]["note"]
    for t in tables.values():
        for r in t["rows"]:
            assert len(r["pick"]) == 3 and len(r["place"]) == 6


def test_an_unknown_experiment_is_one_line(cli_runner, cli_app, tmp_path):
    res = cli_runner.invoke(cli_app, ["experiments", "--only", "Sp-9", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--only Sp-9: no such experiment; choose from case_study, Sp-1" in res.output
    res = cli_runner.invoke(cli_app, ["experiments", "--only", "Sp-1", "--out", str(tmp_path / "o"),
                                      "--readme", str(tmp_path / "no_readme_here")])
    assert res.exit_code == 2 and "--readme" in res.output and "file not found" in res.output
    assert not (tmp_path / "o").exists()
