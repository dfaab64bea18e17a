"""Read an IFC BIM with ifcopenshell: a documented mapping of entities and one property set to Table 1's layers.

Mapping:
- Entities: every ``IfcElement`` with body geometry (walls, slabs, columns,
  members, proxies, furniture, ...), except feature and virtual elements
  (openings, projections). Spaces and other spatial elements are not read.
- Property set ``Viewsel`` (on the element or its type):
  ``Layer`` (``As-built`` / ``Materials`` / ``Targets``; default As-built),
  ``Type``, ``Role``, ``Position``, ``Rotation`` / ``RotationRpyDeg``,
  ``PickDirection``, ``Offset``, ``Normal``, ``Order``: the keys of
  ``viewsel.bim``'s docstring. Vectors are text (``"0, -1, 0"``); lengths
  (Position, Offset) are in the project's length unit.
- Role: ``Role`` if set (an empty text means none), else ``floor`` for an
  ``IfcSlab`` whose PredefinedType is FLOOR or BASESLAB.
- Name: ``Name``, else the GlobalId.
- Geometry: world-space triangles from ``ifcopenshell.geom`` with
  use-world-coords, which gives metres whatever the project unit, on every
  core. An assembly (``IfcElementAssembly``, an elemented wall, a curtain wall,
  a stair: anything ``IfcRelAggregates`` makes of elements) is one element
  made of its own and its parts' geometry.
- The config's ``site`` section (``bim.select``) is applied before anything
  is tessellated; its selectors see the Name, GlobalId, class (with its
  superclasses), containing storey and properties.
- A material without a ``Rotation`` takes the rotation of its ObjectPlacement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewsel.bim.select import assign
from viewsel.bim.shapes import merge_meshes
from viewsel.bim.source import BimSource, SourceObject, canonical_attributes, canonical_layer
from viewsel.config.site import SiteConfig
from viewsel.io.errors import ViewselError
from viewsel.run.executor import usable_cores

PSET = "Viewsel"
"""Name of the property set viewsel reads."""
FLOOR_SLAB_TYPES = ("FLOOR", "BASESLAB")
_SKIP_CLASSES = ("IfcFeatureElement", "IfcVirtualElement")


def unit_name(model, ifcopenshell) -> str:
    import ifcopenshell.util.unit as uu

    unit = uu.get_project_unit(model, "LENGTHUNIT")
    if unit is None:
        return "metre (no unit declared)"
    if unit.is_a("IfcSIUnit"):
        return f"{(unit.Prefix or '').lower()}metre"
    return str(getattr(unit, "Name", unit.is_a())).lower()


def _classes(e, schema) -> list[str]:
    """An entity's class and its superclasses, most specific first."""
    out, decl = [], schema.declaration_by_name(e.is_a())
    while decl is not None:
        out.append(decl.name())
        decl = decl.supertype()
    return out


def _parts(e) -> list:
    """The elements an element is made of (IfcRelAggregates, nested), for assemblies and elemented walls."""
    out = []
    for rel in getattr(e, "IsDecomposedBy", None) or ():
        for p in rel.RelatedObjects:
            if p.is_a("IfcElement"):
                out.append(p)
                out.extend(_parts(p))
    return out


def _whole(e):
    """The outermost element an element is a part of (itself when it is no part)."""
    while True:
        up = next((r.RelatingObject for r in getattr(e, "Decomposes", None) or () if r.RelatingObject.is_a("IfcElement")), None)
        if up is None:
            return e
        e = up


def _storey(e, ue) -> str | None:
    """Name of the building storey containing an element (climbing spaces and aggregates)."""
    s = ue.get_container(e)
    for _ in range(8):
        if s is None or s.is_a("IfcBuildingStorey"):
            break
        s = ue.get_aggregate(s) or ue.get_container(s)
    return (s.Name or s.GlobalId) if s is not None and s.is_a("IfcBuildingStorey") else None


def _tags(e, ue) -> dict[str, str]:
    """An element's properties as text: ``Pset.Name`` and ``Name`` of every property and quantity set (its type's
    too), and its Tag, ObjectType, PredefinedType and Description."""
    out: dict[str, str] = {}
    for pset, props in (ue.get_psets(e) or {}).items():
        for k, v in props.items():
            if k == "id" or isinstance(v, (dict, list)):
                continue
            out[f"{pset}.{k}"] = str(v)
            out.setdefault(k, str(v))
    for k in ("Tag", "ObjectType", "PredefinedType", "Description"):
        v = getattr(e, k, None)
        if v not in (None, ""):
            out.setdefault(k, str(v))
    return out


def element_identities(model) -> list[tuple[object, dict]]:
    """Every element viewsel reads (see the module docstring; an assembly's parts are inside it), with what the
    config's site selectors match, in the file's order."""
    import ifcopenshell.util.element as ue

    schema = ifcopenshell_schema(model)
    out = []
    for e in sorted(model.by_type("IfcElement"), key=lambda e: e.id()):
        if any(e.is_a(c) for c in _SKIP_CLASSES) or _whole(e) is not e:
            continue
        whole_storey = _storey(e, ue)
        out.append((e, {"name": (e.Name or "").strip() or e.GlobalId, "global_id": e.GlobalId,
                        "classes": _classes(e, schema), "storey": whole_storey, "tags": _tags(e, ue)}))
    return out


