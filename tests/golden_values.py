"""The numbers of a run folder, and their comparison number by number (tests/test_golden.py's value check).

Every array of every ``.npz``, every leaf of every JSON artifact but the
manifests (which hold the other files' hashes and times), and the vertices and
faces of every ``.ply`` become named arrays. Two runs agree when they hold the
same names, the same integers, booleans and strings, and floats within the
tolerance of their kind (``tolerance``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TRAJECTORY_ATOL = 1e-6
"""trajectory.npz (joint values in rad, box centres and poses in m): within 1e-6 m (rad)."""
RTOL = 1e-9
"""Every other float: within 1e-9 of the array's own scale (its largest finite magnitude), so near-zero entries
of a rotation matrix are held to the same absolute bound as their neighbours; a JSON document's numbers each
within 1e-9 of their own magnitude (at least 1e-9 absolute). NaN and infinities must be where they were."""


def tolerance(name: str) -> tuple[str, float]:
    """("atol", 1e-6) for a trajectory's arrays, ("rtol", 1e-9) for a JSON document's numbers (each to its own
    magnitude), ("scale", 1e-9) for every other float array (to the array's largest finite magnitude)."""
    if Path(name.split(":", 1)[0]).name == "trajectory.npz":
        return "atol", TRAJECTORY_ATOL
    return ("rtol", RTOL) if name.endswith(":#floats") else ("scale", RTOL)


def _bound(kind: str, tol: float, expected: np.ndarray) -> np.ndarray | float:
    """The allowed difference per value of ``expected`` (finite values only matter)."""
    if kind == "atol":
        return tol
    if kind == "rtol":
        return tol * np.maximum(np.abs(np.nan_to_num(expected, nan=0.0, posinf=0.0, neginf=0.0)), 1.0)
    return tol * max(float(np.abs(expected[np.isfinite(expected)]).max(initial=0.0)), 1e-300)


def _leaves(value, path: str, out: list) -> None:
    if isinstance(value, dict):
        for k in sorted(value):
            _leaves(value[k], f"{path}/{k}", out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _leaves(v, f"{path}/{i}", out)
    else:
        out.append((path, value))


def _json_arrays(rel: str, doc) -> dict[str, np.ndarray]:
    """A JSON document as four arrays: the paths and values of its float leaves, and of every other leaf."""
    leaves: list = []
    _leaves(doc, "", leaves)
    floats = [(p, v) for p, v in leaves if isinstance(v, float)]
    other = [(p, json.dumps(v)) for p, v in leaves if not isinstance(v, float)]
    return {f"{rel}:#float_paths": np.array([p for p, _ in floats], dtype=str),
            f"{rel}:#floats": np.array([v for _, v in floats], dtype=np.float64),
            f"{rel}:#other_paths": np.array([p for p, _ in other], dtype=str),
            f"{rel}:#other": np.array([v for _, v in other], dtype=str)}


def run_files(run_dir: Path):
    """(path relative to the run as a str, Path) of every file of a run folder in sorted order, the Makefile
    chain's stamps (.make/) left out: what the byte and the value checks both read."""
    for p in sorted(run_dir.rglob("*")):
        if p.is_file() and ".make" not in p.parts:
            yield p.relative_to(run_dir).as_posix(), p


def run_values(run_dir: Path) -> dict[str, np.ndarray]:
    """{"<file relative to the run>:<array>": array} for every number the run's artifacts hold."""
    import trimesh

    out: dict[str, np.ndarray] = {}
    for rel, p in run_files(run_dir):
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                out.update({f"{rel}:{k}": z[k] for k in sorted(z.files)})
        elif p.suffix == ".json" and not p.name.endswith(".manifest.json"):
            doc = json.loads(p.read_text())
            if p.name == "scene.json":
                doc.get("source", {}).pop("file", None)  # where the BIM lies relative to the run folder
            out.update(_json_arrays(rel, doc))
        elif p.suffix == ".ply":
            mesh = trimesh.load(p, process=False, force="mesh")
            out[f"{rel}:vertices"] = np.asarray(mesh.vertices, dtype=np.float64)
            out[f"{rel}:faces"] = np.asarray(mesh.faces, dtype=np.int64)
    return out


def compare(found: dict[str, np.ndarray], expected: dict[str, np.ndarray]) -> list[str]:
    """One line per array that differs beyond its tolerance (or is added, missing, or of another shape)."""
    problems = [f"{k}: missing" for k in sorted(set(expected) - set(found))]
    problems += [f"{k}: not in the golden values" for k in sorted(set(found) - set(expected))]
    for k in sorted(set(found) & set(expected)):
        a, b = np.asarray(found[k]), np.asarray(expected[k])
        if a.shape != b.shape:
            problems.append(f"{k}: shape {a.shape}, golden {b.shape}")
        elif a.dtype.kind == "f" and b.dtype.kind == "f":
            kind, tol = tolerance(k)
            bound = _bound(kind, tol, b)
            finite = np.isfinite(a) & np.isfinite(b)
            with np.errstate(invalid="ignore"):
                err = np.where(finite, np.abs(a - b), 0.0)
            # a non-finite value matches only itself (NaN with NaN, +inf with +inf)
            same = np.where(finite, err <= bound, (np.isnan(a) & np.isnan(b)) | (a == b))
            bad = ~same
            if bad.any():
                off = int(np.sum(bad & ~finite))
                worst = float(np.max(np.where(bad & finite, err, 0.0), initial=0.0))
                problems.append(f"{k}: {int(bad.sum())} of {a.size} value(s) differ (by up to {worst:.3g}, "
                                f"{kind} {tol:g}" + (f"; {off} NaN or infinite where the other is not" if off else "")
                                + ")")
        elif not np.array_equal(a, b):
            n = int(np.sum(a != b)) if a.shape else 1
            problems.append(f"{k}: {n} of {max(a.size, 1)} value(s) differ ({a.dtype.kind} compared exactly)")
    return problems


def save(path: Path, values: dict[str, np.ndarray]) -> None:
    np.savez_compressed(path, **values)


def load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}

