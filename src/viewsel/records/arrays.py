"""The .npz records of an op folder: trajectory.npz, poses.npz, candidates.npz, visibility.npz (docs/formats.md).

Each class has ``load(path)`` and ``save(path)``; ``load`` checks the schema
version, the keys, every array's shape and dtype, finiteness and that every
transform is rigid, and raises one ``ViewselError`` line that names the file and
the fix. ``save`` writes exactly the format ``load`` reads (key order included,
so runs stay byte-identical).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from viewsel.geometry.transforms import envelope_points
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_npz, write_npz
from viewsel.records.checks import Checker, rerun_hint, run_first


class _Arrays:
    """Base of the .npz artifacts: dataclass fields in file order, None for an absent optional array."""

    KIND = ""
    path = Path()
    """the file it was read from (set by ``load``)"""

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def save(self, path: Path | str) -> Path:
        return write_npz(path, self.KIND, **self.arrays())

    @classmethod
    def _read(cls, path: Path | str, required: Sequence[str]) -> tuple[dict, Checker]:
        path = Path(path)
        data = read_npz(path, cls.KIND, required=required, hint=run_first(path))
        return data, Checker(path, rerun_hint(path))

    @classmethod
    def _build(cls, c: Checker, d: dict):
        out = cls(**{f.name: d.get(f.name) for f in fields(cls)})
        out.path = c.path
        return out


@dataclass
class Trajectory(_Arrays):
    """``trajectory.npz`` (plan): the construction robot's K states, its L collision boxes, the held element.

    The held element, where there is one, is box ``object_index`` (the last); P = 0 for a pick.
    """

    KIND = "trajectory"

    joint_names: np.ndarray
    """(J,) str"""
    q: np.ndarray
    """(K, J) float, radians / metres"""
    t: np.ndarray
    """(K,) float, seconds"""
    base2world: np.ndarray
    """(4, 4) float"""
    box_names: np.ndarray
    """(L,) str"""
    box_center: np.ndarray
    """(K, L, 3) float, world"""
    box_rotation: np.ndarray
    """(K, L, 3, 3) float, box axes as columns"""
    box_extent: np.ndarray
    """(L, 3) float, full side lengths"""
    object_index: np.ndarray
    """() int, -1 where no element is held"""
    object2world: np.ndarray
    """(K, 4, 4) float, the element's pose at every state"""
    object_points_local: np.ndarray
    """(P, 3) float, target points on the element in its own frame"""

    @classmethod
    def load(cls, path: Path | str) -> "Trajectory":
        names = [f.name for f in fields(cls)]
        d, c = cls._read(path, names)
        c.array("joint_names", d["joint_names"], ("J",), "U")
        c.array("q", d["q"], ("K", "J"))
        c.array("t", d["t"], ("K",))
        c.transforms("base2world", c.array("base2world", d["base2world"], (4, 4)))
        c.array("box_names", d["box_names"], ("L",), "U")
        c.array("box_center", d["box_center"], ("K", "L", 3))
        c.rotations("box_rotation", c.array("box_rotation", d["box_rotation"], ("K", "L", 3, 3)))
        extent = c.array("box_extent", d["box_extent"], ("L", 3))
        if np.any(extent < 0):
            raise c.fail("box_extent holds a negative side length")
        c.array("object_index", d["object_index"], (), "i")
        c.index("object_index", d["object_index"], -1, c.dims["L"])
        c.transforms("object2world", c.array("object2world", d["object2world"], ("K", 4, 4)))
        c.array("object_points_local", d["object_points_local"], ("P", 3))
        if c.dims["K"] == 0:
            raise c.fail("the trajectory has no states")
        return cls._build(c, d)

    @property
    def K(self) -> int:
        return int(self.box_center.shape[0])

    @property
    def L(self) -> int:
        return int(self.box_center.shape[1])

    @property
    def P(self) -> int:
        return int(len(self.object_points_local))

    @property
    def holds_element(self) -> bool:
        """A place: the element is one of the boxes and has target points."""
        return int(self.object_index) >= 0 and self.P > 0

    @cached_property
    def envelope(self) -> np.ndarray:
        """G(s) (Eq. 1): the 8 corners of every box at every state, (8KL, 3), state-major then box then corner."""
        return envelope_points(self.box_center, self.box_rotation, self.box_extent)

    @cached_property
    def envelope_centroid(self) -> np.ndarray:
        """(3,) the centroid of G(s), the point Eq. 8 measures to and Eq. 10 aims at."""
        return self.envelope.mean(axis=0)

    @cached_property
    def object_centroids(self) -> np.ndarray:
        """(K, 3): Centroid(P_obj, theta_i) for Eq. 9, the element's pose applied to the mean of its local points.

        Without sampled points the element frame's origin (the centre of its box) stands in.
        """
        local = np.asarray(self.object_points_local, dtype=np.float64).reshape(-1, 3)
        c_local = local.mean(axis=0) if len(local) else np.zeros(3)
        T = np.asarray(self.object2world, dtype=np.float64)
        return np.einsum("kij,j->ki", T[:, :3, :3], c_local) + T[:, :3, 3]

    def object_points(self, i: int) -> np.ndarray:
        """(P, 3) the target points in world at state i."""
        T = self.object2world[i]
        return self.object_points_local @ T[:3, :3].T + T[:3, 3]

    def boxes(self, without_element: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(box_center (K, L', 3), box_rotation (K, L', 3, 3), box_extent (L', 3)), the element's box left out
        where asked."""
        if not without_element or int(self.object_index) < 0:
            return self.box_center, self.box_rotation, self.box_extent
        keep = np.arange(self.L) != int(self.object_index)
        return self.box_center[:, keep], self.box_rotation[:, keep], self.box_extent[keep]


@dataclass
class Poses(_Arrays):
    """``poses.npz`` (sample-poses): every camera pose that passed the pre-filter, in draw order."""

    KIND = "poses"

    cam2world: np.ndarray
    """(M0, 4, 4) float, OpenCV camera frame"""
    base: np.ndarray
    """(M0, 3) float: x, y (m), yaw (rad) of the supervising robot's base"""
    arm: np.ndarray
    """(M0, J) float, the arm's joint values"""
    n_drawn: np.ndarray
    """() int, draws it took (the first entry of the filter funnel)"""
    joint_names: np.ndarray
    """(J,) str, the arm's joints (the columns of ``arm``); a mixed fleet's (m, J): row g model g's joints, padded
    with empty names"""
    floor_z: np.ndarray
    """() float, the floor height the bases stand on"""
    model: Optional[np.ndarray] = None
    """(M0,) int (mixed fleets only): the index into ``model_names`` of the robot model each pose is for"""
    model_names: Optional[np.ndarray] = None
    """(m,) str (mixed fleets only): the fleet's models as it names them, in order of first appearance"""

    @classmethod
    def load(cls, path: Path | str) -> "Poses":
        names = ["cam2world", "base", "arm", "n_drawn", "joint_names", "floor_z"]
        d, c = cls._read(path, names)
        c.transforms("cam2world", c.array("cam2world", d["cam2world"], ("M", 4, 4)))
        c.array("base", d["base"], ("M", 3))
        c.array("arm", d["arm"], ("M", "J"))
        c.array("n_drawn", d["n_drawn"], (), "i")
        c.array("floor_z", d["floor_z"], ())
        if ("model" in d) != ("model_names" in d):
            raise c.fail("has one of model, model_names but not both")
        if "model" in d:
            c.array("model_names", d["model_names"], ("m",), "U")
            c.array("joint_names", d["joint_names"], ("m", "J"), "U")
            model = c.array("model", d["model"], ("M",), "i")
            if len(model) and (model.min() < 0 or model.max() >= len(d["model_names"])):
                raise c.fail(f"model holds indices outside 0 .. {len(d['model_names']) - 1}")
        else:
            c.array("joint_names", d["joint_names"], ("J",), "U")
        return cls._build(c, d)

    @property
    def M(self) -> int:
        return int(len(self.cam2world))

    @property
    def mixed(self) -> bool:
        """Whether the poses are for a fleet of several models."""
        return self.model is not None

    def model_index(self, i: int) -> int:
        """The model index of pose i (0 for a fleet of one model)."""
        return 0 if self.model is None else int(self.model[i])

    def model_name(self, i: int) -> Optional[str]:
        """The model of pose i as the fleet names it (None for a fleet of one model)."""
        return None if self.model_names is None else str(self.model_names[self.model[i]])

    def joints_of(self, g: int) -> list[str]:
        """Model g's joint names (the first columns of ``arm`` for its poses)."""
        names = self.joint_names if self.joint_names.ndim == 1 else self.joint_names[g]
        return [str(n) for n in names if str(n)]

    def arm_of(self, i: int) -> np.ndarray:
        """Pose i's joint values, without a mixed fleet's padding."""
        return self.arm[i, :len(self.joints_of(self.model_index(i)))]


@dataclass
class Candidates(_Arrays):
    """``candidates.npz`` (filter): the poses that passed every filter, with their packed coverage masks."""

    KIND = "candidates"

    pose_index: np.ndarray
    """(M,) int, rows of poses.npz"""
    cam2world: np.ndarray
    """(M, 4, 4) float"""
    coverage_mask: np.ndarray
    """(M, ceil(8KL / 8)) uint8, np.packbits along axis 1 over G(s)"""
    coverage: np.ndarray
    """(M,) float, C(v) (Eq. 3 with one view)"""
    d_envelope: np.ndarray
    """(M,) float, Eq. 8 for this camera, metres"""
    funnel_names: np.ndarray
    """(F,) str"""
    funnel_counts: np.ndarray
    """(F,) int"""
    target_mask: Optional[np.ndarray] = None
    """(M, K) uint8 (place): packed coverage of the element box's 8K corners"""
    target_coverage: Optional[np.ndarray] = None
    """(M,) float (place)"""
    d_object: Optional[np.ndarray] = None
    """(M,) float (place), Eq. 9 for this camera, metres"""
    model: Optional[np.ndarray] = None
    """(M,) int (mixed fleets only): each candidate's robot model, an index into poses.npz's ``model_names``"""

    @classmethod
    def load(cls, path: Path | str, K: Optional[int] = None, L: Optional[int] = None,
             place: Optional[bool] = None) -> "Candidates":
        """Read and check; with the op's K and L (op.json) the masks' widths too, and with ``place`` that a
        place op's arrays are there."""
        base = ("pose_index", "cam2world", "coverage_mask", "coverage", "d_envelope", "funnel_names", "funnel_counts")
        d, c = cls._read(path, base)
        c.array("pose_index", d["pose_index"], ("M",), "i")
        c.transforms("cam2world", c.array("cam2world", d["cam2world"], ("M", 4, 4)))
        width = "B" if K is None or L is None else -(-8 * K * L // 8)
        c.array("coverage_mask", d["coverage_mask"], ("M", width), "u")
        c.array("coverage", d["coverage"], ("M",))
        c.array("d_envelope", d["d_envelope"], ("M",))
        c.array("funnel_names", d["funnel_names"], ("F",), "U")
        c.array("funnel_counts", d["funnel_counts"], ("F",), "i")
        present = [k for k in ("target_mask", "target_coverage", "d_object") if k in d]
        if present and len(present) < 3:
            raise c.fail(f"has {', '.join(present)} but not all of target_mask, target_coverage, d_object")
        if present:
            c.array("target_mask", d["target_mask"], ("M", "K" if K is None else K), "u")
            c.array("target_coverage", d["target_coverage"], ("M",))
            c.array("d_object", d["d_object"], ("M",))
        if place and not present:
            raise c.fail("a place op needs target_mask, target_coverage and d_object")
        if "model" in d:
            c.array("model", d["model"], ("M",), "i")
        return cls._build(c, d)

    @property
    def M(self) -> int:
        return int(len(self.pose_index))

    @property
    def has_target(self) -> bool:
        return self.d_object is not None

    @property
    def distance(self) -> np.ndarray:
        """(M,) each camera's distance term: Eq. 9 (d_object) for a place, Eq. 8 (d_envelope) for a pick."""
        return self.d_object if self.d_object is not None else self.d_envelope

    def funnel(self) -> dict[str, int]:
        return {str(n): int(k) for n, k in zip(self.funnel_names, self.funnel_counts)}

    def check_poses(self, poses: "Poses") -> None:
        """pose_index must point into poses.npz."""
        if self.M and (self.pose_index.min() < 0 or self.pose_index.max() >= poses.M):
            raise ViewselError(f"{self.path}: pose_index points outside poses.npz ({poses.M} poses); "
                               f"{rerun_hint(self.path)}")


def camera_entries(candidates: Candidates, poses: Poses, combo: Sequence[int]) -> list[dict]:
    """The cameras of a combination of candidates as selection.json and assignment.json list them.

    Each: ``candidate``, ``cam2world`` (4 x 4), ``base`` (x, y, yaw), ``arm``, ``d_envelope`` and, where the
    op has a target, ``d_object`` (Eq. 8 and Eq. 9 for that camera alone).
    """
    candidates.check_poses(poses)
    out = []
    for c in combo:
        c = int(c)
        pi = int(candidates.pose_index[c])
        cam = {"candidate": c, "cam2world": candidates.cam2world[c].tolist(), "base": poses.base[pi].tolist(),
               "arm": poses.arm_of(pi).tolist(), "d_envelope": float(candidates.d_envelope[c])}
        if poses.mixed:
            cam["model"] = poses.model_name(pi)
        if candidates.d_object is not None:
            cam["d_object"] = float(candidates.d_object[c])
        out.append(cam)
    return out


@dataclass
class VisibilityArrays(_Arrays):
    """``visibility.npz`` (visibility): Vis(p_k, v_n) of the front's cameras and every solution's AvgVis."""

    KIND = "visibility"

    camera_candidates: np.ndarray
    """(C,) int, the distinct candidates of the front, ascending"""
    visible: np.ndarray
    """(C, K, P) bool"""
    solution_cameras: np.ndarray
    """(S, N) int, rows of camera_candidates, -1 padding"""
    solution_avg_visibility: np.ndarray
    """(S,) float, NaN for a pick"""
    solution_vis_per_state: np.ndarray
    """(S, K) float, NaN for a pick"""
    ranking: np.ndarray
    """(S,) int, solution indices best first"""
    epsilon: np.ndarray
    """() float, metres"""

    @classmethod
    def load(cls, path: Path | str) -> "VisibilityArrays":
        names = [f.name for f in fields(cls)]
        d, c = cls._read(path, names)
        c.array("camera_candidates", d["camera_candidates"], ("C",), "i")
        c.array("visible", d["visible"], ("C", "K", "P"), "b")
        c.array("solution_cameras", d["solution_cameras"], ("S", "N"), "i")
        c.array("solution_avg_visibility", d["solution_avg_visibility"], ("S",), finite=False)
        c.array("solution_vis_per_state", d["solution_vis_per_state"], ("S", "K"), finite=False)
        c.array("ranking", d["ranking"], ("S",), "i")
        c.array("epsilon", d["epsilon"], ())
        return cls._build(c, d)
