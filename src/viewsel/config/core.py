"""The run configuration: one pydantic model per stage section, plus the shared seed, camera and robots.

Every field carries a description; it shows in ``viewsel <stage> --help`` and in
the JSON schema that ``viewsel config-schema`` prints. Units are SI; keys that
end in ``_deg`` are in degrees and the models expose the radian value.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, ClassVar, Literal, Optional, Sequence, Union

import yaml
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator, model_serializer,
                      model_validator)

from viewsel.io.errors import ViewselError


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, validate_default=True)

    LATER_KEYS: ClassVar[dict[str, Any]] = {}
    """Keys added after the formats were fixed, each with the value a run made before it existed had: a dump
    (run_config.yaml, every manifest's config, the Makefile chain's stamps) holds such a key only when it leaves
    that value, so the files that hold a config keep their bytes where its meaning is unchanged."""

    @model_serializer(mode="wrap")
    def _omit_later_keys_at_their_old_value(self, handler):
        data = handler(self)
        for key, old in self.LATER_KEYS.items():
            if isinstance(data, dict) and getattr(self, key) == old:
                data.pop(key, None)
        return data


# --------------------------------------------------------------------------- shared sections


class CameraConfig(_Section):
    """The supervising robots' camera (Intel RealSense D435, Table 2)."""

    sensor: Literal["depth", "color"] = "color"
    """Which D435 sensor defines the view: `color` (69.4 x 42.5 deg, the default: it matches the paper's tables better, README "The camera model") or `depth` (87 x 58 deg)."""
    fov_h_deg: Optional[float] = Field(None, gt=0, lt=180)
    """Horizontal field of view in degrees; empty to take the chosen sensor's."""
    fov_v_deg: Optional[float] = Field(None, gt=0, lt=180)
    """Vertical field of view in degrees; empty to take the chosen sensor's."""
    near: float = Field(0.28, ge=0)
    """Near distance of the view frustum along the optical axis, metres (D435 min-Z)."""
    far: float = Field(10.0, gt=0)
    """Far distance of the view frustum along the optical axis, metres (D435 depth range)."""
    width: Optional[int] = Field(None, gt=0)
    """Rendered image width in pixels for `simulate`; empty for the sensor's (1280 depth, 1920 colour)."""
    height: Optional[int] = Field(None, gt=0)
    """Rendered image height in pixels for `simulate`; empty for the sensor's (720 depth, 1080 colour)."""

    @model_validator(mode="after")
    def _near_before_far(self):
        if self.near >= self.far:
            raise ValueError(f"near ({self.near}) must be smaller than far ({self.far})")
        return self

    @property
    def fov_h(self) -> float:
        """Horizontal FOV in radians."""
        deg = self.fov_h_deg if self.fov_h_deg is not None else (87.0 if self.sensor == "depth" else 69.4)
        return math.radians(deg)

    @property
    def fov_v(self) -> float:
        """Vertical FOV in radians."""
        deg = self.fov_v_deg if self.fov_v_deg is not None else (58.0 if self.sensor == "depth" else 42.5)
        return math.radians(deg)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels for rendering."""
        w0, h0 = (1280, 720) if self.sensor == "depth" else (1920, 1080)
        return (self.width or w0, self.height or h0)


class BaseStation(_Section):
    """Where the tracked base stands for some targets (``robots.construction.stations``)."""

    targets: list[str] = Field(min_length=1)
    """The targets' names (glob patterns allowed, e.g. `B3_*`) the base installs from here."""
    position: tuple[float, float, float]
    """World position (x, y, z) of the base's footprint centre, metres."""
    yaw_deg: float = 0.0
    """Heading of the base about world Z, degrees."""


