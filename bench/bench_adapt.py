"""An intrusion event to the robots' new assignment: how long `viewsel adapt` takes to decide, and what it caches.

Two sites, each planned in a temporary folder up to allocate:

- the case study's T1 place (02_place_T1: 13 cameras on its Pareto front, 122
  states, 500 target points, 100 candidates);
- a place op of the 48-op building (src/viewsel/examples/bim/large_site.py, 4 x 2 bays;
  only its first pick and place are planned past plan).

On each, the op is opened once (``adapt.reselect.Reselector``: the mask cache
cast, its size printed), then 20 events are answered one by one from where
allocate left the robots: a worker walking across the element's path, standing
at a random place near it, and a pallet set down, each at a seeded random place
and state. Printed: the median and slowest event-to-assignment time
(``decision_ms``: coverage and filter, the front, the ranking, the Hungarian
assignment) and its parts, and the masks alone (``adapt.masks.hidden_by`` on the
front's cameras). Prints only; it never fails on time.
"""

from __future__ import annotations

import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "src" / "viewsel" / "examples" / "case_study.yaml"
sys.path.insert(0, str(REPO / "src" / "viewsel" / "examples" / "bim"))
N_EVENTS = 20


def _events(op, rng: np.random.Generator) -> list[dict]:
    """Seeded intrusions near the element's path: walking workers, standing workers, pallets."""
    tr = op.trajectory
    path = tr.object_centroids[:, :2]
    out = []
    for n in range(N_EVENTS):
        k0 = int(rng.integers(5, tr.K // 2))
        at = path[int(rng.integers(k0, tr.K))]
        away = at + rng.normal(0.0, 1.2, 2)
        kind = n % 3
        if kind == 0:
            a, b = away + rng.normal(0.0, 1.5, 2), away + rng.normal(0.0, 1.5, 2)
            out.append({"kind": "person", "id": f"w{n}", "path": [a.tolist(), b.tolist()],
                        "states": [k0, min(tr.K - 1, k0 + 50)]})
        elif kind == 1:
            out.append({"kind": "person", "id": f"s{n}", "path": [away.tolist()], "states": [k0, tr.K - 1]})
        else:
            out.append({"kind": "box", "id": f"p{n}", "center": [float(away[0]), float(away[1]), 0.55],
                        "size": [1.2, 0.8, 1.1], "yaw_deg": float(rng.uniform(0, 180)), "states": [k0, tr.K - 1]})
    return out


def _bench(label: str, op_dir: Path, cfg) -> None:
    from viewsel.adapt import intrusions, masks
    from viewsel.adapt.reselect import Reselector, fleet_after_allocate

    t0 = time.perf_counter()
    r = Reselector(op_dir, cfg)
    opened = time.perf_counter() - t0
    fleet = fleet_after_allocate(r.op, cfg)
    front = sorted({c for combo in r.op.pareto.combos for c in combo})
    print(f"{label} ({r.op.name}): {r.M} candidates, {len(front)} cameras on the front, {r.K} states, "
          f"{r.points.shape[1]} points; opened in {opened:.2f} s (the mask cache cast in "
          f"{r.cache.built_s or 0.0:.2f} s), the cache {r.cache.size_mb:.2f} MB bit-packed "
          f"({r.cache.path.stat().st_size / 1e6:.2f} MB on disk)")
    rng = np.random.default_rng(7)
    events = [intrusions.parse_intrusion(e, "bench") for e in _events(r.op, rng)]
    r.decide([events[0]], events[0].window(r.t)[0], fleet)  # the first call loads what the process has not yet
    total, parts, moved, mask_ms, moving = [], {}, 0, [], []
    for e in events:
        state = e.window(r.t)[0]
        answer, _ = r.decide([e], state, fleet)
        total.append(answer["decision_ms"])
        for k, v in answer["timings_ms"].items():
            parts.setdefault(k, []).append(v)
        moved += answer["moved"]
        if answer["moved"]:
            moving.append(answer["decision_ms"])
        cams = r.cand.cam2world[front]
        t1 = time.perf_counter()
        masks.hidden_by([e], cams, r.points, r.t, r.eps, r.floor_z, np.arange(state, r.K),
                        r.visible[front][:, state:])
        mask_ms.append(1e3 * (time.perf_counter() - t1))
    split = ", ".join(f"{k} {statistics.median(v):.1f}" for k, v in parts.items())
    print(f"  event to assignment: median {statistics.median(total):.1f} ms, slowest {max(total):.1f} ms over "
          f"{len(total)} events ({moved} moved the robots); median parts (ms): {split}")
    if moving:
        print(f"  the events that moved the robots (their paths and the Hungarian assignment included): median "
              f"{statistics.median(moving):.1f} ms, slowest {max(moving):.1f} ms")
    print(f"  the front's masks alone (hidden_by, {len(front)} cameras): median {statistics.median(mask_ms):.1f} ms")


def main() -> None:
    import large_site

    from viewsel.config.load import load_config
    from viewsel.run.folders import op_dirs
    from viewsel.run.runner import Runner, run_ops, run_stages
    from viewsel.run.executor import InlineExecutor
    from viewsel.run.registry import OP_STAGES

    tmp = Path(tempfile.mkdtemp(prefix="viewsel-bench-adapt-"))
    try:
        cfg = load_config(CONFIG)
        run_dir = tmp / "case_study"
        names = ("extract-bim", "plan", "sample-poses", "filter", "optimize", "visibility", "allocate")
        run_stages(cfg, run_dir, names)
        _bench("the case study", next(d for d in op_dirs(run_dir) if d.name == "02_place_T1"), cfg)

        config = large_site.write(tmp / "site", 4, 2)
        big = load_config(config)
        site = tmp / "large"
        run_stages(big, site, ("extract-bim", "plan"))
        ops = op_dirs(site)
        place = next(i for i, d in enumerate(ops) if "_place_" in d.name)
        stages = [s for s in OP_STAGES if s.name in names]
        run_ops(big, ops[:place + 1], stages, Runner(big), lambda n: InlineExecutor(), None)
        _bench(f"the {len(ops)}-op building", ops[place], big)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
