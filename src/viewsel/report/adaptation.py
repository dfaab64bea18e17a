"""The report's view of an adapted op: AvgVis state by state before and after adapting, the moves, the render.

``plot_adaptation`` draws, from ``adapt/adapt.json`` (and ``sim/simulation.json``'s
``adaptation`` where simulate ran), the held element's Vis (Eq. 7) at every state for

- the plan with nothing intruding (``planned``),
- the plan kept while the intrusions are there (``kept``),
- the adapted schedule (``adapted``),

each intrusion's window shaded, each move marked with the robots' paths, and the
rendered Vis of the kept and the adapted cameras at the rendered states.
``adaptation_fields`` is the op's row of summary.json for it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.io.files import read_json
from viewsel.report.figures import mpl, save_figure

CAPTION = ("adaptation: the element's visibility with the intrusions, the plan kept against the adapted schedule "
           "(and the render where simulate ran)")


def _summary(op_dir: Path) -> Optional[dict]:
    path = op_dir / "adapt" / "adapt.json"
    if not path.is_file():
        return None
    doc = read_json(path, "adaptation", ("decisions", "schedule"))
    return doc if doc["decisions"] else None


def adaptation_fields(op_dir: Path) -> Optional[dict]:
    """summary.json's ``adaptation`` of one op (None where nothing intruded): the decisions, the moves and the
    op's score (AvgVis for a place, C(V) for a pick) planned, kept and adapted; with simulate's render, the
    rendered AvgVis of the kept and the adapted cameras after the first move, and the adapted estimate there."""
    doc = _summary(op_dir)
    if doc is None:
        return None
    score = doc.get("score", "avg_visibility")
    out = {"score": score, "n_decisions": len(doc["decisions"]),
           "moves_at": [d["state"] for d in doc["decisions"] if d["moved"]],
           "moves": [{"state": d["state"], **m} for d in doc["decisions"] if d["moved"] for m in d.get("moves", [])],
           "planned": doc["planned"].get(score), "kept": doc["kept"].get(score), "adapted": doc["adapted"].get(score),
           "decision_ms_median": float(np.median([d["decision_ms"] for d in doc["decisions"]]))}
    sim = op_dir / "sim" / "simulation.json"
    if sim.is_file():
        ad = read_json(sim, "simulation").get("adaptation")
        if ad and ad["states"]:
            out.update(rendered_kept=ad["old"]["rendered_avg"], rendered_adapted=ad["new"]["rendered_avg"],
                       estimate_adapted_at_rendered_states=ad["new"]["estimate_avg"])
    return out


def plot_adaptation(op_dir: Path, out: Path) -> Optional[Path]:
    """The picture of the module docstring; None where nothing intruded or the op holds no element."""
    doc = _summary(op_dir)
    if doc is None or doc.get("score") != "avg_visibility":
        return None
    plt = mpl()
    K = int(doc["n_states"])
    fig, ax = plt.subplots(figsize=(8, 4.4))
    for spec in doc["intrusions"]:
        first, last = spec.get("states") or [0, K - 1]
        if first <= last < K + 1:
            ax.axvspan(first, min(last, K - 1), color="#f4a261", alpha=0.18, lw=0)
            ax.text(first + 0.5, 1.005, f"{spec['id']} ({spec['kind']})", fontsize=7, va="bottom", color="#b5651d")
    x = np.arange(K)
    lines = [("planned", "the plan, nothing intruding", "#8d99ae", "--"),
             ("kept", "the plan kept, with the intrusions", "#d1495b", "-"),
             ("adapted", "adapted, with the intrusions", "#2a9d8f", "-")]
    for key, label, color, style in lines:
        per = doc[key].get("visibility_per_state")
        if per:
            ax.plot(x[:len(per)], per, style, color=color, lw=1.6,
                    label=f"{label}: AvgVis {doc[key]['avg_visibility']:.3f}")
    for d in doc["decisions"]:
        if d["moved"]:
            ax.axvline(d["state"], color="#264653", lw=1, ls=":")
            who = "; ".join(f"{m['robot']} to candidate {m['candidate']}, {m['path_length']:.1f} m"
                            for m in d.get("moves", []))
            ax.text(d["state"] + 0.5, 0.02, f"move {d['decision']}: {who}" if who else f"move {d['decision']}",
                    fontsize=7, color="#264653")
    sim = op_dir / "sim" / "simulation.json"
    ad = read_json(sim, "simulation").get("adaptation") if sim.is_file() else None
    if ad and ad["states"]:
        ax.plot(ad["states"], ad["old"]["rendered_per_state"], "o", color="#d1495b", mec="black", ms=5,
                label=f"rendered, kept: {ad['old']['rendered_avg']:.3f}")
        ax.plot(ad["states"], ad["new"]["rendered_per_state"], "s", color="#2a9d8f", mec="black", ms=5,
                label=f"rendered, adapted: {ad['new']['rendered_avg']:.3f}")
    ax.set_ylim(0, 1.05)
    ax.set_xlim(0, K - 1)
    ax.set_xlabel("trajectory state i")
    ax.set_ylabel("Vis(G_obj, V)")
    ax.set_title(f"{op_dir.name}: adapting to {', '.join(s['id'] for s in doc['intrusions'])}", fontsize=10)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    path = save_figure(fig, out)
    plt.close(fig)
    return path
