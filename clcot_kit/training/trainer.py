"""`ConfidenceWeightedTrainer`: transformers.Trainer with the paper's confidence-weighted loss.

Paper §III-D: each sample's cross-entropy is multiplied by w(c) = 1 / (1 + exp(-alpha (c - beta))),
its closed-loop confidence c through a sigmoid, so samples whose chain contradicts the human's
action, or rests on an uncertain detection, count less. Per sample i of a batch of B:

    l_i = mean over answer tokens t of CE(logits_{t-1}, token_t)          every answer turn
        + action_loss_weight * CE(logits at the action, restricted to the 6 action tokens)
    L   = (1 / B) * sum_i w(c_i) * l_i                                     (uniform: w = 1)

The action term is §III-D's 6-way classification: a softmax over the logits of the six action
tokens only, at the position that predicts the action answer's first token.

Gradient accumulation: `compute_loss` returns the mean over its micro-batch, and the trainer
declares it is *not* scaled for accumulation (`loss_is_scaled_for_ga = False`), so Trainer divides
it by the number of micro-batches: the accumulated gradient is that of the mean over the whole
batch (equal micro-batches; tests/test_trainer.py checks it against one big batch). Without the
declaration, a VLM forward taking **kwargs makes Trainer assume the loss was already scaled, and
with accumulation 2 the loss came out doubled (NOTES.md).

Checkpointing, resuming, logging and distributed runs (torchrun / accelerate) are Trainer's own.
"""

from __future__ import annotations

from collections import defaultdict

import torch
import torch.nn.functional as F
from transformers import Trainer

from clcot_kit.core.config_training import WEIGHTINGS
from clcot_kit.training.chat import IGNORE


def confidence_weight(c: torch.Tensor, alpha: float, beta: float) -> torch.Tensor:
    """The paper's sigmoid weight, elementwise (clcot_kit.hcot.confidence.weight in torch)."""
    return torch.sigmoid(alpha * (c - beta))


def token_losses(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Per-sample mean cross-entropy over supervised tokens: (B, T, V), (B, T) -> (B,)."""
    shifted = logits[:, :-1].float()  # position t predicts token t + 1
    targets = labels[:, 1:]
    ce = F.cross_entropy(
        shifted.reshape(-1, shifted.shape[-1]), targets.reshape(-1),
        ignore_index=IGNORE, reduction="none",
    ).view(targets.shape)  # fmt: skip  # (B, T-1)
    counts = (targets != IGNORE).sum(dim=1)
    return ce.sum(dim=1) / counts.clamp(min=1)


def action_losses(
    logits: torch.Tensor, labels: torch.Tensor, positions: torch.Tensor, action_ids: list[int]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The 6-way action loss per sample (B,), whether each was right (B,), which samples have an
    action (B,): the logits one position before the action's first token, over the action ids."""
    has = positions >= 1
    rows = torch.arange(len(positions), device=logits.device)
    pos = positions.clamp(min=1)
    scores = logits[rows, pos - 1][:, action_ids].float()  # (B, 6)
    ids = torch.tensor(action_ids, device=logits.device)
    target = (labels[rows, pos].unsqueeze(1) == ids).float().argmax(dim=1)  # (B,)
    loss = F.cross_entropy(scores, target, reduction="none") * has
    correct = (scores.argmax(dim=1) == target) & has
    return loss, correct, has


class ConfidenceWeightedTrainer(Trainer):
    """Trainer whose loss is the module docstring's L. Extra arguments:

    action_ids: the six action token ids (Habitat's order), or None for no action term;
    action_loss_weight: the action term's weight; weighting: uniform or confidence;
    alpha, beta: the sigmoid's slope and midpoint (ConfidenceConfig).
    """

    loss_is_scaled_for_ga = False  # compute_loss returns a micro-batch mean: Trainer divides

    def __init__(
        self, *args, action_ids: list[int] | None = None, action_loss_weight: float = 1.0,
        weighting: str = "uniform", alpha: float = 10.0, beta: float = 0.5, **kwargs,
    ):  # fmt: skip
        if weighting not in WEIGHTINGS:
            raise ValueError(f"weighting {weighting!r}; allowed values: {', '.join(WEIGHTINGS)}")
        super().__init__(*args, **kwargs)
        self.action_ids = action_ids
        self.action_loss_weight = action_loss_weight
        self.weighting, self.alpha, self.beta = weighting, alpha, beta
        self._parts: dict[str, list[float]] = defaultdict(list)

    def sample_weights(self, confidence: torch.Tensor) -> torch.Tensor:
        if self.weighting == "uniform":
            return torch.ones_like(confidence)
        return confidence_weight(confidence, self.alpha, self.beta)

    def compute_loss(self, model, inputs, return_outputs=False, num_items_in_batch=None):
        inputs = dict(inputs)
        confidence = inputs.pop("confidence")
        positions = inputs.pop("action_position")
        labels = inputs.pop("labels")
        outputs = model(**inputs)
        per_sample = token_losses(outputs.logits, labels)
        self._note("token_loss", per_sample)
        if self.action_ids is not None and self.action_loss_weight:
            action, correct, has = action_losses(outputs.logits, labels, positions, self.action_ids)
            per_sample = per_sample + self.action_loss_weight * action
            if has.any():
                self._note("action_loss", action[has])
                self._note("action_accuracy", correct[has].float())
        weights = self.sample_weights(confidence.to(per_sample.device))
        self._note("weight", weights)
        loss = (weights * per_sample).mean()
        return (loss, outputs) if return_outputs else loss

    def _note(self, name: str, values: torch.Tensor) -> None:
        if self.model.training:
            self._parts[name].append(float(values.detach().float().mean()))

    def _across_ranks(self, value: float) -> float:
        """The mean over distributed ranks (Trainer's own `loss` is averaged the same way)."""
        if self.args.world_size <= 1:
            return value
        t = torch.tensor(value, device=self.args.device)
        torch.distributed.all_reduce(t)
        return float(t) / self.args.world_size

    def log(self, logs: dict[str, float], *args, **kwargs) -> None:
        """Trainer's log, plus the means of the loss parts since the last log."""
        if "loss" in logs:
            for name, values in self._parts.items():
                logs[name] = round(self._across_ranks(sum(values) / len(values)), 4)
            self._parts.clear()
        super().log(logs, *args, **kwargs)
