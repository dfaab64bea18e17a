"""Reading and writing every artifact (docs/formats.md): schema versions, manifests, atomic writes.

Writers add ``schema_version``; readers check it and the required keys and raise
a ViewselError that names the file and says what to do. All writes go to a
temporary file in the same folder and are renamed into place, so an interrupted
stage never leaves a half-written file. A stage that writes several files uses
``StagedOutputs``: nothing lands until every file is ready.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

import numpy as np

from viewsel.version import __version__
from viewsel.io.errors import ViewselError

# One version per artifact kind; bump it (and note it in the README) when a format changes.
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
}


# --------------------------------------------------------------------------- low-level atomic writes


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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _json_default(o):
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
    return json.dumps(obj, indent=2, default=_json_default, allow_nan=False) + "\n"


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


# --------------------------------------------------------------------------- readers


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
    if not path.exists():
        raise _missing(path, f"{kind} file", hint)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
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
    import zipfile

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


# --------------------------------------------------------------------------- meshes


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


# --------------------------------------------------------------------------- staged, all-or-nothing outputs


COMMIT_MARK = ".commit.json"
"""Written into a staging folder once every file is staged, before the first rename: the files to land and the
old ones to remove; from then on the folder is a replacement to finish, not one to discard (``finish_staged``)."""


class StagedOutputs:
    """Collect a stage's files in a hidden temporary folder and move them into place only on success.

    >>> with StagedOutputs(out_dir) as staged:
    ...     write_json(staged / "scene.json", "scene", {...})
    On an exception (or Ctrl-C) before the files land the temporary folder is removed and nothing in ``out_dir``
    changes. Once every file is staged the folder gets a commit mark (``COMMIT_MARK``, the list of its files) and
    the files are renamed into place one by one; a command killed between two renames leaves the marked folder,
    and the next command on the folder (``runlock.remove_leftovers``) finishes the renames (``finish_staged``), so
    the files are replaced all together or not at all. Paths are relative to ``out_dir``; sub-folders allowed.

    ``replaces`` (glob patterns relative to ``out_dir``) names what the stage's files replace as a whole: what
    matches and is not written again (a file, or a folder nothing is written into) is removed in the same step, so
    no file of an older run lingers among the new ones (the meshes of objects no longer in the model, the frames
    of a longer replay, the op folders of a longer plan).
    """

    def __init__(self, out_dir: Path | str, replaces: Iterable[str] = ()):
        self.out_dir = Path(out_dir)
        self.replaces = tuple(replaces)
        self._tmp: Optional[Path] = None

    def __enter__(self) -> "StagedOutputs":
        # inside the output folder, so a run's staging never lies outside the run (runlock.remove_leftovers
        # removes what a killed command left)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=".staging.", dir=self.out_dir))
        return self

    def __truediv__(self, rel: str) -> Path:
        assert self._tmp is not None, "use StagedOutputs as a context manager"
        p = self._tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    @property
    def files(self) -> list[Path]:
        """Files staged so far, relative to the output folder."""
        assert self._tmp is not None
        return _staged_files(self._tmp)

    def __exit__(self, exc_type, exc, tb) -> bool:
        assert self._tmp is not None
        if exc_type is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return False
        try:
            files = self.files
            stale = self._stale(files)
            mark = {"files": [f.as_posix() for f in files], "remove": [f.as_posix() for f in stale]}
            atomic_write_bytes(self._tmp / COMMIT_MARK, json.dumps(mark).encode())
        except BaseException:
            shutil.rmtree(self._tmp, ignore_errors=True)  # not marked: the old files stay, as if nothing ran
            raise
        # marked: an interruption from here on leaves the folder for the next command to finish
        try:
            _land(self._tmp, self.out_dir, files, stale)
        except OSError as e:  # (a rename inside one folder tree fails only if the folder turned read-only)
            raise ViewselError(f"{e.filename or self.out_dir}: {e.strerror}; some of the stage's new files are in "
                               f"place and the rest wait in {self._tmp}: the next viewsel command on "
                               f"{self.out_dir} puts them in place once it can write there") from e
        return False

    def _stale(self, files: list[Path]) -> list[Path]:
        """What ``replaces`` matches in ``out_dir`` that the staged files neither are nor lie in (deepest first)."""
        kept = {p for f in files for p in (f, *f.parents)}
        found = {p.relative_to(self.out_dir) for pattern in self.replaces for p in self.out_dir.glob(pattern)}
        return sorted((p for p in found if p not in kept and not p.parts[0].startswith(".staging.")),
                      key=lambda p: (-len(p.parts), p))


def _staged_files(tmp: Path) -> list[Path]:
    return sorted(p.relative_to(tmp) for p in tmp.rglob("*")
                  if p.is_file() and not p.name.endswith(".tmp") and p.relative_to(tmp) != Path(COMMIT_MARK))


def _land(tmp: Path, out_dir: Path, files: Iterable[Path], stale: Iterable[Path]) -> None:
    """Rename each staged file still in ``tmp`` to its place under ``out_dir``, remove the ``stale`` paths, then
    ``tmp``; every step may be done again (a landing an interruption cut short is finished this way)."""
    for rel in files:
        src = tmp / rel
        if src.exists():  # (a file an interrupted landing moved already is gone from the staging folder)
            dst = out_dir / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    for rel in stale:
        old = out_dir / rel
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink(missing_ok=True)
    shutil.rmtree(tmp, ignore_errors=True)


def finish_staged(tmp: Path) -> bool:
    """Finish or discard a staging folder an interrupted command left: with its commit mark, land the rest of its
    files in the folder it lies in and remove what they replace (True); without, remove it (False)."""
    try:
        mark = json.loads((tmp / COMMIT_MARK).read_text())
        files, stale = [Path(f) for f in mark["files"]], [Path(f) for f in mark["remove"]]
    except (OSError, ValueError, KeyError, TypeError):
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    _land(tmp, tmp.parent, files, stale)
    return True


# --------------------------------------------------------------------------- manifests, hashing, seeding


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def config_hash(section: dict) -> str:
    """Stable sha256 of a config section (as written in a manifest)."""
    return hashlib.sha256(json.dumps(section, sort_keys=True, default=_json_default).encode()).hexdigest()


def rng_for(seed: int, stage: str, *extra: str) -> np.random.Generator:
    """The numpy Generator of one stage (and optionally one op), from the run's seed and the stage name."""
    words = [int(seed) & 0xFFFFFFFF, zlib.crc32(stage.encode())] + [zlib.crc32(e.encode()) for e in extra]
    return np.random.default_rng(np.random.SeedSequence(words))


