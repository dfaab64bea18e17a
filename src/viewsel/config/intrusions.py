"""Intrusions as config data: a person, a box or a point cloud entering an op, and when (docs/formats.md, "Intrusions").

The shapes are checked here, where the run config's ``adapt.intrusions`` is
read, and by ``viewsel.adapt.intrusions`` for a file or a line on standard
input; ``viewsel.adapt.intrusions.Intrusion`` gives them their geometry.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, model_validator

from viewsel.io.formats import XY, Vec3

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Window = Annotated[list[float], Field(min_length=2, max_length=2)]


class ShapeSpec(BaseModel):
    """What every intrusion has: its name, the op it enters, when it is there and when it is reported."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    id: str = Field(min_length=1, description="A name for the intrusion, unique among those of an op.")
    op: Optional[str] = Field(None, min_length=1, description="The op folder it enters (e.g. 02_place_T1); "
                              "needed in the run config's adapt.intrusions, checked against OP_DIR elsewhere.")
    at: Optional[int] = Field(None, ge=0, description="The op's state at which it is reported, the re-selection's "
                              "first state; empty for the first state of its window.")
    states: Optional[Annotated[list[int], Field(min_length=2, max_length=2)]] = Field(
        None, description="[first, last]: the op's states it is there, inclusive.")
    times: Optional[Window] = Field(None, description="[t0, t1]: seconds on the op's trajectory clock it is there.")

    @model_validator(mode="after")
    def _one_window(self):
        if self.states is not None and self.times is not None:
            raise ValueError("give `states` or `times`, not both")
        w = self.states if self.states is not None else self.times
        if w is not None and not (0 <= w[0] <= w[1]):
            raise ValueError(f"the window {list(w)} must run forward from 0 or later")
        return self


class PersonSpec(ShapeSpec):
    kind: Literal["person"]
    path: list[XY] = Field(min_length=1, description="[[x, y], ...]: where the person's feet go, world metres.")
    radius: Positive = Field(0.25, description="The capsule's radius, metres (a worker's half shoulder width).")
    height: Positive = Field(1.8, description="The person's height, metres.")

    @model_validator(mode="after")
    def _tall_enough(self):
        if self.height < 2 * self.radius:
            raise ValueError(f"height {self.height} is less than twice the radius {self.radius}")
        return self


class BoxSpec(ShapeSpec):
    kind: Literal["box"]
    center: Vec3 = Field(description="[x, y, z]: the box's centre, world metres.")
    size: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        description="[sx, sy, sz]: full side lengths, metres.")
    yaw_deg: float = Field(0.0, description="Turn about +z, degrees.")


class PointsSpec(ShapeSpec):
    kind: Literal["points"]
    file: str = Field(min_length=1, description="A .ply or .npy of (n, 3) world points, relative to this file.")
    radius: Positive = Field(0.05, description="Each point blocks as a ball of this radius, metres.")


Spec = Annotated[Union[PersonSpec, BoxSpec, PointsSpec], Field(discriminator="kind")]
SPEC = TypeAdapter(Spec)
KINDS = ("person", "box", "points")
