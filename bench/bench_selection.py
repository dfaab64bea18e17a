"""Benchmark of viewpoint selection: sample-poses, filter, optimize, visibility per op, NSGA-II against exact, scaling.

For every op of the case study (src/viewsel/examples/case_study.yaml, extracted and planned
into a temporary run folder) at the paper's settings (800 poses, N = 2, NSGA-II
200 x 70, with exact alongside): each of the four stages' own time (from its manifest),
the filter funnel, NSGA-II's share of the exact front's hypervolume and both
solvers' times. Then, on the first place op, a scaling table over 200 to 12,800
poses and N = 1, 2, 3 (exact only where its combinations fit
``optimize.max_exact_combinations``). Where the case study cannot be planned
yet, synthetic ops from tests/synthetic.py stand in, and the table says so.
Prints numbers; asserts nothing about time.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from viewsel.run.provenance import run_stage
from viewsel.run.registry import stage as stage_named

REPO = Path(__file__).resolve().parents[1]
CASE_STUDY = REPO / "src" / "viewsel" / "examples" / "case_study.yaml"
POSES = (200, 800, 3200, 12800)
FLEETS = (1, 2, 3)


def _with(cfg, **sections):
    """A copy of a RunConfig with some section keys replaced: _with(cfg, optimize={"method": "exact"})."""
    from viewsel.config.load import config_from_dict

    data = cfg.model_dump(mode="json")
    for name, values in sections.items():
        if isinstance(values, dict) and isinstance(data.get(name), dict):
            data[name] = {**data[name], **values}
        else:
            data[name] = values
    return config_from_dict(data, base_dir=cfg.base_dir, source=cfg.source)


def _fleet(cfg, n: int) -> dict:
    robots = cfg.model_dump(mode="json")["robots"]
    robots["supervising"]["fleet"] = [{"id": f"sr{i + 1}", "start": [-2.0, -2.0 + i]} for i in range(n)]
    return robots


def _manifest(op: Path, stage: str) -> dict:
    return json.loads((op / f"{stage}.manifest.json").read_text())


def _case_study_ops(workdir: Path):
    """(label, config, op folders) of the planned case study, or of synthetic ops where that is not possible."""
    from viewsel.run.folders import op_dirs
    from viewsel.config.load import load_config
    from viewsel.io.errors import ViewselError

    if CASE_STUDY.exists():
        try:
            from viewsel.run.runner import run_stages

            cfg = load_config(CASE_STUDY)
            run_dir = workdir / "case_study"
            t0 = time.perf_counter()
            run_stages(cfg, run_dir, ("extract-bim", "plan"))
            print(f"case study extracted and planned in {time.perf_counter() - t0:.1f} s")
            ops = op_dirs(run_dir)
            if ops:
                return "case study", cfg, ops
        except (ImportError, ViewselError) as e:
            print(f"case study not available ({e}); using synthetic ops")
    sys.path.insert(0, str(REPO / "tests"))
    from synthetic import make_synthetic_op, write_config

    ops = [make_synthetic_op(workdir / kind, kind=kind, K=40) for kind in ("pick", "place")]
    cfg = load_config(write_config(workdir, {"seed": 0}))
    return "synthetic (tests/synthetic.py)", cfg, ops


def _select(op: Path, cfg) -> dict:
    """Run sample-poses, filter, optimize and visibility on one op; the figures from their manifests and pareto.json."""

    row = {}
    for stage in ("sample-poses", "filter", "optimize", "visibility"):
        run_stage(stage_named(stage), op, cfg)
        row[stage] = _manifest(op, stage)["wall_s"]
    row["funnel"] = _manifest(op, "filter")["funnel"]
    row["timings"] = _manifest(op, "optimize")["timings_s"]
    row["pareto"] = json.loads((op / "pareto.json").read_text())
    return row


def _fmt(v, spec=".2f"):
    return "-" if v is None else format(v, spec)


def main() -> None:
    from viewsel.selection.solvers import count_combinations

    workdir = Path(tempfile.mkdtemp(prefix="viewsel-bench-selection-"))
    label, cfg, ops = _case_study_ops(workdir)
    paper = _with(cfg, sample_poses={"n_poses": 800},
                  optimize={"method": "nsga2", "population": 200, "generations": 70, "compare_with_exact": True},
                  robots=_fleet(cfg, 2))

    print(f"\nViewpoint selection per op ({label}; 800 poses, N = 2, NSGA-II 200 x 70 and exact)")
    head = (f"{'op':<22} {'sample s':>8} {'filter s':>8} {'optim s':>8} {'vis s':>6} {'sum s':>6} {'auto s':>6}  "
            f"{'funnel':<34} "
            f"{'M':>5} {'C(V)':>6} {'nsga2 s':>7} {'exact s':>7} {'HV share':>8}")
    print(head)
    print("-" * len(head))
    for op in ops:
        try:
            r = _select(op, paper)
        except Exception as e:  # a bench reports what failed and goes on
            print(f"{op.name:<22} failed: {e}")
            continue
        f = r["funnel"]
        funnel = " > ".join(str(f[k]) for k in ("sampled", "pre-filtered", "coverage", "target coverage",
                                                 "collision-free"))
        p = r["pareto"]
        total = r["sample-poses"] + r["filter"] + r["optimize"] + r["visibility"]
        auto = total - r["timings"].get("nsga2", 0.0)
        best = p["solutions"][0]["coverage"] if p["solutions"] else None
        print(f"{op.name:<22} {r['sample-poses']:>8.3f} {r['filter']:>8.3f} {r['optimize']:>8.3f} "
              f"{r['visibility']:>6.2f} {total:>6.2f} {auto:>6.2f}  "
              f"{funnel:<34} {p['n_candidates']:>5} {_fmt(best, '.4f'):>6} {_fmt(r['timings'].get('nsga2'), '.3f'):>7} "
              f"{_fmt(r['timings'].get('exact'), '.3f'):>7} {_fmt(p.get('nsga2_hv_share'), '.5f'):>8}")
    print("(sample/filter/optim/vis s: the stages' own wall_s; sum s: the four; optimize here runs NSGA-II and "
          "exact; auto s: the four without NSGA-II's time, as the default method auto runs exact alone at this size)")

    places = [op for op in ops if "_place_" in op.name] or ops
    op = places[0]
    print(f"\nScaling on {op.name} ({label}): times in seconds; exact only where its combinations fit "
          f"optimize.max_exact_combinations = {cfg.optimize.max_exact_combinations:,}")
    head = (f"{'poses':>6} {'M':>6} {'sample':>7} {'filter':>7} " +
            " ".join(f"{'N=' + str(n) + ' nsga2':>10} {'exact':>7} {'HV share':>8}" for n in FLEETS))
    print(head)
    print("-" * len(head))
    for n_poses in POSES:
        base = _with(cfg, sample_poses={"n_poses": n_poses, "max_draws": max(400_000, 400 * n_poses)})
        try:
            run_stage(stage_named("sample-poses"), op, base)
            run_stage(stage_named("filter"), op, base)
        except Exception as e:
            print(f"{n_poses:>6} failed: {e}")
            continue
        t_sample = _manifest(op, "sample-poses")["wall_s"]
        t_filter = _manifest(op, "filter")["wall_s"]
        M = _manifest(op, "filter")["funnel"]["collision-free"]
        cells = []
        for n in FLEETS:
            exact_ok = count_combinations(M, n) <= cfg.optimize.max_exact_combinations
            c = _with(base, robots=_fleet(cfg, n),
                      optimize={"method": "nsga2", "population": 200, "generations": 70,
                                "compare_with_exact": exact_ok})
            try:
                run_stage(stage_named("optimize"), op, c)
            except Exception as e:
                cells.append(f"{'failed: ' + type(e).__name__:>27}")
                continue
            t = _manifest(op, "optimize")["timings_s"]
            share = json.loads((op / "pareto.json").read_text()).get("nsga2_hv_share")
            cells.append(f"{_fmt(t.get('nsga2'), '.3f'):>10} {_fmt(t.get('exact'), '.3f'):>7} {_fmt(share, '.5f'):>8}")
        print(f"{n_poses:>6} {M:>6} {t_sample:>7.3f} {t_filter:>7.3f} " + " ".join(cells))
    print(f"(work folder: {workdir})")


if __name__ == "__main__":
    main()
