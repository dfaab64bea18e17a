"""The case study's artifacts stay byte for byte what they were (tests/golden/case_study.json).

The session's case-study run (extract-bim .. allocate) is hashed file by file and
compared with the hashes recorded when the architecture of viewsel last changed;
any change to a number, a key, its order or its formatting fails here. What may
differ between two correct runs is left out: the measured times and the code
version in manifests, and what depends on where the run folder lies: paths that
leave it (the BIM file, the URDFs), scene.json's ``source.file`` and the
manifests' hashes of scene.json and run_config.yaml, which hold that path.

After a change that is meant to change the artifacts, write the new hashes with
``VIEWSEL_WRITE_GOLDEN=1 pytest tests/test_golden.py`` and say why in the commit.
"""

import hashlib
import json
import os
from pathlib import Path

GOLDEN = Path(__file__).with_name("golden") / "case_study.json"
LOCATED = ("scene.json", "run_config.yaml")
"""Files that hold the BIM's path relative to the run folder (scene.json's source.file, run_config.yaml's bim)."""
def _timing(key: str) -> bool:
    """Measured seconds (every such key ends in ``_s``: wall_s, timings_s, ik_s, ...) and the code version."""
    return key.endswith("_s") or key in ("package_version", "code_sha256")


def _canonical(value, key: str = ""):
    """JSON content with measured times and the code version dropped, and paths that climb out of their folder
    cut to their last two parts."""
    if isinstance(value, dict):
        out = {k: (v if k == "config" else _canonical(v, k)) for k, v in value.items() if not _timing(k)}
        if str(value.get("path", "")).endswith(LOCATED):
            out.pop("sha256", None)  # hashed on their own above, without the path
        return out
    if isinstance(value, list):
        return [_canonical(v, key) for v in value]
    if key == "path" and isinstance(value, str) and (".." in Path(value).parts or Path(value).is_absolute()):
        return "/".join(Path(value).parts[-2:])  # its depth depends on where the run folder lies
    return value


def artifact_hashes(run_dir: Path) -> dict[str, str]:
    """sha256 of every file of a run folder: raw bytes, or for JSON the canonical content (see the docstring)."""
    out = {}
    for p in sorted(run_dir.rglob("*")):
        if not p.is_file() or ".make" in p.parts:
            continue
        rel = p.relative_to(run_dir).as_posix()
        if p.suffix == ".json" and (p.name.endswith(".manifest.json") or p.name in ("scene.json", "summary.json")):
            content = _canonical(json.loads(p.read_text()))
            if p.name == "scene.json":
                content["source"].pop("file", None)
            data = json.dumps(content, sort_keys=True).encode()
        elif p.name == "run_config.yaml":
            continue  # holds the BIM's path relative to the run folder
        else:
            data = p.read_bytes()
        out[rel] = hashlib.sha256(data).hexdigest()
    return out


def test_case_study_artifacts_are_byte_identical_to_the_recorded_ones(case_study):
    found = artifact_hashes(case_study.run_dir)
    if os.environ.get("VIEWSEL_WRITE_GOLDEN") == "1":
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
    expected = json.loads(GOLDEN.read_text())
    assert sorted(found) == sorted(expected), "files added or missing"
    changed = [rel for rel in expected if found[rel] != expected[rel]]
    assert changed == [], f"{len(changed)} artifact(s) changed: {changed[:10]}"


def test_the_canonical_form_drops_only_times_and_outside_paths():
    manifest = {"stage": "plan", "wall_s": 1.5, "package_version": "0.1.0", "seed": 0,
                "inputs": [{"path": "../bim/scene.json", "sha256": "a"},
                           {"path": "../../../../repo/pipeline/robots/urdf/kr60.urdf", "sha256": "b"}],
                "ops": [{"op": "01_pick_T1", "K": 76, "ik_s": 3.8, "plan_s": 0.1, "checks": 645}]}
    assert _canonical(manifest) == {"stage": "plan", "seed": 0,
                                    "inputs": [{"path": "bim/scene.json"},
                                               {"path": "urdf/kr60.urdf", "sha256": "b"}],
                                    "ops": [{"op": "01_pick_T1", "K": 76, "checks": 645}]}
