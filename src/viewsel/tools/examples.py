"""The examples viewsel ships (the case study and the ten scenarios of the paper's §6: their configs and BIMs),
found in the repository or, installed from a wheel, as package data (``viewsel.examples``), and copied out by
`viewsel example NAME OUT`."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes


def example_roots() -> tuple[Path, Path]:
    """The folders of the shipped configs and BIMs, the packages viewsel.examples and viewsel.examples.bim
    (src/viewsel/examples/ and its bim/ in the repository; the same packages in an installed wheel)."""
    configs = Path(str(resources.files("viewsel.examples")))
    bims = Path(str(resources.files("viewsel.examples.bim")))
    return configs, bims


def example_names() -> list[str]:
    """case_study first, then the scenarios in name order."""
    configs, _ = example_roots()
    return ["case_study"] * (configs / "case_study.yaml").is_file() + sorted(
        p.stem for p in (configs / "scenarios").glob("*.yaml")) + sorted(p.stem for p in (configs / "adapt").glob("*.yaml"))


def example_config(name: str) -> Path:
    configs, _ = example_roots()
    for p in (configs / f"{name}.yaml", configs / "scenarios" / f"{name}.yaml", configs / "adapt" / f"{name}.yaml"):
        if p.is_file():
            return p
    raise ViewselError(f"no example {name!r}; the examples are {', '.join(example_names())}")


def copy_example(name: str, out: Path | str, overwrite: bool = False) -> Path:
    """Copy example ``name`` into ``out``: ``out/<name>.yaml`` with its ``bim:`` pointing at ``out/bim/``, and
    the BIM (a .3dm, which holds its geometry). Returns the config's path. Files already there are kept unless
    ``overwrite`` (then replaced); nothing is written when one would be kept."""
    src = example_config(name)
    _, bims = example_roots()
    text = src.read_text(encoding="utf-8")
    m = re.search(r"^bim:\s*(\S+)", text, flags=re.M)
    if m is None:
        raise ViewselError(f"{src}: no `bim:` key; the shipped example is damaged, reinstall viewsel")
    bim = bims / Path(m.group(1)).name
    files = {Path(f"{name}.yaml"): None, Path("bim") / bim.name: bim}
    out = Path(out)
    there = [str(out / rel) for rel in files if (out / rel).exists()]
    if there and not overwrite:
        raise ViewselError(f"{there[0]} exists; pass --overwrite to replace the example's files, or choose another "
                           "folder")
    for rel, source in files.items():
        if source is None:
            data = (text[:m.start(1)] + f"bim/{bim.name}" + text[m.end(1):]).encode("utf-8")
        else:
            data = source.read_bytes()
        atomic_write_bytes(out / rel, data)
    return out / f"{name}.yaml"
