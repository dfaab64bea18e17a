"""``viewsel inspect BIM [--config C]``: what a model holds and what a config's site section picks from it.

It prints the unit the file declares, the model's box, the storeys with their
elevations, the IFC classes (or Rhino layers) with counts, the floor slabs with
their heights and, given a config, what each selector of its ``site`` section
matches; ``--json`` gives the same as one document. It draws a plan view per
storey with the elements' names (``plan_<storey>.png``).

To answer in seconds on a real model it tessellates with openings and
booleans left out (outlines are all a plan needs) and skips the geometry of
furniture, doors and windows, which are drawn at their placements; nothing of
this is what extract-bim uses.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path
from typing import Any, Optional

import numpy as np

from viewsel.bim import ifc, rhino as rh
from viewsel.bim.select import matches
from viewsel.io.bounded import regular_file
from viewsel.io.errors import ViewselError
from viewsel.report.pictures import save_figure

_MARKED_ONLY = ("IfcFurnishingElement", "IfcFurniture", "IfcDoor", "IfcWindow")
"""IFC classes inspect draws at their placement instead of tessellating (their meshes are large and slow)."""


def _ifc_items(path: Path) -> tuple[dict, list[dict]]:
    """(file facts, one dict per element: ident, where, layer, role, vertices or None, placement)."""
    import ifcopenshell.util.placement as up
    import ifcopenshell.util.unit as uu

    model = ifc.open_ifc(path)
    scale = float(uu.calculate_unit_scale(model))
    found = ifc.element_identities(model)
    storeys = sorted(((s.Name or s.GlobalId, float(s.Elevation or 0.0) * scale) for s in model.by_type("IfcBuildingStorey")),
                     key=lambda s: s[1])
    shapes = [x for e, _ in found if not any(e.is_a(c) for c in _MARKED_ONLY) for x in ifc.with_parts(e)]
    meshes = ifc.tessellate(model, shapes, outlines=True)
    items = []
    import ifcopenshell.util.element as ue

    for e, ident in found:
        mesh = ifc.element_mesh(e, meshes)
        place = None
        if e.ObjectPlacement is not None:
            place = np.asarray(up.get_local_placement(e.ObjectPlacement), dtype=np.float64)[:3, 3] * scale
        pset = ue.get_pset(e, ifc.PSET) or {}
        role = "floor" if e.is_a("IfcSlab") and getattr(e, "PredefinedType", None) in ifc.FLOOR_SLAB_TYPES else ""
        items.append({"ident": ident, "where": f"{e.is_a()} '{ident['name']}' (#{e.id()})", "class": e.is_a(),
                      "viewsel_layer": pset.get("Layer"), "role": role,
                      "vertices": None if mesh is None else mesh[0], "placement": place})
    facts = {"format": "ifc", "schema": model.schema, "units": ifc.unit_name(model, None), "scale_to_metres": scale,
             "storeys": [{"name": n, "elevation_m": round(z, 4)} for n, z in storeys]}
    return facts, items


def _rhino_items(path: Path) -> tuple[dict, list[dict]]:
    import rhino3dm

    model = rhino3dm.File3dm.Read(str(path))
    if model is None:
        raise ViewselError(f"{path}: cannot be read as a Rhino .3dm file; save it again from Rhino (version 8 or older)")
    unit = getattr(model.Settings.ModelUnitSystem, "name", str(model.Settings.ModelUnitSystem))
    scale = rh._UNIT_SCALES.get(unit, 1.0)
    paths = {layer.Index: layer.FullPath or layer.Name for layer in model.Layers}
    items = []
    for obj in model.Objects:
        a = obj.Attributes
        meshes = rh._meshes_of(obj.Geometry, rhino3dm)
        v = np.concatenate([rh._vertices(m) for m in meshes]) * scale if meshes else None
        raw = {k: t for k, t in a.GetUserStrings()}
        lp = paths.get(a.LayerIndex, "")
        items.append({"ident": {"name": a.Name or "", "layer": lp, "object_id": str(a.Id), "tags": raw},
                      "where": f"object '{a.Name}' on layer '{lp}'" if a.Name else f"unnamed object {a.Id} on layer '{lp}'",
                      "class": type(obj.Geometry).__name__, "viewsel_layer": None,
                      "role": str(raw.get("role", raw.get("Role", ""))).lower(), "vertices": v, "placement": None})
    facts = {"format": "rhino", "units": unit.lower(), "scale_to_metres": scale, "storeys": [],
             "layers": [{"path": p, "objects": sum(i["ident"]["layer"] == p for i in items)} for p in paths.values()]}
    return facts, items


def _selector_matches(cfg, items: list[dict]) -> list[dict]:
    site = cfg.site
    out = []
    entries = [("site.include", i, s) for i, s in enumerate(site.include)]
    entries += [("site.exclude", i, s) for i, s in enumerate(site.exclude)]
    entries += [("site.targets", i, t.select) for i, t in enumerate(site.targets)]
    if isinstance(site.materials, list):
        entries += [("site.materials", i, m.select) for i, m in enumerate(site.materials)]
    for key, i, sel in entries:
        hit = [it["where"] for it in items if matches(sel, it["ident"])]
        need_one = key in ("site.targets", "site.materials")
        out.append({"key": f"{key}[{i}]", "select": sel.model_dump(exclude_none=True), "matches": hit,
                    "ok": (len(hit) == 1) if need_one else bool(hit)})
    return out


def inspect(bim_file: Path, cfg=None, out: Optional[Path] = None, pictures: bool = True) -> dict[str, Any]:
    """What ``viewsel inspect`` reports, as JSON data (see the module docstring); plan views go to ``out``."""
    bim_file = Path(bim_file)
    regular_file(bim_file, "BIM file", "pass an existing .3dm or .ifc file")
    suffix = bim_file.suffix.lower()
    if suffix == ".ifc":
        facts, items = _ifc_items(bim_file)
    elif suffix == ".3dm":
        facts, items = _rhino_items(bim_file)
    else:
        raise ViewselError(f"{bim_file}: inspect reads .ifc and .3dm files; a viewsel .yaml scene says everything itself")
    with_geometry = [it for it in items if it["vertices"] is not None and len(it["vertices"])]
    pts = [it["vertices"] for it in with_geometry] + [it["placement"][None] for it in items if it["placement"] is not None]
    if not pts:
        raise ViewselError(f"{bim_file}: holds no element with geometry")
    allv = np.concatenate(pts)
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    span = hi - lo
    warnings = []
    if span.max() < 0.5:
        warnings.append(f"the model is only {span.max():.3f} m across: is its unit right?")
    if span.max() > 1000.0:
        warnings.append(f"the model is {span.max() / 1000:.1f} km across: is its unit right?")
    for it in items:
        it["storey"] = it["ident"].get("storey")
    counts = Counter(it["class"] for it in items)
    floors = []
    for it in with_geometry:
        if it["role"] == "floor":
            floors.append({"element": it["where"], "storey": it["storey"], "top_m": round(float(it["vertices"][:, 2].max()), 4)})
    levels = sorted({round(f["top_m"], 2) for f in floors})
    if len(levels) > 1:
        warnings.append(f"floor slabs sit at {', '.join(f'{h:.2f}' for h in levels)} m: site.floor auto picks the one "
                        "the targets stand on")
    if not floors:
        warnings.append("no floor slab (IfcSlab FLOOR/BASESLAB or role = floor): give site.floor {height, polygon}")
    report: dict[str, Any] = {
        "file": str(bim_file), **facts,
        "bounding_box_m": {"min": np.round(lo, 4).tolist(), "max": np.round(hi, 4).tolist(),
                           "size": np.round(span, 4).tolist()},
        "classes": dict(sorted(counts.items())),
        "floor_slabs": floors,
        "elements": [{"where": it["where"], **{k: v for k, v in it["ident"].items() if k != "tags"}}
                     for it in items],
        "warnings": warnings,
    }
    if cfg is not None:
        report["selectors"] = _selector_matches(cfg, items)
    if pictures and out is not None:
        report["pictures"] = [str(p) for p in _plans(items, facts, out, cfg)]
    return report


def _plans(items: list[dict], facts: dict, out: Path, cfg) -> list[Path]:
    """plan_<storey>.png per storey (one plan.png without storeys): outlines, names, targets in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from shapely.geometry import MultiPoint

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    targets = [t.select for t in cfg.site.targets] if cfg is not None else []
    excluded = list(cfg.site.exclude) if cfg is not None else []
    groups: dict[str, list[dict]] = {}
    for it in items:
        groups.setdefault(it["storey"] or "", []).append(it)
    written = []
    for storey, its in groups.items():
        fig, ax = plt.subplots(figsize=(10, 8))
        for it in its:
            v = it["vertices"]
            is_target = any(matches(s, it["ident"]) for s in targets)
            is_out = any(matches(s, it["ident"]) for s in excluded)
            colour = "#d62728" if is_target else ("#bbbbbb" if is_out else ("#9ecae1" if it["role"] == "floor" else "#555555"))
            if v is not None and len(v) >= 3:
                hull = MultiPoint(v[:, :2]).convex_hull
                if hull.geom_type == "Polygon":
                    x, y = hull.exterior.xy
                    ax.fill(x, y, color=colour, alpha=0.35 if it["role"] == "floor" else 0.6, lw=0.6,
                            ec="#222222" if not is_out else "#bbbbbb", zorder=1 if it["role"] == "floor" else 2)
                c = np.asarray(hull.centroid.coords[0])
            elif it["placement"] is not None:
                c = it["placement"][:2]
                ax.plot(*c, marker="s", ms=4, color=colour, zorder=3)
            else:
                continue
            if it["role"] != "floor" or len(its) < 60:
                ax.annotate(it["ident"]["name"][:28], c, fontsize=5.5, ha="center", va="center",
                            color="#d62728" if is_target else "#111111", zorder=4)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_title(f"{facts.get('format', '')} plan view" + (f": storey {storey}" if storey else "")
                     + " (red: site.targets; grey: site.exclude; blue: floor slabs)")
        name = "plan.png" if not storey else f"plan_{re.sub(r'[^A-Za-z0-9_.-]+', '-', storey)}.png"
        written.append(save_figure(fig, out / name, svg=False))
        plt.close(fig)
    return written


