from __future__ import annotations

import re
from dataclasses import replace

import pytest

from clcot_kit.core.config import PRESETS, check_house_config, get_preset


def test_presets_differ_only_where_documented():
    tiny, small, paper = (get_preset(n) for n in PRESETS)
    assert (paper.camera.height, paper.camera.width) == (480, 640)
    assert paper.splits.n_train_scenes == 56 and paper.splits.n_val_scenes == 11
    assert paper.splits.subset_sizes == (28, 40, 56)
    assert paper.house.max_rooms == 14 and paper.house.min_rooms == 7
    assert small.agent == tiny.agent == paper.agent  # the embodiment is the paper's everywhere
    assert small.agent.radius == 0.18 and small.agent.forward_step == 0.25
    assert small.camera.hfov == 79.0 and small.task.max_steps == 500


def test_env_variable_selects_preset(monkeypatch):
    monkeypatch.setenv("CLCOT_PRESET", "tiny")
    assert get_preset().name == "tiny"


def test_unknown_preset_names_allowed_values():
    with pytest.raises(ValueError, match="allowed values: tiny, small, paper"):
        get_preset("huge")


@pytest.mark.parametrize(
    "section, field, value, message",
    [
        ("camera", "height", -4, "camera.height"),
        ("agent", "radius", 0.0, "agent.radius"),
        ("house", "min_room_size", -1.0, "house.min_room_size"),
        ("nav", "cell_size", 0.1, "nav.cell_size"),
        ("camera", "min_depth", 6.0, "camera.min_depth"),
    ],
)
def test_bad_values_are_named(section, field, value, message):
    base = get_preset("tiny")
    bad = replace(getattr(base, section), **{field: value})
    with pytest.raises(ValueError, match=message):
        get_preset("tiny", **{section: bad})


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("min_rooms", 1, "house.min_rooms = 1 is not allowed (>= 2 (the hallway and one room))"),
        ("door_width", 0.3, "house.door_width = 0.3 is not allowed (> 0.53 m so the agent fits"),
        ("wall_height", 0.5, "house.wall_height = 0.5 is not allowed (> the agent height 0.88 m)"),
        ("furniture_fill", float("nan"), "house.furniture_fill = nan must be a finite number"),
    ],
)
def test_house_rules_fail_when_the_preset_is_made(field, value, message):
    """The house rules live in core (check_house_config), so get_preset fails before any house."""
    bad = replace(get_preset("tiny").house, **{field: value})
    with pytest.raises(ValueError) as err:
        get_preset("tiny", house=bad)
    assert str(err.value).startswith(message)
    with pytest.raises(ValueError, match=re.escape(message)):
        check_house_config(bad)


def test_house_rules_use_the_presets_agent():
    agent = replace(get_preset("tiny").agent, radius=0.3)  # needs doors wider than 0.77 m
    house = replace(get_preset("tiny").house, door_width=0.75)
    check_house_config(house)  # fine for the default body
    with pytest.raises(ValueError, match=r"house.door_width = 0.75 is not allowed \(> 0.77 m"):
        get_preset("tiny", agent=agent, house=house)


def test_unknown_override_is_named():
    with pytest.raises(ValueError, match="unknown preset field"):
        get_preset("tiny", colour="red")


def test_annotation_configs_are_checked_by_name():
    base = get_preset("tiny")
    # answerer and variant names are checked against their registries when annotation starts
    # (tests/test_answerers.py), so a preset may name an answerer registered later
    assert get_preset("tiny", annotate=replace(base.annotate, p2="gpt")).annotate.p2 == "gpt"
    with pytest.raises(ValueError, match=r"confidence.beta = 2 is not allowed"):
        get_preset("tiny", confidence=replace(base.confidence, beta=2))
    with pytest.raises(ValueError, match="export_dataset = 'val' is not one of"):
        get_preset("tiny", annotate=replace(base.annotate, export_dataset="val"))
    with pytest.raises(ValueError, match="DetectorConfig.miss_far must be in"):
        replace(base.detector, miss_far=1.5)
