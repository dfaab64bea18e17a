"""Read a Rhino ``.3dm`` BIM (the paper's platform) with rhino3dm.

Layers: an object belongs to the first layer on its layer path (outermost
first) named ``As-built``, ``Materials`` or ``Targets`` (any case; ``As built``,
``as_built``, ``Material``, ``Target`` also work), so ``Materials::Rack A`` is a
material. Objects on other layers are ignored. Geometry: mesh objects; Breps and
extrusions are read through the render meshes Rhino saved with them. With a
``site`` section in the run config every object is read and the section says
what each is (``bim.select``); its selectors see the object's name, layer path,
id and user strings. Attributes:
the object's user strings (Attributes > User Text), keys as in
``viewsel.bim``'s docstring, lengths in the model's units.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.bim.select import assign
from viewsel.bim.shapes import merge_meshes
from viewsel.bim.source import BimSource, SourceObject, canonical_attributes, canonical_layer
from viewsel.config.site import SiteConfig
from viewsel.io.errors import ViewselError

_UNIT_SCALES = {
    "Millimeters": 1e-3, "Centimeters": 1e-2, "Decimeters": 0.1, "Meters": 1.0, "Kilometers": 1e3,
    "Microns": 1e-6, "Inches": 0.0254, "Feet": 0.3048, "Yards": 0.9144,
}


def _faces(mesh) -> np.ndarray:
    """(m, 3) triangles of a rhino3dm Mesh; quads are split along their 0-2 diagonal."""
    tris = []
    for i in range(mesh.Faces.Count):
        a, b, c, d = mesh.Faces[i]
        tris.append((a, b, c))
        if d != c:
            tris.append((a, c, d))
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def _vertices(mesh) -> np.ndarray:
    return np.asarray([(p.X, p.Y, p.Z) for p in mesh.Vertices.ToPoint3dArray()], dtype=np.float64).reshape(-1, 3)


def _meshes_of(geometry, rhino3dm) -> list | None:
    """The rhino3dm Mesh objects of a geometry, [] for a Brep/extrusion saved without render meshes, None for non-surfaces."""
    if isinstance(geometry, rhino3dm.Mesh):
        return [geometry]
    if isinstance(geometry, rhino3dm.Brep):
        out = [geometry.Faces[i].GetMesh(rhino3dm.MeshType.Any) for i in range(len(geometry.Faces))]
        # a Brep with some faces unmeshed would come out with holes; treat it as unmeshed
        return [] if any(m is None for m in out) else out
    if isinstance(geometry, rhino3dm.Extrusion):
        m = geometry.GetMesh(rhino3dm.MeshType.Any)
        return [] if m is None else [m]
    return None


def read_rhino(path: Path, site=None) -> BimSource:
    """Read a .3dm file into a BimSource (world meshes in metres); ``site``: the config's site section."""
    import rhino3dm

    site = site or SiteConfig()

    model = rhino3dm.File3dm.Read(str(path))
    if model is None:
        raise ViewselError(f"{path}: cannot be read as a Rhino .3dm file; save it again from Rhino (version 8 or older)")
    unit = model.Settings.ModelUnitSystem
    unit_name = getattr(unit, "name", str(unit))
    notes: list[str] = []
    if unit_name in ("None", "Unset"):
        scale = 1.0
        notes.append("the model has no unit; read as metres")
    elif unit_name in _UNIT_SCALES:
        scale = _UNIT_SCALES[unit_name]
    else:
        raise ViewselError(f"{path}: model unit '{unit_name}' is not supported; set the model units"
                           " (Document Properties > Units) to millimetres or metres and scale the model")

    layer_of: dict[int, tuple[Optional[str], str]] = {}
    found_layers: set[str] = set()
    for layer in model.Layers:
        full = layer.FullPath or layer.Name
        kind = next((k for k in (canonical_layer(part) for part in full.split("::")) if k is not None), None)
        layer_of[layer.Index] = (kind, full)
        if kind is not None:
            found_layers.add(kind)
    if "target" not in found_layers and not site.given:
        raise ViewselError(f"{path}: no 'Targets' layer; add a layer named Targets (any case, sub-layers allowed)"
                           " holding the elements to install, next to As-built and Materials, or name the targets"
                           " in the config's site.targets (docs/bim.md: \"Real models\")")

    found: list[tuple[SourceObject, object]] = []
    for obj in model.Objects:
        attrs = obj.Attributes
        kind, layer_path = layer_of.get(attrs.LayerIndex, (None, ""))
        if kind is None and not site.given:
            continue
        name = attrs.Name or ""
        where = f"object '{name}' on layer '{layer_path}'" if name else f"unnamed object {attrs.Id} on layer '{layer_path}'"
        raw = {k: v for k, v in attrs.GetUserStrings()}
        o = SourceObject(name=name, layer=kind, attributes=canonical_attributes(raw), vertices=np.zeros((0, 3)),
                         faces=np.zeros((0, 3), dtype=np.int64), where=where)
        o.ident = {"name": name, "layer": layer_path, "object_id": str(attrs.Id), "tags": raw}
        found.append((o, obj.Geometry))
    kept = {id(o) for o in assign([o for o, _ in found], site, path)}

    objects: list[SourceObject] = []
    skipped = 0
    for o, geom in found:
        if id(o) not in kept:
            continue
        meshes = _meshes_of(geom, rhino3dm)
        where = o.where
        if meshes is None:
            if isinstance(geom, rhino3dm.InstanceReference):
                raise ViewselError(f"{path}: {where} is a block instance; explode it in Rhino (Explode) so its"
                                   " geometry is a mesh")
            skipped += 1
            continue
        if not meshes and not isinstance(geom, rhino3dm.Mesh):
            raise ViewselError(f"{path}: {where} is a {type(geom).__name__} saved without a render mesh; convert it"
                               " with the Mesh command or save the file with render meshes")
        v, o.faces = merge_meshes((_vertices(m), _faces(m)) for m in meshes)
        o.vertices = v * scale
        objects.append(o)
    if skipped:
        notes.append(f"skipped {skipped} object(s) without surfaces (curves, points, text) on the BIM layers")
    return BimSource(path=path, format="rhino", units=unit_name.lower(), scale=scale, objects=objects, notes=notes)