def ifcopenshell_schema(model):
    import ifcopenshell.ifcopenshell_wrapper as w

    return w.schema_by_name(model.schema)


def open_ifc(path: Path):
    """The ifcopenshell model of a file, with one line for a file that is truncated or no IFC."""
    import ifcopenshell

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
    return model


def tessellate(model, elements: list, threads: int | None = None,
               outlines: bool = False) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """World triangles in metres of the given elements, by entity id, with ifcopenshell's geometry iterator on
    ``threads`` cores (default: every core this process may use). Elements without body geometry are absent.
    ``outlines``: openings and boolean results left out (quicker; enough for a plan view, not for extract-bim)."""
    import ifcopenshell.geom

    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if not elements:
        return meshes
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    if outlines:
        for key in ("disable-opening-subtractions", "disable-boolean-result"):
            settings.set(key, True)
    it = ifcopenshell.geom.iterator(settings, model, int(threads or usable_cores()), include=elements)
    if it.initialize():
        while True:
            shape = it.get()
            v = np.asarray(shape.geometry.verts, dtype=np.float64).reshape(-1, 3)
            f = np.asarray(shape.geometry.faces, dtype=np.int64).reshape(-1, 3)
            meshes[shape.id] = (v, f)
            if not it.next():
                break
    return meshes


def with_parts(e) -> list:
    """An element and the elements it is made of: what its geometry is tessellated from."""
    return [e] + _parts(e)


def element_mesh(e, meshes: dict[int, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray] | None:
    """An element's world mesh from ``tessellate``'s meshes: its own and its parts' triangles in one, None where
    neither has body geometry."""
    pieces = [meshes[x.id()] for x in with_parts(e) if x.id() in meshes]
    return merge_meshes(pieces) if pieces else None


def read_ifc(path: Path, site=None) -> BimSource:
    """Read an .ifc file into a BimSource (world meshes in metres); ``site``: the config's site section, applied
    before tessellation so what it leaves out costs nothing."""
    import ifcopenshell.util.element as ue
    import ifcopenshell.util.placement as up
    import ifcopenshell.util.unit as uu

    site = site or SiteConfig()
    model = open_ifc(path)
    scale = float(uu.calculate_unit_scale(model))
    found = element_identities(model)
    if not found:
        raise ViewselError(f"{path}: holds no building elements (IfcElement), so no targets either; export the "
                           "model with its walls, slabs and members")

    candidates: list[SourceObject] = []
    entity = {}
    for e, ident in found:
        pset = ue.get_pset(e, PSET) or {}
        pset = {k: v for k, v in pset.items() if k != "id"}
        attrs = canonical_attributes(pset)
        name = ident["name"]
        layer_text = attrs.pop("layer", None)
        layer = "as_built" if layer_text in (None, "") else canonical_layer(str(layer_text))
        where = f"{e.is_a()} '{name}' (#{e.id()})"
        if layer is None:
            raise ViewselError(f"{path}: {where} has {PSET}.Layer = '{layer_text}'; use As-built, Materials or Targets")
        if "role" not in attrs and e.is_a("IfcSlab") and getattr(e, "PredefinedType", None) in FLOOR_SLAB_TYPES:
            attrs["role"] = "floor"
        o = SourceObject(name=name, layer=layer, attributes=attrs, vertices=np.zeros((0, 3)),
                         faces=np.zeros((0, 3), dtype=np.int64), where=where, ident=ident)
        candidates.append(o)
        entity[id(o)] = e
    kept = assign(candidates, site, path)
    meshes = tessellate(model, [x for o in kept for x in with_parts(entity[id(o)])])

    objects: list[SourceObject] = []
    notes: list[str] = []
    no_geometry = 0
    for o in kept:
        e = entity[id(o)]
        mesh = element_mesh(e, meshes)
        if mesh is None:
            if o.layer != "as_built":
                raise ViewselError(f"{path}: {o.where} is a {o.layer} but has no body geometry, nor have its parts;"
                                   " choose an element with a Body representation")
            no_geometry += 1
            continue
        o.vertices, o.faces = mesh
        if e.ObjectPlacement is not None:
            R = np.asarray(up.get_local_placement(e.ObjectPlacement), dtype=np.float64)[:3, :3]
            o.native_rotation = R / np.linalg.norm(R, axis=0, keepdims=True)
        objects.append(o)
    if no_geometry:
        notes.append(f"skipped {no_geometry} element(s) without body geometry")
    if not any(o.layer == "target" for o in objects):
        raise ViewselError(f"{path}: no targets; name the elements to install in the config's site.targets (docs/bim.md: "
                           f"\"Real models\"; `viewsel inspect {path}` lists them) or give them the property set {PSET}"
                           " with Layer = Targets (and Type, Normal, Order)")
    return BimSource(path=path, format="ifc", units=unit_name(model, None), scale=scale,
                     objects=objects, notes=notes)
