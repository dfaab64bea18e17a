"""Read an IFC BIM with ifcopenshell: a documented mapping of entities and one property set to Table 1's layers.

Mapping:
- Entities: every ``IfcElement`` with body geometry (walls, slabs, columns,
  members, proxies, furniture, ...), except feature and virtual elements
  (openings, projections). Spaces and other spatial elements are not read.
- Property set ``Viewsel`` (on the element or its type):
  ``Layer`` (``As-built`` / ``Materials`` / ``Targets``; default As-built),
  ``Type``, ``Role``, ``Position``, ``Rotation`` / ``RotationRpyDeg``,
  ``PickDirection``, ``Offset``, ``Normal``, ``Order``: the keys of
  ``pipeline.bim``'s docstring. Vectors are text (``"0, -1, 0"``); lengths
  (Position, Offset) are in the project's length unit.
- Role: ``Role`` if set (an empty text means none), else ``floor`` for an
  ``IfcSlab`` whose PredefinedType is FLOOR or BASESLAB.
- Name: ``Name``, else the GlobalId.
- Geometry: world-space triangles from ``ifcopenshell.geom`` with
  use-world-coords, which gives metres whatever the project unit.
- A material without a ``Rotation`` takes the rotation of its ObjectPlacement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ViewselError
from .source import BimSource, SourceObject, canonical_attributes, canonical_layer

PSET = "Viewsel"
"""Name of the property set viewsel reads."""
_FLOOR_SLAB_TYPES = ("FLOOR", "BASESLAB")
_SKIP_CLASSES = ("IfcFeatureElement", "IfcVirtualElement")


def _unit_name(model, ifcopenshell) -> str:
    import ifcopenshell.util.unit as uu

    unit = uu.get_project_unit(model, "LENGTHUNIT")
    if unit is None:
        return "metre (no unit declared)"
    if unit.is_a("IfcSIUnit"):
        return f"{(unit.Prefix or '').lower()}metre"
    return str(getattr(unit, "Name", unit.is_a())).lower()


def read_ifc(path: Path) -> BimSource:
    """Read an .ifc file into a BimSource (world meshes in metres)."""
    import ifcopenshell
    import ifcopenshell.geom
    import ifcopenshell.util.element as ue
    import ifcopenshell.util.placement as up
    import ifcopenshell.util.unit as uu

    with open(path, "rb") as fh:  # a STEP file ends with its trailer; ifcopenshell opens one cut short as is
        fh.seek(max(0, path.stat().st_size - 4096))
        tail = fh.read()
    if path.suffix.lower() == ".ifc" and b"END-ISO-10303-21" not in tail:
        raise ViewselError(f"{path}: truncated: no END-ISO-10303-21; at its end (a download or export that broke "
                           "off); export or download it again")
    try:
        model = ifcopenshell.open(str(path))
    except Exception as e:  # ifcopenshell raises its own error types for every kind of bad file
        raise ViewselError(f"{path}: cannot be read as IFC ({type(e).__name__}: {e}); export it again as IFC2X3 or IFC4") from e
    if not model.by_type("IfcProject"):  # ifcopenshell opens a truncated file up to where it breaks off
        raise ViewselError(f"{path}: no IfcProject: the file is truncated or not a complete IFC model; export it "
                           "again as IFC2X3 or IFC4")
    scale = float(uu.calculate_unit_scale(model))
    # by_type groups by class; the file's own order (entity ids) is the order a user wrote them in
    elements = sorted((e for e in model.by_type("IfcElement") if not any(e.is_a(c) for c in _SKIP_CLASSES)),
                      key=lambda e: e.id())

    if not elements:
        raise ViewselError(f"{path}: holds no building elements (IfcElement), so no targets either; export the "
                           "model with its walls, slabs and members")
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if elements:
        it = ifcopenshell.geom.iterator(settings, model, 1, include=elements)
        if it.initialize():
            while True:
                shape = it.get()
                v = np.asarray(shape.geometry.verts, dtype=np.float64).reshape(-1, 3)
                f = np.asarray(shape.geometry.faces, dtype=np.int64).reshape(-1, 3)
                meshes[shape.id] = (v, f)
                if not it.next():
                    break

    objects: list[SourceObject] = []
    notes: list[str] = []
    no_geometry = 0
    for e in elements:
        pset = ue.get_pset(e, PSET) or {}
        pset = {k: v for k, v in pset.items() if k != "id"}
        attrs = canonical_attributes(pset)
        name = (e.Name or "").strip() or e.GlobalId
        layer_text = attrs.pop("layer", None)
        layer = "as_built" if layer_text in (None, "") else canonical_layer(str(layer_text))
        where = f"{e.is_a()} '{name}' (#{e.id()})"
        if layer is None:
            raise ViewselError(f"{path}: {where} has {PSET}.Layer = '{layer_text}'; use As-built, Materials or Targets")
        if "role" not in attrs and e.is_a("IfcSlab") and getattr(e, "PredefinedType", None) in _FLOOR_SLAB_TYPES:
            attrs["role"] = "floor"
        if e.id() not in meshes:
            if layer != "as_built":
                raise ViewselError(f"{path}: {where} is on the {layer_text} layer but has no body geometry; give it a"
                                   " Body representation")
            no_geometry += 1
            continue
        v, f = meshes[e.id()]
        native = None
        if e.ObjectPlacement is not None:
            R = np.asarray(up.get_local_placement(e.ObjectPlacement), dtype=np.float64)[:3, :3]
            native = R / np.linalg.norm(R, axis=0, keepdims=True)
        objects.append(SourceObject(name=name, layer=layer, attributes=attrs, vertices=v, faces=f, where=where,
                                    native_rotation=native))
    if no_geometry:
        notes.append(f"skipped {no_geometry} element(s) without body geometry")
    if not any(o.layer == "target" for o in objects):
        raise ViewselError(f"{path}: no targets; give the elements to install the property set {PSET} with"
                           " Layer = Targets (and Type, Normal, Order)")
    return BimSource(path=path, format="ifc", units=_unit_name(model, ifcopenshell), scale=scale,
                     objects=objects, notes=notes)
