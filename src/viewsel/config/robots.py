"""The config's camera and robots: the sensor, the construction robot and its base, the supervising fleet."""

from __future__ import annotations

import math
from typing import Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from viewsel.config.section import Section


class CameraConfig(Section):
    """The supervising robots' camera (Intel RealSense D435, Table 2)."""

    sensor: Literal["depth", "color"] = "color"
    """Which D435 sensor defines the view: `color` (69.4 x 42.5 deg, the default: it matches the paper's tables better, docs/results.md "The camera model") or `depth` (87 x 58 deg)."""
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


class BaseStation(Section):
    """Where the tracked base stands for some targets (``robots.construction.stations``)."""

    targets: list[str] = Field(min_length=1)
    """The targets' names (glob patterns allowed, e.g. `B3_*`) the base installs from here."""
    position: tuple[float, float, float]
    """World position (x, y, z) of the base's footprint centre, metres."""
    yaw_deg: float = 0.0
    """Heading of the base about world Z, degrees."""


class ConstructionRobotConfig(Section):
    """The construction robot: a KUKA KR60-3 on a tracked base (docs/robots.md)."""

    LATER_KEYS = {"auto_base_spacing": 0.25, "auto_base_tries": 6}

    urdf: str = "kr60_3_tracked"
    """A built-in robot name (`kr60_3_tracked`) or a path to your own URDF, relative to the config file."""
    base_position: Union[Literal["auto"], tuple[float, float, float]] = (0.0, 0.0, 0.0)
    """World position (x, y, z) of the tracked base's footprint centre, metres; the base stands still during an
    op. `auto`: plan searches the floor for a base pose (position and heading) per target from which its grasp and
    its install have IK solutions, clear of the site, keeping the previous target's base where it still works
    (docs/bim.md: "Real models: the site section"); each op's base is in its op.json."""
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


class SupervisorStart(Section):
    """One supervising robot and where it stands before the first op."""

    LATER_KEYS = {"model": None}

    id: str
    """The robot's name, used in `assignment.json` and the summary."""
    model: Optional[str] = None
    """Its robot model: a built-in name (`turtlebot3_omx_d435`, the drone `quadrotor_d435`) or a path to a URDF
    (relative to the config file); empty: `robots.supervising.urdf`. A fleet may mix models (docs/robot-setup.md: "Mixed
    fleets and drones"); each model's settings are in `robots.supervising.models`."""
    start: tuple[float, float] = (0.0, 0.0)
    """Start position (x, y) of its base on the floor, metres (a drone starts landed there and counts its climb to
    its lowest altitude in its first path)."""
    yaw_deg: float = 0.0
    """Start heading in degrees."""


AERIAL_MODELS = frozenset({"quadrotor_d435"})
"""Built-in supervising models that fly (their `kind` defaults to `aerial`)."""


class SupervisingModelConfig(Section):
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


class SupervisingRobotConfig(Section):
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


class RobotsConfig(Section):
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
