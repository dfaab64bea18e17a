"""Models as an architect gives them, written by the tests: no viewsel layers, no property set Viewsel.

``write_house_ifc``: IFC4 in millimetres, storeys EG (0) and OG (2.6 m, its
floor slab the ceiling of EG), four outer walls meeting at corners, a table and
a wardrobe, and an elemented stud wall (IfcWallElementedCase made of IfcMember
studs and two IfcPlate sheets, no geometry of its own) standing free in the
room. ``write_house_3dm``: the same ground floor in Rhino, millimetres, layers
``Walls``, ``Walls::Interior``, ``Slabs``, ``Furniture``, no user strings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewsel.bim.shapes import box_mesh
from viewsel.geometry.transforms import make_transform

ROOM = (6.0, 5.0)
"""Inner size of the room (x, y), metres; the outer walls stand around it, 0.2 m thick."""
WALL_T = 0.2
CEILING = 2.6
STUD_WALL = {"centre": (3.0, 3.2), "length": 1.2, "height": 2.4, "thickness": 0.1}
"""The elemented wall: along x, its face normal y; metres."""


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return box_mesh(hi - lo, make_transform(np.eye(3), (lo + hi) / 2))


def outer_walls():
    """(name, (vertices, faces)) of the four outer walls, metres, meeting at the corners."""
    X, Y = ROOM
    t = WALL_T
    return [("Wall-South", _box((-t, -t, 0), (X + t, 0, CEILING))),
            ("Wall-North", _box((-t, Y, 0), (X + t, Y + t, CEILING))),
            ("Wall-West", _box((-t, 0, 0), (0, Y, CEILING))),
            ("Wall-East", _box((X, 0, 0), (X + t, Y, CEILING)))]


def stud_wall_parts():
    """(class, name, mesh) of the elemented wall's parts, metres: 4 studs and two 12 mm sheets."""
    cx, cy = STUD_WALL["centre"]
    L, H, T = STUD_WALL["length"], STUD_WALL["height"], STUD_WALL["thickness"]
    sheet = 0.012
    core = T - 2 * sheet
    out = []
    for k, x in enumerate(np.linspace(cx - L / 2 + 0.03, cx + L / 2 - 0.03, 4)):
        out.append(("IfcMember", f"Stud {k + 1}", _box((x - 0.03, cy - core / 2, 0), (x + 0.03, cy + core / 2, H))))
    out.append(("IfcPlate", "Sheet A", _box((cx - L / 2, cy - T / 2, 0), (cx + L / 2, cy - core / 2, H))))
    out.append(("IfcPlate", "Sheet B", _box((cx - L / 2, cy + core / 2, 0), (cx + L / 2, cy + T / 2, H))))
    return out


def furniture():
    return [("Table", _box((4.2, 0.6, 0), (5.4, 1.4, 0.75))), ("Wardrobe", _box((0.2, 4.2, 0), (1.4, 4.8, 2.0)))]