class ConstructionRobotConfig(_Section):
    """The construction robot: a KUKA KR60-3 on a tracked base (docs/robots.md)."""

    LATER_KEYS = {"auto_base_spacing": 0.25, "auto_base_tries": 6}

    urdf: str = "kr60_3_tracked"
    """A built-in robot name (`kr60_3_tracked`) or a path to your own URDF, relative to the config file."""
    base_position: Union[Literal["auto"], tuple[float, float, float]] = (0.0, 0.0, 0.0)
    """World position (x, y, z) of the tracked base's footprint centre, metres; the base stands still during an
    op. `auto`: plan searches the floor for a base pose (position and heading) per target from which its grasp and
    its install have IK solutions, clear of the site, keeping the previous target's base where it still works
    (README: "Placing the robot"); each op's base is in its op.json."""
    base_yaw_deg: float = 0.0
    """Heading of the tracked base about world Z, degrees (0: the arm's zero pose points along world +X); with
    `base_position: auto` the search chooses it."""
    auto_base_spacing: float = Field(0.25, gt=0)
    """`base_position: auto`: spacing of the grid of base positions searched over the floor, metres."""
    auto_base_tries: int = Field(6, ge=1)
    """`base_position: auto`: how many base poses plan tries for a target (best first) before it gives up."""
    home_q_deg: list[float] = Field(default_factory=lambda: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    """Start configuration of the arm joints a1..a6 in degrees (KUKA home: a2 = -90, a3 = +90)."""
    tool_frame: str = "gripper_tcp"
    """Name of the URDF link whose origin and +z axis are the gripper's contact point and approach direction."""
    stations: list[BaseStation] = Field(default_factory=list)
    """Other places the tracked base drives to: each names the targets it installs from there (its pick and place
    are planned from that base; the base gets there with the arm at home, a drive viewsel does not plan). Targets
    no station names are installed from `base_position`. Empty: one base for every op."""


class SupervisorStart(_Section):
    """One supervising robot and where it stands before the first op."""

    LATER_KEYS = {"model": None}

    id: str
    """The robot's name, used in `assignment.json` and the summary."""
    model: Optional[str] = None
    """Its robot model: a built-in name (`turtlebot3_omx_d435`, the drone `quadrotor_d435`) or a path to a URDF
    (relative to the config file); empty: `robots.supervising.urdf`. A fleet may mix models (README: "Mixed
    fleets and drones"); each model's settings are in `robots.supervising.models`."""
    start: tuple[float, float] = (0.0, 0.0)
    """Start position (x, y) of its base on the floor, metres (a drone starts landed there and counts its climb to
    its lowest altitude in its first path)."""
    yaw_deg: float = 0.0
    """Start heading in degrees."""


AERIAL_MODELS = frozenset({"quadrotor_d435"})
"""Built-in supervising models that fly (their `kind` defaults to `aerial`)."""


class SupervisingModelConfig(_Section):
    """Settings of one supervising robot model (`robots.supervising.models.<model>`); a ground model's unset keys
    take the values of `robots.supervising` itself."""

    kind: Optional[Literal["ground", "aerial"]] = None
    """`ground`: a mobile manipulator whose base stands on the floor (2D navigation, cylinder collision filter);
    `aerial`: a drone whose URDF's first joint is a prismatic `altitude` (3D flight, sphere collision filter).
    Empty: `aerial` for the built-in `quadrotor_d435`, `ground` otherwise."""
    camera_frame: Optional[str] = None
    """URDF link of the camera (OpenCV convention); empty: `robots.supervising.camera_frame`."""
    radius: Optional[float] = Field(None, gt=0)
    """Ground: bounding-cylinder radius for the collision filter, metres; empty: `robots.supervising.radius`."""
    height: Optional[float] = Field(None, gt=0)
    """Ground: bounding-cylinder height, metres; empty: `robots.supervising.height`."""
    floor_clearance: Optional[float] = Field(None, ge=0)
    """Ground: the cylinder starts this far above the floor, metres; empty: `robots.supervising.floor_clearance`."""
    footprint_radius: Optional[float] = Field(None, gt=0)
    """Ground: the base footprint's radius (inflates the 2D grid), metres; empty:
    `robots.supervising.footprint_radius`."""
    joint_limits_deg: dict[str, tuple[float, float]] = Field(default_factory=dict)
    """Joint name -> [lower, upper] that narrows the URDF's limits where poses are sampled (degrees; metres for a
    prismatic joint other than a drone's altitude), e.g. a gimbal's pitch range."""
    altitude: tuple[float, float] = (1.0, 4.0)
    """Aerial: the band of heights above the floor the drone's body centre keeps, metres; its collision filter
    also keeps it under any ceiling in M(E)."""
    body_radius: float = Field(0.4, gt=0)
    """Aerial: radius of the sphere that bounds the drone with its propellers, metres: it must hold no occupied
    voxel of M(E), and inflates the 3D flight grid."""
    envelope_margin: float = Field(0.5, ge=0)
    """Aerial: the body sphere also keeps this far from every box of the construction robot (and the held
    element) at every state of the op, G(s), metres."""
    flight_cell: float = Field(0.2, gt=0)
    """Aerial: edge of the 3D flight grid's cells, metres (a multiple of the voxel size is used)."""
    region: Literal["site", "off_ground"] = "site"
    """Aerial: where sample-poses draws the drone's x, y: `site`, anywhere over the op's grid M(E); `off_ground`,
    only where the fleet's ground robots cannot stand (the blocked cells of allocate's 2D grid for its first ground
    model: over racks, walls and the construction robot, beyond the floor's edge), so the drone takes the views
    the ground robots cannot."""

    @field_validator("altitude")
    @classmethod
    def _band(cls, v):
        if not 0 <= v[0] < v[1]:
            raise ValueError(f"altitude must be [low, high] with 0 <= low < high, got {list(v)}")
        return v

    @field_validator("joint_limits_deg")
    @classmethod
    def _limits(cls, v):
        for name, (lo, hi) in v.items():
            if not lo < hi:
                raise ValueError(f"joint_limits_deg.{name}: lower {lo} must be below upper {hi}")
        return v


class SupervisingModel:
    """One model of the fleet with its settings resolved (``SupervisingRobotConfig.resolved_models``)."""

    def __init__(self, index: int, name: str, kind: str, settings: SupervisingModelConfig, top: "SupervisingRobotConfig",
                 robots: list[str]):
        self.index = index
        self.name = name
        """the model string of the fleet entries: a built-in name or a URDF path"""
        self.kind = kind
        self.robots = robots
        """ids of the fleet's robots of this model, in fleet order"""
        self.camera_frame = settings.camera_frame or top.camera_frame
        self.radius = settings.radius if settings.radius is not None else top.radius
        self.height = settings.height if settings.height is not None else top.height
        self.floor_clearance = settings.floor_clearance if settings.floor_clearance is not None else top.floor_clearance
        self.footprint_radius = (settings.footprint_radius if settings.footprint_radius is not None
                                 else top.footprint_radius)
        self.joint_limits_deg = dict(settings.joint_limits_deg)
        self.altitude = tuple(settings.altitude)
        self.body_radius = settings.body_radius
        self.envelope_margin = settings.envelope_margin
        self.flight_cell = settings.flight_cell
        self.region = settings.region

    @property
    def aerial(self) -> bool:
        return self.kind == "aerial"

    @property
    def key(self) -> str:
        """The config key of this model's settings."""
        return f"robots.supervising.models.{self.name}"


class SupervisingRobotConfig(_Section):
    """The supervising robots: TurtleBot3 Waffle Pi + OpenManipulator-X + RealSense D435 (docs/robots.md)."""

    LATER_KEYS = {"models": {}}

    urdf: str = "turtlebot3_omx_d435"
    """The fleet's default model: a built-in robot name (`turtlebot3_omx_d435`, `quadrotor_d435`) or a path to
    your own URDF, relative to the config file; a fleet entry's `model` overrides it."""
    camera_frame: str = "camera_optical_frame"
    """URDF link whose frame is the camera in the OpenCV convention (+z optical axis, +x right, +y down)."""
    fleet: list[SupervisorStart] = Field(
        default_factory=lambda: [
            SupervisorStart(id="sr1", start=(-2.0, -2.0)),
            SupervisorStart(id="sr2", start=(-2.0, 2.0)),
        ]
    )
    """The supervising robots; their number is N, the number of cameras a viewpoint solution may use."""
    radius: float = Field(0.45, gt=0)
    """Radius of the cylinder that bounds a supervising robot with its arm (base size plus arm reach), metres; used for the collision filter."""
    height: float = Field(0.65, gt=0)
    """Height of that bounding cylinder above the floor, metres."""
    floor_clearance: float = Field(0.05, ge=0)
    """The bounding box starts this far above the floor, since the floor itself is occupied in M(E), metres."""
    footprint_radius: float = Field(0.21, gt=0)
    """Radius of the base's footprint, metres; the 2D navigation grid is inflated by it."""
    models: dict[str, SupervisingModelConfig] = Field(default_factory=dict)
    """Per-model settings, keyed by the model as the fleet names it (`quadrotor_d435: {altitude: [1.5, 4]}`); a
    model not listed takes the defaults. A key no fleet entry uses is an error."""

    @field_validator("fleet")
    @classmethod
    def _fleet_not_empty(cls, v):
        if not v:
            raise ValueError("at least one supervising robot is needed")
        ids = [r.id for r in v]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique, got {ids}")
        return v

    @model_validator(mode="after")
    def _models_used(self):
        used = {r.model or self.urdf for r in self.fleet}
        unused = sorted(set(self.models) - used)
        if unused:
            raise ValueError(f"models: {unused} name no model of the fleet (its models: {sorted(used)}); give a fleet "
                             "entry that model, or remove the key")
        return self

    @property
    def n_robots(self) -> int:
        """N: how many supervising robots (and so cameras) there are."""
        return len(self.fleet)

    def model_of(self, robot: SupervisorStart) -> str:
        """The model a fleet entry names (its own `model`, else `urdf`)."""
        return robot.model or self.urdf

    @property
    def model_names(self) -> list[str]:
        """The fleet's distinct models in order of first appearance."""
        out: list[str] = []
        for r in self.fleet:
            m = self.model_of(r)
            if m not in out:
                out.append(m)
        return out

    @property
    def mixed(self) -> bool:
        """Whether the fleet has robots of more than one model."""
        return len(self.model_names) > 1

    def resolved_models(self) -> list[SupervisingModel]:
        """Each model of the fleet with its settings resolved, in ``model_names`` order."""
        out = []
        for i, name in enumerate(self.model_names):
            settings = self.models.get(name, SupervisingModelConfig())
            kind = settings.kind or ("aerial" if name in AERIAL_MODELS else "ground")
            out.append(SupervisingModel(i, name, kind, settings, self,
                                        [r.id for r in self.fleet if self.model_of(r) == name]))
        return out

    @property
    def group_sizes(self) -> list[int]:
        """How many robots of each model (``model_names`` order): a chromosome's segment lengths."""
        return [sum(1 for r in self.fleet if self.model_of(r) == m) for m in self.model_names]


class RobotsConfig(_Section):
    """The construction robot and the team of supervising robots."""

    LATER_KEYS = {"package_paths": []}

    construction: ConstructionRobotConfig = Field(default_factory=ConstructionRobotConfig)
    """The construction robot."""
    supervising: SupervisingRobotConfig = Field(default_factory=SupervisingRobotConfig)
    """The supervising robots."""
    package_paths: list[str] = Field(default_factory=list)
    """Folders (relative to the config file) searched, in order, for the ROS packages that a URDF's
    `package://PKG/...` meshes and a .xacro's `$(find PKG)` name: a folder named PKG, one holding PKG, or one
    holding a folder with PKG/package.xml (a workspace's `src`). Searched before the folders of the
    environment's ROS_PACKAGE_PATH (and then the `share` folders of AMENT_PREFIX_PATH, ROS 2); empty: those
    alone."""


class Selector(_Section):
    """Which elements of the model: every key given must match (glob patterns such as `Wand-*`, any case); a
    list of selectors matches what any of them matches."""

    global_id: Optional[str] = None
    """IFC GlobalId."""
    name: Optional[str] = None
    """The element's name (IFC Name, Rhino object name)."""
    ifc_class: Optional[str] = None
    """IFC class, its subclasses included (`IfcWall` also matches IfcWallStandardCase)."""
    storey: Optional[str] = None
    """Name of the IFC building storey that contains the element."""
    layer: Optional[str] = None
    """Rhino layer, its sub-layers included: the full path (`Walls::Interior`) or the name of any layer on it."""
    object_id: Optional[str] = None
    """Rhino object id (GUID)."""
    tag: Optional[str] = None
    """`key=value`: a property (IFC: `Pset_WallCommon.IsExternal` or `IsExternal`; also the element's Tag,
    ObjectType, PredefinedType, Description) or a Rhino user string."""

    @model_validator(mode="after")
    def _one_key_at_least(self):
        if all(getattr(self, k) is None for k in type(self).model_fields):
            raise ValueError(f"a selector needs at least one of {', '.join(type(self).model_fields)}")
        if self.tag is not None and "=" not in self.tag:
            raise ValueError(f"tag {self.tag!r} must read key=value (e.g. IsExternal=True)")
        return self

    def describe(self) -> str:
        """The selector as written in a config, for messages: ``{ifc_class: IfcWall*, storey: EG}``."""
        return "{" + ", ".join(f"{k}: {v}" for k, v in self.model_dump(exclude_none=True).items()) + "}"


class SiteTarget(_Section):
    """One element of the model to install (`site.targets`)."""

    select: Selector
    """Which element: the selector must match exactly one."""
    order: int = Field(ge=1)
    """Its place in the installation sequence, 1 first."""
    normal: Optional[tuple[float, float, float]] = None
    """Face normal of the installed element, towards the side the robot installs from; empty for its thickness
    axis (the shortest side of its oriented box; upright walls keep z up) on the side of the construction robot's
    base (with `base_position: auto`: the side the rack of `materials.from_targets` is on, else the side with the
    floor's middle)."""
    type: Optional[str] = None
    """Element type, matched with the materials' types; empty for the target's name (one material each)."""


class SiteMaterial(_Section):
    """An element of the model that is a material (`site.materials` as a list)."""

    select: Selector
    """Which element: the selector must match exactly one."""
    type: Optional[str] = None
    """Its type; empty for the type of the target at the same place in `site.targets`."""
    pick_direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    """World direction the gripper moves along to touch it (default: down onto its top face)."""


class Rack(_Section):
    """Where the materials of `site.materials.from_targets` stand: one copy of each target, upright as it is
    installed, side by side in installation order."""

    position: tuple[float, float, float]
    """World point under the first element's centre, on the rack's top (x, y, z), metres."""
    yaw_deg: float = 0.0
    """The rack's heading about world Z, degrees: the elements follow each other along it (their length along
    it) and face its left (+y) side, where the gripper comes from: face that side to the construction robot."""
    spacing: float = Field(0.2, ge=0)
    """Gap between neighbouring elements along the rack, metres."""


class FromTargets(_Section):
    """`site.materials: {from_targets: ...}`."""

    from_targets: Rack


class SiteFloor(_Section):
    """A floor the supervising robots stand on, given in the config (`site.floor`)."""

    height: float
    """Height of its top, metres."""
    polygon: list[tuple[float, float]] = Field(min_length=3)
    """Its outline [[x, y], ...], metres."""


class SiteFloorSelect(_Section):
    """The floor slabs named in the config (`site.floor: {select: [...]}`), for a model that does not say which
    slabs are floors (a Rhino layer `Slabs`)."""

    select: list[Selector] = Field(min_length=1)
    """The elements whose top faces are the floor; all others are no floor."""


class SiteConfig(_Section):
    """Turns a model as an architect gives it into a task, without editing the file (README: "Real models").

    Empty (the default) the model must carry viewsel's own layers or property set. Where both speak, this
    section wins."""

    include: list[Selector] = Field(default_factory=list)
    """What stands as-built: the elements these match (empty: every element with body geometry)."""
    exclude: list[Selector] = Field(default_factory=list)
    """Elements left out of the scene altogether (furniture, coverings, other storeys, ...)."""
    targets: list[SiteTarget] = Field(default_factory=list)
    """The elements to install; each is taken out of the as-built scene until its op installs it."""
    materials: Union[FromTargets, list[SiteMaterial], None] = None
    """Where the elements come from: elements of the model (a list) or `{from_targets: {position, yaw_deg,
    spacing}}`, a copy of each target standing on a rack; empty for the model's own materials."""
    floor: Union[Literal["auto", "all"], SiteFloor, SiteFloorSelect] = "auto"
    """`auto`: the floor slabs at the height the targets stand on (a warning when slabs sit at several heights);
    `all`: every floor slab; `{height, polygon}`: a slab made for the run; `{select: [SELECTOR, ...]}`: the
    elements that are the floor."""
    units: Optional[str] = None
    """The model's length unit (m, mm, cm, dm, in, ft) where the file declares a wrong one (a model drawn in
    centimetres saved as millimetres: doors 0.2 m tall); empty for the file's own."""
    surface_thickness: Optional[float] = Field(None, gt=0)
    """A target or material that is a bare surface (no thickness) becomes a panel this thick, metres, grown
    away from its normal; empty to refuse such elements."""

    @property
    def given(self) -> bool:
        """Whether the config says anything here (an empty section keeps the model's own layers)."""
        return self != SiteConfig()


# --------------------------------------------------------------------------- stage sections


class ExtractBimConfig(_Section):
    """`extract-bim` (paper §3.2, §3.3): BIM to scene, meshes and the environment grid M(E)."""

    voxel_size: float = Field(0.05, gt=0, le=0.5)
    """Edge length of an occupancy-grid voxel, metres (not given in the paper); at most 0.5 m, past which the grid cannot tell a supervising robot's way (0.45 m radius) from a wall."""
    grid_margin: float = Field(1.0, ge=0)
    """The grid extends this far beyond the model's box grown by reach_radius on every side but below (nothing is under the lowest object), metres."""
    reach_radius: float = Field(3.0, gt=0)
    """The grid covers this much around the model's box sideways, and up to this above its lowest point, so the construction robot standing at its edge, or just outside it, lies inside the grid with all it reaches (the base is plan's: robots keys do not re-extract the model), metres."""
    sample_spacing: Optional[float] = Field(None, gt=0)
    """Spacing of the points sampled on every mesh to fill M(E), metres; empty for half the voxel size."""
    floor_top_tolerance: float = Field(0.01, ge=0)
    """A floor triangle belongs to the top face when it faces up and all its corners are within this of the floor mesh's top, metres."""


class PlanConfig(_Section):
    """`plan` (paper §3.3): grasp and install poses, IK, RRT-Connect, interpolation."""

    LATER_KEYS = {"pick_approach_distance": None, "place_approach_distance": None, "install_clearance": 0.01}

    planner: Literal["rrtconnect"] = "rrtconnect"
    """OMPL planner in joint space (RRT-Connect, MoveIt's default)."""
    time_limit_s: float = Field(10.0, gt=0)
    """Time limit of one OMPL solve, seconds; the op fails with an error if no path is found within it."""
    max_joint_step: float = Field(0.05, gt=0)
    """Largest change of any joint between consecutive trajectory states, radians."""
    collision_check_sweep: float = Field(0.02, gt=0)
    """Motions are checked at states so close that no point of the robot or the held element moves more than this between two checks, metres; shapes are grown by half of it, so the motion in between keeps collision_margin too."""
    approach_distance: float = Field(0.3, ge=0)
    """Pre-grasp / pre-place poses are backed off by this along the picking direction / target normal, metres
    (where `pick_approach_distance` / `place_approach_distance` are not given)."""
    pick_approach_distance: Optional[float] = Field(None, ge=0)
    """The pre-grasp pose and the retreat with the element are backed off by this, metres; empty for
    `approach_distance`."""
    place_approach_distance: Optional[float] = Field(None, ge=0)
    """The pre-place pose is backed off by this along the target's normal, metres; empty for
    `approach_distance`."""
    install_clearance: float = Field(0.01, ge=0)
    """A target installed against its neighbours (walls meeting at a corner, a frame between two) may touch them
    and overlap them by up to this at its installed pose, metres: the final approach may touch them, and the
    pre-place pose is moved sideways off them. A deeper overlap is an error naming the neighbour."""
    approach_lift: float = Field(0.1, ge=0)
    """Where the held element would still touch something when backed off (a frame standing on the floor), the pre-place pose and the retreat after a grasp are also raised by this, metres."""
    ik_seeds: int = Field(24, ge=1)
    """How many start configurations IK tries for one pose."""
    ik_iterations: int = Field(100, ge=1)
    """IK reset-and-resolve iterations per seed."""
    ik_position_tolerance: float = Field(0.002, gt=0)
    """IK succeeds when the tool position is within this of the goal, metres."""
    ik_orientation_tolerance_deg: float = Field(0.5, gt=0)
    """IK succeeds when the tool orientation is within this of the goal, degrees."""
    object_points: int = Field(500, ge=0)
    """P: points sampled evenly on the held element's mesh, in its own frame (not given in the paper)."""
    collision_margin: float = Field(0.005, ge=0)
    """Bodies closer than this count as colliding, metres."""


class SamplePosesConfig(_Section):
    """`sample-poses` (paper §4.2): configuration-space sampling of camera poses and the Eq. 10 pre-filter."""

    n_poses: int = Field(800, ge=1)
    """How many camera poses must pass the pre-filter (paper: 800)."""
    base_spacing: float = Field(0.2, gt=0)
    """Spacing of the base-position grid inside the floor polygons, metres."""
    operable_area: Optional[list[list[tuple[float, float]]]] = None
    """Polygons [[x, y], ...] that replace the BIM's floor polygons as the area bases may stand in; empty to use the floor."""
    alpha_threshold_deg: float = Field(40.0, gt=0, le=180)
    """Eq. 10: drop a pose whose optical axis is more than this from the direction to the envelope centroid, degrees (not given in the paper)."""
    max_draws: int = Field(400_000, ge=1)
    """Sampling budget: stop after this many draws; the poses that passed by then are kept, with a note if fewer than n_poses, and none passing is an error. At least n_poses."""
    batch_size: int = Field(8192, ge=1)
    """Poses drawn and checked per vectorised batch."""
    min_camera_height: float = Field(0.12, ge=0)
    """Reject a pose whose camera is lower than this above the floor, metres."""

    @model_validator(mode="after")
    def _draws_can_reach_n_poses(self):
        if self.n_poses > self.max_draws:
            raise ValueError(f"n_poses = {self.n_poses} can never pass within max_draws = {self.max_draws} draws; "
                             f"lower n_poses or raise max_draws to at least {self.n_poses}")
        return self


class FilterConfig(_Section):
    """`filter` (paper §4.3): single-view coverage, target-object coverage, collision."""

    c_single: float = Field(0.5, ge=0, le=1)
    """Eq. 11: drop a pose whose own coverage C(v) of the motion envelope is below this (paper: 0.5)."""
    c_single_target: float = Field(0.4, ge=0, le=1)
    """Eq. 12: for a place, drop a pose whose coverage of the target object's envelope is below this (paper: 0.4)."""


DEFAULT_OBJECTIVES = ("coverage", "distance")
"""The objectives of the paper's front (§4.4.1), always the first two of `optimize.objectives`."""


class OptimizeConfig(_Section):
    """`optimize` (paper §4.4.1): maximise coverage C(V), minimise distance d; optionally more objectives."""

    LATER_KEYS = {"objectives": list(DEFAULT_OBJECTIVES), "algorithm": "nsga2"}

    method: Literal["auto", "nsga2", "exact"] = "auto"
    """`nsga2` (the paper's), `exact` (every combination, the true front) or `auto` (exact under max_exact_combinations)."""
    population: int = Field(200, ge=4)
    """NSGA-II population size (paper: 200)."""
    generations: int = Field(70, ge=1)
    """NSGA-II generations (paper: 70)."""
    coverage_threshold: float = Field(0.97, ge=0, le=1)
    """Solutions must reach this coverage C(V) (paper: 0.97)."""
    max_exact_combinations: int = Field(2_000_000, ge=1)
    """`auto` uses `exact` when the number of combinations of up to N candidates is at most this."""
    compare_with_exact: bool = True
    """When NSGA-II runs and exact is affordable, also run exact and record NSGA-II's hypervolume share."""
    allow_below_threshold: bool = False
    """If no solution reaches coverage_threshold, use the best one found instead of failing."""
    objectives: list[Literal["coverage", "distance", "visibility", "distance_variance", "travel"]] = Field(
        default_factory=lambda: list(DEFAULT_OBJECTIVES))
    """The objectives of the front, in column order: `coverage` (maximised, C(V), Eq. 3) and `distance` (minimised, d(V), Eq. 8 / Eq. 9) always first, then any of `visibility` (-AvgVis, Eq. 4: every candidate is ray-cast once, as in `visibility`) and `distance_variance` (the variance over the states of each camera's Eq. 9 distance, averaged over the cameras; the paper's §6), both for place ops only (a pick keeps coverage and distance), and `travel` (every op: the supervising robots' total path length to the combination's viewpoints under the optimal assignment, from where the previous op left them; the paper's §6), metres."""
    algorithm: Literal["nsga2", "nsga3", "auto"] = "nsga2"
    """The evolutionary method where `method` is nsga2: `nsga2` (the paper's, whatever the number of objectives), `nsga3` (pymoo's NSGA-III with Das-Dennis reference directions whenever the front has more than two objectives), `auto` (NSGA-III from four objectives on). README "Choices" has the measurements behind the default."""
    visibility_objective: bool = False
    """Deprecated, use `objectives`: `true` adds `visibility` to `objectives` (the same as listing it there); once loaded it says whether `visibility` is among them."""

    @field_validator("objectives")
    @classmethod
    def _coverage_and_distance_first(cls, v: list[str]) -> list[str]:
        if list(v[:2]) != list(DEFAULT_OBJECTIVES):
            raise ValueError(f"must start with coverage, distance (they are always objectives), then any of "
                             f"visibility, distance_variance, travel; got {list(v)}")
        if len(set(v)) != len(v):
            raise ValueError(f"names an objective twice: {list(v)}")
        return list(v)

    @model_validator(mode="after")
    def _deprecated_visibility_objective(self):
        if self.visibility_objective and "visibility" not in self.objectives:
            self.objectives = [*self.objectives, "visibility"]
        self.visibility_objective = "visibility" in self.objectives
        return self



class VisibilityConfig(_Section):
    """`visibility` (paper §4.1.4, §4.4.2): ray-cast visibility of the held element; the final selection."""

    LATER_KEYS = {"model": "voxel", "occluding_robots": False}

    epsilon: float = Field(0.10, gt=0)
    """Eq. 6: a point is visible when the first occupied voxel on its ray (`model: voxel`), or the first surface (`model: mesh`), is within this of it, metres (not given in the paper)."""
    raycaster: Literal["open3d", "voxel", "reference"] = "open3d"
    """`open3d` (fast): RaycastingScene on the occupied voxels' exposed faces; `voxel`: numpy Amanatides-Woo traversal (exact, slower, no Open3D); `reference`: the same one ray at a time in Python (tests only). Used by `model: voxel` only."""
    element_model: Literal["obb", "surface"] = "obb"
    """How the held element occupies M(theta_i): `obb`, the surface of its oriented bounding box (the paper's Eq. 5); `surface`, the voxels its own mesh surfaces pass through at each state (as M(E) holds the materials), which lets rays through the gaps of an open frame. Used by `model: voxel` only."""
    model: Literal["voxel", "mesh"] = "mesh"
    """The geometry Eq. 6 casts against. `voxel` (the paper's): the occupancy grid M(theta_i) of Eq. 5, with `element_model` and `raycaster`; `mesh`: the true geometry at each state, exact in distance: the as-built and material meshes standing during the op, the construction robot's link boxes (not the element's box) and the held element's own mesh; a point is visible when the first surface on its ray lies within `epsilon` of it (`element_model` and `raycaster` are then unused)."""
    occluding_robots: bool = True
    """With `model: mesh` (the default there; off with `model: voxel`), the supervising robots standing at a solution's other viewpoints also hide points (their URDF collision boxes at their base and arm), as in the rendered views; a camera's share then depends on the solution it is in. Only the visibility stage's ranking uses it: `optimize.visibility_objective` scores every candidate without the other robots."""

    @model_validator(mode="after")
    def _robots_need_the_mesh_model(self):
        if self.occluding_robots and self.model != "mesh":
            if "occluding_robots" in self.model_fields_set:
                raise ValueError("occluding_robots needs model: mesh (the voxel model has no robots at viewpoints); "
                                 "set visibility.model: mesh or occluding_robots: false")
            self.occluding_robots = False  # its default follows the model: the voxel models have no robots
        return self



class AllocateConfig(_Section):
    """`allocate` (paper §3.5.2): 2D grid, shortest paths, Hungarian assignment."""

    height_band: tuple[float, float] = (0.02, 0.65)
    """Occupied voxels whose lower face lies between these heights above the floor block the supervising robots, metres (the voxel layer holding the floor's own top never does)."""
    connectivity: Literal[4, 8] = 8
    """Grid neighbourhood of the path search."""
    fallback_to_next_solution: bool = True
    """If a selected viewpoint cannot be reached, use the next-ranked Pareto solution (and say so) instead of failing."""
    snap_radius: float = Field(0.3, ge=0)
    """A robot or viewpoint standing in a blocked cell moves to the nearest free cell within this, else it is unreachable, metres."""
    smooth_paths: bool = True
    """Shorten each grid path by line of sight over the free cells (string pulling), so the robots drive straight where they can; the cost matrix takes the shortened lengths."""
    block_construction_robot: bool = True
    """The construction robot's boxes at the op's first state block the 2D grid too (it stands there while the supervising robots drive)."""
    picture: bool = True
    """Draw allocation.png (2D grid, floor, starts, paths, goals with headings)."""


class SimulateConfig(_Section):
    """`simulate` (paper §5): PyBullet replay, rendered frames and a fused point cloud."""

    LATER_KEYS = {"all_solutions": False, "workers": 2, "drive_frames": 0}

    every_nth_state: int = Field(10, ge=1)
    """Render every n-th trajectory state."""
    max_frames: int = Field(20, ge=1)
    """At most this many rendered states per op."""
    scale: float = Field(1.0 / 3.0, gt=0, le=1)
    """Render at this fraction of the camera's width, square pixels: the height follows from the FOV (fx = fy); the default a third, 640 x 359 for the colour camera's 1920 x 1080 (427 x 249 for the depth camera's 1280 x 720)."""
    cloud_state: Optional[int] = Field(None, ge=0)
    """Trajectory state whose depth images are fused into sim/fused_cloud.ply (the nearest rendered one); empty for the middle."""
    cloud_voxel: float = Field(0.02, gt=0)
    """Voxel size of the fused point cloud's down-sampling (Open3D), metres."""
    all_solutions: bool = False
    """In a place op also render every Pareto solution's cameras (depth and segmentation only) and compare each
    solution's rendered AvgVis with its grid estimate (sim/simulation.json's `solutions`)."""
    enabled: bool = True
    """Whether `run-all` runs this stage (it is the slowest; the viewpoint results do not depend on it)."""
    workers: int = Field(2, ge=1, json_schema_extra={"changes_results": False})
    """Processes that render side by side (forked, each a share of the states; no more than the cores); the
    files are the same for any number, so changing it re-runs nothing."""
    drive_frames: int = Field(0, ge=0)
    """Frames of `sim/drive.gif`, the supervising robots driving (and flying) to their viewpoints seen from above the
    site, and `sim/overview.png`, its last frame (every robot at its viewpoint); 0: neither is written."""


class SummarizeConfig(_Section):
    """`summarize`: summary.json, summary.md (Table 3) and report/."""

    pictures: bool = True
    """Draw report/ (every op's plan view, Pareto front, funnel, visibility and distance pictures as PNG and
    SVG, and index.html: about 5 s per op). `viewsel sweep` turns it off for its points unless set."""


class RunConfig(_Section):
    """A whole viewsel run: the BIM, the seed, the shared camera and robots, one section per stage."""

    LATER_KEYS = {"site": SiteConfig()}

    name: Optional[str] = None
    """Run name; the default run folder is runs/<name>. Empty for the config file's stem."""
    bim: Path
    """The BIM file (.3dm, .ifc or .yaml), relative to the config file."""
    seed: int = 0
    """Seed of every random draw (numpy and OMPL); the same config and seed give byte-identical artifacts."""
    selection_seed: Optional[int] = None
    """Seed of the viewpoint selection's draws alone (sample-poses, optimize's NSGA-II); empty for `seed`. A
    sweep over it (`viewsel sweep --seeds N`) keeps the construction robot's planned motion, which `seed` also
    draws, the same for every seed."""
    camera: CameraConfig = Field(default_factory=CameraConfig)
    """The camera of the supervising robots."""
    robots: RobotsConfig = Field(default_factory=RobotsConfig)
    """The construction robot and the supervising robots."""
    extract_bim: ExtractBimConfig = Field(default_factory=ExtractBimConfig)
    """Stage `extract-bim`."""
    plan: PlanConfig = Field(default_factory=PlanConfig)
    """Stage `plan`."""
    sample_poses: SamplePosesConfig = Field(default_factory=SamplePosesConfig)
    """Stage `sample-poses`."""
    filter: FilterConfig = Field(default_factory=FilterConfig)
    """Stage `filter`."""
    optimize: OptimizeConfig = Field(default_factory=OptimizeConfig)
    """Stage `optimize`."""
    visibility: VisibilityConfig = Field(default_factory=VisibilityConfig)
    """Stage `visibility`."""
    allocate: AllocateConfig = Field(default_factory=AllocateConfig)
    """Stage `allocate`."""
    simulate: SimulateConfig = Field(default_factory=SimulateConfig)
    """Stage `simulate`."""
    summarize: SummarizeConfig = Field(default_factory=SummarizeConfig)
    """The last step, `summarize`."""
    site: SiteConfig = Field(default_factory=SiteConfig)
    """Which elements of the model are as-built, targets and materials, and the floor, chosen here instead of in
    the model (README: "Real models"); read by extract-bim."""

    # Set by load_config: the folder relative paths in the file are resolved against.
    _base_dir: Path = Path(".")
    _source: Optional[Path] = None

    @property
    def base_dir(self) -> Path:
        """Folder of the config file; relative paths in it are resolved against this."""
        return self._base_dir

    @property
    def source(self) -> Optional[Path]:
        """The config file this was loaded from, if any."""
        return self._source

    def resolve(self, p: Path | str) -> Path:
        """A path from the config, resolved against the config file's folder."""
        p = Path(p)
        return p if p.is_absolute() else (self._base_dir / p)

    @property
    def bim_path(self) -> Path:
        """The BIM file as a path usable from the current directory."""
        return self.resolve(self.bim)

    @property
    def run_name(self) -> str:
        """The run's name: `name`, else the config file's stem."""
        if self.name:
            return self.name
        return self._source.stem if self._source is not None else "run"

    def section(self, stage: str) -> dict[str, Any]:
        """The config a stage depends on: its own section and the shared ones, as plain JSON data."""
        own = stage.replace("-", "_")
        data = {"seed": self.seed, "camera": self.camera.model_dump(mode="json"),
                "robots": self.robots.model_dump(mode="json")}
        if own in type(self).model_fields and own not in ("camera", "robots", "seed"):
            data[own] = getattr(self, own).model_dump(mode="json")
        if own == "optimize" and self.optimize.visibility_objective:
            data["visibility"] = self.visibility.model_dump(mode="json")  # optimize casts rays then
        off_ground = any(m.aerial and m.region == "off_ground" for m in self.robots.supervising.resolved_models())
        if (own == "optimize" and "travel" in self.optimize.objectives) or (own == "sample_poses" and off_ground):
            data["allocate"] = self.allocate.model_dump(mode="json")  # the robots' grids are allocate's then
        return data


def _model_of(annotation):
    """The pydantic model inside an annotation (Optional[M], list[M], M), or None."""
    from typing import get_args

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def _close_key(loc: tuple) -> Optional[str]:
    """The key of the same section spelled most like the unknown last part of ``loc``, if one is close."""
    import difflib

    model = RunConfig
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        model = _model_of(field.annotation) if field is not None else None
        if model is None:
            return None
    if not loc or isinstance(loc[-1], int):
        return None
    match = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.6)
    return match[0] if match else None


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def config_error_message(path: Path | str, err: ValidationError) -> str:
    """One line naming the file, the key path and what was expected, for the first error."""
    first = err.errors()[0]
    loc = _format_loc(tuple(first.get("loc", ())))
    msg = first.get("msg", "invalid value")
    kind = first.get("type", "")
    if kind == "extra_forbidden":
        hint = _close_key(tuple(first.get("loc", ())))
        hint = f" (did you mean '{hint}'?)" if hint else ""
        return (f"{path}: unknown key '{loc}'{hint}; remove it or check its spelling "
                "(`viewsel config-schema` lists every key)")
    if kind == "missing":
        return f"{path}: missing key '{loc}'; add it (`viewsel config-schema` lists every key)"
    got = first.get("input")
    got_s = "" if isinstance(got, (dict, list)) else f" (got {got!r})"
    more = f" and {len(err.errors()) - 1} more problem(s)" if len(err.errors()) > 1 else ""
    return f"{path}: key '{loc}': {msg}{got_s}{more}"


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """A copy of config ``data`` with ``KEY=VALUE`` overrides applied (the CLI's ``--set``).

    KEY is a dotted path of mapping keys (``visibility.epsilon``); VALUE is read as YAML, so numbers, booleans,
    lists (``[0.0, 1.5]``) and mappings work. The result is validated like the file itself.
    """
    out = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = [p.strip() for p in key.split(".")]
        if not sep or not all(parts):
            raise ViewselError(f"--set '{item}': expected KEY=VALUE with a dotted key, e.g. visibility.epsilon=0.15")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ViewselError(f"--set '{item}': the value is not valid YAML ({getattr(e, 'problem', e)})") from e
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ViewselError(f"--set '{item}': '{'.'.join(parts[:depth + 1])}' is not a section of keys")
            node = child
        node[parts[-1]] = value
    return out


