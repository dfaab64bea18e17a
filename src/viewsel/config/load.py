"""Loading a run config: YAML files, ``--set KEY=VALUE`` overrides, one clear line per invalid key, the resolved config a run keeps."""

from __future__ import annotations

import copy
import difflib
import os
from pathlib import Path
from typing import Optional, Sequence, get_args

import yaml
from pydantic import BaseModel, ValidationError

from viewsel.config.schema import RunConfig
from viewsel.io.bounded import load_yaml, read_text
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes


def _model_of(annotation):
    """The pydantic model inside an annotation (Optional[M], list[M], M), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def _close_key(loc: tuple) -> Optional[str]:
    """The key of the same section spelled most like the unknown last part of ``loc``, if one is close."""
    model = RunConfig
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        model = _model_of(field.annotation) if field is not None else None
        if model is None:
            return None
    if not loc or isinstance(loc[-1], int):
        return None
    match = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.6)
    return match[0] if match else None


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def config_error_message(path: Path | str, err: ValidationError) -> str:
    """One line naming the file, the key path and what was expected, for the first error."""
    first = err.errors()[0]
    loc = _format_loc(tuple(first.get("loc", ())))
    msg = first.get("msg", "invalid value")
    kind = first.get("type", "")
    if kind == "extra_forbidden":
        hint = _close_key(tuple(first.get("loc", ())))
        hint = f" (did you mean '{hint}'?)" if hint else ""
        return (f"{path}: unknown key '{loc}'{hint}; remove it or check its spelling "
                "(`viewsel config-schema` lists every key)")
    if kind == "missing":
        return f"{path}: missing key '{loc}'; add it (`viewsel config-schema` lists every key)"
    got = first.get("input")
    got_s = "" if isinstance(got, (dict, list)) else f" (got {got!r})"
    more = f" and {len(err.errors()) - 1} more problem(s)" if len(err.errors()) > 1 else ""
    return f"{path}: key '{loc}': {msg}{got_s}{more}"


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """A copy of config ``data`` with ``KEY=VALUE`` overrides applied (the CLI's ``--set``).

    KEY is a dotted path of mapping keys (``visibility.epsilon``); VALUE is read as YAML, so numbers, booleans,
    lists (``[0.0, 1.5]``) and mappings work. The result is validated like the file itself.
    """
    out = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = [p.strip() for p in key.split(".")]
        if not sep or not all(parts):
            raise ViewselError(f"--set '{item}': expected KEY=VALUE with a dotted key, e.g. visibility.epsilon=0.15")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ViewselError(f"--set '{item}': the value is not valid YAML ({getattr(e, 'problem', e)})") from e
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ViewselError(f"--set '{item}': '{'.'.join(parts[:depth + 1])}' is not a section of keys")
            node = child
        node[parts[-1]] = value
    return out


def load_config(path: Path | str, overrides: Sequence[str] = ()) -> RunConfig:
    """Read and validate a run config from YAML, with ``--set`` overrides; raise ViewselError with one clear
    line on any problem."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise ViewselError(f"{path}: config file not found; pass an existing YAML file (see src/viewsel/examples/case_study.yaml)")
    if path.is_dir():
        raise ViewselError(f"{path}: is a folder; pass the config file (YAML) itself")
    text = read_text(path, "config", "config file", "pass the run config", text="YAML text")
    data = load_yaml(text, str(path))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ViewselError(f"{path}: a config must be a mapping of keys (bim:, seed:, ...), got {type(data).__name__}")
    if overrides:
        return config_from_dict(apply_overrides(data, overrides), base_dir=path.parent, source=path,
                                label=f"{path} with --set {' '.join(overrides)}")
    return config_from_dict(data, base_dir=path.parent, source=path)


def config_from_dict(data: dict, base_dir: Path | str = ".", source: Optional[Path] = None,
                     label: Optional[str] = None) -> RunConfig:
    """Validate a config given as a dict (tests, scripts); relative paths resolve against base_dir.

    Errors name ``label``, else the source file, else "config"."""
    try:
        cfg = RunConfig.model_validate(data)
    except ValidationError as e:
        raise ViewselError(config_error_message(label or source or "config", e)) from e
    cfg._base_dir = Path(base_dir)
    cfg._source = Path(source) if source is not None else None
    return cfg


def default_config(bim: Path | str, overrides: Sequence[str] = ()) -> RunConfig:
    """Defaults (docs/method.md) for a BIM given on the command line without a config, with ``--set`` overrides."""
    bim = Path(bim)
    label = f"--set {' '.join(overrides)}" if overrides else None
    return config_from_dict(apply_overrides({"bim": bim.name}, overrides), base_dir=bim.parent, label=label)


def config_schema() -> dict:
    """The JSON schema of the run config, every field with its description."""
    return RunConfig.model_json_schema()


def dump_config(cfg: RunConfig, path: Path | str) -> Path:
    """Write the resolved config as YAML beside a run (``run_config.yaml``), its BIM path relative to that file.

    Loading it again (``load_config``) gives the same config, so any stage can
    be re-run on the run folder without naming the original config file.
    """
    path = Path(path)
    return atomic_write_bytes(path, config_yaml(cfg, path).encode("utf-8"))


def config_yaml(cfg: RunConfig, path: Path | str) -> str:
    """The text ``dump_config`` writes to ``path``."""
    path = Path(path)
    data = cfg.model_dump(mode="json")
    data["bim"] = Path(os.path.relpath(cfg.bim_path.resolve(), path.parent.resolve())).as_posix()
    for spec, entry in zip(cfg.adapt.intrusions, (data.get("adapt") or {}).get("intrusions", [])):
        if spec.kind == "points":  # a point cloud's file, like the BIM, relative to the file that names it
            entry["file"] = Path(os.path.relpath(cfg.resolve(spec.file).resolve(), path.parent.resolve())).as_posix()
    if data.get("name") is None:
        data["name"] = cfg.run_name
    return "# The resolved config this run was made with (written by viewsel).\n" + yaml.safe_dump(data, sort_keys=False)
