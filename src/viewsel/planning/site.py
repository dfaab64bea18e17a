"""The site as an op finds it: the materials still stored and the elements the ops before it installed."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from viewsel.bim.scene import Scene, SceneObject
from viewsel.geometry.ogm import Grid
from viewsel.geometry.sampling import sample_surface
from viewsel.geometry.transforms import transform_points
from viewsel.records.docs import OpInfo
from viewsel.run.folders import op_dirs

OpRecord = tuple[str, str, str]
"""An op's (kind, target name, material name), as its op.json gives them; kind is ``pick`` or ``place``."""


@dataclass
class Site:
    """What stands where when an op starts: the materials still stored and the elements installed so far."""

    remaining: list[SceneObject]
    """The materials still on their racks, in the scene's order."""
    installed: list[tuple[SceneObject, SceneObject]] = field(default_factory=list)
    """(target, material) pairs, in installation order; the element is the material's mesh at the target's pose."""

    @classmethod
    def initial(cls, scene: Scene) -> Site:
        """Before the first op: every material stored, nothing installed."""
        return cls(list(scene.materials))

    def after(self, kind: str, target: SceneObject, material: SceneObject) -> Site:
        """The site once an op has run: either kind has the material off its rack (a pick lifts it, a place
        carries it), and a place leaves it installed at its target."""
        remaining = [m for m in self.remaining if m.name != material.name]
        installed = self.installed + [(target, material)] if kind == "place" else list(self.installed)
        return Site(remaining, installed)

    def static_objects(self, scene: Scene,
                       without: Optional[str] = None) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
        """(name, vertices (n, 3) float local metres, faces (m, 3) int, object2world (4, 4) float) of everything
        standing, less the object named ``without``."""
        out = []
        for o in scene.as_built:
            V, F = o.mesh_local()
            out.append((o.name, V, F, o.object2world))
        for m in self.remaining:
            if m.name != without:
                V, F = m.mesh_local()
                out.append((m.name, V, F, m.object2world))
        for t, m in self.installed:
            V, F = m.mesh_local()
            out.append((t.name, V, F, t.object2world))
        return out

    def grid(self, scene: Scene, like: Grid, spacing: Optional[float]) -> Grid:
        """The op's M(E): surface points of everything standing, on like's lattice (docs/formats.md); spacing in metres.

        The same voxels as ``grid_from_meshes`` of every standing object's world mesh (tested equal), each
        object's voxels found once per process (``_object_voxels``): an op's site differs from the one before
        by two objects, so a site of many objects is not sampled again for every op."""
        out = Grid(np.zeros(like.shape, dtype=bool), np.asarray(like.origin, dtype=np.float64).copy(),
                   float(like.voxel_size))
        flat = out.occupied.reshape(-1)
        for _, V, F, T in self.static_objects(scene):
            flat[_object_voxels(V, F, T, out, spacing)] = True
        return out


_VOXELS: dict[str, np.ndarray] = {}
"""``_object_voxels`` by mesh, pose and lattice."""


def _object_voxels(V: np.ndarray, F: np.ndarray, T: np.ndarray, grid: Grid, spacing: Optional[float]) -> np.ndarray:
    """The flat indices into ``grid`` of the voxels holding a surface sample of the mesh (V, F) placed at T, as
    ``grid_from_meshes`` marks them (cached)."""

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    T = np.ascontiguousarray(T, dtype=np.float64)
    step = grid.voxel_size / 2.0 if spacing is None else float(spacing)
    lattice = np.concatenate([grid.origin, [grid.voxel_size, step], grid.shape]).astype(np.float64)
    key = hashlib.sha1(b"|".join(a.tobytes() for a in (V, F, T, lattice))).hexdigest()
    if key not in _VOXELS:
        idx = grid.world_to_index(sample_surface(transform_points(T, V), F, step))
        idx = idx[grid.inside(idx)]
        if len(_VOXELS) > 2048:
            _VOXELS.clear()
        _VOXELS[key] = np.unique(np.ravel_multi_index(idx.T, grid.shape)) if len(idx) else np.zeros(0, np.int64)
    return _VOXELS[key]


def site_before(scene: Scene, records: list[OpRecord], i: int) -> Site:
    """The site when op i of the run's ordered op records starts (only records[:i] are used)."""
    site = Site.initial(scene)
    for kind, target, material in records[:i]:
        site = site.after(kind, scene.by_name(target), scene.by_name(material))
    return site


def earlier_op_dirs(run_dir: Path, before: Optional[str] = None) -> list[Path]:
    """The run's op folders in order; with ``before``, only those ahead of the op folder of that name."""
    out = []
    for op_dir in op_dirs(run_dir):
        if op_dir.name == before:
            break
        out.append(op_dir)
    return out


def op_records(run_dir: Path, before: Optional[str] = None) -> list[OpRecord]:
    """The run's op records in op order, read from the op folders' op.json files; with ``before``, only those of
    the ops ahead of the op folder of that name."""
    out = []
    for op_dir in earlier_op_dirs(run_dir, before):
        op = OpInfo.load(op_dir / "op.json")
        out.append((op["kind"], op["target"], op["material"]))
    return out


def site_during(scene: Scene, run_dir: Path, op_name: str) -> Site:
    """The site while the op folder ``op_name`` of the run runs: the earlier ops' op.json files applied in order."""
    earlier = op_records(run_dir, before=op_name)
    return site_before(scene, earlier, len(earlier))
