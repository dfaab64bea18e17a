"""The checks every record makes where it is read: shapes, dtypes, finite values, rigid transforms, and the command that writes a file (for "run it first")."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from viewsel.geometry.transforms import check_transform
from viewsel.io.errors import ViewselError
from viewsel.run.folders import run_dir_of_op
from viewsel.run.registry import writer_of


ROTATION_TOL = 1e-5
"""How far from orthonormal a stored rotation may be (float rounding of float64 products)."""


_KINDS = {"f": ("f", "float"), "i": ("iu", "integer"), "b": ("b", "bool"), "u": ("u", "uint8"), "U": ("U", "text")}
"""dtype kinds ``Checker.array`` accepts: code -> (numpy dtype kinds, what a message calls it)."""


class Checker:
    """Shape, dtype and value checks of one file's arrays, each failure one line naming the file and the fix."""

    def __init__(self, path: Path, fix: str):
        self.path, self.fix = Path(path), fix
        self.dims: dict[str, int] = {}

    def fail(self, what: str) -> ViewselError:
        return ViewselError(f"{self.path}: {what}; {self.fix}")

    def array(self, name: str, a: Any, shape: Sequence, kind: str = "f", finite: bool = True) -> np.ndarray:
        """Check ``a`` against ``shape`` (ints, or letters bound on first use, e.g. ("K", "L", 3)) and dtype kind
        (``f`` float, ``i`` integer, ``b`` bool, ``u`` unsigned, ``U`` text); returns it unchanged."""
        a = np.asarray(a)
        if a.ndim != len(shape):
            raise self.fail(f"{name} has shape {a.shape}, expected {self._shape_text(shape)}")
        for n, want in zip(a.shape, shape):
            if isinstance(want, str):
                want = self.dims.setdefault(want, n)
            if n != want:
                raise self.fail(f"{name} has shape {a.shape}, expected {self._shape_text(shape)}")
        accepted, name_of_kind = _KINDS[kind]
        if a.dtype.kind not in accepted:
            raise self.fail(f"{name} has dtype {a.dtype}, expected {name_of_kind}")
        if finite and kind == "f" and not np.all(np.isfinite(a)):
            raise self.fail(f"{name} holds NaN or infinite values")
        return a

    def _shape_text(self, shape: Sequence) -> str:
        return "(" + ", ".join(str(self.dims.get(s, s)) if isinstance(s, str) else str(s) for s in shape) + ")"

    def transforms(self, name: str, a: np.ndarray) -> np.ndarray:
        try:
            check_transform(a, name)
        except ViewselError as e:
            raise self.fail(str(e)) from None
        return a

    def rotations(self, name: str, R: np.ndarray) -> np.ndarray:
        if R.size and np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max() > ROTATION_TOL:
            raise self.fail(f"{name} holds a matrix that is not a rotation")
        return R

    def index(self, name: str, value: Any, lo: int, hi: int) -> int:
        v = int(value)
        if not lo <= v < hi:
            raise self.fail(f"{name} is {v}, expected {lo} .. {hi - 1}")
        return v


def writer_command(path: Path) -> str:
    """"viewsel <stage> TARGET" for the stage that writes ``path`` (an op folder's file), from the stage registry."""
    s = writer_of(path.name)
    op_dir = path.parent.parent if path.parent.name == "sim" else path.parent
    if s is None:
        return "the stage that writes it"
    return f"`viewsel {s.name} {run_dir_of_op(op_dir) if s.scope == 'run' else op_dir}`"


def run_first(path: Path) -> str:
    return f"run {writer_command(path)} first"


def rerun_hint(path: Path) -> str:
    return f"re-run {writer_command(path)}"