def load_config(path: Path | str, overrides: Sequence[str] = ()) -> RunConfig:
    """Read and validate a run config from YAML, with ``--set`` overrides; raise ViewselError with one clear
    line on any problem."""
    path = Path(path)
    if not path.exists():
        raise ViewselError(f"{path}: config file not found; pass an existing YAML file (see src/viewsel/examples/case_study.yaml)")
    if path.is_dir():
        raise ViewselError(f"{path}: is a folder; pass the config file (YAML) itself")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ViewselError(f"{path}: not a YAML text file (byte {e.start} is not UTF-8); pass the run config") from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or "syntax error"
        raise ViewselError(f"{path}: broken YAML{where}: {problem}; fix the syntax") from e
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ViewselError(f"{path}: a config must be a mapping of keys (bim:, seed:, ...), got {type(data).__name__}")
    if overrides:
        return config_from_dict(apply_overrides(data, overrides), base_dir=path.parent, source=path,
                                label=f"{path} with --set {' '.join(overrides)}")
    return config_from_dict(data, base_dir=path.parent, source=path)


def config_from_dict(data: dict, base_dir: Path | str = ".", source: Optional[Path] = None,
                     label: Optional[str] = None) -> RunConfig:
    """Validate a config given as a dict (tests, scripts); relative paths resolve against base_dir.

    Errors name ``label``, else the source file, else "config"."""
    try:
        cfg = RunConfig.model_validate(data)
    except ValidationError as e:
        raise ViewselError(config_error_message(label or source or "config", e)) from e
    cfg._base_dir = Path(base_dir)
    cfg._source = Path(source) if source is not None else None
    return cfg


