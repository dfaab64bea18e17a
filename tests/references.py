"""Plain per-ray references for the exact visibility model (Eq. 6 on exact distances): meshes by Moller-Trumbore,
boxes by the slab test coordinate by coordinate, one segment at a time; shared by the tests."""

import numpy as np

from viewsel.geometry import transforms


def box_mesh(center, extent, rotation=None) -> tuple[np.ndarray, np.ndarray]:
    """The 8 vertices (world) and 12 outward triangles of a box."""
    R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    v = transforms.CORNER_SIGNS * (np.asarray(extent, dtype=float) / 2.0)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads])
    return v @ R.T + np.asarray(center, dtype=float), f


def merge(*meshes) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of several (vertices, triangles)."""
    V, F, n = [], [], 0
    for v, f in meshes:
        V.append(v)
        F.append(f + n)
        n += len(v)
    return np.concatenate(V), np.concatenate(F)


def moller_trumbore(o: np.ndarray, d: np.ndarray, V: np.ndarray, F: np.ndarray) -> float:
    """Plain numpy Moller-Trumbore, one ray against every triangle: the smallest t >= 0 of o + t d on a triangle
    (inf where none)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
    return float(t[hit].min()) if hit.any() else np.inf


def slab_reference(o: np.ndarray, d: np.ndarray, center, rotation, extent) -> float:
    """One ray against one solid box, coordinate by coordinate in plain Python: its entry t >= 0 (inf if none)."""
    x = (o - center) @ rotation
    dd = d @ rotation
    lo, hi = -np.inf, np.inf
    for a in range(3):
        h = extent[a] / 2.0
        if dd[a] == 0.0:
            if abs(x[a]) > h:
                return np.inf
            continue
        t1, t2 = (-h - x[a]) / dd[a], (h - x[a]) / dd[a]
        lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    lo = max(lo, 0.0)
    return lo if lo <= hi else np.inf


def visible_by_hand(origin, point, eps, meshes=(), boxes=()) -> bool:
    """Eq. 6 on exact distances for one segment: the first hit over the meshes and boxes at >= |segment| - eps."""
    d = np.asarray(point, float) - np.asarray(origin, float)
    t = min([moller_trumbore(np.asarray(origin, float), d, V, F) for V, F in meshes] +
            [slab_reference(np.asarray(origin, float), d, c, R, e) for c, R, e in boxes] + [np.inf])
    return bool(t * np.linalg.norm(d) >= np.linalg.norm(d) - eps)
