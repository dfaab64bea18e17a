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


def differences(lock: Path = LOCK) -> list[str]:
    """One line per locked package whose installed version differs (or that is missing), sorted by name."""
    out = []
    for name, version in sorted(pins(lock).items()):
        try:
            found = metadata.version(name)
        except metadata.PackageNotFoundError:
            found = None
        if found != version:
            out.append(f"{name}: lock {version}, installed {found or 'none'}")
    return out


def main(argv: list[str]) -> int:
    diff = differences(Path(argv[0]) if argv else LOCK)
    print("\n".join(f"  {line}" for line in diff) if diff else "  none: every package is at the lock's version")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
