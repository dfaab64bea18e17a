"""What a stage reads of the config: the keys it touches, recorded with their values, so only they decide whether it is fresh."""

from __future__ import annotations

import json
from typing import Any, Optional

from pydantic import BaseModel

from viewsel.config.schema import RunConfig
from viewsel.io.files import json_default, sha256_file


_UNRECORDED = frozenset({"name"})
"""Top-level fields that say what the run is called, not what a stage computes (where the config lies,
``base_dir``, is no field and so never recorded)."""


def _changes_results(model: type, name: str) -> bool:
    """False for a field that says how a stage runs, not what it computes (``changes_results: False`` in its
    schema, as ``simulate.workers``): reading it records nothing, so changing it re-runs nothing."""
    field = getattr(model, "model_fields", {}).get(name)
    extra = field.json_schema_extra if field is not None else None
    return not (isinstance(extra, dict) and extra.get("changes_results") is False)


def _json_value(value: Any) -> Any:
    """A config value as JSON data (a section or nested model dumped whole), so a read compares with its record."""

    def plain(v: Any) -> Any:
        if isinstance(v, BaseModel):
            return v.model_dump(mode="json")
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    return json.loads(json.dumps(plain(value), default=json_default))


def read_key(cfg: "RunConfig", key: str) -> Any:
    """The value of a recorded key (``ConfigReads``) under ``cfg``, as JSON data: ``section.name`` (a field, a
    nested model or a derived property such as ``camera.fov_h``), ``section`` whole, ``seed``, or ``bim``: the
    sha256 of the BIM file's bytes (None if it is missing), so a moved BIM is the same BIM and another file is
    not. A key this code does not know reads as a value no record holds."""
    if key == "bim":
        return sha256_file(cfg.bim_path) if cfg.bim_path.is_file() else None
    obj: Any = cfg
    for part in key.split("."):
        if not hasattr(obj, part):
            return {"unknown key": key}
        obj = getattr(obj, part)
    return _json_value(obj)


class ConfigReads:
    """A run config that records which keys are read through it (a stage's run gets one: ``provenance.run_recorded``).

    Reading ``cfg.section.name`` records ``section.name``; a section's method (``model_dump``, ...) or a nested
    model records what it reaches whole (``robots.supervising``); ``cfg.bim`` and ``cfg.bim_path`` record the
    BIM's content (``read_key``). ``fingerprint()`` is every recorded key with its value, as a manifest holds it
    (``provenance.write_manifest``, given the reads by ``provenance.run_recorded``); a stage is fresh while each of them still has
    that value. Everything else passes through to the config unchanged.
    """

    def __init__(self, cfg: "RunConfig", prefix: str = "", keys: Optional[set] = None):
        object.__setattr__(self, "_cfg", cfg)
        object.__setattr__(self, "_prefix", prefix)
        object.__setattr__(self, "_keys", set() if keys is None else keys)

    def __getattr__(self, name: str) -> Any:
        cfg, prefix, keys = self._cfg, self._prefix, self._keys
        value = getattr(cfg, name)
        if not prefix:
            if name in ("bim", "bim_path"):
                keys.add("bim")
            elif name in type(cfg).model_fields and isinstance(value, BaseModel):
                return ConfigReads(value, name, keys)  # a section: record its keys one by one
            elif name in type(cfg).model_fields and name not in _UNRECORDED:
                keys.add(name)
        elif name.startswith("_"):
            pass
        elif callable(value):
            keys.add(prefix)  # a section's method sees the whole section
        elif _changes_results(type(cfg), name):
            keys.add(f"{prefix}.{name}")
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a stage's config is read-only")

    def unwrap(self) -> "RunConfig":
        """The config itself."""
        return self._cfg

    def fingerprint(self) -> dict[str, Any]:
        """Every key read so far, with its value (``read_key``), sorted; a key whose section was read whole is
        left out (the section holds it)."""
        cfg, keys = self._cfg, self._keys
        kept = sorted(k for k in keys if not any(k.startswith(f"{w}.") for w in keys))
        return {k: read_key(cfg, k) for k in kept}
