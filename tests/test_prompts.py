"""Prompt templates: every variant renders and parses back; bad files are named."""

from __future__ import annotations

import shutil

import pytest

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.hcot import free_text
from clcot_kit.hcot import prompts as pr


def _fields(action: str) -> dict[str, str]:
    kinds = pr.load_suggestions()
    return {
        "target": "bed",
        "objects": "a cushion on the left, about 1.2 m away",
        "room_sentence": "seeing a cushion suggests a bedroom (probability 0.61)",
        "relevance_sentence": "a cushion is likely near a bed (relevance 0.80)",
        "plausible_sentence": "yes, a bedroom is a plausible place for a bed (probability 0.98)",
        "suggestion": pr.render_suggestion(kinds["approach_object"], "bed", "cushion", "left"),
        "action": action,
        "actions": pr.allowed_actions_text(),
    }


@pytest.mark.parametrize("variant", pr.variant_names())
@pytest.mark.parametrize("action", ACTION_NAMES)
def test_every_template_renders_and_parses_back_to_its_action(variant, action):
    conversation = pr.render_conversation(pr.load_template(variant), _fields(action))
    assert [t["from"] for t in conversation[:2]] == ["human", "gpt"]
    assert sum(t["value"].count("<image>") for t in conversation) == 1
    assert conversation[0]["value"].startswith("<image>\n")
    assert pr.parse_action(conversation[-1]["value"]) == ACTION_NAMES.index(action)


def test_hcot_has_three_perception_then_three_planning_rounds():
    assert pr.load_template("hcot").rounds == ("P1", "P2", "P3", "L1", "L2", "L3")
    assert pr.load_template("standard_cot").rounds == ("CoT", "L3")
    assert pr.load_template("pure_text").rounds == ("L3",)


def test_every_suggestion_parses_back_from_a_sentence():
    kinds = pr.load_suggestions()
    for kind in kinds.values():
        sides = pr.SIDES if "{side}" in kind.phrase else ("",)
        for side in sides:
            obj = "cushion" if "{obj}" in kind.phrase else ""
            text = f"I should {pr.render_suggestion(kind, 'tv_monitor', obj, side)}."
            parsed = pr.parse_suggestion(text)
            assert parsed == {"kind": kind.name, "side": side, "obj": obj, "target": "tv_monitor"}


def test_parsers_read_free_text():
    assert pr.parse_action("I will Move Forward now") == 1
    assert pr.parse_action("turn left, no, turn_right") == 3  # the last one named counts
    assert pr.parse_action("keep calm") is None
    assert free_text.parse_room("this looks like a living_room or a kitchen") == "living_room"
    assert free_text.parse_categories("a sofa next to a tv_monitor and a sofa") == [
        "sofa",
        "tv_monitor",
    ]
    assert free_text.parse_yes_no("Yes, a bedroom is plausible") is True
    assert free_text.parse_yes_no("no") is False and free_text.parse_yes_no("maybe") is None
    assert pr.parse_suggestion("word salad") is None
    assert pr.parse_suggestion("approach the door on the left") is None  # not a category
    assert free_text.parse_room("the living room, I think") == "living_room"  # models write spaces
    assert free_text.parse_categories("a tv monitor and a chest of drawers") == [
        "tv_monitor",
        "chest_of_drawers",
    ]


def test_object_and_relevance_answers_parse_back():
    text = (
        "I see a sofa on the left, about 2.1 m away; a tv_monitor straight ahead, about 3.0 m away"
    )
    assert free_text.parse_objects(text + "; and a bed") == [
        ("sofa", "left", 2.1),
        ("tv_monitor", "center", 3.0),
        ("bed", "center", float("inf")),  # named, not placed
    ]
    p3 = "a cushion is likely near a bed (relevance 0.80); "
    p3 += "a sink is unlikely near a bed (relevance 0.10)."
    assert free_text.parse_relevance(p3, ["cushion", "sink", "tv_monitor"]) == {
        "cushion": 0.8,
        "sink": 0.1,
        "tv_monitor": 0.0,
    }
    assert free_text.parse_relevance("a cushion is near; a sink is not", ["cushion", "sink"]) == {
        "cushion": 1.0,
        "sink": 0.0,
    }


def _copy_prompts(tmp_path):
    folder = tmp_path / "prompts"
    shutil.copytree(pr.PROMPTS_DIR, folder)
    return folder


