"""Answer H-CoT rounds with any local Hugging Face model, and build a tiny one to try it with.

The H-CoT generator asks one question per round (P1 detection, P2 room, P3 association, L1
plausible, L2 suggestion) and normally answers with offline rule-based answerers. The paper used
real models instead (§IV-B): Qwen-VL-Chat for P1, Qwen-7B for P2 and P3, GPT-3.5-turbo for L1 and
L2. `TransformersAnswerer` lets you do the same with whatever model folder you have on disk: it
takes *the same chat messages* the rule-based answerers get and returns the model's reply as text.

    >>> lm = TransformersAnswerer(save_tiny_causal_lm("/tmp/tiny_lm"))
    >>> lm.answer([{"role": "user", "content": "which room is the bed in ?"}])  # word salad
    'bathroom turn sofa ...'

Three things worth knowing when you read the code:

- **Prompt format.** A chat model was trained on one exact layout of roles and separators, its
  *chat template* (a Jinja string shipped with the tokenizer). We apply it when the tokenizer has
  one; otherwise we fall back to the plain layout of `plain_prompt`:
  ``System: ...\\nUser: ...\\nAssistant: ...\\nUser: ...\\nAssistant:``.
- **Determinism.** Decoding is greedy (`do_sample=False`: always the most likely next token), so
  the same model and the same messages give the same text, every run.
- **Batching.** A batch is one padded tensor. Padding goes on the *left* so that every prompt ends
  at the last column, where generation continues; the attention mask hides the padding.

Text-only vs. vision-language. If the folder holds an image-text-to-text model (a processor with an
image processor) the frame is sent along for rounds that have one. A text-only LLM gets no image:
the image argument is ignored, so the prompt must describe the scene in words. That is enough for
the semantic rounds P2, P3, L1 and L2, just as the paper's Qwen-7B / GPT-3.5-turbo answered them
blind.

`save_tiny_causal_lm` (clcot_kit.hcot.hf_tiny, re-exported here) builds a 2-layer model with
random weights and a word-level tokenizer: its word salad is what a parser of model answers must
survive. Nothing here downloads anything.

This module imports torch and transformers (several seconds); import it only when you need it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from transformers import (
    AutoModelForCausalLM,
    AutoModelForImageTextToText,
    AutoProcessor,
    AutoTokenizer,
)

from clcot_kit.hcot.hf_tiny import (  # noqa: F401  (re-exported: the tiny model to try this with)
    DEFAULT_VOCAB,
    SPECIAL_TOKENS,
    TinyLMConfig,
    save_tiny_causal_lm,
)

ROLES = ("system", "user", "assistant")
TOKENIZER_FILES = ("tokenizer.json", "tokenizer_config.json", "tokenizer.model", "vocab.json")
"""Any one of these makes a folder hold a tokenizer (fast, config-only, sentencepiece, BPE)."""


# ---- prompts -------------------------------------------------------------------------------------
def plain_prompt(messages: Sequence[Mapping[str, str]]) -> str:
    """The fallback layout for tokenizers without a chat template: one `Role: text` line per
    message, then `Assistant:` for the model to continue."""
    lines = [f"{m['role'].capitalize()}: {m['content']}" for m in messages]
    return "\n".join([*lines, "Assistant:"])


def check_messages(messages: Sequence[Mapping[str, str]]) -> list[dict[str, str]]:
    """Validate a conversation: a non-empty list of {"role", "content"} dicts ending with the
    user's question. Returns plain-dict copies."""
    if not isinstance(messages, Sequence) or isinstance(messages, str) or not messages:
        raise ValueError("messages must be a non-empty list of {'role', 'content'} dicts")
    for i, m in enumerate(messages):
        if not isinstance(m, Mapping) or set(m) != {"role", "content"}:
            raise ValueError(f"messages[{i}] must be a dict with exactly 'role' and 'content'")
        if m["role"] not in ROLES:
            raise ValueError(f"messages[{i}]: unknown role {m['role']!r}; allowed: {ROLES}")
        if not isinstance(m["content"], str):
            raise ValueError(f"messages[{i}]: content must be a str, got {type(m['content'])}")
    if messages[-1]["role"] != "user":
        raise ValueError("messages must end with the user's question (last role is not 'user')")
    return [{"role": m["role"], "content": m["content"]} for m in messages]


