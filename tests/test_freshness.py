"""Freshness cannot miss a key: for config keys changed one at a time (every key of the stage's own section and of
the shared ones, and others drawn with a fixed seed), every op stage
that its manifest calls up to date under the change computes byte-identical files when it is run anyway (a key
the stage read without the record seeing it would change them), and every key a stage recorded makes it stale."""

import shutil
import typing

import numpy as np
import pytest
from pydantic import BaseModel

from viewsel.run.provenance import manifest_is_fresh, run_stage
from viewsel.io.files import read_json
from viewsel.config.schema import RunConfig
from viewsel.config.load import config_from_dict, load_config
from viewsel.io.errors import ViewselError
from viewsel.run.registry import OP_STAGES

pytestmark = pytest.mark.slow  # stages and run-all re-run after each change


def _leaf_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every dotted key of the schema whose value is not itself a section (nested models recursed into)."""
    out = []
    for name, field in model.model_fields.items():
        sub = field.annotation if isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel) \
            else None
        key = f"{prefix}{name}"
        out += _leaf_keys(sub, f"{key}.") if sub is not None else [key]
    return out


def _changed(value, annotation):
    """Another valid-looking value of the same kind, or None where there is no simple one."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value * 1.1 + 0.01
    if isinstance(value, str):
        choices = [a for a in typing.get_args(annotation) if isinstance(a, str)]
        others = [c for c in choices if c != value]
        return others[0] if others else None
    return None


def _with(data: dict, key: str, cfg: RunConfig):
    parts = key.split(".")
    obj, model = cfg, type(cfg)
    for part in parts[:-1]:
        obj = getattr(obj, part)
        model = type(obj)
    new = _changed(getattr(obj, parts[-1]), model.model_fields[parts[-1]].annotation)
    if new is None:
        return None
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = new
    return data


def _outputs(op, stage) -> dict:
    return {p.name: p.read_bytes() for pattern in stage.outputs for p in sorted(op.glob(pattern)) if p.is_file()}


def test_a_stage_called_up_to_date_after_a_change_computes_the_same_files(small_run, tmp_path):
    import copy

    import yaml

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    base = load_config(run / "run_config.yaml")
    data0 = yaml.safe_load((run / "run_config.yaml").read_text())
    keys = [k for k in _leaf_keys(RunConfig) if k not in ("name", "bim")]
    rng = np.random.default_rng(2026)
    checked_fresh = checked_stale = 0
    for stage in OP_STAGES:
        if stage.name == "simulate":
            continue  # its renders take seconds each; the small run's simulate is covered by test_simulate
        if not stage.enabled(base):
            continue  # adapt: the small run has no intrusions (tests/test_adapt.py runs it and its freshness)
        manifest = stage.manifest_path(op)
        reads = read_json(manifest, "manifest")["reads"]
        before = _outputs(op, stage)
        # the keys a stage is likeliest to read unrecorded: its own section's and the shared ones; and a few more
        near = [k for k in keys if k.split(".")[0] in (stage.section, "camera", "robots", "seed", "visibility")]
        rest = [k for k in keys if k not in near]
        for key in near + list(rng.choice(rest, size=4, replace=False)):
            data = _with(copy.deepcopy(data0), str(key), base)
            if data is None:
                continue
            try:
                cfg = config_from_dict(data, base_dir=run, source=run / "run_config.yaml")
            except ViewselError:
                continue  # the changed value is out of its range: nothing to run
            fresh = manifest_is_fresh(manifest, cfg.section(stage.name), cfg=cfg)
            if any(str(key) == r or str(key).startswith(f"{r}.") for r in reads):
                assert not fresh, (stage.name, key)  # a key it read, changed
            if not fresh:  # (a key may also reach a recorded value it derives, as camera.sensor reaches fov_h)
                checked_stale += 1
                continue
            run_stage(stage, op, cfg)  # up to date, yet run anyway: the files must not change
            assert _outputs(op, stage) == before, (stage.name, key)
            checked_fresh += 1
        run_stage(stage, op, base)  # the record back as it was
    assert checked_fresh >= 30 and checked_stale >= 30, (checked_fresh, checked_stale)


def _manifests(run) -> dict:
    return {p.relative_to(run).as_posix(): read_json(p, "manifest") for p in sorted(run.rglob("*.manifest.json"))}


@pytest.mark.parametrize("key", ["simulate.workers", "allocate.picture", "sample_poses.n_poses",
                                 "visibility.epsilon", "filter.c_single", "plan.ik_seeds"])