def default_config(bim: Path | str, overrides: Sequence[str] = ()) -> RunConfig:
    """Defaults (docs/method.md) for a BIM given on the command line without a config, with ``--set`` overrides."""
    bim = Path(bim)
    label = f"--set {' '.join(overrides)}" if overrides else None
    return config_from_dict(apply_overrides({"bim": bim.name}, overrides), base_dir=bim.parent, label=label)


def config_schema() -> dict:
    """The JSON schema of the run config, every field with its description."""
    return RunConfig.model_json_schema()


def dump_config(cfg: RunConfig, path: Path | str) -> Path:
    """Write the resolved config as YAML beside a run (``run_config.yaml``), its BIM path relative to that file.

    Loading it again (``load_config``) gives the same config, so any stage can
    be re-run on the run folder without naming the original config file.
    """
    from viewsel.io.artifacts import atomic_write_bytes

    path = Path(path)
    return atomic_write_bytes(path, config_yaml(cfg, path).encode("utf-8"))


def config_yaml(cfg: RunConfig, path: Path | str) -> str:
    """The text ``dump_config`` writes to ``path``."""
    import os

    path = Path(path)
    data = cfg.model_dump(mode="json")
    data["bim"] = Path(os.path.relpath(cfg.bim_path.resolve(), path.parent.resolve())).as_posix()
    if data.get("name") is None:
        data["name"] = cfg.run_name
    return "# The resolved config this run was made with (written by viewsel).\n" + yaml.safe_dump(data, sort_keys=False)


