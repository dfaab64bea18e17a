"""Rendering with PyBullet's tiny renderer: OpenCV camera poses and intrinsics to RGB, metric depth and segmentation.

Kept beside ``pybullet_world`` (which owns bodies and collision queries) so the
conversions between viewsel's OpenCV camera model and OpenGL's matrices live
in one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from viewsel.robots.pybullet_world import World, pose_to_pb, pybullet_module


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
    p = pybullet_module()
    flags = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if link else 0
    _, _, rgba, zbuf, seg = p.getCameraImage(
        K.width, K.height, viewMatrix=_view_matrix(cam2world), projectionMatrix=_projection_matrix(K, near, far),
        renderer=p.ER_TINY_RENDERER, shadow=0, flags=flags, physicsClientId=world.client)
    zbuf = np.asarray(zbuf, dtype=np.float32).reshape(K.height, K.width)
    seg = np.asarray(seg, dtype=np.int32).reshape(K.height, K.width)
    # zbuf is OpenGL's non-linear depth in [0, 1]; docs/robots.md's conversion gives metres along the optical axis.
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
    pybullet_module().changeVisualShape(body, link, rgbaColor=list(map(float, rgba)), physicsClientId=world.client)


def near_clip_box(cam2world: np.ndarray, K: Intrinsics, near: float, margin: float = 0.01) -> np.ndarray:
    """(2, 3) [min, max] world box, metres, around the part of a camera's view that its near plane clips away:
    the pyramid from the optical centre to the near plane's four corners, grown by ``margin`` metres.

    cam2world : (4, 4) OpenCV camera pose; K : Intrinsics (pixels); near : metres.
    """
    x0, x1 = -K.cx / K.fx * near, (K.width - K.cx) / K.fx * near
    y0, y1 = -K.cy / K.fy * near, (K.height - K.cy) / K.fy * near
    local = np.array([[0.0, 0.0, 0.0], [x0, y0, near], [x1, y0, near], [x0, y1, near], [x1, y1, near]])
    T = np.asarray(cam2world, dtype=np.float64)
    pts = local @ T[:3, :3].T + T[:3, 3]
    return np.stack([pts.min(axis=0) - margin, pts.max(axis=0) + margin])


def render_faces(vertices: np.ndarray, faces: np.ndarray, poses: np.ndarray,
                 clip_boxes: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The triangles to give the tiny renderer so a mesh looks as it is from every side.

    vertices (n, 3) metres in the body frame; faces (m, 3); poses (Q, 4, 4) every body2world the body takes
    while it is rendered; clip_boxes (E, 2, 3) ``near_clip_box`` of every camera that renders it, or None.
    returns : vertices (n', 3) (duplicates merged) and faces (m', 3).

    The renderer culls the faces wound away from the camera, yet a mesh given in both windings took about 1.5
    times as long to draw as the same mesh given once (measured on the case study's frames). A closed part (watertight, consistently wound) whose box stays out of every camera's
    clip box is seen from outside only, so it is given once, wound outward: culling then skips exactly its far
    side. Every other part is given in both windings, so it is drawn whichever way its faces point, and a part
    the near plane cuts shows its inside instead of what lies behind it (as with clip_boxes None: all parts).
    The shading is the same either way (PyBullet shades a vertex by its normalised position).
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
                           np.asarray(faces, dtype=np.int64).reshape(-1, 3), process=True)
    V, F = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    if len(F) == 0:
        return V, F
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(F))
    out = []
    for label in np.unique(labels):
        f = F[labels == label]
        single = False
        if clip_boxes is not None and len(clip_boxes):
            part = trimesh.Trimesh(V, f, process=False)
            if part.is_watertight and part.is_winding_consistent:
                local = V[np.unique(f)]
                world = np.einsum("qij,nj->qni", poses[:, :3, :3], local) + poses[:, None, :3, 3]
                lo, hi = world.min(axis=1), world.max(axis=1)  # (Q, 3) the part's box at each pose
                boxes = np.asarray(clip_boxes, dtype=np.float64)
                overlap = np.all((lo[:, None] <= boxes[None, :, 1]) & (hi[:, None] >= boxes[None, :, 0]), axis=2)
                mirrored = np.linalg.det(poses[:, :3, :3]) < 0
                if not overlap.any() and (mirrored.all() or not mirrored.any()):
                    single = True
                    if (part.volume < 0) != bool(mirrored[0]):  # outward in world: a mirror turns the winding
                        f = f[:, ::-1]
        out.append(f if single else np.concatenate([f, f[:, ::-1]]))
    return V, np.concatenate(out)


def add_visual_mesh(world: World, name: str, vertices: np.ndarray, faces: np.ndarray, body2world: np.ndarray,
                    rgba: Sequence[float], clip_boxes: Optional[np.ndarray] = None,
                    poses: Optional[np.ndarray] = None) -> int:
    """A body that is only seen, never collides: a coloured triangle mesh (vertices (n, 3) metres, faces (m, 3))
    at body2world (4, 4).

    Bodies made for collision queries may be convex hulls, which the tiny
    renderer does not draw; the simulation shows each mesh as it is. The faces
    are given as ``render_faces`` says: with the cameras' ``clip_boxes``
    (E, 2, 3) and every pose the body will take (``poses`` (Q, 4, 4), default
    body2world), its closed parts out of their reach once, wound outward (a
    third less drawing); without, every face in both windings.
    """
    p = pybullet_module()
    V, F = render_faces(vertices, faces, body2world if poses is None else poses, clip_boxes)
    shape = p.createVisualShape(p.GEOM_MESH, vertices=V.tolist(), indices=F.reshape(-1).tolist(),
                                rgbaColor=list(map(float, rgba)), physicsClientId=world.client)
    pos, orn = pose_to_pb(body2world)
    body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shape,
                             basePosition=pos, baseOrientation=orn, physicsClientId=world.client)
    return world._register(body, name)
