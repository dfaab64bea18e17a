"""Several files that land together or not at all: a stage's outputs staged in a hidden folder, renamed into place on success."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterable, Optional

from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes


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
    and the next command on the folder (``lock.remove_leftovers``) finishes the renames (``finish_staged``), so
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
        # inside the output folder, so a run's staging never lies outside the run (lock.remove_leftovers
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
