"""An intrusion event to the op's new visibility masks: how long ``adapt.masks`` takes on the case study.

The case study is run up to optimize in a temporary folder; on its first place op
(02_place_T1) the cameras of the Pareto front are taken, their masks computed
once (``visibility.model.op_visibility``, the cost adapting does not pay
again), then a worker walking across the site during states 30-80 and a pallet
set down from state 40 are applied to them (``adapt.masks.visible_with``), 20
times each. Prints the median and the slowest time per event, and the masks'
size (what a cache of them per op holds).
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


def main() -> None:
    from viewsel.adapt import intrusions, masks
    from viewsel.config.load import load_config
    from viewsel.records.op import Op
    from viewsel.run.folders import op_dirs
    from viewsel.run.runner import run_stages
    from viewsel.visibility import model

    tmp = Path(tempfile.mkdtemp(prefix="viewsel-bench-adapt-"))
    try:
        cfg = load_config(CONFIG)
        run_dir = tmp / "run"
        run_stages(cfg, run_dir, ("extract-bim", "plan", "sample-poses", "filter", "optimize"))
        op = Op(next(d for d in op_dirs(run_dir) if "_place_" in d.name))
        tr = op.trajectory
        cams_idx = sorted({int(c) for combo in op.pareto.combos for c in combo})
        cams = op.candidates.cam2world[cams_idx]
        t0 = time.perf_counter()
        visible, _ = model.op_visibility(op, cfg, cams)
        full = time.perf_counter() - t0
        points = np.stack([tr.object_points(k) for k in range(tr.K)])
        centre = points.mean(axis=(0, 1))
        events = {
            "worker walking, states 30-80": {"kind": "person", "id": "w", "states": [30, 80],
                                             "path": [[centre[0] - 2.0, centre[1] - 2.0], [centre[0] + 2.0, centre[1] + 2.0]]},
            "pallet set down from state 40": {"kind": "box", "id": "p", "states": [40, tr.K - 1], "yaw_deg": 15.0,
                                              "center": [float(centre[0]) - 1.5, float(centre[1]), 0.6],
                                              "size": [1.2, 0.8, 1.2]},
        }
        print(f"{op.name}: {len(cams)} cameras x {tr.K} states x {tr.P} points; the masks once, in full: "
              f"{full * 1000:.0f} ms; their size: {visible.nbytes / 1e6:.2f} MB as bool "
              f"({np.packbits(visible, axis=-1).nbytes / 1e6:.2f} MB bit-packed)")
        print(f"{'event':<32}{'median ms':>11}{'max ms':>9}{'hidden':>9}")
        for name, spec in events.items():
            found = [intrusions.parse_intrusion(spec, name)]
            times = []
            for _ in range(20):
                t1 = time.perf_counter()
                after = masks.visible_with(visible, found, cams, points, tr.t, cfg.visibility.epsilon)
                times.append(time.perf_counter() - t1)
            hidden = int((visible & ~after).sum())
            print(f"{name:<32}{statistics.median(times) * 1000:>11.1f}{max(times) * 1000:>9.1f}{hidden:>9,}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
