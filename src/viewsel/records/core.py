"""Typed artifacts: one class per file of an op folder, its format checked at the boundary (docs/formats.md).

Each class has ``load(path)`` and ``save(path)``; ``load`` checks the schema
version, the keys, every array's shape and dtype, finiteness and that every
transform is rigid, and raises one ``ViewselError`` line that names the file and
the fix. Inside viewsel nothing re-checks them. ``save`` writes exactly the
format ``load`` reads (key order included, so runs stay byte-identical).
``Op`` is a handle on an op folder that opens its artifacts once each.

The scene (``bim.scene.Scene``) and the occupancy grids (``ogm.Grid``) have
their own modules; ``Op`` opens them too.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Optional, Sequence

import numpy as np
from pydantic import Field, ValidationError

from viewsel.io.artifacts import op_dirs, read_json, read_npz, run_dir_of_op, write_json, write_npz
from viewsel.io.errors import ViewselError
from viewsel.io.formats import XY, Count, Doc, Index, Matrix4, NonNegative, Share, Vec3, XYYaw, doc_error
from viewsel.geometry.transforms import check_transform, envelope_points

ROTATION_TOL = 1e-5
"""How far from orthonormal a stored rotation may be (float rounding of float64 products)."""


# --------------------------------------------------------------------------- checks at the boundary


_KINDS = {"f": ("f", "float"), "i": ("iu", "integer"), "b": ("b", "bool"), "u": ("u", "uint8"), "U": ("U", "text")}
"""dtype kinds ``_Checker.array`` accepts: code -> (numpy dtype kinds, what a message calls it)."""


class _Checker:
    """Shape, dtype and value checks of one file's arrays, each failure one line naming the file and the fix."""

    def __init__(self, path: Path, fix: str):
        self.path, self.fix = Path(path), fix
        self.dims: dict[str, int] = {}

    def fail(self, what: str) -> ViewselError:
        return ViewselError(f"{self.path}: {what}; {self.fix}")

    def array(self, name: str, a: Any, shape: Sequence, kind: str = "f", finite: bool = True) -> np.ndarray:
        """Check ``a`` against ``shape`` (ints, or letters bound on first use, e.g. ("K", "L", 3)) and dtype kind
        (``f`` float, ``i`` integer, ``b`` bool, ``u`` unsigned, ``U`` text); returns it unchanged."""
        a = np.asarray(a)
        if a.ndim != len(shape):
            raise self.fail(f"{name} has shape {a.shape}, expected {self._shape_text(shape)}")
        for n, want in zip(a.shape, shape):
            if isinstance(want, str):
                want = self.dims.setdefault(want, n)
            if n != want:
                raise self.fail(f"{name} has shape {a.shape}, expected {self._shape_text(shape)}")
        accepted, name_of_kind = _KINDS[kind]
        if a.dtype.kind not in accepted:
            raise self.fail(f"{name} has dtype {a.dtype}, expected {name_of_kind}")
        if finite and kind == "f" and not np.all(np.isfinite(a)):
            raise self.fail(f"{name} holds NaN or infinite values")
        return a

    def _shape_text(self, shape: Sequence) -> str:
        return "(" + ", ".join(str(self.dims.get(s, s)) if isinstance(s, str) else str(s) for s in shape) + ")"

    def transforms(self, name: str, a: np.ndarray) -> np.ndarray:
        try:
            check_transform(a, name)
        except ViewselError as e:
            raise self.fail(str(e)) from None
        return a

    def rotations(self, name: str, R: np.ndarray) -> np.ndarray:
        if R.size and np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max() > ROTATION_TOL:
            raise self.fail(f"{name} holds a matrix that is not a rotation")
        return R

    def index(self, name: str, value: Any, lo: int, hi: int) -> int:
        v = int(value)
        if not lo <= v < hi:
            raise self.fail(f"{name} is {v}, expected {lo} .. {hi - 1}")
        return v


def _writer(path: Path) -> str:
    """"viewsel <stage> TARGET" for the stage that writes ``path`` (an op folder's file), from the stage registry."""
    from viewsel.run.registry import writer_of

    s = writer_of(path.name)
    op_dir = path.parent.parent if path.parent.name == "sim" else path.parent
    if s is None:
        return "the stage that writes it"
    return f"`viewsel {s.name} {run_dir_of_op(op_dir) if s.scope == 'run' else op_dir}`"


def _first(path: Path) -> str:
    return f"run {_writer(path)} first"


def _rerun(path: Path) -> str:
    return f"re-run {_writer(path)}"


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
    def _read(cls, path: Path | str, required: Sequence[str]) -> tuple[dict, _Checker]:
        path = Path(path)
        data = read_npz(path, cls.KIND, required=required, hint=_first(path))
        return data, _Checker(path, _rerun(path))

    @classmethod
    def _build(cls, c: _Checker, d: dict):
        out = cls(**{f.name: d.get(f.name) for f in fields(cls)})
        out.path = c.path
        return out


