"""The config's ``site`` section: how a model as an architect gives it becomes a task (targets, materials, racks, floor)."""

from __future__ import annotations

from typing import Literal, Optional, Union

from pydantic import Field, model_validator

from viewsel.config.section import Section


class Selector(Section):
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


class SiteTarget(Section):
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


class SiteMaterial(Section):
    """An element of the model that is a material (`site.materials` as a list)."""

    select: Selector
    """Which element: the selector must match exactly one."""
    type: Optional[str] = None
    """Its type; empty for the type of the target at the same place in `site.targets`."""
    pick_direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    """World direction the gripper moves along to touch it (default: down onto its top face)."""


class Rack(Section):
    """Where the materials of `site.materials.from_targets` stand: one copy of each target, upright as it is
    installed, side by side in installation order."""

    position: tuple[float, float, float]
    """World point under the first element's centre, on the rack's top (x, y, z), metres."""
    yaw_deg: float = 0.0
    """The rack's heading about world Z, degrees: the elements follow each other along it (their length along
    it) and face its left (+y) side, where the gripper comes from: face that side to the construction robot."""
    spacing: float = Field(0.2, ge=0)
    """Gap between neighbouring elements along the rack, metres."""


class FromTargets(Section):
    """`site.materials: {from_targets: ...}`."""

    from_targets: Rack


class SiteFloor(Section):
    """A floor the supervising robots stand on, given in the config (`site.floor`)."""

    height: float
    """Height of its top, metres."""
    polygon: list[tuple[float, float]] = Field(min_length=3)
    """Its outline [[x, y], ...], metres."""


class SiteFloorSelect(Section):
    """The floor slabs named in the config (`site.floor: {select: [...]}`), for a model that does not say which
    slabs are floors (a Rhino layer `Slabs`)."""

    select: list[Selector] = Field(min_length=1)
    """The elements whose top faces are the floor; all others are no floor."""


class SiteConfig(Section):
    """Turns a model as an architect gives it into a task, without editing the file (docs/bim.md: "Real models").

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
