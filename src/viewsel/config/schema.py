"""The run configuration: one pydantic model per stage section, plus the shared seed, camera and robots.

Every field carries a description; it shows in ``viewsel <stage> --help`` and in
the JSON schema that ``viewsel config-schema`` prints. Units are SI; keys that
end in ``_deg`` are in degrees and the models expose the radian value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

from pydantic import Field

from viewsel.config.robots import CameraConfig, RobotsConfig
from viewsel.config.section import Section
from viewsel.config.sections import (AdaptConfig, AllocateConfig, ExtractBimConfig, FilterConfig, OptimizeConfig, PlanConfig,
                                     SamplePosesConfig, SimulateConfig, SummarizeConfig, VisibilityConfig)
from viewsel.config.site import SiteConfig


class RunConfig(Section):
    """A whole viewsel run: the BIM, the seed, the shared camera and robots, one section per stage."""

    LATER_KEYS = {"site": SiteConfig(), "adapt": AdaptConfig()}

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
    adapt: AdaptConfig = Field(default_factory=AdaptConfig)
    """Stage `adapt`: intrusions during the ops, and the viewpoints re-selected for them."""
    simulate: SimulateConfig = Field(default_factory=SimulateConfig)
    """Stage `simulate`."""
    summarize: SummarizeConfig = Field(default_factory=SummarizeConfig)
    """The last step, `summarize`."""
    site: SiteConfig = Field(default_factory=SiteConfig)
    """Which elements of the model are as-built, targets and materials, and the floor, chosen here instead of in
    the model (docs/bim.md: "Real models"); read by extract-bim."""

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
