"""Training examples and their collator: token ids, labels, images and the confidence column.

An example (one dict per sample, what the torch Dataset yields) holds `input_ids`, `labels`,
`action_position` (see clcot_kit.training.chat.Encoded), `image` ((H, W, 3) uint8, a PNG path
read here, or None) and
`confidence` (c in [0, 1]). `Collator` pads the text on the right, stacks the images of the
samples that have one (InternVL fills the `<IMG_CONTEXT>` positions with them in order), and
carries the per-sample confidence through to `compute_loss`, as trl's RewardTrainer carries its
extra columns (clcot_kit.training.trainer). Trainer must keep the extra columns:
`remove_unused_columns=False` (NOTES.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from clcot_kit.training.chat import IGNORE
from clcot_kit.training.model import pixel_values


class ExampleDataset(Dataset):
    """A list of examples as a torch Dataset (Trainer shuffles and batches it)."""

    def __init__(self, examples: list[dict]):
        self.examples = examples

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, i: int) -> dict:
        return self.examples[i]


@dataclass
class Collator:
    """Pads a list of examples into one batch of tensors."""

    pad_token_id: int
    image_size: int
    """Side the images are resized to (the model's vision config)."""

    def __call__(self, examples: list[dict]) -> dict[str, torch.Tensor]:
        longest = max(len(e["input_ids"]) for e in examples)
        ids = torch.full((len(examples), longest), self.pad_token_id, dtype=torch.long)
        labels = torch.full((len(examples), longest), IGNORE, dtype=torch.long)
        mask = torch.zeros((len(examples), longest), dtype=torch.long)
        for i, e in enumerate(examples):
            n = len(e["input_ids"])
            ids[i, :n] = torch.tensor(e["input_ids"])
            labels[i, :n] = torch.tensor(e["labels"])
            mask[i, :n] = 1
        batch = {
            "input_ids": ids,  # (B, T)
            "labels": labels,  # (B, T)
            "attention_mask": mask,  # (B, T)
            "action_position": torch.tensor([e["action_position"] for e in examples]),  # (B,)
            "confidence": torch.tensor([e["confidence"] for e in examples], dtype=torch.float32),
        }
        images = [_pixels(e["image"]) for e in examples if e.get("image") is not None]
        if images:
            batch["pixel_values"] = pixel_values(np.stack(images), self.image_size)  # (N, 3, S, S)
        return batch


def _pixels(image: np.ndarray | Path) -> np.ndarray:
    return read_image(image) if isinstance(image, Path) else image


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 of a PNG, or a ValueError naming the file."""
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: cannot read the image ({err})") from None