def check_model_folder(path: str | Path) -> Path:
    """Raise ValueError unless `path` is a folder with a config.json and tokenizer files."""
    folder = Path(path)
    if not folder.exists():
        raise ValueError(f"model path {folder} does not exist")
    if not folder.is_dir():
        raise ValueError(f"model path {folder} is a file, not a model folder")
    if not (folder / "config.json").is_file():
        raise ValueError(f"{folder} is not a model folder: config.json is missing")
    if not any((folder / name).is_file() for name in TOKENIZER_FILES):
        raise ValueError(
            f"{folder} has no tokenizer: none of {', '.join(TOKENIZER_FILES)} is present"
        )
    return folder


def _is_multimodal(folder: Path) -> bool:
    """A folder holds an image-text-to-text model if it ships an image preprocessor or its config
    nests a vision tower (as Llava, InternVL, Idefics3, Qwen2-VL configs do)."""
    if (folder / "preprocessor_config.json").is_file():
        return True
    config = json.loads((folder / "config.json").read_text())
    return "vision_config" in config


def _to_pil(image: np.ndarray) -> Image.Image:
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"image must be an (H, W, 3) uint8 array, got {array.dtype} {array.shape}")
    return Image.fromarray(array)


# ---- the answerer --------------------------------------------------------------------------------
class TransformersAnswerer:
    """Answer chat messages with a local Hugging Face model folder (greedy, deterministic).

    `model_path` must be a folder on disk (config.json + tokenizer files); nothing is downloaded.
    A text-only causal LM ignores `image` arguments: describe the frame in the prompt instead.
    An image-text-to-text model (the folder has a preprocessor_config.json or a vision_config) gets
    the frame as a PIL image through its processor. `torch.set_num_threads` is left to the caller.
    """

    def __init__(self, model_path: str | Path, max_new_tokens: int = 48, seed: int = 0):
        if max_new_tokens < 1:
            raise ValueError(f"max_new_tokens must be >= 1, got {max_new_tokens}")
        self.path = check_model_folder(model_path)
        self.max_new_tokens = max_new_tokens
        self.seed = seed
        self.multimodal = _is_multimodal(self.path)
        """True if images are sent to the model; False: images are ignored (text-only LLM)."""
        if self.multimodal:
            self.processor, self.model = _load_vision_language(self.path)
            self.tokenizer = self.processor.tokenizer
        else:
            self.processor = None
            self.tokenizer, self.model = _load_causal_lm(self.path)
        self.model.eval()
        self.tokenizer.padding_side = "left"  # prompts must end where generation continues
        if self.tokenizer.pad_token is None:  # many LLMs ship none; masked out, so any id works
            self.tokenizer.pad_token = self.tokenizer.eos_token

    def answer(self, messages: Sequence[Mapping[str, str]], image: np.ndarray | None = None) -> str:
        """The model's reply to a conversation that ends with the user's question, stripped.
        `image` is an (H, W, 3) uint8 frame, sent only to a vision-language model."""
        return self.answer_batch([messages], None if image is None else [image])[0]

    def answer_batch(
        self,
        conversations: Sequence[Sequence[Mapping[str, str]]],
        images: Sequence[np.ndarray | None] | None = None,
    ) -> list[str]:
        """`answer` for many conversations in one padded forward pass (same texts, faster)."""
        if not conversations:
            return []
        images = [None] * len(conversations) if images is None else list(images)
        if len(images) != len(conversations):
            raise ValueError(f"{len(images)} images for {len(conversations)} conversations")
        checked = [check_messages(m) for m in conversations]
        if self.multimodal:
            inputs = self._encode_with_images(checked, images)
        else:
            inputs = self._encode_text(checked)
        return self._generate(inputs)

    @property
    def has_chat_template(self) -> bool:
        template = self.processor or self.tokenizer
        return bool(getattr(template, "chat_template", None))

    def _encode_text(self, conversations: list[list[dict[str, str]]]) -> dict[str, torch.Tensor]:
        if self.has_chat_template:
            prompts = [
                self.tokenizer.apply_chat_template(m, add_generation_prompt=True, tokenize=False)
                for m in conversations
            ]
        else:
            prompts = [plain_prompt(m) for m in conversations]
        # A chat template writes its own begin-of-text token; the plain layout needs the
        # tokenizer's (if it adds one).
        add_special = not self.has_chat_template
        return self.tokenizer(
            prompts, return_tensors="pt", padding=True, add_special_tokens=add_special
        )

    def _encode_with_images(
        self, conversations: list[list[dict[str, str]]], images: list[np.ndarray | None]
    ) -> dict[str, torch.Tensor]:
        prompts = [
            self._vision_prompt(m, img is not None)
            for m, img in zip(conversations, images, strict=True)
        ]
        pictures = [_to_pil(img) for img in images if img is not None]
        # Processors pair images with the image placeholders of the texts, in order.
        return self.processor(
            text=prompts, images=pictures or None, return_tensors="pt", padding=True
        )

    def _vision_prompt(self, messages: list[dict[str, str]], with_image: bool) -> str:
        if not self.has_chat_template:
            if with_image:
                token = getattr(self.processor, "image_token", "<image>")
                last = {"role": "user", "content": f"{token}\n{messages[-1]['content']}"}
                messages = [*messages[:-1], last]
            return plain_prompt(messages)
        # Processor templates expect content as a list of typed parts; the image goes first in the
        # question, as in the paper's "<image> What objects do you see?" prompts.
        structured = [{"role": m["role"], "content": [{"type": "text", "text": m["content"]}]}
                      for m in messages]  # fmt: skip
        if with_image:
            structured[-1]["content"].insert(0, {"type": "image"})
        return self.processor.apply_chat_template(
            structured, add_generation_prompt=True, tokenize=False
        )

    def _generate(self, inputs: Mapping[str, torch.Tensor]) -> list[str]:
        torch.manual_seed(self.seed)  # greedy needs no randomness; this guards custom models
        with torch.inference_mode():
            output = self.model.generate(
                **inputs,
                max_new_tokens=self.max_new_tokens,
                do_sample=False,
                pad_token_id=self.tokenizer.pad_token_id,
            )  # (batch, prompt + new tokens)
        new_tokens = output[:, inputs["input_ids"].shape[1] :]
        texts = self.tokenizer.batch_decode(new_tokens, skip_special_tokens=True)
        return [text.strip() for text in texts]