def write_house_ifc(path: Path, with_upper_storey: bool = True, corner: float | None = None) -> Path:
    """The IFC described in the module docstring (millimetres). ``corner``: a wall 'Wall-Corner' meets the stud
    wall's west end at a right angle on the robot's side, overlapping it by this (0: flush), metres."""
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.project
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    api = ifcopenshell.api
    model = api.project.create_file(version="IFC4")
    project = api.root.create_entity(model, ifc_class="IfcProject", name="House")
    api.unit.assign_unit(model, units=[api.unit.add_si_unit(model, unit_type="LENGTHUNIT", prefix="MILLI")])
    ctx = api.context.add_context(model, context_type="Model")
    body = api.context.add_context(model, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW",
                                   parent=ctx)
    site = api.root.create_entity(model, ifc_class="IfcSite", name="Site")
    building = api.root.create_entity(model, ifc_class="IfcBuilding", name="House")
    api.aggregate.assign_object(model, products=[site], relating_object=project)
    api.aggregate.assign_object(model, products=[building], relating_object=site)
    storeys = {}
    for name, z in (("EG", 0.0), ("OG", CEILING)) if with_upper_storey else (("EG", 0.0),):
        s = api.root.create_entity(model, ifc_class="IfcBuildingStorey", name=name)
        s.Elevation = z * 1000.0
        api.aggregate.assign_object(model, products=[s], relating_object=building)
        storeys[name] = s

    def element(cls, name, mesh, storey="EG", **kw):
        el = api.root.create_entity(model, ifc_class=cls, name=name, **kw)
        if storey is not None:
            api.spatial.assign_container(model, products=[el], relating_structure=storeys[storey])
        api.geometry.edit_object_placement(model, product=el, matrix=np.eye(4), is_si=True)
        if mesh is not None:
            v, f = mesh
            rep = api.geometry.add_mesh_representation(model, context=body, vertices=[v.tolist()],
                                                       faces=[f.tolist()])
            api.geometry.assign_representation(model, product=el, representation=rep)
        return el

    X, Y = ROOM
    t = WALL_T
    element("IfcSlab", "Floor EG", _box((-t, -t, -0.25), (X + t, Y + t, 0.0)), predefined_type="FLOOR")
    for name, mesh in outer_walls():
        element("IfcWall", name, mesh)
    for name, mesh in furniture():
        element("IfcFurniture", name, mesh)
    wall = element("IfcWallElementedCase", "Stud wall W1", None)
    parts = [element(cls, name, mesh, storey=None) for cls, name, mesh in stud_wall_parts()]
    api.aggregate.assign_object(model, products=parts, relating_object=wall)
    if corner is not None:
        cx, cy = STUD_WALL["centre"]
        x1 = cx - STUD_WALL["length"] / 2 + corner
        element("IfcWall", "Wall-Corner", _box((x1 - 0.1, 2.5, 0.0), (x1, cy + STUD_WALL["thickness"] / 2, 2.4)))
    if with_upper_storey:
        element("IfcSlab", "Floor OG", _box((-t, -t, CEILING), (X + t, Y + t, CEILING + 0.25)), storey="OG",
                predefined_type="FLOOR")
        element("IfcWall", "Wall-OG-South", _box((-t, -t, CEILING + 0.25), (X + t, 0, 2 * CEILING)), storey="OG")
    model.write(str(path))
    return path


def write_house_3dm(path: Path) -> dict:
    """The Rhino model described in the module docstring (millimetres, architect's layers, no user strings);
    returns {"panel": the stud wall's object id}."""
    import rhino3dm

    model = rhino3dm.File3dm()
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Millimeters
    index = {}
    for full in ("Walls", "Walls::Interior", "Slabs", "Furniture"):
        lay = rhino3dm.Layer()
        parts = full.split("::")
        lay.Name = parts[-1]
        if len(parts) > 1:
            lay.ParentLayerId = model.Layers[index[parts[0]]].Id
        index[full] = model.Layers.Add(lay)

    def add(layer, name, mesh):
        v, f = mesh
        m = rhino3dm.Mesh()
        for p in v * 1000.0:
            m.Vertices.Add(*map(float, p))
        for a, b, c in f:
            m.Faces.AddFace(int(a), int(b), int(c))
        attrs = rhino3dm.ObjectAttributes()
        attrs.Name = name
        attrs.LayerIndex = index[layer]
        return model.Objects.AddMesh(m, attrs)

    X, Y = ROOM
    t = WALL_T
    add("Slabs", "Floor", _box((-t, -t, -0.25), (X + t, Y + t, 0.0)))
    for name, mesh in outer_walls():
        add("Walls", name, mesh)
    for name, mesh in furniture():
        add("Furniture", name, mesh)
    cx, cy = STUD_WALL["centre"]
    L, H, T = STUD_WALL["length"], STUD_WALL["height"], STUD_WALL["thickness"]
    ids = {"panel": add("Walls::Interior", "", _box((cx - L / 2, cy - T / 2, 0), (cx + L / 2, cy + T / 2, H)))}
    model.Write(str(path), 7)
    return ids
