"""Write the Makefile chain's config stamps: RUN_DIR/.make/<stage>.json and vars.mk, each only when it changes.

A stamp holds exactly the config a stage depends on (``cfg.section(stage)``;
for extract-bim also the BIM file's path and sha256). Stage targets depend on
their stamp, and a stamp's mtime moves only when its content does, so a change
to one section re-runs that stage and what follows it, nothing before it.

usage: python mk/config_stamps.py CONFIG STAMP_DIR
"""

import json
import sys
from pathlib import Path

from viewsel.pipeline.artifacts import atomic_write_bytes, sha256_file
from viewsel.pipeline.config import load_config
from viewsel.pipeline.errors import ViewselError

STAGES = ("extract-bim", "plan", "sample-poses", "filter", "optimize", "visibility", "allocate", "simulate")


def write_if_changed(path: Path, text: str) -> None:
    data = text.encode("utf-8")
    if path.exists() and path.read_bytes() == data:
        return
    atomic_write_bytes(path, data)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    try:
        cfg = load_config(argv[0])
        bim = cfg.bim_path
        if not bim.exists():
            raise ViewselError(f"{argv[0]}: key 'bim': {bim} not found; give the BIM file's path relative to the "
                               "config")
        out = Path(argv[1])
        for stage in STAGES:
            section = cfg.section(stage)
            if stage == "extract-bim":
                section = {**section, "bim_file": bim.as_posix(), "bim_sha256": sha256_file(bim)}
            write_if_changed(out / f"{stage}.json", json.dumps(section, sort_keys=True, indent=1) + "\n")
        write_if_changed(out / "vars.mk", f"BIM_FILE := {bim.as_posix()}\n"
                                          f"SIMULATE := {'yes' if cfg.simulate.enabled else ''}\n")
    except ViewselError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
