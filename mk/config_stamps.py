"""Write the Makefile chain's config stamps and stage table: RUN_DIR/.make/<stage>.json and vars.mk.

A stamp holds exactly the config a stage depends on (``cfg.section(stage)``;
for extract-bim also the BIM file's path and sha256). Stage targets depend on
their stamp, and a stamp's mtime moves only when its content does, so a change
to one section re-runs that stage and what follows it, nothing before it.
vars.mk also carries the per-op stages of the registry (src/viewsel/run/registry.py):
each one's target file and prerequisites, which mk/run.mk turns into rules. Each
file is rewritten only when its content changes.

The overrides after STAMP_DIR (the Makefile's ``SET``) apply as ``--set`` does.

usage: python mk/config_stamps.py CONFIG STAMP_DIR [KEY=VALUE ...]
"""

import json
import sys
from pathlib import Path

from viewsel.io.files import atomic_write_bytes, sha256_file
from viewsel.config.load import load_config
from viewsel.io.errors import ViewselError
from viewsel.run.registry import OP_STAGES, STAGES


def write_if_changed(path: Path, text: str) -> None:
    data = text.encode("utf-8")
    if path.exists() and path.read_bytes() == data:
        return
    atomic_write_bytes(path, data)


def make_vars(cfg, bim: Path) -> str:
    """vars.mk: the BIM file, and per op stage of the registry (enabled by the config) its target and
    prerequisites: ``DEP.<stage>`` in the op folder, ``RUNDEP.<stage>`` in the run folder, ``PREV.<stage>`` in the
    previous op's folder."""
    lines = [f"BIM_FILE := {bim.as_posix()}",
             "OP_STAGES := " + " ".join(s.name for s in OP_STAGES if s.enabled(cfg))]
    for s in OP_STAGES:
        inputs = s.inputs_for(cfg)  # optimize with the travel objective reads the previous op's assignment too
        local = [i for i in inputs if ":" not in i]
        lines += [f"OUT.{s.name} := {s.outputs[0]}", f"DEP.{s.name} := {' '.join(local)}",
                  f"RUNDEP.{s.name} := {' '.join(i[4:] for i in inputs if i.startswith('run:'))}",
                  f"PREV.{s.name} := {' '.join(i[5:] for i in inputs if i.startswith('prev:'))}"]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    try:
        cfg = load_config(argv[0], argv[2:])
        bim = cfg.bim_path
        if not bim.exists():
            raise ViewselError(f"{argv[0]}: key 'bim': {bim} not found; give the BIM file's path relative to the "
                               "config")
        out = Path(argv[1])
        for stage in STAGES:
            section = cfg.section(stage.name)
            if stage.name == "extract-bim":
                section = {**section, "bim_file": bim.as_posix(), "bim_sha256": sha256_file(bim)}
            write_if_changed(out / f"{stage.name}.json", json.dumps(section, sort_keys=True, indent=1) + "\n")
        write_if_changed(out / "vars.mk", make_vars(cfg, bim))
    except ViewselError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
