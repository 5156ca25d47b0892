"""Tests for the transformers answerer backend, on tiny random-weight models built offline."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers
from transformers import (
    CLIPImageProcessorPil,
    CLIPVisionConfig,
    LlamaConfig,
    LlavaConfig,
    LlavaForConditionalGeneration,
    LlavaProcessor,
    PreTrainedTokenizerFast,
)

from clcot_kit.core.layout import CATEGORIES, ROOM_TYPES
from clcot_kit.hcot import hf_backend as hf
from clcot_kit.hcot import hf_tiny

CONVERSATION = [
    {"role": "system", "content": "You are a robot searching a house for a bed ."},
    {"role": "user", "content": "I see a sofa and a tv_monitor . Which room is this ?"},
]
OTHERS = [
    [{"role": "user", "content": "Is a toilet likely in the kitchen ?"}],
    [
        {"role": "user", "content": "Where should I go ?"},
        {"role": "assistant", "content": "turn_left"},
        {"role": "user", "content": "and now ?"},
    ],
]
WORDS = set(hf.DEFAULT_VOCAB)


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory):
    return hf.save_tiny_causal_lm(tmp_path_factory.mktemp("tiny_lm"))


@pytest.fixture(scope="module")
def answerer(tiny_folder):
    return hf.TransformersAnswerer(tiny_folder, max_new_tokens=48)


def _vocabulary_words(text: str) -> bool:
    return all(word in WORDS for word in text.split())


# ---- building ------------------------------------------------------------------------------------
def test_tiny_model_builds_deterministically(tmp_path):
    folder = hf.save_tiny_causal_lm(tmp_path / "a", seed=3)
    for name in ("config.json", "model.safetensors", "tokenizer.json", "generation_config.json"):
        assert (folder / name).is_file(), name
    same = hf.save_tiny_causal_lm(tmp_path / "b", seed=3)
    other = hf.save_tiny_causal_lm(tmp_path / "c", seed=4)
    weights = (folder / "model.safetensors").read_bytes()
    assert weights == (same / "model.safetensors").read_bytes()
    assert weights != (other / "model.safetensors").read_bytes()


def test_building_leaves_the_callers_torch_rng_alone(tmp_path):
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    hf.save_tiny_causal_lm(tmp_path / "m")
    assert torch.equal(torch.rand(3), expected)


def test_default_vocabulary_covers_the_navigation_words():
    for word in (*CATEGORIES, *ROOM_TYPES, *hf_tiny.ACTION_WORDS, "yes", "no", "left", "explore"):
        assert word in WORDS, word
    assert len(hf.DEFAULT_VOCAB) == len(WORDS)  # no duplicates


def test_custom_vocabulary_and_its_errors(tmp_path):
    folder = hf.save_tiny_causal_lm(tmp_path / "m", vocab_words=["yes", "no", "yes"])
    lm = hf.TransformersAnswerer(folder, max_new_tokens=8)
    assert len(lm.tokenizer) == len(hf.SPECIAL_TOKENS) + 2
    assert set(lm.answer([{"role": "user", "content": "yes ?"}]).split()) <= {"yes", "no"}
    with pytest.raises(ValueError, match="not single words"):
        hf.save_tiny_causal_lm(tmp_path / "x", vocab_words=["living room"])
    with pytest.raises(ValueError, match="not one string"):
        hf.save_tiny_causal_lm(tmp_path / "x", vocab_words="chair")


# ---- answering -----------------------------------------------------------------------------------
def test_answer_is_deterministic_vocabulary_text(answerer):
    assert not answerer.multimodal and answerer.has_chat_template
    text = answerer.answer(CONVERSATION)
    assert isinstance(text, str) and text == text.strip() and text
    assert _vocabulary_words(text)
    assert answerer.answer(CONVERSATION) == text
    assert hf.TransformersAnswerer(answerer.path).answer(CONVERSATION) == text  # a fresh load too


def test_the_prompt_decides_the_answer(answerer):
    answers = {answerer.answer(c) for c in (CONVERSATION, *OTHERS)}
    assert len(answers) == 3


def test_answer_batch_equals_answer_per_item(answerer):
    conversations = [CONVERSATION, *OTHERS]  # different lengths: left padding is exercised
    assert answerer.answer_batch(conversations) == [answerer.answer(c) for c in conversations]
    assert answerer.answer_batch([]) == []
    with pytest.raises(ValueError, match="2 images for 3 conversations"):
        answerer.answer_batch(conversations, images=[None, None])


def test_text_only_model_ignores_the_image(answerer):
    frame = np.full((12, 16, 3), 200, np.uint8)
    assert answerer.answer(CONVERSATION, frame) == answerer.answer(CONVERSATION)


def test_max_new_tokens_bounds_the_answer(tiny_folder):
    short = hf.TransformersAnswerer(tiny_folder, max_new_tokens=3)
    assert 1 <= len(short.answer(CONVERSATION).split()) <= 3
    with pytest.raises(ValueError, match="max_new_tokens"):
        hf.TransformersAnswerer(tiny_folder, max_new_tokens=0)


def test_plain_prompt_fallback(tiny_folder):
    assert hf.plain_prompt(CONVERSATION[:1] + OTHERS[0]) == (
        "System: You are a robot searching a house for a bed .\n"
        "User: Is a toilet likely in the kitchen ?\nAssistant:"
    )
    lm = hf.TransformersAnswerer(tiny_folder)
    with_template = lm.answer(CONVERSATION)
    lm.tokenizer.chat_template = None
    assert not lm.has_chat_template
    plain = lm.answer(CONVERSATION)
    assert _vocabulary_words(plain) and plain != with_template


def test_bad_messages_are_named(answerer):
    with pytest.raises(ValueError, match="non-empty"):
        answerer.answer([])
    with pytest.raises(ValueError, match="end with the user"):
        answerer.answer([{"role": "user", "content": "hi"}, {"role": "assistant", "content": "x"}])
    with pytest.raises(ValueError, match="unknown role 'robot'"):
        answerer.answer([{"role": "robot", "content": "hi"}])
    with pytest.raises(ValueError, match=r"messages\[0\].*'role' and 'content'"):
        answerer.answer([{"role": "user", "text": "hi"}])


# ---- loading errors and offline mode -------------------------------------------------------------
def test_missing_or_incomplete_folders_raise_clear_errors(tmp_path, tiny_folder):
    with pytest.raises(ValueError, match=r"nowhere does not exist"):
        hf.TransformersAnswerer(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="config.json is missing"):
        hf.TransformersAnswerer(empty)
    (empty / "config.json").write_text((tiny_folder / "config.json").read_text())
    with pytest.raises(ValueError, match="no tokenizer: none of tokenizer.json"):
        hf.TransformersAnswerer(empty)
    with pytest.raises(ValueError, match="is a file"):
        hf.TransformersAnswerer(tiny_folder / "config.json")


def test_hub_ids_are_not_downloaded():
    assert os.environ.get("HF_HUB_OFFLINE") == "1"  # tests/conftest.py sets it
    with pytest.raises(ValueError, match="does not exist"):
        hf.TransformersAnswerer("Qwen/Qwen-7B-Chat")  # a hub id is not a local folder


# ---- a tiny vision-language model (Llava with a Pil image processor: no torchvision) -------------
def _save_tiny_llava(folder) -> None:
    specials = [*hf.SPECIAL_TOKENS, "<image>"]
    vocab = {token: i for i, token in enumerate([*specials, *hf.DEFAULT_VOCAB])}
    core = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    core.pre_tokenizer = pre_tokenizers.Whitespace()
    core.add_special_tokens(specials)
    core.decoder = decoders.WordPiece(cleanup=False)
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=core,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<s>",
        eos_token="</s>",
    )
    template = (
        "{% for m in messages %}<s> {{ m['role'] }} : {% for c in m['content'] %}"
        "{% if c['type'] == 'image' %}<image> {% else %}{{ c['text'] }} {% endif %}{% endfor %}"
        "</s> {% endfor %}{% if add_generation_prompt %}<s> assistant : {% endif %}"
    )
    processor = LlavaProcessor(
        image_processor=CLIPImageProcessorPil(
            size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}
        ),
        tokenizer=tokenizer,
        patch_size=8,  # 32 px / 8 = 4x4 = 16 image tokens; CLS is the one extra the model drops
        num_additional_image_tokens=1,
        vision_feature_select_strategy="default",
        image_token="<image>",
        chat_template=template,
    )
    config = LlavaConfig(
        vision_config=CLIPVisionConfig(
            hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
            image_size=32, patch_size=8, projection_dim=32,
        ),
        text_config=LlamaConfig(
            vocab_size=len(vocab), hidden_size=64, intermediate_size=128, num_hidden_layers=2,
            num_attention_heads=2, num_key_value_heads=2, initializer_range=0.5,
            pad_token_id=0, bos_token_id=2, eos_token_id=3,
        ),
        image_token_index=vocab["<image>"],
        vision_feature_select_strategy="default",
    )  # fmt: skip
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        LlavaForConditionalGeneration(config).save_pretrained(folder)
    processor.save_pretrained(folder)


@pytest.fixture(scope="module")
def vlm(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny_vlm")
    _save_tiny_llava(folder)
    return hf.TransformersAnswerer(folder, max_new_tokens=12)


def test_vision_language_model_sees_the_image(vlm):
    assert vlm.multimodal
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(2)]
    question = [{"role": "user", "content": "What objects do you see ?"}]
    seen = [vlm.answer(question, f) for f in frames]
    assert seen[0] != seen[1] and all(_vocabulary_words(t) for t in seen)
    assert vlm.answer(question, frames[0]) == seen[0]
    batch = vlm.answer_batch([question, OTHERS[0], question], [frames[0], None, frames[1]])
    assert batch == [seen[0], vlm.answer(OTHERS[0]), seen[1]]
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        vlm.answer(question, frames[0].astype(np.float32))


def test_unbuildable_processor_raises_not_implemented(tmp_path, tiny_folder):
    folder = tmp_path / "broken_vlm"
    folder.mkdir()
    for file in tiny_folder.iterdir():
        (folder / file.name).write_bytes(file.read_bytes())
    (folder / "preprocessor_config.json").write_text('{"image_processor_type": "NoSuchProcessor"}')
    with pytest.raises(NotImplementedError, match="image-text-to-text"):
        hf.TransformersAnswerer(folder)


# ---- speed (measured by benchmarks/annotate_throughput.py; here only what is called) -----------
def test_measure_answer_speed_warms_up_then_times_n_answers():
    class Counting:
        calls: list = []

        def answer(self, messages, image=None):
            self.calls.append((messages, image))
            return "yes"

    counting = Counting()
    per_second = hf.measure_answer_speed(counting, CONVERSATION, n=3)
    assert len(counting.calls) == 4 and all(m is CONVERSATION for m, _ in counting.calls)
    assert per_second > 0
    with pytest.raises(ValueError, match="n must be"):
        hf.measure_answer_speed(counting, CONVERSATION, n=0)
