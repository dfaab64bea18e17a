"""Benchmark: the whole case study through run-all (fresh temporary folder, --force): total time and each stage's share.

The shares come from the stages' manifests (``wall_s``, each stage's own time);
what is left of the total is start-up, freshness checks, the summary and the
report pictures. Prints only; the goal is under 60 s for the six ops on a
2-core machine.
"""

import io
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "src" / "viewsel" / "examples" / "case_study.yaml"


def main() -> None:
    from rich.console import Console

    from viewsel.stages import run_all, summarize
    from viewsel.config.load import load_config

    cfg = load_config(CONFIG)
    with tempfile.TemporaryDirectory(prefix="viewsel-bench-") as tmp:
        run_dir = Path(tmp) / "run"
        quiet = Console(file=io.StringIO(), width=160)
        t0 = time.perf_counter()
        run_all.run(cfg, run_dir, force=True, console=quiet)
        total = time.perf_counter() - t0
        data = summarize.build_summary(run_dir, cfg)

    per_stage: dict[str, float] = {s: v for s, v in data["stage_wall_s"].items() if v is not None}
    for row in data["ops"]:
        for s, v in row["stage_wall_s"].items():
            per_stage[s] = per_stage.get(s, 0.0) + (v or 0.0)
    staged = sum(per_stage.values())
    print(f"case study: {len(data['ops'])} ops, run-all total {total:.1f} s (goal < 60 s)")
    print(f"{'stage':<14}{'wall s':>9}{'share':>8}")
    for s, v in per_stage.items():
        print(f"{s:<14}{v:>9.2f}{v / total:>8.1%}")
    print(f"{'other':<14}{total - staged:>9.2f}{(total - staged) / total:>8.1%}  (start-up, checks, summary, report)")
    slowest = max(data["ops"], key=lambda r: sum(v or 0.0 for v in r["stage_wall_s"].values()))
    print(f"slowest op: {slowest['op']} ({sum(v or 0.0 for v in slowest['stage_wall_s'].values()):.2f} s)")


if __name__ == "__main__":
    main()
