"""Benchmark: a whole building (src/viewsel/examples/bim/large_site.py: 8 bays, 24 targets, 48 ops) through run-all, its ops
one after another, on a local pool of two processes (--jobs 2) and on a Dask LocalCluster of two workers.

extract-bim and plan run once (they are run-level and serial: the site changes with every install) and are timed
on their own; each of the three runs then starts from a copy of the planned folder, so it times what the executor
changes: every op's stages after plan, and the summary. The three runs' artifacts are compared (the golden test's
canonical hashes: measured times left out). Then how the serial time grows with the number of ops, from the
serial run's own stage times. Prints only; `VIEWSEL_BENCH_BAYS=XxY` picks another grid of bays (default 4x2).
"""

import io
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "viewsel" / "examples" / "bim"))
sys.path.insert(0, str(REPO / "tests"))


def _viewsel(*args) -> float:
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", "from viewsel.cli.main import main; main()", *map(str, args)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"viewsel {' '.join(map(str, args))} failed:\n{res.stderr[-3000:]}")
    return time.perf_counter() - t0


def main() -> None:
    import large_site
    from test_golden import artifact_hashes

    from viewsel.io.files import read_json

    bx, by = (int(v) for v in os.environ.get("VIEWSEL_BENCH_BAYS", "4x2").split("x"))
    with tempfile.TemporaryDirectory(prefix="viewsel-large-") as tmp:
        tmp = Path(tmp)
        config = large_site.write(tmp / "site", bx, by)
        planned = tmp / "planned"
        from viewsel.config.load import load_config
        from rich.console import Console

        from viewsel.run.runner import Runner, run_stages

        run_stages(load_config(config), planned, ["extract-bim", "plan"],
                   runner=Runner(load_config(config), console=Console(file=io.StringIO())))
        n_ops = len(list((planned / "ops").glob("[0-9][0-9]_*")))
        m = read_json(planned / "ops" / "plan.manifest.json", "manifest")
        plan_s = m.get("wall_s", float("nan"))
        print(f"large site: {bx * by} bays, {n_ops // 2} targets, {n_ops} ops; plan {plan_s:.1f} s (run-level: "
              f"serial whatever the executor)")

        def fresh_copy(name: str) -> Path:
            d = tmp / name
            d.mkdir()
            shutil.copytree(planned / "bim", d / "bim")
            (d / "ops").mkdir()
            shutil.copy2(planned / "ops" / "plan.manifest.json", d / "ops")
            for op in sorted((planned / "ops").glob("[0-9][0-9]_*")):
                (d / "ops" / op.name).mkdir()
                for f in ("op.json", "trajectory.npz", "env_ogm.npz"):
                    shutil.copy2(op / f, d / "ops" / op.name / f)
            return d

        times = {}
        serial = fresh_copy("serial")
        times["serial (--jobs 1)"] = _viewsel("run-all", config, "--out", serial, "--jobs", "1")
        pool = fresh_copy("pool")
        times["local pool (--jobs 2)"] = _viewsel("run-all", config, "--out", pool, "--jobs", "2")
        from distributed import LocalCluster

        dask_dir = fresh_copy("dask")
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            times["Dask LocalCluster, 2 workers"] = _viewsel("run-all", config, "--out", dask_dir, "--executor",
                                                             "dask", "--scheduler", cluster.scheduler_address)
        ref = artifact_hashes(serial)
        same = {name: artifact_hashes(d) == ref for name, d in (("pool", pool), ("dask", dask_dir))}
        base = times["serial (--jobs 1)"]
        print(f"{'run-all after plan':<32}{'wall s':>9}{'speed-up':>10}")
        for name, t in times.items():
            print(f"{name:<32}{t:>9.1f}{base / t:>9.2f}x")
        print(f"artifacts identical to the serial run's: pool {same['pool']}, dask {same['dask']}")

        # growth: the serial run's op stages, op by op
        summary = read_json(serial / "summary.json", "summary")
        per_op = [sum(v or 0.0 for v in row["stage_wall_s"].values()) for row in summary["ops"]]
        print(f"serial op stages: {sum(per_op):.1f} s over {len(per_op)} ops, {sum(per_op) / len(per_op):.2f} s per "
              f"op (min {min(per_op):.2f}, max {max(per_op):.2f})")
        marks = sorted({max(1, len(per_op) * k // 4) for k in (1, 2, 3, 4)})
        print("cumulative after " + ", ".join(f"{k} ops {sum(per_op[:k]):.1f} s" for k in marks)
              + f"; plan {plan_s / max(n_ops, 1):.2f} s per op")


if __name__ == "__main__":
    main()
