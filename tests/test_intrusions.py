"""Intrusions as data (src/viewsel/adapt/intrusions.py): the formats, their windows, what each kind hides, and one
clear line for every bad entry."""

import json

import numpy as np
import pytest

from viewsel.adapt import intrusions
from viewsel.io.errors import ViewselError
from viewsel.io.files import write_ply

T = np.linspace(0.0, 9.9, 100)
"""An op's trajectory clock: 100 states, 0.1 s apart."""
CAMERA = np.array([0.0, 0.0, 1.0])
TARGET = np.array([4.0, 0.0, 1.0])


def _one(obj, tmp_path=None):
    return intrusions.parse_intrusion(obj, "test", tmp_path or ".")


def test_a_worker_walking_across_the_sight_line_hides_it_only_while_on_it():
    worker = _one({"kind": "person", "id": "w1", "path": [[2.0, -3.0], [2.0, 3.0]], "states": [30, 80]})
    assert worker.window(T) == (30, 80)
    hidden = [bool(worker.blocks(CAMERA, TARGET, s, T)[0]) for s in range(100)]
    # the foot crosses y = 0 half-way through the window, at state 55; radius 0.25 over 6 m in 50 states
    assert hidden[55] and not hidden[29] and not hidden[81] and not hidden[30] and not hidden[80]
    on = [s for s in range(100) if hidden[s]]
    assert on == list(range(on[0], on[-1] + 1)) and 52 <= on[0] <= 54 and 56 <= on[-1] <= 58
    np.testing.assert_allclose(worker.foot(55, T), [2.0, 0.0], atol=1e-9)


def test_a_standing_worker_and_the_window_by_time():
    worker = _one({"kind": "person", "id": "w", "path": [[2.0, 0.0]], "times": [1.0, 2.05]})
    assert worker.window(T) == (10, 20)
    assert worker.blocks(CAMERA, TARGET, 15, T)[0] and not worker.blocks(CAMERA, TARGET, 21, T)[0]
    # a short worker stands below a sight line at 2.5 m
    low = _one({"kind": "person", "id": "w", "path": [[2.0, 0.0]], "height": 1.6})
    assert not low.blocks([0, 0, 2.5], [4, 0, 2.5], 5, T)[0] and low.blocks(CAMERA, TARGET, 5, T)[0]
    assert low.window(T) == (0, 99)  # no window: the whole op
    late = _one({"kind": "box", "id": "b", "center": [2, 0, 1], "size": [1, 1, 1], "times": [20.0, 30.0]})
    assert late.window(T) == (1, 0) and not late.active(T).any()


def test_a_pallet_and_a_cloud_hide_what_lies_behind_them(tmp_path):
    pallet = _one({"kind": "box", "id": "p", "center": [2.0, 0.0, 0.6], "size": [1.2, 0.8, 1.2],
                   "yaw_deg": 90, "states": [40, 99]})
    assert pallet.blocks(CAMERA, TARGET, 40, T)[0] and not pallet.blocks(CAMERA, TARGET, 39, T)[0]
    assert not pallet.blocks([0, 0, 1.5], [4, 0, 1.5], 50, T)[0]  # over it
    wall = np.column_stack([np.full(200, 2.0), np.repeat(np.linspace(-1, 1, 20), 10), np.tile(np.linspace(0, 2, 10), 20)])
    np.save(tmp_path / "seen.npy", wall)
    write_ply(tmp_path / "seen.ply", wall)
    for name in ("seen.npy", "seen.ply"):
        cloud = _one({"kind": "points", "id": "c", "file": name, "radius": 0.15}, tmp_path)
        assert cloud.points.shape == (200, 3)
        assert cloud.blocks(CAMERA, TARGET, 0, T)[0] and not cloud.blocks([0, 0, 1], [1.5, 0, 1], 0, T)[0]


