"""Time and memory of `viewsel inspect` and `viewsel extract-bim` on the real models of src/viewsel/examples/real_models/.

The models are not part of viewsel (their licences are their authors'; each config names the public repository
to get its model from). Put them in one folder and set ``VIEWSEL_REAL_MODELS`` to it; without it this bench
says so and measures nothing. Each command runs as its own process, which reports its own peak resident memory (``ru_maxrss``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "src" / "viewsel" / "examples" / "real_models"


_WRAPPED = """
import resource, sys
from viewsel.cli.main import main
sys.argv = ["viewsel"] + sys.argv[1:]
try:
    main()
except SystemExit as e:
    code = e.code
else:
    code = 0
sys.stderr.write(f"\\nmaxrss_kb={resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\\n")
sys.exit(code)
"""


def _run(args: list[str]) -> tuple[float, float, int]:
    """(wall seconds, peak resident MB, exit code) of one viewsel command in its own process."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _WRAPPED, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    kb = [line.split("=", 1)[1] for line in proc.stderr.splitlines() if line.startswith("maxrss_kb=")]
    if proc.returncode != 0:
        print(proc.stdout[-400:], proc.stderr[-400:])
    return wall, float(kb[-1]) / 1024.0 if kb else float("nan"), proc.returncode


def main() -> None:
    folder = os.environ.get("VIEWSEL_REAL_MODELS")
    if not folder:
        print("skipped: set VIEWSEL_REAL_MODELS to a folder holding the models src/viewsel/examples/real_models/*.yaml name")
        return
    folder = Path(folder)
    print(f"{'model':32s} {'MB file':>8s} {'inspect s':>10s} {'MB':>7s} {'extract-bim s':>14s} {'MB':>7s}")
    rows = []
    for config in sorted(CONFIGS.glob("*.yaml")):
        data = yaml.safe_load(config.read_text())
        model = folder / Path(data["bim"]).name
        if not model.is_file():
            print(f"{model.name:32s} missing: {model}")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            cfg = Path(tmp) / config.name
            cfg.write_text(yaml.safe_dump({**data, "bim": str(model)}))
            ti, mi, ri = _run(["-q", "inspect", str(model), "--config", str(cfg), "--out", str(Path(tmp) / "plans")])
            te, me, re_ = _run(["-q", "extract-bim", str(model), "--out", str(Path(tmp) / "run"), "--config", str(cfg)])
        rows.append((model.name, model.stat().st_size / 1e6, ti, mi, te, me))
        print(f"{model.name:32s} {model.stat().st_size / 1e6:8.2f} {ti:10.1f} {mi:7.0f} {te:14.1f} {me:7.0f}"
              + ("" if ri == re_ == 0 else f"  (exit {ri}, {re_})"), flush=True)


if __name__ == "__main__":
    main()
