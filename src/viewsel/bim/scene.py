"""The scene: the BIM's as-built, material and target objects as later stages read them from bim/scene.json.

Also the two helpers that turn meshes into the environment grid M(E) (§3.3):
``grid_from_meshes`` (points from ``sampling.sample_surface``).
M(E) is surface-only: a voxel is occupied when a point sampled on some mesh
surface lies in it; the inside of a thick solid stays free.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Iterable, Literal, Optional, Sequence

import numpy as np
from pydantic import Field, ValidationError
from shapely.geometry import Polygon

from viewsel.bim.floor import polygons_from_json
from viewsel.geometry.ogm import Grid, empty_grid, load_grid
from viewsel.geometry.sampling import sample_surface
from viewsel.geometry.transforms import check_transform, transform_points
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_json, read_ply, read_ply_vertices
from viewsel.io.formats import Doc, Matrix4, Vec3, XY, doc_error

SCENE_FILE = "scene.json"
MESH_DIR = "meshes"
GRID_FILE = "env_ogm.npz"


@dataclass
class SceneObject:
    """One object of scene.json (docs/formats.md). Meshes are stored in the object's own frame."""

    name: str
    layer: str
    """``as_built``, ``material`` or ``target``."""
    type: str
    """Element type; a target is built from a material of the same type ('' for as-built objects)."""
    role: str
    """``floor`` or ''."""
    mesh: str
    """Path of its ``.ply``, relative to ``bim/``."""
    object2world: np.ndarray
    """(4, 4) float: its stored pose (materials), the pose to install it in (targets), identity for as-built."""
    pick_direction: Optional[np.ndarray] = None
    """(3,) unit vector, world: the gripper moves along it to touch the material (materials only)."""
    offset: Optional[float] = None
    """Distance from the element's centre back to the face the gripper touches, metres (materials only)."""
    position: Optional[np.ndarray] = None
    """(3,) world position of the installed element's centre (targets only)."""
    normal: Optional[np.ndarray] = None
    """(3,) unit face normal of the installed element, towards the side the robot installs from (targets only)."""
    order: Optional[int] = None
    """Installation order, 1 first (targets only)."""
    bim_dir: Optional[Path] = field(default=None, repr=False)
    _mesh_cache: Optional[tuple[np.ndarray, np.ndarray]] = field(default=None, repr=False)

    @property
    def is_floor(self) -> bool:
        return self.role == "floor"

    def mesh_local(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh in the object's own frame: vertices (n, 3) float metres, faces (m, 3) int."""
        if self._mesh_cache is None:
            if self.bim_dir is None:
                raise ViewselError(f"object '{self.name}': no mesh loaded and no bim folder to read it from")
            self._mesh_cache = read_ply(self.bim_dir / self.mesh)
        v, f = self._mesh_cache
        return v.copy(), f.copy()

    def mesh_world(self, object2world: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """The mesh moved to world by its object2world (or the pose given): vertices (n, 3), faces (m, 3)."""
        v, f = self.mesh_local()
        T = self.object2world if object2world is None else np.asarray(object2world, dtype=np.float64)
        return transform_points(T, v), f

    def to_json(self) -> dict:
        """This object as written in scene.json."""
        d = {"name": self.name, "layer": self.layer, "type": self.type, "role": self.role, "mesh": self.mesh,
             "object2world": _clean(self.object2world)}
        if self.layer == "material":
            d["pick_direction"] = _clean(self.pick_direction)
            d["offset"] = float(_clean(self.offset))
        if self.layer == "target":
            d["position"] = _clean(self.position)
            d["normal"] = _clean(self.normal)
            d["order"] = int(self.order)
        return d

    @classmethod
    def from_json(cls, d: dict, bim_dir: Optional[Path] = None) -> "SceneObject":
        def vec(key):
            return None if d.get(key) is None else np.asarray(d[key], dtype=np.float64)

        return cls(name=d["name"], layer=d["layer"], type=d.get("type", ""), role=d.get("role", ""), mesh=d["mesh"],
                   object2world=np.asarray(d["object2world"], dtype=np.float64), pick_direction=vec("pick_direction"),
                   offset=None if d.get("offset") is None else float(d["offset"]), position=vec("position"),
                   normal=vec("normal"), order=None if d.get("order") is None else int(d["order"]), bim_dir=bim_dir)


@dataclass
class Scene:
    """The content of bim/scene.json: objects in layer order, the floor polygons and where the BIM came from."""

    objects: list[SceneObject]
    floor_polygons: list[Polygon]
    source: dict
    bim_dir: Optional[Path] = None

    @property
    def as_built(self) -> list[SceneObject]:
        return [o for o in self.objects if o.layer == "as_built"]

    @property
    def materials(self) -> list[SceneObject]:
        return [o for o in self.objects if o.layer == "material"]

    @property
    def targets(self) -> list[SceneObject]:
        """The targets, sorted by installation order."""
        return sorted((o for o in self.objects if o.layer == "target"), key=lambda o: o.order)

    @property
    def floors(self) -> list[SceneObject]:
        return [o for o in self.objects if o.is_floor]

    @property
    def floor_height(self) -> float:
        """Height of the floor's top face: the highest vertex of the floor-role meshes, metres.

        0 where the scene has no floor object (docs/formats.md, conventions: floor at z = 0 unless the BIM says otherwise).
        Reads only the meshes' vertices (no trimesh), so stages that need just this stay quick.
        """
        tops = []
        for o in self.floors:
            v = read_ply_vertices(self.bim_dir / o.mesh) if self.bim_dir is not None else o.mesh_local()[0]
            if len(v):
                tops.append(float(transform_points(o.object2world, v)[:, 2].max()))
        return max(tops) if tops else 0.0

    def by_name(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise ViewselError(f"scene: no object named '{name}'; names are listed in bim/scene.json")

    def env_grid(self) -> Grid:
        """M(E) as written by extract-bim (bim/env_ogm.npz)."""
        if self.bim_dir is None:
            raise ViewselError("scene: not loaded from a run folder, so there is no env_ogm.npz to read")
        return load_grid(self.bim_dir / GRID_FILE)


def _clean(x):
    """Numbers for JSON: rounded to 1e-12 so float noise and -0.0 do not show."""
    return (np.round(np.asarray(x, dtype=np.float64), 12) + 0.0).tolist()


def load_scene(run_dir: Path | str) -> Scene:
    """Read RUN_DIR/bim/scene.json (meshes are read lazily from RUN_DIR/bim/meshes/)."""
    bim_dir = Path(run_dir) / "bim"
    data = read_json(bim_dir / SCENE_FILE, "scene", required=("objects", "floor_polygons"),
                     hint=f"run `viewsel extract-bim BIM_FILE --out {run_dir}` first")
    return scene_from_json(data, bim_dir)


class _ObjectDoc(Doc):
    name: str
    layer: Literal["as_built", "material", "target"]
    mesh: str
    object2world: Matrix4
    type: str = ""
    role: str = ""
    pick_direction: Optional[Vec3] = None
    offset: Optional[float] = None
    position: Optional[Vec3] = None
    normal: Optional[Vec3] = None
    order: Optional[int] = None


class _PolygonDoc(Doc):
    exterior: Annotated[list[XY], Field(min_length=3)]
    holes: list[Annotated[list[XY], Field(min_length=3)]] = []


class _SceneDoc(Doc):
    objects: list[_ObjectDoc]
    floor_polygons: list[_PolygonDoc]
    source: dict = {}


_NEEDS = {"material": ("pick_direction", "offset"), "target": ("position", "normal", "order")}
"""What an object of a layer needs beyond every object's keys (``SceneObject.to_json`` writes them)."""


def scene_from_json(data: dict, bim_dir: Path) -> Scene:
    """The Scene of scene.json's content ``data``, its mesh paths relative to ``bim_dir``; its format checked
    (``_SceneDoc``, every object2world rigid), a failure one line naming the file and the place in it."""
    bim_dir = Path(bim_dir)
    path = bim_dir / SCENE_FILE

    def fail(what: str) -> ViewselError:
        return ViewselError(f"{path}: {what}; re-run extract-bim")

    try:
        _SceneDoc.model_validate(data)
    except ValidationError as e:
        raise fail(doc_error(e)) from None
    for n, d in enumerate(data["objects"]):
        missing = [k for k in _NEEDS.get(d["layer"], ()) if d.get(k) is None]
        if missing:
            raise fail(f"objects[{n}] ({d['name']}, a {d['layer']}) has no {', '.join(missing)}")
        try:
            check_transform(np.asarray(d["object2world"], dtype=np.float64), f"objects[{n}].object2world")
        except ViewselError as e:
            raise fail(str(e)) from None
    try:
        polygons = polygons_from_json(data["floor_polygons"])
    except ValueError as e:  # (shapely: a ring it cannot make)
        raise fail(f"a floor polygon cannot be made ({e})") from e
    objects = [SceneObject.from_json(d, bim_dir) for d in data["objects"]]
    return Scene(objects=objects, floor_polygons=polygons, source=data.get("source", {}), bim_dir=bim_dir)


# --------------------------------------------------------------------------- surface points and grids


def grid_from_meshes(meshes_world: Iterable[tuple[np.ndarray, np.ndarray]], like: Optional[Grid] = None,
                     lo: Optional[Sequence[float]] = None, hi: Optional[Sequence[float]] = None,
                     voxel_size: Optional[float] = None, spacing: Optional[float] = None) -> Grid:
    """An occupancy grid with every voxel that holds a point sampled on one of the meshes' surfaces.

    meshes_world : (vertices (n, 3), faces (m, 3)) pairs, world, metres.
    like : take origin, shape and voxel size from this grid (so an op's grid
    lines up with bim/env_ogm.npz); otherwise the grid covers [lo, hi] (3,)
    (default: the meshes' bounds) at ``voxel_size``.
    spacing : sample spacing, metres (default half the voxel size).
    Points outside the grid are dropped.
    """
    meshes = [(np.asarray(v, dtype=np.float64).reshape(-1, 3), np.asarray(f, dtype=np.int64).reshape(-1, 3))
              for v, f in meshes_world]
    if like is not None:
        grid = Grid(np.zeros(like.shape, dtype=bool), np.asarray(like.origin, dtype=np.float64).copy(),
                    float(like.voxel_size))
    else:
        if voxel_size is None:
            raise ViewselError("grid_from_meshes: give a voxel_size or a grid to copy (like=)")
        verts = [v for v, _ in meshes if len(v)]
        if lo is None or hi is None:
            if not verts:
                raise ViewselError("grid_from_meshes: no vertices to take the grid's bounds from; give lo and hi")
            allv = np.concatenate(verts)
            lo = allv.min(axis=0) if lo is None else lo
            hi = allv.max(axis=0) + voxel_size if hi is None else hi
        grid = empty_grid(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64), float(voxel_size))
    step = grid.voxel_size / 2.0 if spacing is None else float(spacing)
    for v, f in meshes:
        grid.mark_points(sample_surface(v, f, step))
    return grid