# --------------------------------------------------------------------------- trajectory.npz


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


# --------------------------------------------------------------------------- poses.npz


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


# --------------------------------------------------------------------------- candidates.npz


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
                               f"{_rerun(self.path)}")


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


# --------------------------------------------------------------------------- visibility.npz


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


# --------------------------------------------------------------------------- JSON artifacts



# --------------------------------------------------------------------------- the JSON artifacts' formats


class _CameraDoc(Doc):
    cam2world: Matrix4
    base: XYYaw
    arm: list[float]
    model: Optional[str] = None
    candidate: Optional[Index] = None
    d_envelope: Optional[float] = None
    d_object: Optional[float] = None


class _MetricsDoc(Doc):
    coverage: Share
    distance: NonNegative
    avg_visibility: Optional[Share] = None
    visibility_per_state: Optional[list[Share]] = None
    target_coverage: Optional[Share] = None


class _SegmentDoc(Doc):
    kind: str
    start: Index
    end: Index
    allowed_contacts: list = []


class _OpCameraDoc(Doc):
    fov_h: Annotated[float, Field(gt=0, lt=np.pi)]
    fov_v: Annotated[float, Field(gt=0, lt=np.pi)]
    near: NonNegative
    far: Annotated[float, Field(gt=0)]


class _BaseDoc(Doc):
    position: Vec3
    yaw_deg: float


class _OpDoc(Doc):
    kind: str
    target: str
    material: str
    K: Count
    L: Count
    order: Optional[int] = None
    camera: Optional[_OpCameraDoc] = None
    files: Optional[dict[str, str]] = None
    robot: Optional[dict[str, str]] = None
    base: Optional[_BaseDoc] = None
    segments: Optional[list[_SegmentDoc]] = None


class _SolutionDoc(Doc):
    candidates: Annotated[list[Index], Field(min_length=1)]
    coverage: Share
    distance: NonNegative
    avg_visibility: Optional[Share] = None


class _ParetoDoc(Doc):
    solutions: list[_SolutionDoc]
    hypervolume: Optional[float] = None
    objectives: Optional[list[str]] = None
    n_cameras: Optional[Count] = None
    coverage_threshold: Optional[float] = None
    threshold_met: Optional[bool] = None


class _SelectionDoc(Doc):
    solution: Index
    cameras: Annotated[list[_CameraDoc], Field(min_length=1)]
    metrics: _MetricsDoc
    ranking: list[Index]
    ranking_avg_visibility: Optional[list[Optional[float]]] = None
    visibility: Optional[dict[str, Any]] = None


class _MoveDoc(Doc):
    robot: str
    camera: Optional[Index]
    start: XY
    goal: XYYaw
    path: Annotated[list[XY], Field(min_length=1)]
    path_length: NonNegative
    model: Optional[str] = None
    altitude: Optional[NonNegative] = None
    flight_path: Optional[list[Vec3]] = None


class _AssignmentDoc(Doc):
    solution: Index
    viewpoints: list[_CameraDoc]
    assignments: list[_MoveDoc]
    total_cost: NonNegative
    metrics: _MetricsDoc
    fallback_from: Optional[Index] = None
    fallback_reason: Optional[str] = None
    cost_matrix: Optional[list[list[Optional[float]]]] = None


class _SimCameraDoc(Doc):
    index: Index
    cam2world: Matrix4
    animation: Optional[str] = None


class _SimVisibilityDoc(Doc):
    epsilon: Optional[float] = None
    rendered_per_state: list[Share]
    rendered_per_camera: list[list[Share]]
    rendered_avg: Share
    grid_per_state: Optional[list[Share]] = None
    grid_avg_at_rendered_states: Optional[float] = None
    mean_abs_difference: Optional[float] = None


class _SimulationDoc(Doc):
    states: list[Index]
    cameras: list[_SimCameraDoc]
    solution: Optional[Index] = None
    image: Optional[dict[str, Any]] = None
    cloud_state: Optional[Index] = None
    cloud_points: Optional[Index] = None
    visibility: Optional[_SimVisibilityDoc] = None