def test_run_all_after_a_change_re_runs_the_stages_it_reaches_and_no_other(small_run, tmp_path, cli_runner,
                                                                            cli_app, key):
    # run-all with one key changed: a stage re-runs only when a key it read changed or an input's bytes did
    # (a stage above it that re-ran but wrote the same bytes stops the wave), and afterwards every stage is up to
    # date under the new config; a key that changes no result (simulate.workers) re-runs nothing
    import yaml

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    base = load_config(run / "run_config.yaml")
    data = _with(yaml.safe_load((run / "run_config.yaml").read_text()), key, base)
    before = _manifests(run)
    value = data
    for part in key.split("."):
        value = value[part]
    res = cli_runner.invoke(cli_app, ["run-all", str(small_run.config), "--out", str(run),
                                      "--set", f"{key}={yaml.safe_dump(value, default_flow_style=True).strip()}",
                                      "--set", "summarize.pictures=false"])  # summarize keeps no manifest
    assert res.exit_code == 0, res.output
    after = _manifests(run)
    assert after.keys() == before.keys()
    cfg = load_config(run / "run_config.yaml")
    ran = []
    for rel, new in after.items():
        old = before[rel]
        assert manifest_is_fresh(run / rel, {}, cfg=cfg), rel
        if new == old:
            continue
        ran.append(new["stage"])
        changed_reads = [k for k in new["reads"] if new["reads"][k] != old["reads"].get(k)]
        old_inputs = {e["path"]: e["sha256"] for e in old["inputs"]}
        changed_inputs = [e["path"] for e in new["inputs"] if old_inputs.get(e["path"]) != e["sha256"]]
        assert changed_reads or changed_inputs, (key, rel, "re-ran with nothing it reads changed")
    if key in ("simulate.workers", "plan.ik_seeds"):
        # plan.ik_seeds seeds the numeric IK only, which the KR60-3's closed form leaves unread
        assert ran == []
    else:
        assert ran, key  # each of the others is read by some stage


def test_a_run_folder_reached_through_a_link_records_paths_inside_it_relative(tmp_path):
    """extract-bim lands its files in the resolved folder, but its manifest names them from the folder as given,
    so the run stays fresh when it is moved or reached another way."""
    from pathlib import Path

    from viewsel.run.provenance import is_fresh
    from viewsel.run.registry import stage

    repo = Path(__file__).resolve().parents[1]
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real", target_is_directory=True)
    bim = tmp_path / "scene.yaml"
    shutil.copy(repo / "src" / "viewsel" / "examples" / "bim" / "case_study.yaml", bim)
    shutil.copytree(repo / "src" / "viewsel" / "examples" / "bim" / "meshes", tmp_path / "meshes")
    cfg = config_from_dict({"bim": bim.name}, base_dir=tmp_path)
    run_stage(stage("extract-bim"), tmp_path / "link" / "run", cfg)
    manifest = read_json(tmp_path / "real" / "run" / "bim" / "extract-bim.manifest.json", "manifest")
    outputs = [e["path"] for e in manifest["outputs"]]
    assert "scene.json" in outputs and "env_ogm.npz" in outputs and not [p for p in outputs if p.startswith(("/", ".."))]
    for way in ("link", "real"):
        assert is_fresh(stage("extract-bim"), tmp_path / way / "run", cfg), way
    shutil.move(tmp_path / "real" / "run", tmp_path / "moved")
    assert is_fresh(stage("extract-bim"), tmp_path / "moved", cfg)


def test_a_single_stage_refuses_a_key_an_earlier_stage_read_or_cascades(small_run, tmp_path, cli_runner, cli_app):
    """One run describes one camera: a single op stage run with a --set of a key an earlier stage of the op (or
    plan) read is refused in one line naming those stages; --cascade runs the op's ones again first."""
    import json

    import yaml

    run = tmp_path / "run"
    shutil.copytree(small_run.run_dir, run)
    op = run / "ops" / "02_place_T1"
    base = load_config(run / "run_config.yaml")
    leaves = set(_leaf_keys(RunConfig))
    names = [s.name for s in OP_STAGES]
    checked = 0
    for s in OP_STAGES:
        if not s.enabled(base) or s.name == "sample-poses":
            continue
        for e in OP_STAGES[:names.index(s.name)]:
            if not e.enabled(base):
                continue
            reads = json.loads(e.manifest_path(op).read_text())["reads"]
            for key in sorted(k for k in reads if k in leaves)[:3]:
                data = _with({}, key, base)
                if data is None:
                    continue
                node = data
                for part in key.split(".")[:-1]:
                    node = node[part]
                value = yaml.safe_dump(node[key.split(".")[-1]], default_flow_style=True).strip().removesuffix("...")
                res = cli_runner.invoke(cli_app, [s.name, str(op), "--set", f"{key}={value.strip()}"])
                lines = res.output.strip().splitlines()
                if res.exit_code == 2 and f"key '{key}'" in res.output:
                    continue  # the changed value is out of its range: the config itself refuses it
                assert res.exit_code == 2 and len(lines) == 1, (s.name, key, res.output)
                assert f"{e.name} read" in lines[0] and key.split(".")[-1] in lines[0], (s.name, key, lines[0])
                checked += 1
    assert checked >= 10, checked
    before = (op / "candidates.npz").read_bytes()
    res = cli_runner.invoke(cli_app, ["visibility", str(op), "--set", "filter.c_single=0.45", "--cascade"])
    assert res.exit_code == 0, res.output
    assert (op / "candidates.npz").read_bytes() != before  # filter ran again, then optimize, then visibility
    assert json.loads((op / "filter.manifest.json").read_text())["reads"]["filter.c_single"] == 0.45