class StageTimer:
    """Measure a stage's own wall time (start-up excluded) and write its manifest."""

    def __init__(self, stage: str):
        self.stage = stage
        self.t0 = time.perf_counter()
        self.extra: dict[str, Any] = {}

    @property
    def wall_s(self) -> float:
        return time.perf_counter() - self.t0


_CODE: dict[str, str] = {}


def code_version() -> str:
    """sha256 of viewsel's own code and the data it ships with it (every .py, .urdf and .yaml file under
    src/viewsel/ but the examples, by path and content), computed once per process: a manifest written by other
    code is stale, whatever its package version says."""
    if "sha" not in _CODE:
        h = hashlib.sha256()
        base = Path(__file__).resolve().parent.parent
        for p in sorted(base.rglob("*")):
            rel = p.relative_to(base)
            if p.suffix in (".py", ".urdf", ".yaml") and "__pycache__" not in rel.parts \
                    and rel.parts[0] != "examples" and p.is_file():
                h.update(f"{rel.as_posix()}\0".encode())
                h.update(p.read_bytes())
        _CODE["sha"] = h.hexdigest()
    return _CODE["sha"]


_RECORDING: list = []
"""The config-reads recorders of the stages running now, innermost last (``recording``)."""


@contextlib.contextmanager
def recording(reads) -> Iterator[None]:
    """While a stage runs: ``write_manifest`` writes ``reads.fingerprint()`` (the config keys the stage read, with
    their values: ``config.ConfigReads``) as the manifest's ``reads``."""
    _RECORDING.append(reads)
    try:
        yield
    finally:
        _RECORDING.remove(reads)