class _Json:
    """Base of the JSON artifacts: the file's content (key order kept), checked on load, typed accessors."""

    KIND = ""
    REQUIRED: tuple[str, ...] = ()
    DOC: Optional[type[Doc]] = None
    """the file's format, checked before ``check`` (the data itself is kept as read, key order and all)"""

    def __init__(self, data: dict, path: Optional[Path] = None):
        self.data = data
        self.path = Path(path) if path is not None else Path(f"{self.KIND}.json")
        if self.DOC is not None:
            try:
                self.DOC.model_validate(data)
            except ValidationError as e:
                raise self.fail(doc_error(e)) from None
        self.check()

    def check(self) -> None:
        """Format checks beyond the required keys (raise ``self.fail``)."""

    def fail(self, what: str) -> ViewselError:
        return ViewselError(f"{self.path}: {what}; {_rerun(self.path)}")

    @classmethod
    def load(cls, path: Path | str):
        path = Path(path)
        return cls(read_json(path, cls.KIND, required=cls.REQUIRED, hint=_first(path)), path)

    def save(self, path: Path | str) -> Path:
        return write_json(path, self.KIND, self.data)

    def __getitem__(self, key: str):
        return self.data[key]

    def get(self, key: str, default=None):
        return self.data.get(key, default)

    def _cameras(self, key: str) -> list[dict]:
        """The cameras under ``key`` (their format checked by ``DOC``), each cam2world a rigid transform."""
        cams = self.data[key]
        for n, cam in enumerate(cams):
            try:
                check_transform(np.asarray(cam["cam2world"], dtype=np.float64), f"{key}[{n}].cam2world")
            except ViewselError as e:
                raise self.fail(str(e)) from None
        return cams


class OpInfo(_Json):
    """``op.json`` (plan): the op's kind, target and material, K and L, the camera, the trajectory's segments."""

    KIND = "op"
    REQUIRED = ("kind", "target", "material", "K", "L")
    DOC = _OpDoc

    def check(self) -> None:
        if self.data["kind"] not in ("pick", "place"):
            raise self.fail(f"kind is {self.data['kind']!r}, expected pick or place")

    @property
    def kind(self) -> str:
        return self.data["kind"]

    @property
    def is_place(self) -> bool:
        return self.kind == "place"


class ParetoSet(_Json):
    """``pareto.json`` (optimize): the front's solutions (candidate indices, C(V), d(V)[, AvgVis]) and its hypervolume."""

    KIND = "pareto"
    REQUIRED = ("solutions",)
    DOC = _ParetoDoc

    @property
    def combos(self) -> list[list[int]]:
        return [[int(c) for c in s["candidates"]] for s in self.data["solutions"]]

    def check_against(self, candidates: Candidates) -> None:
        for j, combo in enumerate(self.combos):
            if max(combo) >= candidates.M:
                raise self.fail(f"solution {j} has candidates {combo}, expected indices into candidates.npz's "
                                f"{candidates.M} candidates")


class Selection(_Json):
    """``selection.json`` (visibility): the solution the visibility ranking chose, its cameras and metrics, and
    the ranking of every Pareto solution (best first) that allocate falls back along."""

    KIND = "selection"
    REQUIRED = ("solution", "cameras", "metrics", "ranking")
    DOC = _SelectionDoc

    def __init__(self, data: dict, path: Optional[Path] = None):
        if isinstance(data.get("cameras"), list) and not data["cameras"]:
            self.path = Path(path) if path is not None else Path("selection.json")
            raise self.fail("'cameras' is empty: a selection needs the cameras of its solution")
        super().__init__(data, path)

    def check(self) -> None:
        self._cameras("cameras")

    @property
    def cameras(self) -> list[dict]:
        return self.data["cameras"]

    @property
    def ranking(self) -> list[int]:
        return [int(j) for j in self.data.get("ranking") or []]


class Assignment(_Json):
    """``assignment.json`` (allocate): the one record of the op's final viewpoints (``viewpoints``, ``metrics``:
    the solution the robots go to, after any reachability fall-back) and which robot goes where."""

    KIND = "assignment"
    REQUIRED = ("solution", "viewpoints", "metrics", "assignments", "total_cost")
    DOC = _AssignmentDoc

    def check(self) -> None:
        cams = self._cameras("viewpoints")
        for n, a in enumerate(self.data["assignments"]):
            if a["camera"] is not None and a["camera"] >= len(cams):
                raise self.fail(f"assignments[{n}].camera is {a['camera']}, expected 0 .. {len(cams) - 1} (an index "
                                "into viewpoints) or null")

    @property
    def viewpoints(self) -> list[dict]:
        return self.data["viewpoints"]

    @property
    def metrics(self) -> dict:
        return self.data["metrics"]

    @property
    def assignments(self) -> list[dict]:
        return self.data["assignments"]


class _DriveDoc(Doc):
    waypoints: Annotated[list[XYYaw], Field(min_length=1)]
    length: NonNegative


class _FlightDoc(Doc):
    waypoints: Annotated[list[Annotated[list[float], Field(min_length=4, max_length=4)]], Field(min_length=1)]
    length: NonNegative


