"""Read a Rhino ``.3dm`` BIM (the paper's platform) with rhino3dm.

Layers: an object belongs to the first layer on its layer path (outermost
first) named ``As-built``, ``Materials`` or ``Targets`` (any case; ``As built``,
``as_built``, ``Material``, ``Target`` also work), so ``Materials::Rack A`` is a
material. Objects on other layers are ignored. Geometry: mesh objects; Breps and
extrusions are read through the render meshes Rhino saved with them. Attributes:
the object's user strings (Attributes > User Text), keys as in
``pipeline.bim``'s docstring, lengths in the model's units.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ViewselError
from .source import BimSource, SourceObject, canonical_attributes, canonical_layer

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


def read_rhino(path: Path) -> BimSource:
    """Read a .3dm file into a BimSource (world meshes in metres)."""
    import rhino3dm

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

    layer_of: dict[int, tuple[str, str]] = {}
    found_layers: set[str] = set()
    for layer in model.Layers:
        full = layer.FullPath or layer.Name
        kind = next((k for k in (canonical_layer(part) for part in full.split("::")) if k is not None), None)
        if kind is not None:
            layer_of[layer.Index] = (kind, full)
            found_layers.add(kind)
    if "target" not in found_layers:
        raise ViewselError(f"{path}: no 'Targets' layer; add a layer named Targets (any case, sub-layers allowed)"
                           " holding the elements to install, next to As-built and Materials")

    objects: list[SourceObject] = []
    skipped = 0
    for obj in model.Objects:
        attrs = obj.Attributes
        if attrs.LayerIndex not in layer_of:
            continue
        kind, layer_path = layer_of[attrs.LayerIndex]
        name = attrs.Name or ""
        where = f"object '{name}' on layer '{layer_path}'" if name else f"unnamed object {attrs.Id} on layer '{layer_path}'"
        geom = obj.Geometry
        meshes = _meshes_of(geom, rhino3dm)
        if meshes is None:
            if isinstance(geom, rhino3dm.InstanceReference):
                raise ViewselError(f"{path}: {where} is a block instance; explode it in Rhino (Explode) so its"
                                   " geometry is a mesh")
            skipped += 1
            continue
        if not meshes and not isinstance(geom, rhino3dm.Mesh):
            raise ViewselError(f"{path}: {where} is a {type(geom).__name__} saved without a render mesh; convert it"
                               " with the Mesh command or save the file with render meshes")
        vs, fs, n = [], [], 0
        for m in meshes:
            v = _vertices(m)
            vs.append(v)
            fs.append(_faces(m) + n)
            n += len(v)
        vertices = np.concatenate(vs) * scale if vs else np.zeros((0, 3))
        faces = np.concatenate(fs) if fs else np.zeros((0, 3), dtype=np.int64)
        raw = {k: v for k, v in attrs.GetUserStrings()}
        objects.append(SourceObject(name=name, layer=kind, attributes=canonical_attributes(raw),
                                    vertices=vertices, faces=faces, where=where))
    if skipped:
        notes.append(f"skipped {skipped} object(s) without surfaces (curves, points, text) on the BIM layers")
    return BimSource(path=path, format="rhino", units=unit_name.lower(), scale=scale, objects=objects, notes=notes)
