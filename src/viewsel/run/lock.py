"""One writer per run folder: OS locks (``fcntl.flock``) on the run folder and each op folder themselves (no lock
file is written, so a run's files are only its results).

A command that writes a whole run (run-all, extract-bim, plan, summarize) holds the run's lock alone; a command
that writes one op (sample-poses .. simulate on an op folder) shares the run's lock with other op commands and
holds its op's lock alone, so ops of one run can be worked on side by side while nothing else writes the run.
A command that finds the lock held waits, saying so once, or with ``wait=False`` stops with one line. Readers
take no lock. The lock goes with the process, so a killed command never leaves the folder locked.

Under the run's own lock the leftovers of a killed command are cleared (``remove_leftovers``): a stage killed while
its files were being renamed into place has the renames finished, other staging folders and ``.tmp`` files are
removed; under an op's lock those of that op.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from pathlib import Path
from typing import Callable, Iterator, Optional

from viewsel.io.errors import ViewselError
from viewsel.io.staged import finish_staged
from viewsel.run.folders import run_dir_of_op


@contextlib.contextmanager
def folder_lock(folder: Path, exclusive: bool, wait: bool, on_wait: Optional[Callable[[str], None]]) -> Iterator[None]:
    """Hold the lock of ``folder`` (made if need be, and removed again if the command leaves it empty: a command
    that fails before writing anything leaves no folder behind), alone or shared."""
    made = _first_missing(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        mode = fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            busy = f"{folder} is being written by another viewsel command"
            if not wait:
                raise ViewselError(f"{busy}; wait for it to finish, or write another run folder (--out)") from None
            if on_wait is not None:
                on_wait(f"waiting: {busy}; pass --no-wait to stop instead")
            fcntl.flock(fd, mode)
        yield
    finally:
        os.close(fd)  # releases the lock
        if made is not None and made.is_dir() and not any(p.is_file() for p in made.rglob("*")):
            shutil.rmtree(made, ignore_errors=True)


def _first_missing(folder: Path) -> Optional[Path]:
    """The outermost of ``folder`` and its parents that does not exist yet (None: it exists)."""
    folder = Path(folder).absolute()
    missing = None
    for p in [folder, *folder.parents]:
        if p.exists():
            break
        missing = p
    return missing


def remove_leftovers(folder: Path) -> tuple[int, int]:
    """Clear what a killed command left anywhere in ``folder``: a staging folder (``.staging.*``) whose files
    were being renamed into place has the renames finished (``staged.finish_staged``), any other is removed,
    and so are temporary files (``.*.tmp``, and the older ``.<name>.staging.*`` folders); returns how many
    replacements were finished and how many leftovers removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0, 0
    finished = removed = 0
    for p in sorted(folder.rglob(".*"), key=lambda q: len(q.parts)):  # a staging folder before what it holds
        if not p.exists():
            continue
        if p.is_dir() and p.name.startswith(".staging."):
            if finish_staged(p):
                finished += 1
            else:
                removed += 1
        elif p.is_dir() and ".staging." in p.name:
            shutil.rmtree(p, ignore_errors=True)
            removed += 1
        elif p.is_file() and p.name.endswith(".tmp"):
            p.unlink(missing_ok=True)
            removed += 1
    return finished, removed


def _say_cleaned(folder: Path, finished: int, removed: int, on_clean: Optional[Callable[[str], None]]) -> None:
    if on_clean is None:
        return
    if finished:
        on_clean(f"finished replacing the files of {finished} interrupted stage(s) in {folder} (all of their new "
                 "files are in place)")
    if removed:
        on_clean(f"removed {removed} temporary file(s) or folder(s) an interrupted command left in {folder}")


@contextlib.contextmanager
def run_lock(run_dir: Path | str, wait: bool = True, on_wait: Optional[Callable[[str], None]] = None,
             on_clean: Optional[Callable[[str], None]] = None) -> Iterator[None]:
    """Hold ``run_dir`` alone (its folder made if need be), then remove a killed command's leftovers in it and
    beside it (an older viewsel staged the run's own files there), telling ``on_clean``."""
    run_dir = Path(run_dir)
    with folder_lock(run_dir, True, wait, on_wait):
        finished, removed = remove_leftovers(run_dir)
        for p in run_dir.resolve().parent.glob(f".{run_dir.resolve().name}.staging.*"):
            shutil.rmtree(p, ignore_errors=True)
            removed += 1
        _say_cleaned(run_dir, finished, removed, on_clean)
        yield


@contextlib.contextmanager
def op_lock(op_dir: Path | str, wait: bool = True, on_wait: Optional[Callable[[str], None]] = None,
            on_clean: Optional[Callable[[str], None]] = None) -> Iterator[None]:
    """Share the run's lock with other op commands and hold the op folder alone; then remove the op's
    leftovers."""
    op_dir = Path(op_dir)
    with folder_lock(run_dir_of_op(op_dir), False, wait, on_wait), folder_lock(op_dir, True, wait, on_wait):
        _say_cleaned(op_dir, *remove_leftovers(op_dir), on_clean)
        yield
