"""Floor polygons from the top faces of floor meshes (paper §4.2.1, Fig. 9).

The triangles at the height of a floor mesh's top surface are projected to the
plane and merged with shapely; what comes out is one or more polygons, holes
kept (a shaft, a column through the slab). The supervising robots' bases are
sampled inside them.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

GRID = 1e-6
"""Coordinates are snapped to this grid (metres) while merging, so triangles that share an edge merge exactly."""

_MIN_AREA = 1e-8


def top_face_triangles(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> np.ndarray:
    """The triangles of a mesh's top surface, projected to the plane.

    vertices : (n, 3) float world, faces : (m, 3) int; tolerance : metres.
    A triangle belongs to the top surface when all three corners lie within
    ``tolerance`` of the mesh's highest point and it faces up.
    returns : (t, 3, 2) float
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return np.zeros((0, 3, 2))
    tri = v[f]
    top = v[:, 2].max()
    near_top = np.all(tri[:, :, 2] >= top - tolerance, axis=1)
    n_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    return tri[near_top & (n_z > 0)][:, :, :2]


def floor_polygons(meshes_world: Iterable[tuple[np.ndarray, np.ndarray]], tolerance: float) -> list[Polygon]:
    """The union of the top faces of the given floor meshes, as polygons with holes.

    meshes_world : (vertices (n, 3), faces (m, 3)) pairs in world coordinates, metres.
    returns : polygons, exteriors counter-clockwise and holes clockwise, largest first.
    """
    tris = [top_face_triangles(v, f, tolerance) for v, f in meshes_world]
    tris = [t for t in tris if len(t)]
    if not tris:
        return []
    tri = np.concatenate(tris)
    shells = shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1))
    merged = shapely.union_all(shells[shapely.area(shells) > _MIN_AREA], grid_size=GRID)
    parts = list(merged.geoms) if isinstance(merged, MultiPolygon) else [merged]
    out = []
    for p in parts:
        if not isinstance(p, Polygon) or p.area <= _MIN_AREA:
            continue
        # the grid-snapped union keeps the triangulation's collinear vertices; drop them
        out.append(orient(p.simplify(0.0), 1.0))
    out.sort(key=lambda p: (-round(p.area, 9), p.bounds))
    return out


def _ring(coords) -> list[list[float]]:
    pts = np.asarray(coords, dtype=np.float64)[:-1]
    return (np.round(pts, 9) + 0.0).tolist()


def polygons_to_json(polygons: Iterable[Polygon]) -> list[dict]:
    """``floor_polygons`` of scene.json: ``[{exterior: [[x, y], ...], holes: [[[x, y], ...], ...]}]``, rings not closed."""
    return [{"exterior": _ring(p.exterior.coords), "holes": [_ring(h.coords) for h in p.interiors]} for p in polygons]


def polygons_from_json(data: Iterable[dict]) -> list[Polygon]:
    """Shapely polygons from scene.json's ``floor_polygons``."""
    return [Polygon(d["exterior"], d.get("holes", [])) for d in data]