# --------------------------------------------------------------------------- what a stage reads


_UNRECORDED = frozenset({"name"})
"""Top-level fields that say what the run is called, not what a stage computes (where the config lies,
``base_dir``, is no field and so never recorded)."""


def _changes_results(model: type, name: str) -> bool:
    """False for a field that says how a stage runs, not what it computes (``changes_results: False`` in its
    schema, as ``simulate.workers``): reading it records nothing, so changing it re-runs nothing."""
    field = getattr(model, "model_fields", {}).get(name)
    extra = field.json_schema_extra if field is not None else None
    return not (isinstance(extra, dict) and extra.get("changes_results") is False)


def _json_value(value: Any) -> Any:
    """A config value as JSON data (a section or nested model dumped whole), so a read compares with its record."""
    import json

    from viewsel.io.artifacts import _json_default

    def plain(v: Any) -> Any:
        if isinstance(v, BaseModel):
            return v.model_dump(mode="json")
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    return json.loads(json.dumps(plain(value), default=_json_default))


def selection_seed(cfg: "RunConfig") -> int:
    """The seed sample-poses and optimize draw from: `selection_seed`, else `seed` (read through ``cfg``, so a
    stage's ``ConfigReads`` records the one it used)."""
    return cfg.seed if cfg.selection_seed is None else cfg.selection_seed


