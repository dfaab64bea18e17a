"""Reading and writing every artifact (docs/formats.md): schema versions, atomic writes, JSON, npz and PLY.

Writers add ``schema_version``; readers check it and the required keys and raise
a ViewselError that names the file and says what to do. All writes go to a
temporary file in the same folder and are renamed into place, so an interrupted
stage never leaves a half-written file (several files together: ``io.staged``).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any, Iterable, Optional

import numpy as np

from viewsel.io import bounded
from viewsel.io.errors import ViewselError
from viewsel.version import __version__


# One version per artifact kind; bump it (and note it in docs/formats.md) when a format changes.
SCHEMA_VERSIONS: dict[str, int] = {
    "scene": 1,
    "ogm": 1,
    "op": 1,
    "trajectory": 1,
    "poses": 1,
    "candidates": 1,
    "pareto": 1,
    "selection": 1,
    "visibility": 1,
    "assignment": 2,
    "control": 1,
    "simulation": 1,
    "summary": 1,
    "manifest": 1,
    "adapt_masks": 1,
    "adaptation": 1,
}


def _file_mode() -> int:
    """The mode an ordinary new file gets under the process's umask (0o644 under the usual 022)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path: Path | str, data: bytes) -> Path:
    """Write bytes to path through a temporary file and a rename; returns the path. The file gets the mode any
    new file would (``_file_mode``: readable by others as the umask allows), not the temporary file's 0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:  # name the file being written, not its temporary name
        raise type(e)(e.errno, e.strerror, str(path)) from None
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise type(e)(e.errno, e.strerror, str(path)) from None  # a full disk names the file, not "a file"
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, Path):
        return o.as_posix()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


def dumps_json(obj: Any) -> str:
    """Deterministic JSON text (sorted keys off, fixed indent) with numpy values converted."""
    return json.dumps(obj, indent=2, default=json_default, allow_nan=False) + "\n"


def write_json(path: Path | str, kind: str, obj: dict) -> Path:
    """Write a JSON artifact of the given kind, with ``schema_version`` first."""
    data = {"schema_version": SCHEMA_VERSIONS[kind], **{k: v for k, v in obj.items() if k != "schema_version"}}
    return atomic_write_bytes(path, dumps_json(data).encode("utf-8"))


def write_npz(path: Path | str, kind: str, **arrays) -> Path:
    """Write an ``.npz`` artifact (no pickles) with a ``schema_version`` scalar."""
    buf = io.BytesIO()
    clean = {}
    for k, v in arrays.items():
        a = np.asarray(v)
        if a.dtype == object:
            raise TypeError(f"{k}: object arrays cannot be written without pickles")
        clean[k] = a
    clean["schema_version"] = np.asarray(SCHEMA_VERSIONS[kind], dtype=np.int64)
    np.savez_compressed(buf, **clean)
    return atomic_write_bytes(path, buf.getvalue())


def _missing(path: Path, what: str, hint: Optional[str]) -> ViewselError:
    fix = hint or "run the stage that writes it first"
    return ViewselError(f"{path}: {what} not found; {fix}")


def _check_version(path: Path, kind: str, found) -> None:
    expected = SCHEMA_VERSIONS[kind]
    if found is None:
        raise ViewselError(f"{path}: no schema_version; it was not written by viewsel, re-run the stage that writes it")
    # (an npz's is a 0-d integer array, a JSON file's a plain int; bool is no version)
    value = found.item() if isinstance(found, np.ndarray) and found.shape == () and found.dtype.kind in "iu" \
        else found
    if not isinstance(value, int) or isinstance(value, bool):
        raise ViewselError(f"{path}: schema_version is {found!r:.40}, expected a whole number; it was not written by "
                           "viewsel (or is damaged): re-run the stage that writes it")
    if int(value) != expected:
        raise ViewselError(
            f"{path}: {kind} artifact has schema_version {int(value)}, this viewsel ({__version__}) reads {expected};"
            " re-run the stage that writes it"
        )


def read_json(path: Path | str, kind: str, required: Iterable[str] = (), hint: Optional[str] = None) -> dict:
    """Read a JSON artifact, checking its schema version and that the required keys are there."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise _missing(path, f"{kind} file", hint)
    raw = bounded.read_bytes(path, "json", f"{kind} file", "re-run the stage that writes it")
    try:
        data = json.loads(raw.decode("utf-8"))
    except json.JSONDecodeError as e:
        raise ViewselError(f"{path}: not valid JSON (line {e.lineno}): {e.msg}; re-run the stage that writes it") from e
    except UnicodeDecodeError as e:
        raise ViewselError(f"{path}: not a JSON text file (byte {e.start} is not UTF-8: damaged, or another kind of "
                           "file); re-run the stage that writes it") from e
    if not isinstance(data, dict):
        raise ViewselError(f"{path}: expected a JSON object; re-run the stage that writes it")
    _check_version(path, kind, data.get("schema_version"))
    missing = [k for k in required if k not in data]
    if missing:
        raise ViewselError(f"{path}: missing key(s) {', '.join(missing)}; re-run the stage that writes it")
    return data


