"""One training run with transformers.Trainer: arguments, checkpoints, resume, a clean log.

Both stages train through `train`: a `ConfidenceWeightedTrainer` over a list of examples, with
Trainer's own checkpoints (`<folder>/checkpoints/checkpoint-N`, every `save_steps`) and resume
(`resume=True` continues from the newest checkpoint: a killed run loses at most `save_steps`
steps). The log kept is Trainer's `log_history` without its wall-clock fields, so the same
preset and seed give the same file; the timings are returned instead.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import torch
from transformers import TrainerCallback, TrainingArguments
from transformers.trainer_utils import get_last_checkpoint

from clcot_kit.training.collate import Collator, ExampleDataset
from clcot_kit.training.model import image_size
from clcot_kit.training.trainer import ConfidenceWeightedTrainer

TIMING_KEYS = ("train_runtime", "train_samples_per_second", "train_steps_per_second")
"""Wall-clock fields of Trainer's log: returned, never written (files stay deterministic)."""


@dataclass(frozen=True)
class RunSettings:
    """What one run needs beyond the model and data (filled from Pretrain/FinetuneConfig)."""

    steps: int
    """Optimizer steps (-1: `epochs` passes)."""
    batch_size: int
    learning_rate: float
    warmup_steps: int
    weight_decay: float
    seed: int
    epochs: float = 1.0
    gradient_accumulation: int = 1
    save_steps: int = 200
    logging_steps: int = 10


def training_arguments(s: RunSettings, folder: Path) -> TrainingArguments:
    """Trainer's arguments for a CPU run writing checkpoints under folder/checkpoints."""
    return TrainingArguments(
        output_dir=str(folder / "checkpoints"),
        per_device_train_batch_size=s.batch_size,
        gradient_accumulation_steps=s.gradient_accumulation,
        learning_rate=s.learning_rate,
        weight_decay=s.weight_decay,
        warmup_steps=s.warmup_steps,
        lr_scheduler_type="cosine",
        num_train_epochs=s.epochs,
        max_steps=s.steps,
        logging_steps=s.logging_steps,
        save_steps=s.save_steps,
        save_total_limit=1,
        seed=s.seed,
        data_seed=s.seed,
        remove_unused_columns=False,  # keep the confidence column (NOTES.md)
        report_to=[],
        use_cpu=not torch.cuda.is_available(),  # CPU here; the same code on a GPU machine
        bf16=torch.cuda.is_available() and torch.cuda.is_bf16_supported(),
        dataloader_num_workers=0,
    )


def train(
    model: torch.nn.Module, examples: list[dict], settings: RunSettings, folder: Path,
    pad_token_id: int, resume: bool = False, callbacks: tuple[TrainerCallback, ...] = (),
    **loss_options,
) -> dict:  # fmt: skip
    """Train `model` in place; return {"log": [...], "timing": {...}} (see the module doc).
    `loss_options` go to ConfidenceWeightedTrainer (action_ids, weighting, alpha, beta, ...)."""
    args = training_arguments(settings, folder)
    trainer = ConfidenceWeightedTrainer(
        model=model,
        args=args,
        train_dataset=ExampleDataset(examples),
        data_collator=Collator(pad_token_id, image_size(model.config)),
        callbacks=list(callbacks),
        **loss_options,
    )
    last = (
        get_last_checkpoint(args.output_dir) if resume and Path(args.output_dir).exists() else None
    )
    result = trainer.train(resume_from_checkpoint=last)
    log = [
        {k: v for k, v in row.items() if k not in TIMING_KEYS} for row in trainer.state.log_history
    ]
    timing = {k: result.metrics.get(k) for k in TIMING_KEYS}
    timing["resumed_from"] = Path(last).name if last else None
    return {"log": log, "timing": timing, "steps": trainer.state.global_step}


def drop_checkpoints(folder: Path) -> None:
    """Remove the run's checkpoints once its final weights are saved (they hold the optimizer
    state: twice the model again, and useless after the end)."""
    shutil.rmtree(folder / "checkpoints", ignore_errors=True)
