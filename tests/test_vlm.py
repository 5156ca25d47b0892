"""The compact VLM, its tokenizer and chat encoding: a real InternVL built offline, answers
supervised exactly, save/load round trips, clear errors for bad checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from clcot_kit.core.config import get_preset
from clcot_kit.training.chat import (
    BLOCKED,
    IGNORE,
    encode,
    history_codes,
    history_text,
    questions,
    with_history,
)
from clcot_kit.training.model import (
    build_vlm,
    image_placeholder,
    image_tokens,
    load_vlm,
    pixel_values,
)
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary, unknown_words

CFG = get_preset("tiny").vlm
CONVERSATION = [
    {"from": "human", "value": "<image>\nWhich objects do you see?"},
    {"from": "gpt", "value": "I see a sofa on the left, about 2.8 m away."},
    {"from": "human", "value": "Which action do you take now?"},
    {"from": "gpt", "value": "turn_left"},
]


@pytest.fixture(scope="module")
def tok():
    return build_tokenizer(
        build_vocabulary([t["value"] for t in CONVERSATION] + questions("hcot", "bed"))
    )


def test_the_model_is_internvl_with_the_configured_image_tokens(tok):
    model = build_vlm(CFG, tok)
    assert type(model).__name__ == "InternVLForConditionalGeneration"
    assert model.config.image_seq_length == image_tokens(CFG) == 4  # (64 / 16)^2 / 4
    assert image_tokens(get_preset("small").vlm) == 16
    ids = encode(tok, CONVERSATION, image_placeholder(model.config)).input_ids
    logits = model(
        input_ids=torch.tensor([ids]),
        pixel_values=pixel_values(np.zeros((1, 64, 64, 3), np.uint8), 64),
    ).logits
    assert logits.shape == (1, len(ids), len(tok))


def test_labels_cover_exactly_the_answers(tok):
    enc = encode(tok, CONVERSATION, "<img></img>")
    supervised = [i for i, label in zip(enc.input_ids, enc.labels, strict=True) if label != IGNORE]
    words = tok.convert_ids_to_tokens(supervised)
    assert words == [*"I see a sofa on the left , about 2 . 8 m away .".split(), "<|im_end|>",
                     "turn_left", "<|im_end|>"]  # fmt: skip
    assert tok.convert_ids_to_tokens(enc.input_ids[enc.action_position]) == "turn_left"
    assert not unknown_words(tok, [t["value"] for t in CONVERSATION])
    assert unknown_words(tok, ["a zebra"]) == ["zebra"]


def test_history_is_written_after_the_image_line():
    assert history_text([1, 2], 4) == "Your last 4 actions: none, none, move_forward, turn_left."
    assert history_text([1, 2, 3, 0, 5], 2) == "Your last 2 actions: stop, look_down."
    conv = with_history(CONVERSATION, [3], 2)
    assert conv[0]["value"].startswith("<image>\nYour last 2 actions: none, turn_right. Which")
    assert with_history(CONVERSATION, [3], 0) == CONVERSATION
    assert CONVERSATION[0]["value"] == "<image>\nWhich objects do you see?"  # not mutated


def test_a_forward_step_that_came_up_short_is_written_blocked():
    poses = [(0, 0), (0.25, 0), (0.25, 0), (0.3, 0.05), (0.3, 0.05)]  # moved, 0, 0.07 m, turned
    codes = history_codes([1, 1, 1, 2], poses, forward_step=0.25)
    assert codes == [1, BLOCKED, BLOCKED, 2]
    assert history_text(codes, 3) == (
        "Your last 3 actions: move_forward blocked, move_forward blocked, turn_left."
    )
    assert history_codes([1, 1], poses[:2], 0.25) == [1, 1]  # the last step's result unknown yet


def test_save_then_load_gives_identical_logits(tok, tmp_path):
    model = build_vlm(CFG, tok)
    model.save_pretrained(tmp_path)
    tok.save_pretrained(tmp_path)
    assert (tmp_path / "model.safetensors").is_file()
    loaded, tok2 = load_vlm(tmp_path)
    ids = torch.tensor([encode(tok2, CONVERSATION, image_placeholder(loaded.config)).input_ids])
    pv = pixel_values(np.random.default_rng(0).integers(0, 255, (1, 64, 64, 3), dtype=np.uint8), 64)
    with torch.no_grad():
        assert torch.equal(
            model(input_ids=ids, pixel_values=pv).logits,
            loaded(input_ids=ids, pixel_values=pv).logits,
        )
    assert tok2.chat_template == tok.chat_template


def test_bad_checkpoints_are_named(tok, tmp_path):
    with pytest.raises(ValueError, match="not a model folder"):
        load_vlm(tmp_path / "nowhere")
    (tmp_path / "config.json").write_text("{oops")
    with pytest.raises(ValueError, match="config.json: not valid JSON"):
        load_vlm(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "llama"}))
    with pytest.raises(ValueError, match="model_type is 'llama'"):
        load_vlm(tmp_path)


def test_image_size_must_fold_into_tokens():
    from dataclasses import replace

    with pytest.raises(ValueError, match="vlm.image_size"):
        image_tokens(replace(CFG, image_size=72))