def test_unknown_field_is_named_with_file_and_turn(tmp_path):
    folder = _copy_prompts(tmp_path)
    path = folder / "hcot.toml"
    path.write_text(path.read_text().replace("{room_sentence}", "{room_sentense}"))
    with pytest.raises(
        ValueError, match=r"hcot.toml: turn 2: answer: unknown field.*room_sentense"
    ):
        pr.load_template("hcot", folder)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('round = "P2"', 'round = "P9"', r"turn 2: round = 'P9'; allowed values"),
        ('answer = "{action}"', 'answer = "done"', "last turn must be round 'L3' with {action}"),
        ("<image>\\n", "", "<image> must appear exactly once"),
        ('name = "hcot"', 'name = "hcot', "not valid TOML"),
        ("arranged?", "arranged? {objects}", r"turn 1: question: unknown field.*objects"),
    ],
)
def test_malformed_templates_give_clear_errors(tmp_path, old, new, message):
    folder = _copy_prompts(tmp_path)
    path = folder / "hcot.toml"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ValueError, match=message):
        pr.load_template("hcot", folder)


def test_bad_suggestion_actions_are_named(tmp_path):
    folder = _copy_prompts(tmp_path)
    path = folder / "suggestions.toml"
    path.write_text(path.read_text().replace('agree = ["stop"]', 'agree = ["halt"]'))
    with pytest.raises(ValueError, match=r"\[stop\] agree: \['halt'\] must be a list of action"):
        pr.load_suggestions(str(folder))


def test_missing_phrase_is_named(tmp_path):
    folder = _copy_prompts(tmp_path)
    path = folder / "phrases.toml"
    path.write_text(path.read_text().replace("pair = ", "pairs = "))
    with pytest.raises(ValueError, match=r"\[objects\] is missing 'pair'"):
        pr.load_phrases(str(folder))


def test_unknown_variant_lists_allowed_values():
    with pytest.raises(ValueError, match="allowed values: pure_text, standard_cot, hcot"):
        pr.load_template("cot")


# ---- variants are discovered from the folder ---------------------------------------------------
def test_variants_are_the_files_with_turns_in_table_five_order():
    assert pr.variant_names() == ("pure_text", "standard_cot", "hcot")
    assert [pr.load_template(v).row for v in pr.variant_names()] == [1, 2, 3]


def _add_variant(folder, name="chatty", row=4, extra=""):
    text = (pr.PROMPTS_DIR / "pure_text.toml").read_text()
    text = text.replace('name = "pure_text"', f'name = "{name}"').replace("row = 1", f"row = {row}")
    (folder / f"{name}.toml").write_text(text.replace("Which action", f"{extra}Which action"))


def test_a_new_variant_file_is_a_new_variant(tmp_path):
    folder = _copy_prompts(tmp_path)
    _add_variant(folder, "chatty", row=4, extra="Think about it. ")
    _add_variant(folder, "brief", row=5)  # sorts before chatty by name, after it by row
    assert pr.variant_names(folder) == ("pure_text", "standard_cot", "hcot", "chatty", "brief")
    template = pr.load_template("chatty", folder)
    assert (template.name, template.row) == ("chatty", 4)
    turns = pr.render_conversation(template, _fields("turn_left"))
    assert "Think about it. Which action" in turns[0]["value"] and turns[-1]["value"] == "turn_left"
    with pytest.raises(ValueError, match="unknown variant 'chatty'; allowed values: pure_text, "):
        pr.load_template("chatty")  # not in data/prompts


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("row = 1", "row = 3", r"row = 3 is already hcot.toml's"),
        ("row = 1", 'row = "1"', r"row = '1'; expected a whole number >= 1"),
        ("row = 1", "row = 0", r"row = 0; expected a whole number >= 1"),
        ("row = 1", "", r"row = None; expected"),
        ('name = "pure_text"', 'name = "pure"', r"name = 'pure'; it must be the file's stem"),
        ("description =", "colour = 1\ndescription =", r"unknown key\(s\) \['colour'\]"),
    ],
)
def test_bad_variant_files_are_named(tmp_path, old, new, message):
    folder = _copy_prompts(tmp_path)
    path = folder / "pure_text.toml"
    assert old in path.read_text()
    path.write_text(path.read_text().replace(old, new, 1))
    with pytest.raises(ValueError, match=r"pure_text.toml: " + message):
        pr.variant_names(folder)
