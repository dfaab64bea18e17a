"""The case study's artifacts stay what they were: byte for byte where that can hold, number by number everywhere.

Two checks of the session's case-study run (extract-bim .. allocate):

- **Bytes** (tests/golden/case_study.json): every file hashed and compared with
  the hashes recorded when the results last changed on purpose; any change to a
  number, a key, its order or its formatting shows. What may differ between two
  correct runs is left out: the measured times and the code version in
  manifests, and what depends on where the run folder lies (paths that leave
  it, scene.json's ``source.file``, the manifests' hashes of scene.json and
  run_config.yaml). Bytes can only hold where the packages and the processor are
  the ones the hashes were made with: numpy picks its SIMD kernels (sin, cos,
  exp) by processor, and a release may change a last digit. So the golden file
  records what it was made on (the lock's sha256, whether the installed packages
  were exactly the lock's, numpy's version and SIMD features, the machine, the
  operating system and Python), and
  the check fails only where all of that is the same here; elsewhere (another
  processor, ``make test-latest``, whose VIEWSEL_GOLDEN_BYTES=may-differ says so)
  a difference is reported as an expected failure with the files that differ.
- **Values** (tests/golden/case_study_values.npz, tests/golden_values.py): every
  array and JSON number of the run compared number by number: trajectories
  within 1e-6 m, every other float within 1e-9 of its array's scale (a JSON
  number of its own magnitude), integers, booleans and strings exactly (so the
  chosen cameras, their assignment and every coverage mask are the same). This
  holds on any machine and against the newest releases; it fails on every real
  change of a result. It reads .npz, JSON and .ply files: where the byte check
  is only reported, the allocation pictures and the manifests' records of what
  each stage read are not compared.

After a change that is meant to change the artifacts, write both files anew with
``VIEWSEL_WRITE_GOLDEN=1 pytest tests/test_golden.py`` (under the lock, `make
setup`'s venv) and say why in the commit.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

import golden_values

GOLDEN = Path(__file__).with_name("golden") / "case_study.json"
VALUES = GOLDEN.with_name("case_study_values.npz")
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
    for rel, p in golden_values.run_files(run_dir):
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


def simd_features() -> list[str]:
    """The SIMD extensions numpy uses on this processor (its baseline and the dispatched ones found)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as umath
    wanted = set(umath.__cpu_baseline__) | set(umath.__cpu_dispatch__)
    return sorted(f for f, on in umath.__cpu_features__.items() if on and f in wanted)


def environment() -> dict:
    """What byte-identical results depend on: the lock, whether it is what is installed, numpy and the processor."""
    import platform
    import sys

    import numpy as np

    from lockfile import differences, lock_sha256

    return {"lock_sha256": lock_sha256(), "installed_is_the_lock": not differences(), "numpy": np.__version__,
            "simd": simd_features(), "machine": platform.machine(), "platform": sys.platform,
            "python": platform.python_version()}


def bytes_must_match(made_on: dict, here: dict, setting: str | None) -> tuple[bool, str]:
    """(strict, why): the byte check fails on a difference only under the lock it was made with, on a processor
    with the same SIMD features, and unless VIEWSEL_GOLDEN_BYTES=may-differ."""
    if setting == "may-differ":
        return False, "VIEWSEL_GOLDEN_BYTES=may-differ (make test-latest)"
    if not here["installed_is_the_lock"]:
        return False, "the installed packages are not requirements.lock's (python tests/lockfile.py lists them)"
    if not made_on.get("installed_is_the_lock"):
        return False, "the golden files were not made under requirements.lock"
    # the lock is universal: another operating system or Python takes other wheels from it
    other = [k for k in ("lock_sha256", "numpy", "simd", "machine", "platform", "python") if made_on.get(k) != here[k]]
    if other:
        return False, "made on another " + " and ".join(other) + f" ({', '.join(str(made_on.get(k)) for k in other)})"
    return True, "same lock, same processor features"


def _write_golden(case_study, hashes: dict) -> None:
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps({"made_on": environment(), "files": hashes}, indent=1, sort_keys=True) + "\n")
    golden_values.save(VALUES, golden_values.run_values(case_study.run_dir))


def test_case_study_artifacts_are_byte_identical_to_the_recorded_ones(case_study):
    found = artifact_hashes(case_study.run_dir)
    if os.environ.get("VIEWSEL_WRITE_GOLDEN") == "1":
        _write_golden(case_study, found)
    golden = json.loads(GOLDEN.read_text())
    expected = golden["files"]
    assert sorted(found) == sorted(expected), "files added or missing"
    changed = [rel for rel in expected if found[rel] != expected[rel]]
    if not changed:
        return
    strict, why = bytes_must_match(golden["made_on"], environment(), os.environ.get("VIEWSEL_GOLDEN_BYTES"))
    message = f"{len(changed)} artifact(s) changed: {changed[:10]}"
    if not strict:
        pytest.xfail(f"{message}; expected to differ here: {why}")
    assert changed == [], f"{message} ({why}: the bytes must be the same)"


def test_case_study_numbers_are_the_recorded_ones(case_study):
    problems = golden_values.compare(golden_values.run_values(case_study.run_dir), golden_values.load(VALUES))
    assert problems == [], f"{len(problems)} array(s) differ: " + "; ".join(problems[:8])


