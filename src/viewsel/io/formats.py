"""The JSON artifacts' formats as pydantic models (records/ and bim/scene.py build on ``Doc``): what a reader
checks before it uses a file, so a value of the wrong type, a NaN or a list of the wrong length is one line that
names the file and the place in it (``doc_error``), never an error deep inside a stage."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError


class Doc(BaseModel):
    """A JSON artifact's format: types exact (no "1" for 1, no true for 1), numbers finite, other keys kept."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)


Index = Annotated[int, Field(ge=0)]
"""A whole number >= 0 (an index into a list or array); the others: >= 1, [x, y], [x, y, yaw], a 4 x 4
matrix as nested lists, [x, y, z]."""
Count = Annotated[int, Field(ge=1)]
XY = Annotated[list[float], Field(min_length=2, max_length=2)]
XYYaw = Annotated[list[float], Field(min_length=3, max_length=3)]
Matrix4 = Annotated[list[Annotated[list[float], Field(min_length=4, max_length=4)]], Field(min_length=4,
                                                                                             max_length=4)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Share = Annotated[float, Field(ge=0, le=1)]
"""A fraction in [0, 1] (a coverage, a visibility)."""
NonNegative = Annotated[float, Field(ge=0)]
"""A length or cost, >= 0."""


def doc_error(e: ValidationError) -> str:
    """A pydantic error as one line: where in the file, what was wrong, what was found."""
    err = e.errors()[0]
    where = "".join(f"[{x}]" if isinstance(x, int) else f".{x}" for x in err["loc"]).lstrip(".") or "the file"
    found = repr(err.get("input"))
    found = found if len(found) <= 40 else found[:37] + "..."
    text = err["msg"][0].lower() + err["msg"][1:]
    return f"{where}: {text}" + ("" if err["type"] == "missing" else f" (found {found})")
