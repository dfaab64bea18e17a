"""The JSON records of an op folder: op.json, pareto.json, selection.json, assignment.json, control.json, sim/simulation.json (docs/formats.md), each checked against its pydantic format where it is read."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
from pydantic import Field, ValidationError

from viewsel.geometry.transforms import check_transform
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_json, write_json
from viewsel.io.formats import Count, Doc, Index, Matrix4, NonNegative, Share, Vec3, XY, XYYaw, doc_error
from viewsel.records.arrays import Candidates
from viewsel.records.checks import rerun_hint, run_first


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
        return ViewselError(f"{self.path}: {what}; {rerun_hint(self.path)}")

    @classmethod
    def load(cls, path: Path | str):
        path = Path(path)
        return cls(read_json(path, cls.KIND, required=cls.REQUIRED, hint=run_first(path)), path)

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
