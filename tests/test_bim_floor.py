"""Tests of the floor polygons (paper §4.2.1, Fig. 9): top faces merged, holes kept, sides and lower faces ignored."""

import numpy as np
import pytest
from shapely.geometry import Point

from viewsel.bim.floor import floor_polygons, polygons_from_json, polygons_to_json, top_face_triangles
from viewsel.bim.shapes import box_mesh, boxes_mesh, slab_mesh
from viewsel.geometry.transforms import make_transform

L_RECTS = [(0.0, 0.0, 4.0, 2.0), (0.0, 2.0, 2.0, 4.0)]
COLUMN_HOLE = (0.5, 0.5, 0.8, 0.8)
L_AREA = 4.0 * 2.0 + 2.0 * 2.0 - 0.3 * 0.3


def test_l_shaped_slab_with_a_column_hole_gives_its_area_and_the_hole():
    v, f = slab_mesh(L_RECTS, [COLUMN_HOLE], z_bottom=-0.25, z_top=0.0)
    polys = floor_polygons([(v, f)], tolerance=0.01)
    assert len(polys) == 1
    p = polys[0]
    assert p.area == pytest.approx(L_AREA)
    assert len(p.interiors) == 1
    assert p.contains(Point(3.0, 1.0)) and p.contains(Point(1.0, 3.0))
    assert not p.contains(Point(3.0, 3.0))  # the notch of the L
    assert not p.contains(Point(0.65, 0.65))  # the column's hole
    assert p.exterior.is_ccw and not p.interiors[0].is_ccw
    # the merged outline keeps only its corners, not the triangulation's vertices
    assert len(p.exterior.coords) - 1 == 6 and len(p.interiors[0].coords) - 1 == 4


def test_the_same_floor_from_touching_boxes_merges_to_the_same_polygon():
    # the L with a hole tiled by five boxes: their top faces share edges and merge into one polygon with a hole
    tiles = [(0, 0, 4, 0.5), (0, 0.5, 0.5, 0.8), (0.8, 0.5, 4, 0.8), (0, 0.8, 4, 2), (0, 2, 2, 4)]
    boxes = [((x1 - x0, y1 - y0, 0.2), make_transform(translation=((x0 + x1) / 2, (y0 + y1) / 2, -0.1)))
             for x0, y0, x1, y1 in tiles]
    polys = floor_polygons([boxes_mesh(boxes)], tolerance=0.01)
    assert len(polys) == 1 and polys[0].area == pytest.approx(L_AREA) and len(polys[0].interiors) == 1


def test_side_faces_and_lower_parts_do_not_count():
    # a slab with a thick lower part: only the top (z = 0) counts, not the footprint of the bigger lower box
    top = box_mesh((2, 2, 0.2), make_transform(translation=(0, 0, -0.1)))
    lower = box_mesh((3, 3, 0.2), make_transform(translation=(0, 0, -0.3)))
    v = np.concatenate([top[0], lower[0]])
    f = np.concatenate([top[1], lower[1] + len(top[0])])
    polys = floor_polygons([(v, f)], tolerance=0.01)
    assert len(polys) == 1 and polys[0].area == pytest.approx(4.0)
    # vertical faces whose corners are near the top never form area
    tris = top_face_triangles(*top, tolerance=0.5)
    assert len(tris) == 2


def test_separate_floors_give_separate_polygons_at_their_own_heights():
    a = box_mesh((2, 2, 0.2), make_transform(translation=(0, 0, -0.1)))
    b = box_mesh((1, 1, 0.3), make_transform(translation=(5, 0, 0.15)))  # a raised platform, top at 0.3
    polys = floor_polygons([a, b], tolerance=0.01)
    assert [round(p.area, 6) for p in polys] == [4.0, 1.0]
    assert floor_polygons([], tolerance=0.01) == []


def test_polygons_json_round_trip():
    v, f = slab_mesh(L_RECTS, [COLUMN_HOLE])
    polys = floor_polygons([(v, f)], tolerance=0.01)
    data = polygons_to_json(polys)
    assert set(data[0]) == {"exterior", "holes"} and len(data[0]["holes"]) == 1
    assert data[0]["exterior"][0] != data[0]["exterior"][-1]  # rings are written open
    back = polygons_from_json(data)
    assert back[0].equals(polys[0])
