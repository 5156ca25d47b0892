"""Training examples of both stages: conversations encoded for the model, with their images.

Stage 1's examples come from a QA dataset (clcot_kit.hcot.qa): the sample's conversation with
the demonstrator's previous k actions written in (chat.with_history; they come from the cleaned
demonstration the sample was cut from, as the policy's come from its own past), its PNG frame
(its path: the collator reads it) and its confidence. With `history_blocked`, a forward step the
poses show came up short is the BLOCKED code (chat.history_codes), as the policy reads it from
gps. Stage 0's come from clcot_kit.training.pretrain_data, with confidence 1.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm
from transformers import PreTrainedTokenizerBase

from clcot_kit.demos.files import DemoSet
from clcot_kit.hcot.qa import Sample
from clcot_kit.training.chat import encode, history_codes, with_history


def example(
    tokenizer: PreTrainedTokenizerBase, conversation: list[dict], placeholder: str,
    image: np.ndarray | Path | None, confidence: float = 1.0, has_action: bool = True,
) -> dict:  # fmt: skip
    """One example dict (clcot_kit.training.collate documents the keys)."""
    enc = encode(tokenizer, conversation, placeholder, has_action)
    if enc.n_images != (0 if image is None else 1):
        raise ValueError(
            f"a conversation with {enc.n_images} <image> has "
            f"{'no' if image is None else 'one'} image"
        )
    return {
        "input_ids": enc.input_ids,
        "labels": enc.labels,
        "action_position": enc.action_position,
        "image": image,
        "confidence": float(confidence),
    }


def demo_history(demo, blocked_step: float | None = None) -> list[int]:
    """A demonstration's actions as history codes: its actions, with each forward step that
    moved under half of `blocked_step` (the forward step) as chat.BLOCKED when it is given."""
    if blocked_step is None:
        return list(demo.actions)
    return history_codes(demo.actions, demo.poses, blocked_step)


def demo_actions(
    clean_files: Iterable[Path], blocked_step: float | None = None
) -> dict[str, list[int]]:
    """demo id -> its whole history (demo_history), from cleaned demonstration files."""
    actions: dict[str, list[int]] = {}
    for path in clean_files:
        for demo in DemoSet(path):
            actions[demo.demo_id] = demo_history(demo, blocked_step)
    return actions


def previous_actions(sample: Sample, actions: dict[str, list[int]]) -> list[int]:
    """The demonstrator's actions before the sample's step (what its policy would remember)."""
    demo_id, step = sample.provenance["demo_id"], int(sample.provenance["step"])
    if demo_id not in actions:
        raise ValueError(
            f"sample {sample.sample_id}: its demonstration {demo_id!r} is not in "
            "the cleaned demonstrations (rebuild: python -m clcot_kit annotate)"
        )
    return actions[demo_id][:step]


def qa_examples(
    samples: list[Sample], qa_root: Path, tokenizer: PreTrainedTokenizerBase, placeholder: str,
    history: int, actions: dict[str, list[int]], progress: bool = True,
) -> list[dict]:  # fmt: skip
    """Stage 1's examples of `samples` (frames read from qa_root)."""
    out = []
    for s in tqdm(samples, desc="encode", disable=not progress, mininterval=2):
        conversation = with_history(s.conversation, previous_actions(s, actions), history)
        image = qa_root / s.image  # read by the collator: 17k frames would hold ~0.8 GB
        if not image.is_file():
            raise ValueError(f"{image}: the image of sample {s.sample_id} is missing "
                             "(rebuild: python -m clcot_kit annotate)")  # fmt: skip
        out.append(example(tokenizer, conversation, placeholder, image, s.confidence))
    return out
