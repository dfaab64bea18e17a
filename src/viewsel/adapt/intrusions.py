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
from typing import Iterable, Optional, Union

import numpy as np
from pydantic import ValidationError

from viewsel.adapt import kernels
from viewsel.config.intrusions import KINDS, SPEC, BoxSpec, PersonSpec, PointsSpec
from viewsel.geometry import occluders
from viewsel.geometry.transforms import rot_z
from viewsel.io.bounded import load_yaml, read_text
from viewsel.io.errors import ViewselError
from viewsel.io.files import read_ply_vertices
from viewsel.io.formats import doc_error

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

    def foot(self, state, t: np.ndarray) -> np.ndarray:
        """A person's (x, y) at ``state`` (an int: (2,); an array of states: (n, 2)): along ``path`` by arc
        length, at constant speed over the window."""
        path = np.asarray(self.spec.path, dtype=np.float64)
        states = np.asarray(state, dtype=np.int64)
        flat = states.reshape(-1)
        if len(path) == 1:
            out = np.repeat(path, len(flat), axis=0)
        else:
            first, last = self.window(t)
            span = float(t[last]) - float(t[first]) if last > first else 0.0
            u = np.zeros(len(flat)) if span <= 0 else np.clip((t[flat] - t[first]) / max(span, 1e-12), 0.0, 1.0)
            along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
            s = u * along[-1]
            out = np.column_stack([np.interp(s, along, path[:, 0]), np.interp(s, along, path[:, 1])])
        return out[0] if states.ndim == 0 else out

    def _axis(self, state, t: np.ndarray, floor_z: float) -> tuple[np.ndarray, np.ndarray]:
        """A person's capsule axis (p, q) at ``state`` (int: (3,) each; array: (n, 3) each)."""
        s = self.spec
        xy = np.atleast_2d(self.foot(state, t))
        p = np.column_stack([xy, np.full(len(xy), floor_z + s.radius)])
        q = np.column_stack([xy, np.full(len(xy), floor_z + s.height - s.radius)])
        return (p[0], q[0]) if np.ndim(state) == 0 else (p, q)

    def blocks(self, a: np.ndarray, b: np.ndarray, state, t: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
        """(n,) bool: the segments a_i b_i (camera centres to target points, world) it blocks at ``state`` (one
        int, or (n,) a state per segment; none outside its window); a person stands on ``floor_z``, a box where
        its centre says."""
        a, b = np.broadcast_arrays(np.atleast_2d(np.asarray(a, dtype=np.float64)),
                                   np.atleast_2d(np.asarray(b, dtype=np.float64)))
        first, last = self.window(t)
        states = np.broadcast_to(np.asarray(state, dtype=np.int64), (len(a),))
        out = np.zeros(len(a), dtype=bool)
        inside = (states >= first) & (states <= last)
        if not inside.any():
            return out
        a, b, states = a[inside], b[inside], states[inside]
        s = self.spec
        if s.kind == "person":
            p, q = self._axis(states, t, floor_z)
            out[inside] = occluders.capsule_blocks(a, b, p, q, s.radius)
        elif s.kind == "box":
            out[inside] = occluders.box_blocks(a, b, np.asarray(s.center, dtype=np.float64),
                                               rot_z(math.radians(s.yaw_deg)), np.asarray(s.size, dtype=np.float64))
        else:
            out[inside] = occluders.cloud_blocks(a, b, self.points, s.radius)
        return out

    def shape_rows(self, states: np.ndarray, t: np.ndarray, floor_z: float = 0.0) -> tuple[int, np.ndarray, np.ndarray]:
        """The shape at each of ``states`` as ``adapt.kernels`` takes it: (kind code, (S, 15) rows, cloud (n, 3))."""
        states = np.asarray(states, dtype=np.int64).reshape(-1)
        rows = np.zeros((len(states), 15))
        s = self.spec
        cloud = np.zeros((1, 3))
        if s.kind == "person":
            p, q = self._axis(states, t, floor_z)
            rows[:, 0:3], rows[:, 3:6], rows[:, 6] = p, q, s.radius
            return kernels.CAPSULE, rows, cloud
        if s.kind == "box":
            rows[:, 0:3] = s.center
            rows[:, 3:12] = rot_z(math.radians(s.yaw_deg)).reshape(-1)
            rows[:, 12:15] = 0.5 * np.asarray(s.size, dtype=np.float64)
            return kernels.BOX, rows, cloud
        rows[:, 6] = s.radius
        rows[:, 7:10] = self.points.min(axis=0)
        rows[:, 10:13] = self.points.max(axis=0)
        return kernels.CLOUD, rows, np.ascontiguousarray(self.points, dtype=np.float64)

    def mesh_local(self) -> tuple[np.ndarray, np.ndarray]:
        """A triangle mesh of the shape in its own frame (vertices (n, 3) metres, faces (m, 3)), for the render:
        a person a capsule standing on its frame's origin, a box centred there, a cloud each point an octahedron
        of its radius (in world, its frame the world's)."""
        import trimesh

        s = self.spec
        if s.kind == "person":
            mesh = trimesh.creation.capsule(height=s.height - 2 * s.radius, radius=s.radius, count=[16, 16])
            return np.asarray(mesh.vertices) + [0.0, 0.0, s.height / 2.0], np.asarray(mesh.faces)
        if s.kind == "box":
            mesh = trimesh.creation.box(extents=s.size)
            return np.asarray(mesh.vertices), np.asarray(mesh.faces)
        r = s.radius
        ov = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, r], [0, 0, -r]], dtype=np.float64)
        of = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
        n = len(self.points)
        return (self.points[:, None, :] + ov[None]).reshape(-1, 3), (of[None] + 6 * np.arange(n)[:, None, None]).reshape(-1, 3)

    def pose(self, state: int, t: np.ndarray, floor_z: float = 0.0) -> Optional[np.ndarray]:
        """(4, 4) where ``mesh_local`` stands at ``state``, None outside its window."""
        first, last = self.window(t)
        if not first <= state <= last:
            return None
        s = self.spec
        T = np.eye(4)
        if s.kind == "person":
            T[:2, 3] = self.foot(int(state), t)
            T[2, 3] = floor_z
        elif s.kind == "box":
            T[:3, :3] = rot_z(math.radians(s.yaw_deg))
            T[:3, 3] = s.center
        return T

    def states_in(self, t: np.ndarray, states: np.ndarray) -> np.ndarray:
        """The given state indices (ascending) at which it is there."""
        first, last = self.window(t)
        states = np.asarray(states, dtype=np.int64)
        return states[(states >= first) & (states <= last)]

    def collides(self, base_xy: np.ndarray, radius: float, z0: float, z1: float, states: np.ndarray,
                 t: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
        """(M,) bool: a supervising robot's bounding cylinder (``radius`` about each of base_xy (M, 2), heights
        [z0, z1]) meets the shape at one of ``states`` while it is there (a person over the floor to its height)."""
        base_xy = np.asarray(base_xy, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(base_xy), dtype=bool)
        ks = self.states_in(t, states)
        if not len(ks) or not len(base_xy):
            return out
        s = self.spec
        if s.kind == "person":
            if z0 > floor_z + s.height or z1 < floor_z:
                return out
            feet = self.foot(ks, t)
            d = np.linalg.norm(base_xy[:, None, :] - feet[None], axis=2).min(axis=1)
            return d <= radius + s.radius
        if s.kind == "box":
            if z1 < s.center[2] - s.size[2] / 2.0 or z0 > s.center[2] + s.size[2] / 2.0:
                return out
            c, a = math.cos(math.radians(s.yaw_deg)), math.sin(math.radians(s.yaw_deg))
            rel = base_xy - np.asarray(s.center[:2])
            local = np.column_stack([c * rel[:, 0] + a * rel[:, 1], -a * rel[:, 0] + c * rel[:, 1]])
            gap = np.maximum(np.abs(local) - np.asarray(s.size[:2]) / 2.0, 0.0)
            return np.linalg.norm(gap, axis=1) <= radius
        pts = self.points[(self.points[:, 2] >= z0 - s.radius) & (self.points[:, 2] <= z1 + s.radius)]
        for i in range(0, len(pts), 4096):
            d = np.linalg.norm(base_xy[:, None, :] - pts[None, i:i + 4096, :2], axis=2).min(axis=1)
            out |= d <= radius + s.radius
        return out

    def footprint(self, states: np.ndarray, t: np.ndarray, z0: float, z1: float, floor_z: float = 0.0):
        """The ground it takes between heights z0 and z1 at the given states while it is there (a shapely
        geometry, None where it takes none): a walking person's swept disk, a box's rectangle, the points' disks."""
        import shapely

        ks = self.states_in(t, states)
        s = self.spec
        if not len(ks):
            return None
        if s.kind == "person":
            if z0 > floor_z + s.height or z1 < floor_z:
                return None
            feet = self.foot(ks, t)
            line = shapely.Point(feet[0]) if len(feet) == 1 else shapely.LineString(feet)
            return line.buffer(s.radius)
        if s.kind == "box":
            if z1 < s.center[2] - s.size[2] / 2.0 or z0 > s.center[2] + s.size[2] / 2.0:
                return None
            hx, hy = s.size[0] / 2.0, s.size[1] / 2.0
            R = rot_z(math.radians(s.yaw_deg))[:2, :2]
            corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ R.T + np.asarray(s.center[:2])
            return shapely.Polygon(corners)
        pts = self.points[(self.points[:, 2] >= z0 - s.radius) & (self.points[:, 2] <= z1 + s.radius)]
        return shapely.MultiPoint(pts[:, :2]).buffer(s.radius) if len(pts) else None


def parse_intrusion(obj, where: str, base_dir: Path | str = ".") -> Intrusion:
    """One intrusion from its JSON/YAML object; ``where`` names it in an error ("FILE, entry 2", "stdin line 3").
    A ``points`` file is read here, relative to ``base_dir``."""
    if not isinstance(obj, dict):
        raise ViewselError(f"{where}: an intrusion is a mapping with `kind` ({', '.join(KINDS)}), not "
                           f"{type(obj).__name__}")
    if obj.get("kind") not in KINDS:
        raise ViewselError(f"{where}: `kind` is {obj.get('kind')!r}; give one of {', '.join(KINDS)}")
    try:
        spec = SPEC.validate_python(obj)
    except ValidationError as e:
        line = doc_error(e)
        # pydantic names the discriminator's branch first ("person.radius"); the entry is already named
        line = line.split(".", 1)[1] if line.split(".", 1)[0] in KINDS and "." in line.split(":")[0] else line
        raise ViewselError(f"{where}: {line}; see docs/formats.md, \"Intrusions\"") from None
    return intrusion_of(spec, where, base_dir)


def intrusion_of(spec, where: str, base_dir: Path | str = ".") -> Intrusion:
    """An intrusion from its checked spec (``config.intrusions``), a ``points`` file read relative to ``base_dir``."""
    points = _load_points(Path(base_dir) / spec.file, where) if spec.kind == "points" else None
    return Intrusion(spec, points)


def planned_intrusions(cfg, op_name: str) -> list[Intrusion]:
    """The intrusions the plan of an op knows from the start: ``adapt.intrusions`` of the op with
    ``adapt.plan_ahead``, else none."""
    return config_intrusions(cfg, op_name) if cfg.adapt.plan_ahead else []


def config_intrusions(cfg, op_name: str) -> list[Intrusion]:
    """The run config's ``adapt.intrusions`` of one op (their point files relative to the config file)."""
    where = f"{cfg.source or 'the run config'}: adapt.intrusions"
    return [intrusion_of(spec, f"{where}, {spec.id!r}", cfg.base_dir) for spec in cfg.adapt.intrusions
            if spec.op == op_name]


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


def load_events(path: Path | str) -> list[Union[Intrusion, "Leave"]]:
    """The events of a file in its order: ``.yaml``/``.yml`` (a list of intrusions, or ``intrusions:`` holding
    one; each arrives) or JSON lines (anything else: one intrusion or ``{"leave": ID}`` per line, blank lines and
    ``#`` comments skipped). Two intrusions with one ``id`` are an error unless the first has left."""
    path = Path(path)
    text = read_text(path, "intrusions", "intrusions file", "give the intrusions file (YAML, or JSON lines)")
    if path.suffix in (".yaml", ".yml"):
        data = load_yaml(text, str(path))
        if isinstance(data, dict) and "intrusions" in data:
            data = data["intrusions"]
        if data is None:
            data = []
        if not isinstance(data, list):
            raise ViewselError(f"{path}: expected a list of intrusions (or `intrusions:` holding one)")
        events = [parse_intrusion(o, f"{path}, entry {n + 1}", path.parent) for n, o in enumerate(data)]
        check_unique(events, str(path))
        return events
    return events_of_lines(text.splitlines(), str(path), path.parent)


def events_of_lines(lines: Iterable[str], where: str, base_dir: Path | str = ".") -> list:
    """The events of JSON lines (``parse_line`` each), the n-th named "WHERE:n" in an error."""
    events, here = [], set()
    for n, line in enumerate(lines, start=1):
        event = parse_line(line, f"{where}:{n}", base_dir)
        if isinstance(event, Intrusion):
            if event.id in here:
                raise ViewselError(f"{where}:{n}: an intrusion called {event.id!r} is already there; give each "
                                   "its own `id`, or end the first with {\"leave\": ID}")
            here.add(event.id)
        elif isinstance(event, Leave):
            here.discard(event.id)
        if event is not None:
            events.append(event)
    return events


def load_intrusions(path: Path | str) -> list[Intrusion]:
    """The intrusions of a file (``load_events``) still there after its last line."""
    out: list[Intrusion] = []
    for e in load_events(path):
        if isinstance(e, Intrusion):
            out.append(e)
        else:
            out = [i for i in out if i.id != e.id]
    return out


@dataclass(frozen=True)
class Leave:
    """A line that ends an intrusion early: ``{"leave": ID}``, with ``at``, the state it is reported at."""

    id: str
    at: Optional[int] = None


def parse_line(line: str, where: str, base_dir: Path | str = ".") -> Union[Intrusion, Leave, None]:
    """One JSON line: an intrusion, one that leaves (``{"leave": ID, "at": STATE}``, ``at`` optional), or None
    for a blank line or a ``#`` comment."""
    line = line.strip()
    if not line or line.startswith("#"):
        return None
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as e:
        raise ViewselError(f"{where}: not a JSON object ({e.msg} at column {e.colno}); give one intrusion per "
                           "line") from None
    if isinstance(obj, dict) and "leave" in obj:
        if set(obj) - {"leave", "at"}:
            raise ViewselError(f"{where}: a leave line holds `leave` and `at` only, not "
                               f"{', '.join(sorted(set(obj) - {'leave', 'at'}))}")
        if not isinstance(obj["leave"], str) or not obj["leave"]:
            raise ViewselError(f"{where}: `leave` names the `id` of an intrusion, a string")
        at = obj.get("at")
        if at is not None and (isinstance(at, bool) or not isinstance(at, int) or at < 0):
            raise ViewselError(f"{where}: `at` is the op's state the intrusion leaves at, an integer >= 0, not {at!r}")
        return Leave(obj["leave"], at)
    return parse_intrusion(obj, where, base_dir)
