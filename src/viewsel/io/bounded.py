"""Bounded reads: every text viewsel reads whole is a regular file under a size limit, and its YAML under node,
alias and depth limits, checked before the work, so no input hangs a command or exhausts its memory.

- ``regular_file(path, what, fix)``: the path's ``os.stat``, or one line that names what it is instead: missing,
  a folder, a FIFO, a device, a socket, a symlink loop, unreadable.
- ``read_text(path, kind, what, fix)``: the file's text, refused above ``LIMITS_MB[kind]`` megabytes (10^6
  bytes; ``VIEWSEL_MAX_<KIND>_MB`` overrides one, e.g. ``VIEWSEL_MAX_CONFIG_MB=64``); at most that many bytes
  are ever read, so a file that grows while it is read (or lies about its size) is cut off too.
- ``load_yaml(text, where)``: PyYAML's safe loader after one pass over the event stream (its C parser where
  the wheel has it, which is fast) that counts nodes, aliases and nesting, each against ``YAML_LIMITS``.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import yaml

from viewsel.io.errors import ViewselError

LIMITS_MB = {"config": 16.0, "scene": 512.0, "json": 1024.0, "intrusions": 64.0}
"""Largest file of each kind read whole, megabytes: a run config, a YAML scene, a JSON artifact, an intrusions
file. A config of a few hundred keys is a few kB; the limits leave room for long site polygons and intrusion
paths and stop /dev/zero-like inputs at once."""

YAML_LIMITS = {"nodes": 1_000_000, "aliases": 10_000, "depth": 64}
"""Most YAML nodes, aliases (``*name``) and levels of nesting a document may hold: the first stops a list of
millions of numbers before PyYAML spends minutes on it, the second an alias bomb, the third a stack overflow."""

_KINDS_OF = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def limit_bytes(kind: str) -> int:
    """The size limit of ``kind`` in bytes, ``VIEWSEL_MAX_<KIND>_MB`` if set (a positive number), else
    ``LIMITS_MB[kind]``."""
    env = f"VIEWSEL_MAX_{kind.upper()}_MB"
    raw = os.environ.get(env)
    if raw is not None:
        try:
            mb = float(raw)
        except ValueError:
            raise ViewselError(f"${env} is {raw!r}; give the limit in megabytes, a positive number") from None
        if not mb > 0:
            raise ViewselError(f"${env} is {raw!r}; give the limit in megabytes, a positive number")
        return int(mb * 1e6)
    return int(LIMITS_MB[kind] * 1e6)


def regular_file(path: Path | str, what: str, fix: str) -> os.stat_result:
    """``os.stat`` of a regular file, or one line: ``PATH: <what> not found / is a FIFO / ...; <fix>``."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise ViewselError(f"{path}: a symlink loop (it points back to itself); {fix}") from None
        if e.errno in (errno.ENOENT, errno.ENOTDIR):
            if os.path.islink(path):
                raise ViewselError(f"{path}: a symlink to nothing ({os.readlink(path)}); {fix}") from None
            raise ViewselError(f"{path}: {what} not found; {fix}") from None
        raise ViewselError(f"{path}: cannot be read ({e.strerror}); {fix}") from None
    for test, name in _KINDS_OF:
        if test(st.st_mode):
            raise ViewselError(f"{path}: is {name}, not a file; {fix}")
    if not stat.S_ISREG(st.st_mode):
        raise ViewselError(f"{path}: is not a regular file; {fix}")
    return st


def read_text(path: Path | str, kind: str, what: str, fix: str, text: str = "text") -> str:
    """The UTF-8 text of a regular file of ``kind`` within its size limit (see the module docstring); ``text``
    names what it should have been ("YAML text") where it is not UTF-8."""
    data = read_bytes(path, kind, what, fix)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ViewselError(f"{path}: not a {text} file (byte {e.start} is not UTF-8); {fix}") from None


def read_bytes(path: Path | str, kind: str, what: str, fix: str) -> bytes:
    """The bytes of a regular file of ``kind`` within its size limit (see the module docstring)."""
    path = Path(path)
    st = regular_file(path, what, fix)
    limit = limit_bytes(kind)
    too_big = (f"{path}: {{size}} bytes, more than the {limit / 1e6:g} MB a {what} may hold; {fix}, or raise "
               f"$VIEWSEL_MAX_{kind.upper()}_MB")
    if st.st_size > limit:
        raise ViewselError(too_big.format(size=f"{st.st_size:,}"))
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise ViewselError(f"{path}: cannot be read ({e.strerror}); {fix}") from None
    if len(data) > limit:
        raise ViewselError(too_big.format(size="more than that many"))
    return data


_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load_yaml(text: str, where: str):
    """``yaml.safe_load(text)`` within ``YAML_LIMITS`` (one line naming ``where`` and the limit otherwise), the
    limits counted first on the C parser's events (fast); a syntax error is one line too: ``WHERE: broken YAML
    at line L, column C: PROBLEM; fix the syntax``."""
    try:
        _within_limits(text, where)
    except yaml.YAMLError:
        pass  # safe_load below says where, in its own words
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or "syntax error"
        raise ViewselError(f"{where}: broken YAML{at}: {problem}; fix the syntax") from None


def _within_limits(text: str, where: str) -> None:
    nodes = aliases = depth = deepest = 0
    for event in yaml.parse(text, Loader=_LOADER):
        if isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > YAML_LIMITS["aliases"]:
                raise ViewselError(f"{where}: more than {YAML_LIMITS['aliases']:,} YAML aliases (*name); write the "
                                   "values out, or split the file")
        elif isinstance(event, (yaml.ScalarEvent, yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            nodes += 1
            if nodes > YAML_LIMITS["nodes"]:
                raise ViewselError(f"{where}: more than {YAML_LIMITS['nodes']:,} YAML values; a config holds a few "
                                   "hundred: give long data (points, paths) in a file of its own")
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                deepest = max(deepest, depth)
                if deepest > YAML_LIMITS["depth"]:
                    raise ViewselError(f"{where}: YAML nested more than {YAML_LIMITS['depth']} levels deep; "
                                       "flatten it")
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            depth -= 1
