"""Tests of the committed run configs: the paper's values written out, one config per scenario, a lossless dump."""

from pathlib import Path

import pytest
import yaml

from viewsel.config.load import config_from_dict, dump_config, load_config
from viewsel.io.errors import ViewselError

REPO = Path(__file__).resolve().parents[1]
CASE = REPO / "src" / "viewsel" / "examples" / "case_study.yaml"
SCENARIOS = ["Sp-1", "Sp-2", "Sp-3", "Se-1", "Se-2", "P-1", "P-2", "P-3", "L-1", "L-2"]

# (section, key) -> the paper's value (§5 and Table 2)
PAPER_VALUES = {
    ("sample_poses", "n_poses"): 800,
    ("filter", "c_single"): 0.5,
    ("filter", "c_single_target"): 0.4,
    ("optimize", "population"): 200,
    ("optimize", "generations"): 70,
    ("optimize", "coverage_threshold"): 0.97,
    ("camera", "fov_h_deg"): 69.4,  # the colour camera's view (docs/results.md: "The camera model")
    ("camera", "fov_v_deg"): 42.5,
    ("camera", "far"): 10.0,
}
DESIGN_DEFAULTS = {
    ("sample_poses", "alpha_threshold_deg"): 40.0,
    ("extract_bim", "voxel_size"): 0.05,
    ("visibility", "epsilon"): 0.10,
    ("plan", "object_points"): 500,
    ("camera", "near"): 0.28,
}


def _all_configs():
    return [CASE] + [REPO / "src" / "viewsel" / "examples" / "scenarios" / f"{n}.yaml" for n in SCENARIOS]


@pytest.mark.parametrize("path", _all_configs(), ids=lambda p: p.stem)
def test_config_writes_the_paper_values_out_with_a_comment_each(path):
    raw = yaml.safe_load(path.read_text())
    lines = path.read_text().splitlines()
    for (section, key), value in {**PAPER_VALUES, **DESIGN_DEFAULTS}.items():
        assert raw[section][key] == value, (section, key)
    for (section, key), _ in PAPER_VALUES.items():
        line = next(ln for ln in lines if ln.strip().startswith(f"{key}:"))
        assert "# paper" in line, line
    assert len(raw["robots"]["supervising"]["fleet"]) == 2  # N = 2 supervising robots
    cfg = load_config(path)
    assert cfg.sample_poses.n_poses == 800 and cfg.robots.supervising.n_robots == 2
    assert not Path(raw["bim"]).is_absolute() and cfg.bim_path.exists()
    assert cfg.run_name == path.stem
    assert "base_position" in raw["robots"]["construction"] and "base_yaw_deg" in raw["robots"]["construction"]


def test_every_scenario_has_a_config_and_nothing_else_is_there():
    found = sorted(p.stem for p in (REPO / "src" / "viewsel" / "examples" / "scenarios").glob("*.yaml"))
    assert found == sorted(SCENARIOS)


def test_dumped_config_loads_back_the_same(tmp_path):
    cfg = load_config(CASE)
    out = tmp_path / "deep" / "run_config.yaml"
    dump_config(cfg, out)
    back = load_config(out)
    assert back.bim_path.resolve() == cfg.bim_path.resolve()
    a, b = cfg.model_dump(mode="json"), back.model_dump(mode="json")
    a.pop("bim"), b.pop("bim"), a.pop("name"), b.pop("name")
    assert a == b and back.run_name == "case_study"


def test_config_errors_name_the_key():
    with pytest.raises(ViewselError, match="reach_radus"):
        config_from_dict({"bim": "x.3dm", "extract_bim": {"reach_radus": 2.0}})
    with pytest.raises(ViewselError, match="voxel_size"):
        config_from_dict({"bim": "x.3dm", "extract_bim": {"voxel_size": -1}})


@pytest.mark.parametrize("data, hint", [
    ({"optimize": {"methd": "exact"}}, "'optimize.methd' (did you mean 'method'?)"),
    ({"robots": {"supervising": {"fleet": [{"id": "a", "strat": [0, 0]}]}}}, "(did you mean 'start'?)"),
    ({"visiblity": {}}, "(did you mean 'visibility'?)"),
])
def test_a_misspelt_key_gets_the_closest_key_of_its_section(data, hint):
    with pytest.raises(ViewselError) as e:
        config_from_dict({"bim": "x.3dm", **data})
    assert hint in str(e.value)