def test_the_value_check_holds_each_kind_to_its_tolerance(tmp_path):
    rng = np.random.default_rng(3)
    golden = {"ops/01/trajectory.npz:q": rng.normal(size=(50, 8)),
              "ops/01/poses.npz:cam2world": rng.normal(size=(20, 4, 4)),
              "ops/01/selection.json:#other": np.array(["3", "17", "true"]),
              "ops/01/candidates.npz:coverage_mask": rng.integers(0, 255, size=(20, 9)).astype(np.uint8)}
    golden_values.save(tmp_path / "v.npz", golden)
    same = golden_values.load(tmp_path / "v.npz")
    assert golden_values.compare(same, golden) == []
    near = {**golden, "ops/01/trajectory.npz:q": golden["ops/01/trajectory.npz:q"] + 5e-7,
            "ops/01/poses.npz:cam2world": golden["ops/01/poses.npz:cam2world"] * (1 + 1e-12)}
    assert golden_values.compare(near, golden) == []
    far = {**golden, "ops/01/trajectory.npz:q": golden["ops/01/trajectory.npz:q"] + 2e-6}
    assert [p.split(":")[0] for p in golden_values.compare(far, golden)] == ["ops/01/trajectory.npz"]
    moved = golden["ops/01/poses.npz:cam2world"].copy()
    moved[3, 0, 3] += 1e-6
    assert "1 of 320 value(s)" in golden_values.compare({**golden, "ops/01/poses.npz:cam2world": moved}, golden)[0]
    other_camera = {**golden, "ops/01/selection.json:#other": np.array(["3", "18", "true"])}
    assert "compared exactly" in golden_values.compare(other_camera, golden)[0]
    mask = golden["ops/01/candidates.npz:coverage_mask"].copy()
    mask[0, 0] ^= 1
    assert golden_values.compare({**golden, "ops/01/candidates.npz:coverage_mask": mask}, golden) != []
    fewer = {k: v for k, v in golden.items() if "poses" not in k}
    assert golden_values.compare(fewer, golden) == ["ops/01/poses.npz:cam2world: missing"]
    # NaN and infinities: each matches only itself, and neither sets the scale of the rest
    odd = {"ops/01/visibility.npz:score": np.array([np.nan, np.inf, 1.0, 0.5])}
    assert golden_values.compare({k: v.copy() for k, v in odd.items()}, odd) == []
    for changed in ([0.0, np.inf, 1.0, 0.5], [np.nan, 5.0, 1.0, 0.5], [np.nan, np.inf, 1.0, 0.5 + 1e-6]):
        found = {"ops/01/visibility.npz:score": np.array(changed)}
        assert len(golden_values.compare(found, odd)) == 1, changed
    # a JSON document's numbers each to their own magnitude: a fraction is not held to a path length's scale
    doc = {"s.json:#floats": np.array([0.97, 11.5])}
    assert golden_values.compare({"s.json:#floats": np.array([0.97 + 5e-10, 11.5 + 5e-9])}, doc) == []
    assert golden_values.compare({"s.json:#floats": np.array([0.97 + 5e-9, 11.5])}, doc) != []


def test_json_numbers_are_compared_by_path():
    a = golden_values._json_arrays("s.json", {"metrics": {"coverage": 0.99, "n": 2}, "cameras": [{"candidate": 4}]})
    assert list(a["s.json:#float_paths"]) == ["/metrics/coverage"] and list(a["s.json:#floats"]) == [0.99]
    assert list(a["s.json:#other_paths"]) == ["/cameras/0/candidate", "/metrics/n"]
    assert list(a["s.json:#other"]) == ["4", "2"]


def test_the_byte_check_is_strict_only_where_it_can_hold():
    here = {"lock_sha256": "L", "installed_is_the_lock": True, "numpy": "2.4.6", "simd": ["AVX2", "SSE42"],
            "machine": "x86_64", "platform": "linux", "python": "3.11.7"}
    assert bytes_must_match(dict(here), here, None)[0]
    assert not bytes_must_match(dict(here), here, "may-differ")[0]
    assert "simd" in bytes_must_match({**here, "simd": ["AVX2", "AVX512F", "SSE42"]}, here, None)[1]
    assert "lock_sha256" in bytes_must_match({**here, "lock_sha256": "old"}, here, None)[1]
    assert not bytes_must_match(dict(here), {**here, "installed_is_the_lock": False}, None)[0]
    assert not bytes_must_match({**here, "installed_is_the_lock": False}, here, None)[0]
    assert "platform" in bytes_must_match({**here, "platform": "darwin"}, here, None)[1]


def test_the_recorded_environment_is_this_lock_and_processor_kind():
    """The golden file names the lock it was made under: refreshing the lock without regenerating it shows here."""
    made_on = json.loads(GOLDEN.read_text())["made_on"]
    from lockfile import lock_sha256

    assert made_on["lock_sha256"] == lock_sha256(), ("requirements.lock changed since the golden files were "
                                                     "made: run the suite, then VIEWSEL_WRITE_GOLDEN=1 if meant")
    assert made_on["installed_is_the_lock"] and made_on["simd"] and made_on["numpy"]


def test_the_canonical_form_drops_only_times_and_outside_paths():
    manifest = {"stage": "plan", "wall_s": 1.5, "package_version": "0.1.0", "seed": 0,
                "inputs": [{"path": "../bim/scene.json", "sha256": "a"},
                           {"path": "../../../../repo/pipeline/robots/urdf/kr60.urdf", "sha256": "b"}],
                "ops": [{"op": "01_pick_T1", "K": 76, "ik_s": 3.8, "plan_s": 0.1, "checks": 645}]}
    assert _canonical(manifest) == {"stage": "plan", "seed": 0,
                                    "inputs": [{"path": "bim/scene.json"},
                                               {"path": "urdf/kr60.urdf", "sha256": "b"}],
                                    "ops": [{"op": "01_pick_T1", "K": 76, "checks": 645}]}