class _ControlRobotDoc(Doc):
    robot: str
    model: str
    kind: str
    camera: Optional[Index]
    collision_free: bool
    joints: dict[str, float]
    drive: Optional[_DriveDoc] = None
    flight: Optional[_FlightDoc] = None


class _ControlDoc(Doc):
    op: str
    robots: list[_ControlRobotDoc]


class Control(_Json):
    """``control.json`` (allocate): per supervising robot, what its controller executes for the op: a ground
    robot's drive (waypoints x, y, heading) and arm joint targets, a drone's flight (x, y, z, yaw) and gimbal."""

    KIND = "control"
    REQUIRED = ("op", "robots")
    DOC = _ControlDoc

    @property
    def robots(self) -> list[dict]:
        return self.data["robots"]


class Simulation(_Json):
    """``sim/simulation.json`` (simulate): the rendered states and cameras, the rendered visibility."""

    KIND = "simulation"
    REQUIRED = ("states", "cameras")
    DOC = _SimulationDoc

    def check(self) -> None:
        vis, n_states, n_cams = self.data.get("visibility"), len(self.data["states"]), len(self.data["cameras"])
        if vis is None:
            return
        if len(vis["rendered_per_state"]) != n_states or (vis.get("grid_per_state") is not None
                                                           and len(vis["grid_per_state"]) != n_states):
            raise self.fail(f"visibility per state has not one value for each of the {n_states} states")
        if len(vis["rendered_per_camera"]) != n_cams or any(len(r) != n_states for r in vis["rendered_per_camera"]):
            raise self.fail(f"visibility.rendered_per_camera is not {n_cams} cameras x {n_states} states")


# --------------------------------------------------------------------------- the op folder


class Op:
    """A handle on one op folder (``RUN_DIR/ops/NN_kind_target``) that opens each artifact once, checked.

    >>> op = Op("runs/case_study/ops/02_place_T1")
    >>> op.trajectory.K, op.candidates.M, op.selection.cameras[0]["base"]
    """

    def __init__(self, op_dir: Path | str):
        self.dir = Path(op_dir)
        if not (self.dir / "op.json").is_file():
            if not self.dir.exists():
                raise ViewselError(f"{self.dir}: op folder not found; pass RUN_DIR/ops/NN_kind_target after "
                                   "`viewsel plan`")
            raise ViewselError(f"{self.dir}: not an op folder (no op.json); pass RUN_DIR/ops/NN_kind_target after "
                               "`viewsel plan`")

    @property
    def name(self) -> str:
        return self.dir.name

    @property
    def run_dir(self) -> Path:
        return run_dir_of_op(self.dir)

    def path(self, name: str) -> Path:
        return self.dir / name

    @cached_property
    def info(self) -> OpInfo:
        return OpInfo.load(self.dir / "op.json")

    @cached_property
    def trajectory(self) -> Trajectory:
        tr = Trajectory.load(self.dir / "trajectory.npz")
        info = self.info
        if (tr.K, tr.L) != (int(info["K"]), int(info["L"])):
            raise ViewselError(f"{self.dir / 'trajectory.npz'}: K = {tr.K}, L = {tr.L} differ from op.json's "
                               f"{info['K']}, {info['L']}; re-run `viewsel plan {self.run_dir}`")
        return tr

    @cached_property
    def grid(self):
        from viewsel.geometry.ogm import load_grid

        return load_grid(self.dir / "env_ogm.npz")

    @cached_property
    def poses(self) -> Poses:
        return Poses.load(self.dir / "poses.npz")

    @cached_property
    def candidates(self) -> Candidates:
        info = self.info
        return Candidates.load(self.dir / "candidates.npz", int(info["K"]), int(info["L"]), info.is_place)

    @cached_property
    def pareto(self) -> ParetoSet:
        p = ParetoSet.load(self.dir / "pareto.json")
        p.check_against(self.candidates)
        return p

    @cached_property
    def selection(self) -> Selection:
        return Selection.load(self.dir / "selection.json")

    @cached_property
    def visibility(self) -> VisibilityArrays:
        return VisibilityArrays.load(self.dir / "visibility.npz")

    @cached_property
    def assignment(self) -> Assignment:
        return Assignment.load(self.dir / "assignment.json")

    @cached_property
    def simulation(self) -> Simulation:
        return Simulation.load(self.dir / "sim" / "simulation.json")

    @cached_property
    def scene(self):
        from viewsel.bim.scene import load_scene

        return load_scene(self.run_dir)

    @property
    def scene_path(self) -> Path:
        return self.run_dir / "bim" / "scene.json"

    @cached_property
    def previous(self) -> Optional["Op"]:
        """The op before this one in the run (None for the first)."""
        ops = op_dirs(self.run_dir)
        names = [p.name for p in ops]
        if self.name not in names:
            return None
        i = names.index(self.name)
        return Op(ops[i - 1]) if i > 0 else None
