"""Intrusions: shapes outside the BIM that enter the site during an op, and when they are there (the paper's §7).

Three kinds, each with an ``id`` and an active window (docs/formats.md, "Intrusions"):

- ``person``: a standing or walking worker, a vertical capsule of ``radius``
  and ``height`` whose foot follows ``path`` ([[x, y], ...], world metres) at
  constant speed over the window (one point: standing there);
- ``box``: an oriented box (``center`` [x, y, z], ``size`` [sx, sy, sz] full
  side lengths, ``yaw_deg`` about +z): a pallet set down, a scissor lift;
- ``points``: a point cloud a sensor saw (``file``, a ``.ply`` or ``.npy`` of
  (n, 3) world points, relative to the file that names it), each point a ball of
  ``radius``.

The window is ``states: [first, last]`` (the op's state indices, inclusive) or
``times: [t0, t1]`` (seconds on the op's trajectory clock, ``trajectory.npz``'s
``t``), or neither: the whole op. They come from a YAML file (a list, or a
mapping with the list under ``intrusions``), from JSON lines (one object per
line; ``{"leave": ID}`` ends one early), or from the run config's
``adapt.intrusions``. Every bad entry is one line naming the file, the entry
and the key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Iterable, Literal, Optional, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from viewsel.geometry import occluders
from viewsel.geometry.transforms import rot_z
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_ply_vertices
from viewsel.io.formats import XY, Vec3, doc_error

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Window = Annotated[list[float], Field(min_length=2, max_length=2)]


class _Shape(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    id: str = Field(min_length=1, description="A name for the intrusion, unique among those of an op.")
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


class PersonSpec(_Shape):
    kind: Literal["person"]
    path: list[XY] = Field(min_length=1, description="[[x, y], ...]: where the person's feet go, world metres.")
    radius: Positive = Field(0.25, description="The capsule's radius, metres (a worker's half shoulder width).")
    height: Positive = Field(1.8, description="The person's height, metres.")

    @model_validator(mode="after")
    def _tall_enough(self):
        if self.height < 2 * self.radius:
            raise ValueError(f"height {self.height} is less than twice the radius {self.radius}")
        return self


class BoxSpec(_Shape):
    kind: Literal["box"]
    center: Vec3 = Field(description="[x, y, z]: the box's centre, world metres.")
    size: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        description="[sx, sy, sz]: full side lengths, metres.")
    yaw_deg: float = Field(0.0, description="Turn about +z, degrees.")


class PointsSpec(_Shape):
    kind: Literal["points"]
    file: str = Field(min_length=1, description="A .ply or .npy of (n, 3) world points, relative to this file.")
    radius: Positive = Field(0.05, description="Each point blocks as a ball of this radius, metres.")


Spec = Annotated[Union[PersonSpec, BoxSpec, PointsSpec], Field(discriminator="kind")]
_SPEC = TypeAdapter(Spec)
KINDS = ("person", "box", "points")


@dataclass(frozen=True)
class Intrusion:
    """One intrusion, checked, its points loaded: ``blocks`` answers Eq. 6's question for it at a state."""

    spec: Union[PersonSpec, BoxSpec, PointsSpec]
    points: Optional[np.ndarray] = None
    """(n, 3) world points of a ``points`` intrusion, else None."""

    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def kind(self) -> str:
        return self.spec.kind

    def window(self, t: np.ndarray) -> tuple[int, int]:
        """(first, last) state indices it is there, inclusive, clipped to the op's K states (``t``: (K,) the
        trajectory's times); (1, 0), an empty window, when it falls outside the op."""
        K = len(t)
        if self.spec.states is not None:
            first, last = int(self.spec.states[0]), int(self.spec.states[1])
        elif self.spec.times is not None:
            t0, t1 = self.spec.times
            inside = np.flatnonzero((t >= t0 - 1e-9) & (t <= t1 + 1e-9))
            if not len(inside):
                return 1, 0
            first, last = int(inside[0]), int(inside[-1])
        else:
            first, last = 0, K - 1
        first, last = max(first, 0), min(last, K - 1)
        return (first, last) if first <= last else (1, 0)

    def active(self, t: np.ndarray) -> np.ndarray:
        """(K,) bool: the states it is there."""
        first, last = self.window(t)
        out = np.zeros(len(t), dtype=bool)
        out[first:last + 1] = True
        return out

    def foot(self, state: int, t: np.ndarray) -> np.ndarray:
        """A person's (x, y) at ``state``: along ``path`` by arc length, at constant speed over the window."""
        path = np.asarray(self.spec.path, dtype=np.float64)
        if len(path) == 1:
            return path[0]
        first, last = self.window(t)
        u = 0.0 if last <= first else (float(t[state]) - float(t[first])) / max(float(t[last]) - float(t[first]),
                                                                                  1e-12)
        u = min(max(u, 0.0), 1.0)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        along = np.concatenate([[0.0], np.cumsum(seg)])
        s = u * along[-1]
        i = int(min(np.searchsorted(along, s, side="right") - 1, len(seg) - 1))
        frac = 0.0 if seg[i] <= 0 else (s - along[i]) / seg[i]
        return path[i] + frac * (path[i + 1] - path[i])

    def blocks(self, a: np.ndarray, b: np.ndarray, state: int, t: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
        """(n,) bool: the segments a_i b_i (camera centres to target points, world) it blocks at ``state``
        (none outside its window); a person and a box stand on ``floor_z`` unless the box's centre says where."""
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        n = len(np.broadcast_arrays(a, np.atleast_2d(np.asarray(b, dtype=np.float64)))[0])
        first, last = self.window(t)
        if not first <= state <= last:
            return np.zeros(n, dtype=bool)
        s = self.spec
        if s.kind == "person":
            x, y = self.foot(state, t)
            p = np.array([x, y, floor_z + s.radius])
            q = np.array([x, y, floor_z + s.height - s.radius])
            return occluders.capsule_blocks(a, b, p, q, s.radius)
        if s.kind == "box":
            return occluders.box_blocks(a, b, np.asarray(s.center, dtype=np.float64), rot_z(math.radians(s.yaw_deg)),
                                        np.asarray(s.size, dtype=np.float64))
        return occluders.cloud_blocks(a, b, self.points, s.radius)


def parse_intrusion(obj, where: str, base_dir: Path | str = ".") -> Intrusion:
    """One intrusion from its JSON/YAML object; ``where`` names it in an error ("FILE, entry 2", "stdin line 3").
    A ``points`` file is read here, relative to ``base_dir``."""
    if not isinstance(obj, dict):
        raise ViewselError(f"{where}: an intrusion is a mapping with `kind` ({', '.join(KINDS)}), not "
                           f"{type(obj).__name__}")
    if obj.get("kind") not in KINDS:
        raise ViewselError(f"{where}: `kind` is {obj.get('kind')!r}; give one of {', '.join(KINDS)}")
    try:
        spec = _SPEC.validate_python(obj)
    except ValidationError as e:
        line = doc_error(e)
        # pydantic names the discriminator's branch first ("person.radius"); the entry is already named
        line = line.split(".", 1)[1] if line.split(".", 1)[0] in KINDS and "." in line.split(":")[0] else line
        raise ViewselError(f"{where}: {line}; see docs/formats.md, \"Intrusions\"") from None
    points = _load_points(Path(base_dir) / spec.file, where) if spec.kind == "points" else None
    return Intrusion(spec, points)


def _load_points(path: Path, where: str) -> np.ndarray:
    if not path.is_file():
        raise ViewselError(f"{where}: points file {path} not found; give `file` relative to the file that names it")
    try:
        pts = np.load(path) if path.suffix == ".npy" else read_ply_vertices(path)
    except (OSError, ValueError) as e:
        raise ViewselError(f"{where}: {path} cannot be read as points ({e}); give a .npy of (n, 3) floats or a "
                           ".ply") from None
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ViewselError(f"{where}: {path} holds {pts.shape} values; give (n, 3) finite world points, metres")
    return pts


def check_unique(found: Iterable[Intrusion], where: str) -> list[Intrusion]:
    """The intrusions, with an error if two share an ``id``."""
    out, seen = [], set()
    for i in found:
        if i.id in seen:
            raise ViewselError(f"{where}: two intrusions are called {i.id!r}; give each its own `id`")
        seen.add(i.id)
        out.append(i)
    return out


def load_intrusions(path: Path | str) -> list[Intrusion]:
    """The intrusions of a file: ``.yaml``/``.yml`` (a list, or ``intrusions:`` holding one) or JSON lines
    (anything else: one object per line, blank lines and ``#`` comments skipped)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ViewselError(f"{path}: {e.strerror or e}; give the intrusions file (YAML, or JSON lines)") from None
    if path.suffix in (".yaml", ".yml"):
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            at = f" at line {mark.line + 1}" if mark is not None else ""
            raise ViewselError(f"{path}: not valid YAML{at}; fix the syntax") from None
        if isinstance(data, dict) and "intrusions" in data:
            data = data["intrusions"]
        if data is None:
            data = []
        if not isinstance(data, list):
            raise ViewselError(f"{path}: expected a list of intrusions (or `intrusions:` holding one)")
        found = [parse_intrusion(o, f"{path}, entry {n + 1}", path.parent) for n, o in enumerate(data)]
    else:
        found = []
        for n, line in enumerate(text.splitlines(), start=1):
            event = parse_line(line, f"{path}:{n}", path.parent)
            if isinstance(event, Intrusion):
                found.append(event)
            elif isinstance(event, str):
                found = [i for i in found if i.id != event]
    return check_unique(found, str(path))


def parse_line(line: str, where: str, base_dir: Path | str = ".") -> Union[Intrusion, str, None]:
    """One JSON line: an intrusion, the ``id`` of one that leaves (``{"leave": ID}``), or None for a blank
    line or a ``#`` comment."""
    line = line.strip()
    if not line or line.startswith("#"):
        return None
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as e:
        raise ViewselError(f"{where}: not a JSON object ({e.msg} at column {e.colno}); give one intrusion per "
                           "line") from None
    if isinstance(obj, dict) and set(obj) == {"leave"}:
        if not isinstance(obj["leave"], str) or not obj["leave"]:
            raise ViewselError(f"{where}: `leave` names the `id` of an intrusion, a string")
        return obj["leave"]
    return parse_intrusion(obj, where, base_dir)
