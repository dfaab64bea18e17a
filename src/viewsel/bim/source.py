"""What a BIM reader hands on: objects with world meshes in metres and their raw attributes.

Every reader (Rhino, IFC, YAML) turns its file into a ``BimSource``: a list of
``SourceObject`` with the layer already mapped to one of ``as_built``,
``material``, ``target``, the attributes under their canonical keys (values
still as the file gave them: text or numbers, lengths in the file's unit), and
the triangle mesh in world coordinates converted to metres. ``bim.build``
then computes poses, checks everything and makes the scene.

Attribute keys are matched ignoring case, spaces, ``_`` and ``-``, so
``PickDirection``, ``pick_direction`` and ``Picking direction`` are one key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from viewsel.io.errors import ViewselError

LAYERS = ("as_built", "material", "target")
"""The three layers of Table 1, as written in scene.json."""

_LAYER_ALIASES = {"asbuilt": "as_built", "material": "material", "materials": "material",
                  "target": "target", "targets": "target"}

ATTRIBUTE_KEYS = {
    "type": "type",
    "role": "role",
    "layer": "layer",
    "position": "position",
    "rotation": "rotation",
    "rotationrpydeg": "rotation_rpy_deg",
    "rpydeg": "rotation_rpy_deg",
    "pickdirection": "pick_direction",
    "pickingdirection": "pick_direction",
    "offset": "offset",
    "normal": "normal",
    "order": "order",
}
"""Spellings (lower case, without spaces, ``_`` or ``-``) -> the canonical attribute key."""

LENGTH_UNITS = {
    "m": 1.0, "metre": 1.0, "meter": 1.0, "metres": 1.0, "meters": 1.0,
    "mm": 1e-3, "millimetre": 1e-3, "millimeter": 1e-3, "millimetres": 1e-3, "millimeters": 1e-3,
    "cm": 1e-2, "centimetre": 1e-2, "centimeter": 1e-2, "centimetres": 1e-2, "centimeters": 1e-2,
    "dm": 0.1, "decimetre": 0.1, "decimeter": 0.1, "decimetres": 0.1, "decimeters": 0.1,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
}
"""Length unit names -> metres per unit."""


def squash(text: str) -> str:
    """Lower case without spaces, underscores and hyphens: the form names are compared in."""
    return re.sub(r"[\s_\-]+", "", str(text)).lower()


def canonical_layer(name: str) -> Optional[str]:
    """``as_built``, ``material`` or ``target`` for a layer name (any case, ``As-built``, ``Targets``, ...), else None."""
    return _LAYER_ALIASES.get(squash(name))


def canonical_key(key: str) -> Optional[str]:
    """The canonical attribute key for a spelling, or None for a key viewsel does not read."""
    return ATTRIBUTE_KEYS.get(squash(key))


def canonical_attributes(raw: dict[str, Any]) -> dict[str, Any]:
    """Attributes under their canonical keys; keys viewsel does not read are dropped."""
    out: dict[str, Any] = {}
    for k, v in raw.items():
        ck = canonical_key(k)
        if ck is not None:
            out[ck] = v
    return out


@dataclass
class SourceObject:
    """One object found in a BIM file, before poses are computed."""

    name: str
    """Its name in the file ('' where the file gives none)."""
    layer: Optional[str]
    """``as_built``, ``material`` or ``target``; None (readers only) for an object the model puts on no viewsel
    layer, which only the config's ``site`` section can bring in."""
    attributes: dict[str, Any]
    """Canonical key -> raw value (text or numbers; lengths in the file's unit)."""
    vertices: np.ndarray
    """(n, 3) float, world coordinates in metres."""
    faces: np.ndarray
    """(m, 3) int triangles."""
    where: str
    """How to find it in the file, for messages (e.g. "object 'M1' on layer 'Materials::Rack A'")."""
    native_rotation: Optional[np.ndarray] = None
    """(3, 3) rotation the format itself gives the object (IFC placement, YAML pose), used where no rotation attribute is set."""
    ident: dict[str, Any] = field(default_factory=dict)
    """What the config's ``site`` selectors match (``bim.select``): ``name``, ``global_id``, ``classes`` (its IFC
    class and superclasses), ``storey``, ``layer`` (Rhino layer path), ``object_id``, ``tags`` (key -> text)."""
    site_role: Optional[tuple[str, int]] = None
    """``("target", k)`` / ``("material", k)`` when ``site.targets[k]`` / ``site.materials[k]`` names it."""


@dataclass
class BimSource:
    """Everything a reader found in one BIM file."""

    path: Path
    format: str
    """``rhino``, ``ifc`` or ``yaml``."""
    units: str
    """The length unit the file declares, as named there."""
    scale: float
    """Metres per file unit; attribute lengths are multiplied by it."""
    objects: list[SourceObject]
    notes: list[str] = field(default_factory=list)
    """Things skipped or assumed, for the stage's summary line."""


# --------------------------------------------------------------------------- value parsing

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def parse_numbers(value: Any, n: int, what: str) -> np.ndarray:
    """A value holding n numbers: a list/tuple of numbers or a text like ``"0, -1, 0"`` or ``"[0 -1 0]"``.

    returns : (n,) float; raises ViewselError naming ``what`` if the count or a number is wrong.
    """
    if isinstance(value, (list, tuple, np.ndarray)):
        try:
            arr = np.asarray([float(x) for x in value], dtype=np.float64)
        except (TypeError, ValueError):
            raise ViewselError(f"{what}: expected {n} numbers, got {value!r}") from None
    elif isinstance(value, str):
        stripped = value.strip().strip("[]()")
        tokens = [t for t in re.split(r"[\s,;]+", stripped) if t]
        if not all(_NUMBER.fullmatch(t) for t in tokens):
            raise ViewselError(f"{what}: expected {n} numbers like '0, -1, 0', got {value!r}")
        arr = np.asarray([float(t) for t in tokens], dtype=np.float64)
    else:
        raise ViewselError(f"{what}: expected {n} numbers, got {value!r}")
    if arr.shape != (n,):
        raise ViewselError(f"{what}: expected {n} numbers, got {len(arr)} in {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ViewselError(f"{what}: numbers must be finite, got {value!r}")
    return arr


def parse_float(value: Any, what: str) -> float:
    """One finite number from a number or a text."""
    if isinstance(value, bool):
        raise ViewselError(f"{what}: expected a number, got {value!r}")
    if isinstance(value, (int, float, np.floating, np.integer)):
        x = float(value)
    elif isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        x = float(value.strip())
    else:
        raise ViewselError(f"{what}: expected a number, got {value!r}")
    if not math.isfinite(x):
        raise ViewselError(f"{what}: the number must be finite, got {value!r}")
    return x


def parse_int(value: Any, what: str) -> int:
    """A whole number from an int, an integral float or a text like ``"2"``."""
    x = parse_float(value, what)
    if x != int(x):
        raise ViewselError(f"{what}: expected a whole number, got {value!r}")
    return int(x)


def unit_scale(name: str, what: str) -> float:
    """Metres per unit for a unit name (m, mm, cm, in, ft, ...)."""
    s = LENGTH_UNITS.get(str(name).strip().lower())
    if s is None:
        raise ViewselError(f"{what}: unknown length unit {name!r}; use one of m, mm, cm, dm, in, ft")
    return s
