"""Planning time per op of the case study: extract-bim and plan into a temporary run folder, figures from plan's manifest."""

import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main(config: Path = REPO / "src" / "viewsel" / "examples" / "case_study.yaml") -> None:
    from viewsel.run.provenance import run_stage
    from viewsel.run.registry import stage
    from viewsel.io.files import read_json
    from viewsel.config.load import load_config
    from viewsel.io.errors import ViewselError

    cfg = load_config(config)
    with tempfile.TemporaryDirectory(prefix="bench_plan_") as tmp:
        run_dir = Path(tmp) / "run"
        run_stage(stage("extract-bim"), run_dir, cfg)
        t0 = time.perf_counter()
        try:
            run_stage(stage("plan"), run_dir, cfg)
        except ViewselError as e:
            print(f"plan failed after {time.perf_counter() - t0:.1f} s: {e}")
            return
        wall = time.perf_counter() - t0
        m = read_json(run_dir / "ops" / "plan.manifest.json", "manifest")
    print(f"{'op':<16}{'K':>5}{'IK s':>8}{'plan s':>8}{'checks':>9}{'clear m':>9}")
    for s in m["ops"]:
        print(f"{s['op']:<16}{s['K']:>5}{s['ik_s']:>8.2f}{s['plan_s']:>8.2f}{s['checks']:>9}{s['clearance']:>9.3f}")
    n = len(m["ops"])
    print(f"plan: {n} ops in {wall:.1f} s ({wall / max(n, 1):.2f} s per op; stage wall_s {m['wall_s']:.1f})")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "src" / "viewsel" / "examples" / "case_study.yaml")
