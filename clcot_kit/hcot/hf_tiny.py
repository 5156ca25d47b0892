"""A tiny random-weight causal LM to try the transformers answerers with, built offline.

`save_tiny_causal_lm` builds a 2-layer Llama with random weights and a word-level tokenizer over the
words a navigation conversation uses (`DEFAULT_VOCAB`), and saves both to a folder that loads like
any downloaded model (clcot_kit.hcot.hf_backend.TransformersAnswerer, or
`AutoModelForCausalLM.from_pretrained`). Its answers are grammatical nonsense made of real
vocabulary, which is exactly what a parser of model answers must survive. Nothing here downloads
anything; it imports torch and transformers.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers
from transformers import GenerationConfig, LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

from clcot_kit.core.io import write_atomic
from clcot_kit.core.layout import CATEGORIES, ROOM_TYPES

SPECIAL_TOKENS = ("<pad>", "<unk>", "<s>", "</s>")
"""Padding, unknown word, begin and end of a turn; ids 0-3 in every tiny vocabulary."""

ACTION_WORDS = ("stop", "move_forward", "turn_left", "turn_right", "look_up", "look_down")
ENGLISH_WORDS = (
    "a", "an", "the", "is", "are", "am", "on", "in", "at", "to", "of", "and", "or", "not", "it",
    "this", "that", "there", "here", "left", "right", "center", "middle", "near", "far", "front",
    "behind", "room", "yes", "no", "explore", "another", "turn", "around", "approach", "go", "move",
    "forward", "back", "look", "up", "down", "I", "you", "see", "can", "could", "should", "would",
    "be", "likely", "unlikely", "maybe", "probably", "which", "what", "where", "object", "objects",
    "target", "goal", "find", "found", "visible", "view", "image", "frame", "metres", "meters",
    "distance", "side", "confidence", "plausible", "next", "action", "answer", "question", "none",
    "nothing", "one", "two", "three", "with", "for", "from", "toward", "towards", "closer", "away",
    "open", "door", "wall", "floor", "corner", "house", "agent", "robot", "searching", "search",
    "user", "assistant", "system",
)  # fmt: skip
PUNCTUATION = (":", ",", ".", "?", "!", "(", ")", "-", "'", '"', "/", "=")
DEFAULT_VOCAB: tuple[str, ...] = tuple(
    dict.fromkeys((*ACTION_WORDS, *CATEGORIES, *ROOM_TYPES, *ENGLISH_WORDS, *PUNCTUATION))
)
"""The tiny model's words: actions, the 21 categories, the 9 room types, common English, punctuation
(the Whitespace pre-tokenizer splits punctuation off words, so it needs tokens of its own)."""

# Roles are spelled out as words so the word-level tokenizer knows them; <s> ... </s> wraps a turn.
TINY_CHAT_TEMPLATE = (
    "{% for m in messages %}<s> {{ m['role'] }} : {{ m['content'] }} </s> {% endfor %}"
    "{% if add_generation_prompt %}<s> assistant : {% endif %}"
)


@dataclass(frozen=True)
class TinyLMConfig:
    """Shape of the random-weight model `save_tiny_causal_lm` builds (a LlamaConfig underneath)."""

    hidden_size: int = 64
    """Width of every token vector: small, so answers are quick on one core
    (benchmarks/annotate_throughput.py measures them)."""
    num_layers: int = 2
    """Transformer blocks: two is the fewest where attention can combine earlier context."""
    num_heads: int = 2
    """Attention heads per block (head size 32); also the number of key/value heads."""
    intermediate_size: int = 128
    """Feed-forward width, 2x hidden (real models use ~3-4x; irrelevant with random weights)."""
    max_positions: int = 1024
    """Longest prompt + answer in tokens; H-CoT conversations stay well under this."""
    initializer_range: float = 0.5
    """Std of the random weights. The usual 0.02 makes near-uniform logits, so greedy decoding
    repeats one token; 0.5 gives varied word salad, a better test for an answer parser."""


def save_tiny_causal_lm(
    path: str | Path,
    vocab_words: Sequence[str] = DEFAULT_VOCAB,
    seed: int = 0,
    config: TinyLMConfig = TinyLMConfig(),
) -> Path:
    """Build a random-weight causal LM with a word-level tokenizer and save both to `path`.

    The folder then loads like any downloaded model (`AutoModelForCausalLM.from_pretrained`).
    Same `vocab_words`, `seed` and `config` give byte-identical weights. Returns the folder."""
    words = _check_vocab(vocab_words)
    tokenizer = _word_level_tokenizer(words)
    model = _random_llama(len(tokenizer), seed, config)
    path = Path(path)
    with tempfile.TemporaryDirectory() as scratch:
        # save_pretrained writes files its own way; copying through write_atomic keeps every file
        # in `path` whole even if the process is killed mid-save.
        model.save_pretrained(scratch)
        tokenizer.save_pretrained(scratch)
        for file in sorted(Path(scratch).iterdir()):
            write_atomic(path / file.name, file.read_bytes())
    return path


def _check_vocab(vocab_words: Sequence[str]) -> tuple[str, ...]:
    if isinstance(vocab_words, str):
        raise ValueError("vocab_words must be a sequence of words, not one string")
    words = tuple(dict.fromkeys(w for w in vocab_words if w not in SPECIAL_TOKENS))
    bad = [w for w in words if not isinstance(w, str) or not w or w != w.strip() or " " in w]
    if bad:
        raise ValueError(f"vocab_words: {bad[:5]!r} are not single words (empty or with spaces)")
    if not words:
        raise ValueError("vocab_words is empty: the tiny model needs at least one word")
    return words


def _word_level_tokenizer(words: tuple[str, ...]) -> PreTrainedTokenizerFast:
    vocab = {token: i for i, token in enumerate((*SPECIAL_TOKENS, *words))}
    core = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    core.pre_tokenizer = pre_tokenizers.Whitespace()  # "chair?" -> "chair", "?"
    core.add_special_tokens(list(SPECIAL_TOKENS))  # matched before splitting: "<s>" stays whole
    core.decoder = decoders.WordPiece(cleanup=False)  # joins words with single spaces
    return PreTrainedTokenizerFast(
        tokenizer_object=core,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<s>",
        eos_token="</s>",
        chat_template=TINY_CHAT_TEMPLATE,
    )


def _random_llama(vocab_size: int, seed: int, config: TinyLMConfig) -> LlamaForCausalLM:
    ids = {name: SPECIAL_TOKENS.index(tok) for name, tok in _SPECIAL_IDS.items()}
    llama = LlamaConfig(
        vocab_size=vocab_size,
        hidden_size=config.hidden_size,
        intermediate_size=config.intermediate_size,
        num_hidden_layers=config.num_layers,
        num_attention_heads=config.num_heads,
        num_key_value_heads=config.num_heads,
        max_position_embeddings=config.max_positions,
        initializer_range=config.initializer_range,
        tie_word_embeddings=True,
        **ids,
    )
    with torch.random.fork_rng(devices=[]):  # seed the init without touching the caller's RNG
        torch.manual_seed(seed)
        model = LlamaForCausalLM(llama)
    model.generation_config = GenerationConfig(do_sample=False, **ids)
    return model.eval()


_SPECIAL_IDS = {"pad_token_id": "<pad>", "bos_token_id": "<s>", "eos_token_id": "</s>"}
