"""A whole building's worth of installs, generated: the case study's bay repeated on a grid of bays.

    python src/viewsel/examples/bim/large_site.py OUT_DIR [--bays-x 4] [--bays-y 2]

Each bay is the case study's layout (three frames on an arc about the tracked base, three racks behind it, two
columns; its walls left out so the supervising robots can drive from bay to bay), moved by BAY_PITCH. The
targets are named ``B<bay>_T<k>`` and installed bay by bay; the config gives each bay's base a
``robots.construction.stations`` entry, so the construction robot drives (arm at home) to the next bay's base
before its first pick. The default 4 x 2 bays are 24 targets, 48 ops, on one 36 m x 16.8 m floor (600 m2: two
storeys of a 300 m2 building laid side by side). Writes ``OUT_DIR/large_site.3dm`` and
``OUT_DIR/large_site.yaml`` (simulate off and no report pictures: the benchmark times the selection); returns
the config's path. Nothing of it is committed: `make bench` builds it in a temporary folder.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import build_samples as bs  # noqa: E402

BAY_PITCH = (9.0, 8.4)
"""Distance between the bays' bases along x and y, metres (the case study's floor is 9 m x 8 m)."""
BAY_FLOOR = (-4.5, -4.0, 4.5, 4.4)
"""One bay's floor about its base, metres: x0, y0, x1, y1."""


def bay_offsets(bays_x: int, bays_y: int) -> list[tuple[float, float]]:
    """Each bay's base (x, y), row by row."""
    return [(bx * BAY_PITCH[0], by * BAY_PITCH[1]) for by in range(bays_y) for bx in range(bays_x)]


def site_objects(bays_x: int = 4, bays_y: int = 2) -> list:
    """The site's objects: one floor slab under every bay, then each bay's columns, racks, materials and targets."""
    from viewsel.bim.shapes import slab_mesh
    from viewsel.geometry.transforms import make_transform

    bay = [o for o in bs.expand("case_study", bs.SCENES["case_study"])
           if not (o.layer == "as_built" and o.ifc_class in ("IfcSlab", "IfcWall"))]
    offsets = bay_offsets(bays_x, bays_y)
    x0, y0, x1, y1 = BAY_FLOOR
    rect = (x0, y0, x1 + (bays_x - 1) * BAY_PITCH[0], y1 + (bays_y - 1) * BAY_PITCH[1])
    v, f = slab_mesh([rect], (), z_bottom=-0.2, z_top=0.0)
    objs = [bs.Obj("floor_slab", "as_built", "Floor", "IfcSlab", np.eye(4), mesh=(v, f, "large_site_floor"),
                   attrs={"role": "floor"}, ifc_predefined="FLOOR")]
    n_targets = sum(o.layer == "target" for o in bay)
    for b, (dx, dy) in enumerate(offsets, start=1):
        move = make_transform(translation=(dx, dy, 0.0))
        for o in bay:
            c = copy.deepcopy(o)
            c.name = f"B{b}_{o.name}"
            c.object2world = move @ o.object2world
            if "position" in c.attrs:
                x, y, z = c.attrs["position"]
                c.attrs["position"] = (x + dx, y + dy, z)
            if "order" in c.attrs:
                c.attrs["order"] = (b - 1) * n_targets + o.attrs["order"]
            objs.append(c)
    order = {"as_built": 0, "material": 1, "target": 2}
    return sorted(objs, key=lambda o: order[o.layer])


def write(out_dir: Path | str, bays_x: int = 4, bays_y: int = 2) -> Path:
    """Write large_site.3dm and large_site.yaml into ``out_dir``; returns the config's path."""
    import yaml

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bs.write_3dm(out_dir / "large_site.3dm", "large_site", site_objects(bays_x, bays_y), "m")
    cfg = yaml.safe_load(bs.CONFIG_TEMPLATE.format(title="large site", name="large_site", bim="large_site.3dm",
                                                   base="[0.0, 0.0, 0.0]", yaw="0.0",
                                                   fleet="      - {id: sr1, start: [-2, -3]}\n"
                                                         "      - {id: sr2, start: [2, 3]}"))
    cfg["robots"]["construction"]["stations"] = [
        {"targets": [f"B{b}_*"], "position": [dx, dy, 0.0], "yaw_deg": 0.0}
        for b, (dx, dy) in enumerate(bay_offsets(bays_x, bays_y), start=1) if b > 1]
    cfg["simulate"] = {"enabled": False}
    cfg["summarize"] = {"pictures": False}
    path = out_dir / "large_site.yaml"
    path.write_text("# viewsel run config: a generated site of "
                    f"{bays_x * bays_y} bays (src/viewsel/examples/bim/large_site.py)\n" + yaml.safe_dump(cfg, sort_keys=False))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--bays-x", type=int, default=4)
    ap.add_argument("--bays-y", type=int, default=2)
    a = ap.parse_args(argv)
    print(write(a.out, a.bays_x, a.bays_y))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
