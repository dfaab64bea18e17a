"""One config section per stage: extract-bim, plan, sample-poses, filter, optimize, visibility, allocate, adapt, simulate, summarize."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field, field_validator, model_validator

from viewsel.config.intrusions import Spec
from viewsel.config.section import Section


class ExtractBimConfig(Section):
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


class PlanConfig(Section):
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


class SamplePosesConfig(Section):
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


class FilterConfig(Section):
    """`filter` (paper §4.3): single-view coverage, target-object coverage, collision."""

    c_single: float = Field(0.5, ge=0, le=1)
    """Eq. 11: drop a pose whose own coverage C(v) of the motion envelope is below this (paper: 0.5)."""
    c_single_target: float = Field(0.4, ge=0, le=1)
    """Eq. 12: for a place, drop a pose whose coverage of the target object's envelope is below this (paper: 0.4)."""


DEFAULT_OBJECTIVES = ("coverage", "distance")
"""The objectives of the paper's front (§4.4.1), always the first two of `optimize.objectives`."""


class OptimizeConfig(Section):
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
    """The evolutionary method where `method` is nsga2: `nsga2` (the paper's, whatever the number of objectives), `nsga3` (pymoo's NSGA-III with Das-Dennis reference directions whenever the front has more than two objectives), `auto` (NSGA-III from four objectives on). docs/choices.md has the measurements behind the default."""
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


class VisibilityConfig(Section):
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


class AllocateConfig(Section):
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


class AdaptConfig(Section):
    """`adapt` (the paper's §7): workers and obstacles that enter an op, and the viewpoints re-selected for them."""

    intrusions: list[Spec] = Field(default_factory=list)
    """Intrusions known before the run (docs/formats.md, "Intrusions"), each naming its `op`: run-all's `adapt` stage answers each as it arrives and leaves, as `viewsel adapt --follow` would; with `plan_ahead` the op's selection knows them from the start. Empty: the stage does not run."""
    plan_ahead: bool = False
    """Take `intrusions` into account from the start: filter, optimize, visibility and allocate plan the op for a site that holds them while they are there, and the `adapt` stage writes the op's schedule, split where a robot must move (at most `max_moves`). Off: the plan knows nothing of them and `adapt` reacts to each when it is reported."""
    max_moves: int = Field(1, ge=0)
    """With `plan_ahead`: at most this many times per op the supervising robots move to another viewpoint set (0: one set for the whole op)."""
    min_gain: float = Field(0.02, ge=0, le=1)
    """A re-selection moves the robots only when its choice beats the viewpoints they hold by more than this, in AvgVis over the states that remain (a pick: in coverage C(V)); else they stay (a move costs time and the gain is in the noise)."""

    @property
    def enabled(self) -> bool:
        """run-all runs the `adapt` stage only when there are intrusions."""
        return bool(self.intrusions)

    @model_validator(mode="after")
    def _each_names_its_op(self):
        seen = set()
        for n, i in enumerate(self.intrusions):
            if i.op is None:
                raise ValueError(f"intrusion {n + 1} ({i.id!r}) names no `op`; give the op folder it enters, "
                                 "e.g. op: 02_place_T1")
            if (i.op, i.id) in seen:
                raise ValueError(f"two intrusions of op {i.op} are called {i.id!r}; give each its own `id`")
            seen.add((i.op, i.id))
        return self


class SimulateConfig(Section):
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


class SummarizeConfig(Section):
    """`summarize`: summary.json, summary.md (Table 3) and report/."""

    pictures: bool = True
    """Draw report/ (every op's plan view, Pareto front, funnel, visibility and distance pictures as PNG and
    SVG, and index.html: about 5 s per op). `viewsel sweep` turns it off for its points unless set."""
