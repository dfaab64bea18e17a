"""bench/paper_tables.py: a run's Table 3 row beside the paper's, and the mean differences."""

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("paper_tables", REPO / "bench" / "paper_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_run_is_set_beside_the_paper_row_of_its_name(tmp_path, capsys):
    mod = _module()
    run = tmp_path / "Sp-1_mine"
    run.mkdir()
    paper = mod.PAPER["Sp-1"]
    ops = [{"op": "01_pick_T1", "kind": "pick", "target": "T1", "order": 1, "coverage": 1.0,
            "d_envelope": [paper[2] + 0.5, paper[1] + 0.1]},  # our cameras in the other order
           {"op": "02_place_T1", "kind": "place", "target": "T1", "order": 1, "coverage": 0.99,
            "d_envelope": [paper[4], paper[5]], "d_object": [paper[6] - 1.0, paper[7] - 1.0],
            "avg_visibility": paper[8] - 0.2}]
    (run / "summary.json").write_text(json.dumps({"run": "Sp-1", "ops": ops}))
    rows = mod.rows_of(run)
    assert [k for k, _ in rows] == ["Sp-1"]
    assert rows[0][1][1:3] == (paper[1] + 0.1, paper[2] + 0.5)  # sorted, as the paper's are compared sorted
    assert mod.main([str(run)]) == 0
    out = capsys.readouterr().out
    means = {line.split("|")[1].strip(): float(line.split("|")[2]) for line in out.splitlines()
             if line.startswith("| ") and line.split("|")[2].strip().startswith(("+", "-"))}
    assert means["pick d"] == pytest.approx(0.3, abs=0.005)
    assert means["place d(G(s))"] == pytest.approx(0.0, abs=0.005)
    assert means["place d(obj)"] == pytest.approx(-1.0, abs=0.005)
    assert means["every distance"] == pytest.approx(-0.7 / 3 * 1, abs=0.01)
    assert means["AvgVis"] == pytest.approx(-0.2, abs=0.005)
    # a run of no scenario of the paper gives no row
    (run / "summary.json").write_text(json.dumps({"run": "my_site", "ops": ops}))
    assert mod.rows_of(run) == []