def test_a_key_like_nothing_gets_no_guess():
    with pytest.raises(ViewselError) as e:
        config_from_dict({"bim": "x.3dm", "filter": {"zzzz": 1}})
    assert "did you mean" not in str(e.value) and "unknown key 'filter.zzzz'" in str(e.value)


def test_overrides_set_nested_keys_with_yaml_values():
    from viewsel.config.load import apply_overrides

    data = {"bim": "x.3dm", "filter": {"c_single": 0.5}}
    out = apply_overrides(data, ["filter.c_single=0.4", "optimize.method=exact", "seed=7",
                                 "sample_poses.operable_area=[[[0, 0], [1, 0], [1, 1]]]", "simulate.enabled=false"])
    assert data == {"bim": "x.3dm", "filter": {"c_single": 0.5}}  # the input is left as it was
    cfg = config_from_dict(out)
    assert cfg.filter.c_single == 0.4 and cfg.optimize.method == "exact" and cfg.seed == 7
    assert cfg.sample_poses.operable_area == [[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]] and cfg.simulate.enabled is False
    with pytest.raises(ViewselError, match="is not a section"):
        apply_overrides(data, ["bim.file=y.3dm"])
    with pytest.raises(ViewselError, match="dotted key"):
        apply_overrides(data, ["filter..c_single=1"])


def test_optimize_objectives_default_to_the_papers_two_and_extend_in_order():
    cfg = config_from_dict({"bim": "x.3dm"})
    assert cfg.optimize.objectives == ["coverage", "distance"] and cfg.optimize.visibility_objective is False
    # left out of the dump when default, so a default run's optimize manifest is what it was before the key
    assert "objectives" not in cfg.model_dump(mode="json")["optimize"]
    assert "objectives" not in cfg.section("optimize")["optimize"]
    cfg = config_from_dict({"bim": "x.3dm", "optimize": {"objectives": ["coverage", "distance", "distance_variance",
                                                                        "visibility"]}})
    assert cfg.optimize.objectives == ["coverage", "distance", "distance_variance", "visibility"]
    assert cfg.optimize.visibility_objective is True  # it says whether visibility is among them
    assert cfg.section("optimize")["optimize"]["objectives"] == cfg.optimize.objectives
    assert "visibility" in cfg.section("optimize")  # optimize casts rays then


def test_the_deprecated_visibility_objective_adds_visibility():
    cfg = config_from_dict({"bim": "x.3dm", "optimize": {"visibility_objective": True}})
    assert cfg.optimize.objectives == ["coverage", "distance", "visibility"]
    cfg = config_from_dict({"bim": "x.3dm", "optimize": {"visibility_objective": True,
                                                         "objectives": ["coverage", "distance", "distance_variance"]}})
    assert cfg.optimize.objectives == ["coverage", "distance", "distance_variance", "visibility"]
    from viewsel.config.load import config_schema

    props = config_schema()["$defs"]["OptimizeConfig"]["properties"]
    assert "Deprecated" in props["visibility_objective"]["description"]
    assert "distance_variance" in props["objectives"]["description"]


def test_non_default_objectives_dump_and_load_back(tmp_path):
    cfg = load_config(CASE, ["optimize.objectives=[coverage, distance, distance_variance]"])
    dump_config(cfg, tmp_path / "run_config.yaml")
    back = load_config(tmp_path / "run_config.yaml")
    assert back.optimize.objectives == ["coverage", "distance", "distance_variance"]
    assert back.section("optimize") == cfg.section("optimize")


@pytest.mark.parametrize("objectives, says", [
    (["coverage", "distance", "sharpness"], "key 'optimize.objectives[2]': Input should be 'coverage', 'distance', "
                                            "'visibility', 'distance_variance' or 'travel' (got 'sharpness')"),
    (["coverage"], "must start with coverage, distance"),
    (["distance", "coverage", "visibility"], "must start with coverage, distance"),
    (["coverage", "distance", "distance_variance", "distance_variance"], "names an objective twice"),
    ("coverage", "key 'optimize.objectives': Input should be a valid list"),
])
def test_a_bad_objective_list_is_one_clear_line(objectives, says):
    with pytest.raises(ViewselError) as e:
        config_from_dict({"bim": "x.3dm", "optimize": {"objectives": objectives}})
    assert says in str(e.value) and "\n" not in str(e.value)
