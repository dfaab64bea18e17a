"""Rendering with PyBullet's tiny renderer: OpenCV camera poses and intrinsics to RGB, metric depth and segmentation.

Kept beside ``pybullet_world`` (which owns bodies and collision queries) so the
conversions between viewsel's OpenCV camera model and OpenGL's matrices live
in one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .pybullet_world import World, _pb


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: image size in pixels, focal lengths and principal point in pixels (OpenCV)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def scaled(self, s: float) -> "Intrinsics":
        """The same camera at s times the resolution."""
        w, h = max(int(round(self.width * s)), 1), max(int(round(self.height * s)), 1)
        return Intrinsics(w, h, self.fx * w / self.width, self.fy * h / self.height, self.cx * w / self.width,
                          self.cy * h / self.height)


@dataclass
class Rendered:
    """One rendered view, (H, W) images in OpenCV pixel order (row v, column u).

    rgb (H, W, 3) uint8, or None where it was not asked for; depth (H, W) float64 metres along the optical
    axis (inf where nothing was hit); body (H, W) int32 body id (-1: background); link (H, W) int32 link index
    (-1: the base or background), or None where it was not asked for.
    """

    rgb: Optional[np.ndarray]
    depth: np.ndarray
    body: np.ndarray
    link: Optional[np.ndarray]


def _projection_matrix(K: Intrinsics, near: float, far: float) -> list[float]:
    """OpenGL projection (column-major, 16 floats) of a pinhole camera with OpenCV intrinsics.

    near, far : metres. For square pixels and a centred principal point this is
    PyBullet's ``computeProjectionMatrixFOV`` (vertical FOV 2 atan(H / 2 fy),
    aspect W / H) but for one term, ``P[1, 2] = 2 / H``: the tiny renderer
    samples pixel rows at integer window coordinates and flips the image, so
    without it every rendered row would lie one pixel above the OpenCV model's
    (tests/test_simulate.py checks both). Built from fx, fy, cx, cy it keeps
    any intrinsics registered with the OpenCV model the rest of viewsel uses.
    """
    w, h = K.width, K.height
    P = np.zeros((4, 4))
    P[0, 0] = 2 * K.fx / w
    P[1, 1] = 2 * K.fy / h
    P[0, 2] = 1 - 2 * K.cx / w
    P[1, 2] = 2 * (K.cy + 1) / h - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def _view_matrix(cam2world: np.ndarray) -> list[float]:
    """OpenGL view matrix (column-major) of an OpenCV camera pose: flip y and z (OpenGL looks down -z, y up)."""
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    gl_cam2world = np.asarray(cam2world, dtype=np.float64) @ flip
    R = gl_cam2world[:3, :3]
    t = gl_cam2world[:3, 3]
    V = np.eye(4)
    V[:3, :3] = R.T
    V[:3, 3] = -R.T @ t
    return V.T.reshape(-1).tolist()


def render_view(world: World, cam2world: np.ndarray, K: Intrinsics, near: float, far: float,
                rgb: bool = True, link: bool = True) -> Rendered:
    """Render metric depth and segmentation (and RGB) from an OpenCV camera pose with PyBullet's tiny renderer.

    cam2world : (4, 4) OpenCV camera pose (x right, y down, z forward) in world; near, far : metres.
    rgb, link : whether to return the colour image and the link indices (the tiny renderer draws colour
    either way; leaving them out saves their copies and the link decoding, e.g. for a visibility check that
    needs only depth and the body ids).
    returns : see ``Rendered``.
    """
    p = _pb()
    flags = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if link else 0
    _, _, rgba, zbuf, seg = p.getCameraImage(
        K.width, K.height, viewMatrix=_view_matrix(cam2world), projectionMatrix=_projection_matrix(K, near, far),
        renderer=p.ER_TINY_RENDERER, shadow=0, flags=flags, physicsClientId=world.client)
    zbuf = np.asarray(zbuf, dtype=np.float32).reshape(K.height, K.width)
    seg = np.asarray(seg, dtype=np.int32).reshape(K.height, K.width)
    # zbuf is OpenGL's non-linear depth in [0, 1]; ROBOTS.md's conversion gives metres along the optical axis.
    depth = (far * near) / (far - (far - near) * zbuf.astype(np.float64))
    background = seg < 0
    depth[background | (zbuf >= 1.0)] = np.inf
    if link:
        # seg = body + ((link + 1) << 24), -1 for the background
        body = np.where(background, -1, seg & ((1 << 24) - 1))
        links = np.where(background, -1, (seg >> 24) - 1)
    else:
        body, links = seg, None  # without the link flag PyBullet writes the body id alone
    colour = np.asarray(rgba, dtype=np.uint8).reshape(K.height, K.width, 4)[..., :3].copy() if rgb else None
    return Rendered(colour, depth, body, links)


def set_color(world: World, body: int, rgba: Sequence[float], link: int = -1) -> None:
    """Give a body (or one of its links) a colour for rendering."""
    _pb().changeVisualShape(body, link, rgbaColor=list(map(float, rgba)), physicsClientId=world.client)


def add_visual_mesh(world: World, name: str, vertices: np.ndarray, faces: np.ndarray, body2world: np.ndarray,
                    rgba: Sequence[float]) -> int:
    """A body that is only seen, never collides: a coloured triangle mesh (vertices (n, 3), faces (m, 3)) at body2world.

    Bodies made for collision queries may be convex hulls, which the tiny
    renderer does not draw; the simulation shows each mesh as it is.
    """
    from .pybullet_world import pose_to_pb

    p = _pb()
    V = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    # Both windings, so a mesh is drawn whichever way its faces point.
    both = np.concatenate([F, F[:, ::-1]]).reshape(-1)
    shape = p.createVisualShape(p.GEOM_MESH, vertices=V.tolist(), indices=both.tolist(),
                                rgbaColor=list(map(float, rgba)), physicsClientId=world.client)
    pos, orn = pose_to_pb(body2world)
    body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shape,
                             basePosition=pos, baseOrientation=orn, physicsClientId=world.client)
    return world._register(body, name)