def test_files_in_yaml_and_json_lines_with_a_leave(tmp_path):
    (tmp_path / "site.yaml").write_text(
        "intrusions:\n"
        "  - {kind: person, id: w1, path: [[0, 0], [1, 1]], states: [0, 10]}\n"
        "  - {kind: box, id: pallet, center: [1, 2, 0.5], size: [1.2, 0.8, 1.0]}\n")
    found = intrusions.load_intrusions(tmp_path / "site.yaml")
    assert [(i.kind, i.id) for i in found] == [("person", "w1"), ("box", "pallet")]
    lines = [json.dumps({"kind": "person", "id": "w1", "path": [[0, 0]]}), "", "# a comment",
             json.dumps({"kind": "box", "id": "b", "center": [0, 0, 0], "size": [1, 1, 1]}), '{"leave": "w1"}']
    (tmp_path / "events.jsonl").write_text("\n".join(lines) + "\n")
    assert [i.id for i in intrusions.load_intrusions(tmp_path / "events.jsonl")] == ["b"]
    assert intrusions.parse_line('{"leave": "b"}', "stdin line 1") == intrusions.Leave("b")
    assert intrusions.parse_line('{"leave": "b", "at": 40}', "stdin line 1") == intrusions.Leave("b", 40)
    assert intrusions.parse_line("   ", "stdin line 2") is None


@pytest.mark.parametrize("obj, words", [
    ({"kind": "robot", "id": "x"}, ["`kind` is 'robot'", "person, box, points"]),
    ([1, 2], ["a mapping with `kind`"]),
    ({"kind": "person", "id": "w", "path": []}, ["path", "at least 1"]),
    ({"kind": "person", "id": "w", "path": [[0, 0]], "radius": -1}, ["radius", "greater than 0"]),
    ({"kind": "person", "id": "w", "path": [[0, 0]], "radius": 1.0, "height": 1.5}, ["less than twice the radius"]),
    ({"kind": "person", "id": "w", "path": [[0, 0]], "states": [5, 2]}, ["run forward"]),
    ({"kind": "person", "id": "w", "path": [[0, 0]], "states": [0, 2], "times": [0, 1]}, ["not both"]),
    ({"kind": "box", "id": "b", "center": [0, 0], "size": [1, 1, 1]}, ["center", "at least 3"]),
    ({"kind": "box", "id": "b", "center": [0, 0, 0], "size": [1, 1, 1], "colour": "red"}, ["colour", "extra"]),
    ({"kind": "points", "id": "c", "file": "nowhere.npy"}, ["nowhere.npy not found"]),
    ({"kind": "box", "center": [0, 0, 0], "size": [1, 1, 1]}, ["id", "required"]),
])
def test_a_bad_intrusion_is_one_line_naming_the_entry_and_the_key(obj, words, tmp_path):
    with pytest.raises(ViewselError) as e:
        intrusions.parse_intrusion(obj, "site.yaml, entry 3", tmp_path)
    text = str(e.value)
    assert "\n" not in text and text.startswith("site.yaml, entry 3: ") and all(w in text for w in words), text


def test_bad_files_are_one_line_too(tmp_path):
    (tmp_path / "bad.yaml").write_text("intrusions: [ {kind: box\n")
    (tmp_path / "twice.yaml").write_text("- {kind: box, id: a, center: [0, 0, 0], size: [1, 1, 1]}\n"
                                         "- {kind: box, id: a, center: [1, 0, 0], size: [1, 1, 1]}\n")
    (tmp_path / "bad.jsonl").write_text('{"kind": "box", "id": "a", "center": [0, 0, 0], "size": [1, 1, 1]}\n{oops\n')
    np.save(tmp_path / "flat.npy", np.zeros((4, 2)))
    (tmp_path / "cloud.yaml").write_text("- {kind: points, id: c, file: flat.npy}\n")
    for name, words in (("bad.yaml", "broken YAML at line"), ("twice.yaml", "two intrusions are called 'a'"),
                        ("bad.jsonl", "bad.jsonl:2: not a JSON object"), ("cloud.yaml", "give (n, 3) finite"),
                        ("missing.yaml", "missing.yaml")):
        with pytest.raises(ViewselError) as e:
            intrusions.load_intrusions(tmp_path / name)
        assert words in str(e.value) and "\n" not in str(e.value), (name, str(e.value))
