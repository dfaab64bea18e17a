"""What requirements.lock pins for this interpreter, and how the installed packages differ from it.

    python tests/lockfile.py [LOCK]     # prints the packages whose installed version is not the lock's

The golden byte check (tests/test_golden.py) is strict only where the installed
packages are exactly the lock's; ``make test-latest`` prints this comparison
before it runs the suite against the newest releases.
"""

from __future__ import annotations

import hashlib
import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.markers import Marker
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements.lock"

_PIN = re.compile(r"^([A-Za-z0-9_.\-]+)==([^\s;\\]+)\s*(?:;\s*([^\\]+?))?\s*\\?$")


def lock_sha256(lock: Path = LOCK) -> str:
    return hashlib.sha256(lock.read_bytes()).hexdigest()


def pins(lock: Path = LOCK) -> dict[str, str]:
    """{canonical name: version} of every pin in ``lock`` whose environment marker holds for this interpreter."""
    out = {}
    for line in lock.read_text(encoding="utf-8").splitlines():
        m = _PIN.match(line)
        if m and (m.group(3) is None or Marker(m.group(3)).evaluate()):
            out[canonicalize_name(m.group(1))] = m.group(2)
    return out


NOT_LOCKED = frozenset({"pip", "viewsel"})
"""Installed beside the lock's packages by set-up itself: the venv's pip and viewsel (editable)."""


def _same(a: str, b: str) -> bool:
    try:
        return Version(a) == Version(b)
    except InvalidVersion:
        return a == b


def differences(lock: Path = LOCK) -> list[str]:
    """One line per locked package whose installed version differs (or that is missing), and per installed
    package the lock does not pin (left over from an older set-up), sorted by name."""
    pinned = pins(lock)
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()
                 if d.metadata["Name"]}
    out = [f"{name}: lock {version}, installed {installed.get(name, 'none')}"
           for name, version in sorted(pinned.items())
           if name not in installed or not _same(installed[name], version)]
    out += [f"{name}: installed {version}, not in the lock" for name, version in sorted(installed.items())
            if name not in pinned and name not in NOT_LOCKED]
    return sorted(out)


def main(argv: list[str]) -> int:
    diff = differences(Path(argv[0]) if argv else LOCK)
    print("\n".join(f"  {line}" for line in diff) if diff else "  none: every package is at the lock's version")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
