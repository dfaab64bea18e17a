"""Set runs beside the paper's Tables 3-6: `python bench/paper_tables.py RUN_DIR [RUN_DIR ...]`.

Each RUN_DIR is a finished run of the case study or of one of the ten scenarios (its summary.json); the run's
name (`name` in its config) picks the paper's row(s). Prints a markdown table in Table 3's columns, ours above
the paper's for each scenario, and the mean differences (ours - paper) of the pick distances, the place
distances to the envelope, the place distances to the element, all of those together and AvgVis, with their
mean absolute values.
The distances of each op's two cameras are compared sorted, as the paper's own v1 / v2 order is arbitrary.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

def _paper() -> dict[str, tuple]:
    """scenario/target -> (pick C, pick d1, pick d2, place C, place dG1, dG2, dobj1, dobj2, AvgVis), from the
    paper's tables viewsel ships (src/viewsel/examples/paper_tables.yaml, read by ``viewsel.tools.experiments``)."""
    from viewsel.tools.experiments import paper_tables

    return {(f"case_study/{r['target']}" if t["number"] == 3 else r["run"]): tuple(r["pick"]) + tuple(r["place"])
            for t in paper_tables() for r in t["rows"]}


PAPER = _paper()
"""The paper's Table 3 (case study, per target) and Tables 4-6 (the scenarios), metres."""


def rows_of(run_dir: Path) -> list[tuple[str, tuple]]:
    """(paper key, our 9 values) per target of a run, from its summary.json."""
    summary = json.loads((run_dir / "summary.json").read_text())
    name = summary["run"] if isinstance(summary["run"], str) else summary["run"].get("name", run_dir.name)
    by_target: dict[str, dict] = {}
    for op in summary["ops"]:
        by_target.setdefault(op["target"], {})[op["kind"]] = op
    out = []
    for target, ops in sorted(by_target.items(), key=lambda kv: min(o["order"] for o in kv[1].values())):
        key = f"case_study/{target}" if f"case_study/{target}" in PAPER and name.startswith("case") else name
        pick, place = ops.get("pick"), ops.get("place")
        if key not in PAPER or pick is None or place is None:
            continue
        out.append((key, (pick["coverage"], *sorted(pick["d_envelope"]), place["coverage"],
                          *sorted(place["d_envelope"]), *sorted(place["d_object"]), place["avg_visibility"])))
    return out


def main(argv: list[str]) -> int:
    runs = [Path(a) for a in argv]
    if not runs:
        print(__doc__.strip().splitlines()[0])
        return 2
    head = ("| Run | Pick C(V) | d(G(s),v1) | d(G(s),v2) | Place C(V) | d(G(s),v1) | d(G(s),v2) | d(obj,v1) | "
            "d(obj,v2) | AvgVis(V) |")
    print(head)
    print("|" + "---|" * 10)
    diffs: dict[str, list[float]] = {"pick d": [], "place d(G(s))": [], "place d(obj)": [], "AvgVis": []}
    for run in runs:
        for key, ours in rows_of(run):
            paper = PAPER[key]
            paper_sorted = (paper[0], *sorted(paper[1:3]), paper[3], *sorted(paper[4:6]), *sorted(paper[6:8]), paper[8])
            fmt = lambda v: " | ".join(f"{x:.3f}" if i in (0, 3) else f"{x:.2f}" for i, x in enumerate(v))
            print(f"| {key} ({run.name}) | {fmt(ours)} |")
            print(f"| paper {key} | {fmt(paper_sorted)} |")
            diffs["pick d"] += [ours[i] - paper_sorted[i] for i in (1, 2)]
            diffs["place d(G(s))"] += [ours[i] - paper_sorted[i] for i in (4, 5)]
            diffs["place d(obj)"] += [ours[i] - paper_sorted[i] for i in (6, 7)]
            diffs["AvgVis"].append(ours[8] - paper_sorted[8])
    print()
    print("| ours - paper | mean | mean absolute |")
    print("|---|---|---|")
    diffs["every distance"] = diffs["pick d"] + diffs["place d(G(s))"] + diffs["place d(obj)"]
    for name, d in diffs.items():
        if d:
            print(f"| {name} | {sum(d) / len(d):+.2f} | {sum(abs(x) for x in d) / len(d):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
