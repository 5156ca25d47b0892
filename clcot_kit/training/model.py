"""The compact VLM: a real `InternVLForConditionalGeneration`, built from a config or loaded.

The paper fine-tunes InternVL2-2B. The kit builds the same class, small: a 2-layer ViT and a
2-layer Qwen2 decoder (VlmConfig), ~1 M parameters, which trains on one CPU core. Nothing is
downloaded: `build_vlm` makes random weights from configs, `load_vlm` reads a local folder
written by `save_pretrained` (the kit's stage-0 output, or a real InternVL checkpoint in
transformers' format with its own tokenizer and chat template).

Images: InternVL's processor needs torchvision, which does not import beside torch 2.13 here
(NOTES.md), so `pixel_values` does what it does by hand: resize to the model's image size,
scale to [0, 1], normalise with ImageNet's mean and std. In the text, each `<image>` becomes
`<img>` + N x `<IMG_CONTEXT>` + `</img>` (`image_placeholder`), N = `config.image_seq_length`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from transformers import (
    AutoTokenizer,
    InternVLConfig,
    InternVLForConditionalGeneration,
    InternVLVisionConfig,
    PreTrainedTokenizerBase,
    Qwen2Config,
)

from clcot_kit.core.config_training import VlmConfig
from clcot_kit.training.tokenizer import IMG_CONTEXT, IMG_END, IMG_START

IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)
"""ImageNet statistics, as InternVL's image processor normalises."""
DOWNSAMPLE_RATIO = 0.5
"""InternVL's pixel shuffle: 2 x 2 patches fold into one image token."""


def image_tokens(cfg: VlmConfig) -> int:
    """Image tokens per image: (side / patch)^2 patches, folded 4:1 by the pixel shuffle."""
    side = cfg.image_size // cfg.patch_size
    if cfg.image_size % cfg.patch_size or side % 2:
        raise ValueError(
            f"vlm.image_size ({cfg.image_size}) must be an even multiple of vlm.patch_size "
            f"({cfg.patch_size}) for the 0.5 pixel shuffle"
        )
    return int((side * DOWNSAMPLE_RATIO) ** 2)


def build_vlm(
    cfg: VlmConfig, tokenizer: PreTrainedTokenizerBase
) -> InternVLForConditionalGeneration:
    """Random weights (seeded by cfg.seed) of the InternVL family at the config's size."""
    n_tokens = image_tokens(cfg)
    vision = InternVLVisionConfig(
        hidden_size=cfg.vision_hidden,
        num_hidden_layers=cfg.vision_layers,
        num_attention_heads=cfg.heads,
        intermediate_size=4 * cfg.vision_hidden,
        image_size=[cfg.image_size, cfg.image_size],
        patch_size=[cfg.patch_size, cfg.patch_size],
        use_mean_pooling=False,
    )
    text = Qwen2Config(
        vocab_size=len(tokenizer),
        hidden_size=cfg.text_hidden,
        num_hidden_layers=cfg.text_layers,
        num_attention_heads=cfg.heads,
        num_key_value_heads=cfg.heads,
        intermediate_size=4 * cfg.text_hidden,
        max_position_embeddings=cfg.max_positions,
        tie_word_embeddings=True,
        pad_token_id=tokenizer.pad_token_id,
        eos_token_id=tokenizer.eos_token_id,
    )
    config = InternVLConfig(
        vision_config=vision,
        text_config=text,
        image_token_id=tokenizer.convert_tokens_to_ids(IMG_CONTEXT),
        image_seq_length=n_tokens,  # not derived by the config: set by hand (NOTES.md)
        downsample_ratio=DOWNSAMPLE_RATIO,
        tie_word_embeddings=True,
    )
    torch.manual_seed(cfg.seed)
    return InternVLForConditionalGeneration(config).eval()


def load_vlm(path: str | Path) -> tuple[InternVLForConditionalGeneration, PreTrainedTokenizerBase]:
    """A local InternVL checkpoint and its tokenizer, or a ValueError naming what is wrong."""
    path = Path(path)
    config_file = path / "config.json"
    if not config_file.is_file():
        raise ValueError(
            f"{path}: not a model folder (no config.json); expected a folder "
            "written by save_pretrained, e.g. runs/<preset>/models/base"
        )
    try:
        model_type = json.loads(config_file.read_text()).get("model_type")
    except json.JSONDecodeError as err:
        raise ValueError(f"{config_file}: not valid JSON ({err})") from None
    if model_type != "internvl":
        raise ValueError(
            f"{config_file}: model_type is {model_type!r}; the kit fine-tunes "
            "'internvl' checkpoints (InternVLForConditionalGeneration)"
        )
    model = InternVLForConditionalGeneration.from_pretrained(path, local_files_only=True)
    tokenizer = AutoTokenizer.from_pretrained(path, local_files_only=True)
    if tokenizer.chat_template is None:
        raise ValueError(f"{path}: the tokenizer has no chat template")
    return model.eval(), tokenizer


def image_placeholder(model_config: InternVLConfig) -> str:
    """What each `<image>` of a conversation becomes in the text the model reads."""
    return IMG_START + IMG_CONTEXT * model_config.image_seq_length + IMG_END


def image_size(model_config: InternVLConfig) -> int:
    size = model_config.vision_config.image_size
    return int(size[0] if isinstance(size, list | tuple) else size)


def pixel_values(frames: np.ndarray, size: int) -> torch.Tensor:
    """(N, H, W, 3) uint8 frames -> (N, 3, size, size) float32, normalised as InternVL's."""
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-1] != size or x.shape[-2] != size:
        x = torch.nn.functional.interpolate(x, size=(size, size), mode="bilinear", antialias=True)
    mean = torch.tensor(IMAGE_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGE_STD).view(1, 3, 1, 1)
    return (x - mean) / std


def count_parameters(model: torch.nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