def _load_causal_lm(folder: Path) -> tuple[object, torch.nn.Module]:
    try:
        tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
        model = AutoModelForCausalLM.from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"{folder}: could not load a causal LM and its tokenizer: {err}") from err
    return tokenizer, model


def _load_vision_language(folder: Path) -> tuple[object, torch.nn.Module]:
    try:
        processor = AutoProcessor.from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, ImportError, TypeError, AttributeError) as err:
        raise NotImplementedError(
            f"{folder} holds an image-text-to-text model, but its processor could not be built "
            f"({err}). Without torchvision, transformers' default image processors are "
            "placeholders: set image_processor_type to a *Pil class (e.g. CLIPImageProcessorPil) "
            "in preprocessor_config.json, or answer only the text rounds with a text-only LLM."
        ) from err
    if getattr(processor, "image_processor", None) is None or not hasattr(processor, "tokenizer"):
        raise NotImplementedError(
            f"{folder} looks like an image-text-to-text model (preprocessor_config.json or "
            f"vision_config), but AutoProcessor gave a {type(processor).__name__}, not a processor "
            "with an image processor and a tokenizer; only such processors are supported"
        )
    try:
        model = AutoModelForImageTextToText.from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"{folder}: could not load an image-text-to-text model: {err}") from err
    return processor, model


def measure_answer_speed(
    answerer: TransformersAnswerer,
    messages: Sequence[Mapping[str, str]],
    n: int = 10,
    image: np.ndarray | None = None,
) -> float:
    """Answers per second over `n` calls of `answerer.answer`, after one untimed warm-up call
    (the first call pays for lazy initialisation that a long annotation run pays only once)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    answerer.answer(messages, image)
    start = time.perf_counter()
    for _ in range(n):
        answerer.answer(messages, image)
    return n / (time.perf_counter() - start)