def read_key(cfg: "RunConfig", key: str) -> Any:
    """The value of a recorded key (``ConfigReads``) under ``cfg``, as JSON data: ``section.name`` (a field, a
    nested model or a derived property such as ``camera.fov_h``), ``section`` whole, ``seed``, or ``bim``: the
    sha256 of the BIM file's bytes (None if it is missing), so a moved BIM is the same BIM and another file is
    not. A key this code does not know reads as a value no record holds."""
    if key == "bim":
        from viewsel.io.artifacts import sha256_file

        return sha256_file(cfg.bim_path) if cfg.bim_path.is_file() else None
    obj: Any = cfg
    for part in key.split("."):
        if not hasattr(obj, part):
            return {"unknown key": key}
        obj = getattr(obj, part)
    return _json_value(obj)


class ConfigReads:
    """A run config that records which keys are read through it (a stage's run gets one: ``stages.Stage.run``).

    Reading ``cfg.section.name`` records ``section.name``; a section's method (``model_dump``, ...) or a nested
    model records what it reaches whole (``robots.supervising``); ``cfg.bim`` and ``cfg.bim_path`` record the
    BIM's content (``read_key``). ``fingerprint()`` is every recorded key with its value, as a manifest holds it
    (``artifacts.write_manifest`` while ``artifacts.recording``); a stage is fresh while each of them still has
    that value. Everything else passes through to the config unchanged.
    """

    def __init__(self, cfg: "RunConfig", prefix: str = "", keys: Optional[set] = None):
        object.__setattr__(self, "_cfg", cfg)
        object.__setattr__(self, "_prefix", prefix)
        object.__setattr__(self, "_keys", set() if keys is None else keys)

    def __getattr__(self, name: str) -> Any:
        cfg, prefix, keys = self._cfg, self._prefix, self._keys
        value = getattr(cfg, name)
        if not prefix:
            if name in ("bim", "bim_path"):
                keys.add("bim")
            elif name in type(cfg).model_fields and isinstance(value, BaseModel):
                return ConfigReads(value, name, keys)  # a section: record its keys one by one
            elif name in type(cfg).model_fields and name not in _UNRECORDED:
                keys.add(name)
        elif name.startswith("_"):
            pass
        elif callable(value):
            keys.add(prefix)  # a section's method sees the whole section
        elif _changes_results(type(cfg), name):
            keys.add(f"{prefix}.{name}")
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a stage's config is read-only")

    def unwrap(self) -> "RunConfig":
        """The config itself."""
        return self._cfg

    def fingerprint(self) -> dict[str, Any]:
        """Every key read so far, with its value (``read_key``), sorted; a key whose section was read whole is
        left out (the section holds it)."""
        cfg, keys = self._cfg, self._keys
        kept = sorted(k for k in keys if not any(k.startswith(f"{w}.") for w in keys))
        return {k: read_key(cfg, k) for k in kept}
