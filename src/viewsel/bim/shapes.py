"""Triangle meshes of simple building shapes: boxes, sets of boxes, rectilinear slabs with holes.

A mesh is a pair (vertices (n, 3) float, faces (m, 3) int) with faces wound
counter-clockwise seen from outside. These shapes serve the YAML scene format
(boxes), the sample BIMs and the tests.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from viewsel.geometry.transforms import CORNER_SIGNS, transform_points

# The 12 triangles of a box, as indices into its corners in CORNER_SIGNS order
# (index = 4 * (sx > 0) + 2 * (sy > 0) + (sz > 0)), outward-facing.
_BOX_FACES = np.array([
    [0, 1, 3], [0, 3, 2],  # x = -1
    [4, 6, 7], [4, 7, 5],  # x = +1
    [0, 4, 5], [0, 5, 1],  # y = -1
    [2, 3, 7], [2, 7, 6],  # y = +1
    [0, 2, 6], [0, 6, 4],  # z = -1
    [1, 5, 7], [1, 7, 3],  # z = +1
], dtype=np.int64)


def box_mesh(size: Sequence[float], box2frame: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A box of full side lengths ``size`` (3,), centred at the origin of its own frame, moved by box2frame (4, 4).

    returns : vertices (8, 3) float, faces (12, 3) int
    """
    size = np.asarray(size, dtype=np.float64)
    v = CORNER_SIGNS * size / 2.0
    if box2frame is not None:
        v = transform_points(box2frame, v)
    return v, _BOX_FACES.copy()


def merge_meshes(meshes: Iterable[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh from several: vertices stacked, face indices shifted."""
    vs, fs, n = [], [], 0
    for v, f in meshes:
        v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        vs.append(v)
        fs.append(np.asarray(f, dtype=np.int64).reshape(-1, 3) + n)
        n += len(v)
    if not vs:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(vs), np.concatenate(fs)


def boxes_mesh(boxes: Iterable[tuple[Sequence[float], np.ndarray | None]]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh from boxes given as (size (3,), box2frame (4, 4) or None)."""
    return merge_meshes(box_mesh(size, T) for size, T in boxes)


def slab_mesh(rects: Sequence[Sequence[float]], holes: Sequence[Sequence[float]] = (), z_bottom: float = -0.2,
              z_top: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A closed prism over a rectilinear outline: the union of ``rects`` minus ``holes``.

    rects, holes : sequences of (x0, y0, x1, y1) axis-aligned rectangles, metres.
    The plane is cut into the cells of the grid of all rectangle edges; a cell
    is solid when its centre is in some rect and in no hole. Top and bottom
    faces are two triangles per solid cell, sides close every cell edge that
    borders a non-solid cell, so the mesh is watertight with no T-junctions.
    returns : vertices (n, 3) float, faces (m, 3) int
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    holes = np.asarray(holes, dtype=np.float64).reshape(-1, 4)
    xs = np.unique(np.concatenate([rects[:, [0, 2]].ravel(), holes[:, [0, 2]].ravel()]))
    ys = np.unique(np.concatenate([rects[:, [1, 3]].ravel(), holes[:, [1, 3]].ravel()]))
    cx = (xs[:-1] + xs[1:]) / 2.0
    cy = (ys[:-1] + ys[1:]) / 2.0
    CX, CY = np.meshgrid(cx, cy, indexing="ij")

    def covered(r):
        return (CX[..., None] > r[:, 0]) & (CX[..., None] < r[:, 2]) & (CY[..., None] > r[:, 1]) & (CY[..., None] < r[:, 3])

    solid = covered(rects).any(-1)
    if len(holes):
        solid &= ~covered(holes).any(-1)
    nx, ny = len(xs), len(ys)

    def vid(i, j, top):
        return (i * ny + j) * 2 + int(top)

    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    verts = np.stack([np.repeat(gx.ravel(), 2), np.repeat(gy.ravel(), 2),
                      np.tile([z_bottom, z_top], nx * ny)], axis=1)
    faces = []
    padded = np.pad(solid, 1)
    for i, j in np.argwhere(solid):
        a, b, c, d = (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)
        faces += [[vid(*a, 1), vid(*b, 1), vid(*c, 1)], [vid(*a, 1), vid(*c, 1), vid(*d, 1)]]
        faces += [[vid(*a, 0), vid(*c, 0), vid(*b, 0)], [vid(*a, 0), vid(*d, 0), vid(*c, 0)]]
        # each side edge (p -> q) runs counter-clockwise around the cell seen from above
        for (di, dj), p, q in (((0, -1), a, b), ((1, 0), b, c), ((0, 1), c, d), ((-1, 0), d, a)):
            if not padded[i + 1 + di, j + 1 + dj]:
                faces += [[vid(*p, 0), vid(*q, 0), vid(*q, 1)], [vid(*p, 0), vid(*q, 1), vid(*p, 1)]]
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[faces]