def read_npz(path: Path | str, kind: str, required: Iterable[str] = (), hint: Optional[str] = None) -> dict[str, np.ndarray]:
    """Read an ``.npz`` artifact into a dict of arrays, checking version and required keys."""
    path = Path(path)
    if not path.exists():
        raise _missing(path, f"{kind} file", hint)
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic != b"PK\x03\x04":  # numpy would try it as a pickle and say so
            raise ViewselError(f"{path}: not an .npz archive (truncated, or another kind of file); re-run the "
                               "stage that writes it")
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError, zlib.error, EOFError, zipfile.BadZipFile) as e:
        raise ViewselError(f"{path}: cannot read ({e}); the file is damaged or truncated: re-run the stage that "
                           "writes it") from e
    _check_version(path, kind, data.pop("schema_version", None))
    missing = [k for k in required if k not in data]
    if missing:
        raise ViewselError(f"{path}: missing array(s) {', '.join(missing)}; re-run the stage that writes it")
    return data


def write_ply(path: Path | str, vertices: np.ndarray, faces: Optional[np.ndarray] = None,
              colors: Optional[np.ndarray] = None) -> Path:
    """Write a binary little-endian PLY: vertices (n, 3) float, optional faces (m, 3) int, colors (n, 3) uint8."""
    v = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}",
              "property float x", "property float y", "property float z"]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    f = None if faces is None else np.ascontiguousarray(faces, dtype="<i4").reshape(-1, 3)
    if f is not None:
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    out = io.BytesIO()
    out.write(("\n".join(header) + "\n").encode("ascii"))
    if colors is not None:
        c = np.ascontiguousarray(colors, dtype=np.uint8).reshape(-1, 3)
        rec = np.empty(len(v), dtype=[("p", "<f4", 3), ("c", "u1", 3)])
        rec["p"], rec["c"] = v, c
        out.write(rec.tobytes())
    else:
        out.write(v.tobytes())
    if f is not None:
        rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"], rec["i"] = 3, f
        out.write(rec.tobytes())
    return atomic_write_bytes(path, out.getvalue())


def read_ply(path: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh written by ``write_ply`` (or any PLY trimesh reads): (vertices (n, 3), faces (m, 3)).

    A binary little-endian PLY laid out as ``write_ply`` writes it (vertex element first, then triangles as
    ``list uchar int``) is read with numpy alone; any other goes through trimesh."""
    path = Path(path)
    fast = _read_plain_ply(path, faces=True)
    if fast is not None:
        return fast
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    except Exception as e:  # trimesh raises what its parser meets: ValueError, KeyError, IndexError, ...
        raise ViewselError(f"{path}: not a readable PLY mesh ({type(e).__name__}: {e}); the file is damaged or "
                           "truncated: re-run extract-bim") from e


_PLY_TYPES = {"char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1", "short": "<i2", "ushort": "<u2",
              "int16": "<i2", "uint16": "<u2", "int": "<i4", "uint": "<u4", "int32": "<i4", "uint32": "<u4",
              "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8"}


def read_ply_vertices(path: Path | str) -> np.ndarray:
    """The vertices (n, 3) float64 of a PLY, without importing trimesh where it is binary little-endian with the
    vertex element first (as ``write_ply`` writes it); any other PLY goes through ``read_ply``."""
    fast = _read_plain_ply(Path(path), faces=False)
    return fast[0] if fast is not None else read_ply(path)[0]


def _read_plain_ply(path: Path, faces: bool) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(vertices (n, 3) float64, faces (m, 3) int64) of a binary little-endian PLY whose first element is the
    vertices (scalar properties with x, y, z) and, where ``faces``, whose second and last is a face element of
    triangles as ``list uchar int|uint``; None for any other layout (the caller's trimesh reads those)."""
    if not path.exists():
        raise _missing(path, "mesh", "re-run extract-bim")
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    lines = data[:max(end, 0)].decode("ascii", "replace").splitlines()
    if end < 0 or "format binary_little_endian 1.0" not in lines:
        return None
    elements: list[list] = []  # [name, count, properties]
    for line in lines:
        words = line.split()
        if words[:1] == ["element"] and len(words) == 3:
            elements.append([words[1], int(words[2]), []])
        elif words[:1] == ["property"] and elements:
            elements[-1][2].append(words[1:])
    if not elements or elements[0][0] != "vertex":
        return None
    props = elements[0][2]
    if any(p[0] == "list" or p[0] not in _PLY_TYPES or len(p) != 2 for p in props):
        return None
    fields = [(p[1], _PLY_TYPES[p[0]]) for p in props]
    if not {"x", "y", "z"} <= {f for f, _ in fields}:
        return None
    n = elements[0][1]
    offset = end + len(b"end_header\n")
    vdtype = np.dtype(fields)
    if len(data) < offset + n * vdtype.itemsize:
        return None
    rec = np.frombuffer(data, dtype=vdtype, count=n, offset=offset)
    V = np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float64)
    if not faces or len(elements) == 1:
        return V, np.zeros((0, 3), dtype=np.int64)
    if len(elements) != 2 or elements[1][0] != "face" or len(elements[1][2]) != 1 or \
            elements[1][2][0][:3] not in (["list", "uchar", "int"], ["list", "uchar", "uint"]):
        return None
    m = elements[1][1]
    offset += n * vdtype.itemsize
    fdtype = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    if len(data) != offset + m * fdtype.itemsize:
        return None  # polygons other than triangles
    frec = np.frombuffer(data, dtype=fdtype, count=m, offset=offset)
    if m and not np.all(frec["n"] == 3):
        return None
    return V, frec["i"].astype(np.int64)


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