def write_manifest(path: Path | str, stage: str, config_section: dict, inputs: Iterable[Path | str],
                   outputs: Iterable[Path | str], wall_s: float, root: Optional[Path] = None,
                   extra: Optional[dict] = None) -> Path:
    """Write ``<stage>.manifest.json``: stage, config section and its hash, the config keys the stage read (while
    ``recording``), seed, inputs and outputs with sha256, the package and code versions, wall_s.

    Paths inside the run folder (``run_folder_of(root)``) are written relative to ``root`` (default: the
    manifest's folder), so the run folder can move; paths outside it absolute.
    """
    path = Path(path)
    root = Path(root) if root is not None else path.parent
    run = run_folder_of(root)

    def entry(p):
        p = Path(p)
        try:
            rel = os.path.relpath(p, root)
        except ValueError:
            rel = str(p)
        if rel.startswith("..") and not _inside(p, run):  # the BIM, a URDF: where it is, so a moved run finds it
            rel = str(p.resolve())
        return {"path": Path(rel).as_posix(), "sha256": sha256_file(p) if p.exists() else None}

    data = {
        "stage": stage,
        "package_version": __version__,
        "code_sha256": code_version(),
        "seed": config_section.get("seed"),
        "config": config_section,
        "config_sha256": config_hash(config_section),
    }
    if _RECORDING:
        data["reads"] = _RECORDING[-1].fingerprint()
    data.update({
        "inputs": [entry(p) for p in inputs],
        "outputs": [entry(p) for p in outputs],
        "wall_s": round(float(wall_s), 6),
    })
    if extra:
        data.update(extra)
    return write_json(path, "manifest", data)


def run_folder_of(folder: Path) -> Path:
    """The run folder a manifest's folder belongs to: RUN_DIR for ``RUN_DIR/bim``, ``RUN_DIR/ops`` and an op folder
    ``RUN_DIR/ops/NN_kind_target``; the folder itself otherwise."""
    folder = Path(folder)
    if folder.name in ("bim", "ops"):
        return folder.parent
    if folder.parent.name == "ops":
        return folder.parent.parent
    return folder


def _inside(p: Path, folder: Path) -> bool:
    try:
        Path(os.path.abspath(p)).relative_to(os.path.abspath(folder))
        return True
    except ValueError:
        return False


def read_manifest(path: Path | str) -> Optional[dict]:
    """A manifest, or None if there is none or it cannot be read (so the stage counts as stale)."""
    try:
        return read_json(path, "manifest", required=("stage", "inputs", "outputs", "config_sha256"))
    except ViewselError:
        return None


def manifest_is_fresh(path: Path | str, config_section: dict, root: Optional[Path] = None, cfg=None) -> bool:
    """True when the manifest was written by this code (``code_version``), its config still holds (with ``cfg``
    and a manifest that lists the keys its stage read: each of them has the value it had; otherwise the
    config section's hash) and its inputs and outputs all still match the files on disk."""
    m = read_manifest(path)
    if m is None or m.get("code_sha256") != code_version():
        return False
    if cfg is not None and isinstance(m.get("reads"), dict):
        from viewsel.config.core import read_key

        if any(read_key(cfg, k) != v for k, v in m["reads"].items()):
            return False
    elif m.get("config_sha256") != config_hash(config_section):
        return False
    root = Path(root) if root is not None else Path(path).parent
    for e in list(m["inputs"]) + list(m["outputs"]):
        p = root / e["path"]
        if not p.exists() or e.get("sha256") is None or sha256_file(p) != e["sha256"]:
            return False
    return True


# --------------------------------------------------------------------------- run and op folders


def op_dirs(run_dir: Path | str) -> list[Path]:
    """The op folders of a run, in order (``ops/NN_kind_target``)."""
    ops = Path(run_dir) / "ops"
    if not ops.is_dir():
        return []
    return sorted(p for p in ops.iterdir() if p.is_dir() and p.name[:2].isdigit())


def run_dir_of_op(op_dir: Path | str) -> Path:
    """The run folder an op folder belongs to (``RUN_DIR/ops/NN_kind_target`` -> ``RUN_DIR``)."""
    op_dir = Path(op_dir)
    return op_dir.parent.parent


def require_op_dir(op_dir: Path | str) -> Path:
    """Check an op folder exists and has an op.json; raise a clear error otherwise."""
    op_dir = Path(op_dir)
    if not (op_dir / "op.json").exists():
        raise ViewselError(f"{op_dir}: not an op folder (no op.json); pass RUN_DIR/ops/NN_kind_target after `viewsel plan`")
    return op_dir


@contextlib.contextmanager
def stage_outputs(out_dir: Path | str) -> Iterator[StagedOutputs]:
    """Shorthand for ``with StagedOutputs(out_dir) as staged``."""
    with StagedOutputs(out_dir) as s:
        yield s
