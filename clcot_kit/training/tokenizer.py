"""The kit's word-level tokenizer: one token per word of the kit's conversations.

A real VLM brings a 150k-token BPE vocabulary; the kit's conversations use a few hundred words,
so the compact model gets one token per word (`tokenizers` WordLevel with the Whitespace
pre-tokenizer, which splits "2.8" into "2", ".", "8" and keeps "move_forward" whole). Every action
name is then one token, so the action can be scored as a 6-way classification over six logits.

The vocabulary is built from the texts the model will read (stage 0's corpus and every QA
variant), sorted, so the same data give the same ids. Special tokens:

- `<pad>`, `<unk>`;
- `<|im_start|>`, `<|im_end|>`: ChatML turn markers, used by the chat template (the template
  of Qwen2 and InternVL chat checkpoints), so the kit's model and a real checkpoint go through
  the same `apply_chat_template` code;
- `<img>`, `<IMG_CONTEXT>`, `</img>`: InternVL's image placeholder tokens. They must be added as
  special tokens, or "<img><IMG_CONTEXT>" written without spaces would not split (NOTES.md).
"""

from __future__ import annotations

from collections.abc import Iterable

from tokenizers import Tokenizer, decoders, models, pre_tokenizers
from transformers import PreTrainedTokenizerFast

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.layout import CATEGORIES, ROOM_TYPES

PAD, UNK = "<pad>", "<unk>"
IM_START, IM_END = "<|im_start|>", "<|im_end|>"
IMG_START, IMG_CONTEXT, IMG_END = "<img>", "<IMG_CONTEXT>", "</img>"
SPECIAL_TOKENS = (PAD, UNK, IM_START, IM_END, IMG_START, IMG_CONTEXT, IMG_END)
ROLES = ("system", "user", "assistant")

CHAT_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n{{ m['content'] }}<|im_end|>\n"
    "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
"""ChatML, as Qwen2 and InternVL chat models format turns."""

_SPLIT = pre_tokenizers.Whitespace()


def words(text: str) -> list[str]:
    """The words of `text` as the tokenizer splits them."""
    return [w for w, _ in _SPLIT.pre_tokenize_str(text)]


def build_vocabulary(texts: Iterable[str]) -> list[str]:
    """Special tokens, then every word of `texts`, the roles, the actions, the categories, the
    room types and the digits, sorted (stable ids for the same data)."""
    found = set(ROLES) | set(ACTION_NAMES) | set(CATEGORIES) | set(ROOM_TYPES)
    found |= {str(d) for d in range(10)}
    for text in texts:
        found.update(words(text))
    found -= set(SPECIAL_TOKENS)
    return [*SPECIAL_TOKENS, *sorted(found)]


def build_tokenizer(vocabulary: list[str]) -> PreTrainedTokenizerFast:
    """A fast tokenizer over `vocabulary` (special tokens first), with the ChatML template."""
    if list(vocabulary[: len(SPECIAL_TOKENS)]) != list(SPECIAL_TOKENS):
        raise ValueError(f"the vocabulary must start with the special tokens {SPECIAL_TOKENS}")
    core = Tokenizer(models.WordLevel({w: i for i, w in enumerate(vocabulary)}, unk_token=UNK))
    core.pre_tokenizer = _SPLIT
    core.decoder = decoders.WordPiece(prefix="##")  # joins words with spaces
    core.add_special_tokens(list(SPECIAL_TOKENS))
    tok = PreTrainedTokenizerFast(
        tokenizer_object=core,
        pad_token=PAD,
        unk_token=UNK,
        eos_token=IM_END,
        extra_special_tokens={"image_token": IMG_CONTEXT},
    )
    tok.chat_template = CHAT_TEMPLATE
    return tok


def unknown_words(tokenizer: PreTrainedTokenizerFast, texts: Iterable[str]) -> list[str]:
    """Words of `texts` the tokenizer maps to <unk> (the tests want none)."""
    vocab = tokenizer.get_vocab()
    return sorted({w for t in texts for w in words(t) if w not in vocab})