def format_report(r: dict) -> str:
    """The report as text lines for the terminal."""
    lines = [f"{r['file']}: {r['format']}" + (f" {r['schema']}" if r.get("schema") else "")
             + f", unit {r['units']} ({r['scale_to_metres']:g} m per unit)"]
    b = r["bounding_box_m"]
    lines.append(f"box: {' x '.join(f'{x:.2f}' for x in b['size'])} m from {b['min']} to {b['max']}")
    if r["storeys"]:
        lines.append("storeys: " + ", ".join(f"{s['name']} at {s['elevation_m']:.2f} m" for s in r["storeys"]))
    if r.get("layers"):
        lines.append("layers: " + ", ".join(f"{x['path']} ({x['objects']})" for x in r["layers"]))
    lines.append("classes: " + ", ".join(f"{k} {v}" for k, v in r["classes"].items()))
    lines.append("floor slabs: " + (", ".join(f"{f['element']} top {f['top_m']:.2f} m" + (f" ({f['storey']})" if f["storey"] else "")
                                              for f in r["floor_slabs"]) or "none"))
    lines.append("elements:")
    for e in r["elements"]:
        extra = ", ".join(f"{k} {e[k]}" for k in ("storey", "global_id", "layer") if e.get(k))
        lines.append(f"  {e['where']}" + (f": {extra}" if extra else ""))
    for s in r.get("selectors", []):
        mark = "ok" if s["ok"] else "NO"
        hit = ", ".join(s["matches"][:6]) + (f" and {len(s['matches']) - 6} more" if len(s["matches"]) > 6 else "")
        lines.append(f"{mark} {s['key']} {s['select']}: {len(s['matches'])} match(es){': ' + hit if hit else ''}")
    for w in r["warnings"]:
        lines.append(f"warning: {w}")
    for p in r.get("pictures", []):
        lines.append(f"plan view: {p}")
    return "\n".join(lines)
