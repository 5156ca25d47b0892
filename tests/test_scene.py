"""Tests for clcot_kit.sim.scene: the JSON round trip; bad house files named by file and field."""

from __future__ import annotations

import json
import re

import pytest

from clcot_kit.core.config import get_preset
from clcot_kit.sim.house import load_scene
from clcot_kit.sim.scene import Scene

TINY = get_preset("tiny")


@pytest.fixture(scope="module")
def house() -> dict:
    return json.loads(load_scene("house_000", TINY).to_json())


def test_round_trip_is_byte_exact(tmp_path, house):
    text = load_scene("house_000", TINY).to_json()
    assert Scene.from_json(text).to_json() == text
    path = tmp_path / "house_000.json"
    path.write_text(text, encoding="utf-8-sig")  # as a spreadsheet-era editor might save it
    assert Scene.load(path).to_json() == text


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(width="wide"), "field 'width' must be a finite number, got 'wide'"),
        (lambda d: d.pop("depth"), "missing field 'depth'"),
        (lambda d: d.update(seed=1.5), "field 'seed' must be an integer, got 1.5"),
        (lambda d: d.update(rooms={}), "field 'rooms' must be a list"),
        (lambda d: d["rooms"][1].pop("x1"), "missing field 'rooms[1].x1'"),
        (
            lambda d: d["rooms"][0].update(floor_color=[1, 2]),
            "'rooms[0].floor_color' must be an RGB",
        ),
        (lambda d: d["doors"][0].update(room_a="0"), "'doors[0].room_a' must be an integer"),
        (lambda d: d["boxes"][3].update(z1=None), "'boxes[3].z1' must be a finite number"),
        (
            lambda d: d["boxes"][3].update(colour=[0, 0, 0]),
            "unknown field(s) ['boxes[3].colour']",
        ),
        (lambda d: d["boxes"][2].update(box_id=7), "boxes[2] has box_id 7"),
        (lambda d: d["boxes"][2].update(kind="door"), "kind 'door'"),
        (lambda d: d.update(schema_version=9), "field 'schema_version' is 9"),
        (lambda d: d.update(meta=[]), "field 'meta' must be a JSON object"),
        (lambda d: d.update(schema_version=1), "is 1; this kit reads version 2 (version 2 added"),
        (lambda d: d["lighting"].update(tint=[1, 1]), "'lighting.tint' must be a list of 3"),
        (lambda d: d["lighting"].update(intensity="dim"), "'lighting.intensity' must be a finite"),
        (lambda d: d["lighting"].update(room_gain=[1.0]), "'lighting.room_gain' has 1 values"),
        (lambda d: d["lighting"].update(intensity=-1), "'lighting' has a negative factor"),
        (lambda d: d["boxes"][5].update(pattern=3), "'boxes[5].pattern' must be a string"),
    ],
)
def test_bad_fields_are_named_with_the_file(tmp_path, house, change, message):
    bad = json.loads(json.dumps(house))
    change(bad)
    path = tmp_path / "house_000.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: .*{re.escape(message)}"):
        Scene.load(path)
    with pytest.raises(ValueError, match=f"^scene: .*{re.escape(message)}"):  # no file: says so
        Scene.from_dict(bad)


def test_unreadable_files_are_named(tmp_path):
    with pytest.raises(ValueError, match="scene file .*missing.json does not exist"):
        Scene.load(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text('{"scene_id": "house_000",\n "width": }')
    with pytest.raises(ValueError, match=f"^{broken}:2: not valid JSON"):
        Scene.load(broken)
    with pytest.raises(ValueError, match="a scene must be a JSON object, got list"):
        Scene.from_json("[]", where="x.json")
