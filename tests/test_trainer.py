"""ConfidenceWeightedTrainer's loss against a hand computation: uniform weights give plain
cross-entropy, a zero weight gives zero gradient, and gradient accumulation gives the loss and
gradient of the whole batch."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from transformers import TrainerCallback

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.config import get_preset
from clcot_kit.training.chat import action_token_ids
from clcot_kit.training.collate import Collator
from clcot_kit.training.examples import example
from clcot_kit.training.model import build_vlm, image_placeholder
from clcot_kit.training.run import RunSettings, train
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary
from clcot_kit.training.trainer import ConfidenceWeightedTrainer, confidence_weight

CFG = get_preset("tiny").vlm
CONVERSATIONS = [
    [("<image>\nWhich objects do you see?", "I see a sofa on the left."),
     ("Which action do you take now?", "turn_left")],
    [("<image>\nWhich objects do you see?", "no objects, only floor and walls."),
     ("What should you do next?", "I should explore another room."),
     ("Which action do you take now?", "move_forward")],
    [("<image>\nWhere is the bed?", "I see a bed straight ahead, about 1.2 m away."),
     ("Which action do you take now?", "stop")],
]  # fmt: skip


def _turns(pairs):
    out = []
    for q, a in pairs:
        out += [{"from": "human", "value": q}, {"from": "gpt", "value": a}]
    return out


@pytest.fixture(scope="module")
def setup():
    texts = [t for pairs in CONVERSATIONS for pair in pairs for t in pair]
    tok = build_tokenizer(build_vocabulary(texts))
    model = build_vlm(CFG, tok)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    examples = [
        example(tok, _turns(p), image_placeholder(model.config), frames[i], confidence=c)
        for i, (p, c) in enumerate(zip(CONVERSATIONS, (0.9, 0.2, 0.6), strict=True))
    ]
    return tok, model, examples


def _trainer(model, tok, tmp_path, **kw):
    args = dict(action_ids=action_token_ids(tok), action_loss_weight=1.0, alpha=10.0, beta=0.5)
    args.update(kw)
    from clcot_kit.training.run import training_arguments

    settings = RunSettings(1, 3, 1e-3, 0, 0.0, 0)
    return ConfidenceWeightedTrainer(
        model=model, args=training_arguments(settings, tmp_path), **args
    )


def _hand_loss(model, batch, ids, weights):
    """The module docstring's L, written out one sample at a time."""
    logits = model(input_ids=batch["input_ids"], attention_mask=batch["attention_mask"],
                   pixel_values=batch["pixel_values"]).logits  # fmt: skip
    total = 0.0
    for i in range(len(logits)):
        keep = batch["labels"][i, 1:] != -100
        token = F.cross_entropy(logits[i, :-1][keep], batch["labels"][i, 1:][keep])
        p = int(batch["action_position"][i])
        target = ids.index(int(batch["labels"][i, p]))
        action = F.cross_entropy(logits[i, p - 1, ids][None], torch.tensor([target]))
        total = total + weights[i] * (token + action)
    return total / len(logits)


def test_uniform_loss_is_plain_cross_entropy(setup, tmp_path):
    tok, model, examples = setup
    batch = Collator(tok.pad_token_id, 64)(examples)
    trainer = _trainer(model, tok, tmp_path, weighting="uniform")
    got = trainer.compute_loss(model, batch)
    want = _hand_loss(model, batch, action_token_ids(tok), [1.0, 1.0, 1.0])
    assert torch.allclose(got, want, atol=1e-5)
    assert 1.0 < float(got) < 2 * math.log(len(tok)) + math.log(6)  # a real, untrained loss


def test_confidence_weights_follow_the_paper_sigmoid(setup, tmp_path):
    tok, model, examples = setup
    batch = Collator(tok.pad_token_id, 64)(examples)
    trainer = _trainer(model, tok, tmp_path, weighting="confidence")
    w = [1 / (1 + math.exp(-10 * (c - 0.5))) for c in (0.9, 0.2, 0.6)]
    want = _hand_loss(model, batch, action_token_ids(tok), w)
    assert torch.allclose(trainer.compute_loss(model, batch), want, atol=1e-5)
    assert torch.allclose(confidence_weight(torch.tensor([0.5]), 10, 0.5), torch.tensor([0.5]))


def test_a_zero_weight_gives_zero_gradient(setup, tmp_path):
    tok, model, examples = setup
    batch = Collator(tok.pad_token_id, 64)(examples)
    trainer = _trainer(model, tok, tmp_path, weighting="confidence")
    trainer.sample_weights = lambda c: torch.zeros_like(c)
    model.zero_grad()
    trainer.compute_loss(model, batch).backward()
    assert all(p.grad is None or not p.grad.any() for p in model.parameters())
    # one sample weighted 1, the others 0: the gradient of that sample alone, over 3
    trainer.sample_weights = lambda c: torch.tensor([0.0, 1.0, 0.0])
    model.zero_grad()
    trainer.compute_loss(model, batch).backward()
    mixed = [p.grad.clone() for p in model.parameters()]
    alone = Collator(tok.pad_token_id, 64)([examples[1]])
    trainer.sample_weights = lambda c: torch.ones_like(c)
    model.zero_grad()
    (trainer.compute_loss(model, alone) / 3).backward()
    assert all(
        torch.allclose(a, p.grad, atol=1e-6) for a, p in zip(mixed, model.parameters(), strict=True)
    )


class _Grads(TrainerCallback):
    """Keeps the accumulated gradient just before the optimizer step."""

    def on_pre_optimizer_step(self, args, state, control, model=None, **kwargs):
        self.grads = [p.grad.clone() for p in model.parameters() if p.grad is not None]


@pytest.mark.parametrize("weighting", ["uniform", "confidence"])
def test_gradient_accumulation_gives_the_whole_batch(setup, tmp_path, weighting):
    tok, _, examples = setup
    four = examples + [examples[0]]
    runs = {}
    for batch, accumulation in ((4, 1), (2, 2)):
        model = build_vlm(CFG, tok)
        grads = _Grads()
        settings = RunSettings(1, batch, 1e-3, 0, 0.0, 0, gradient_accumulation=accumulation,
                               logging_steps=1)  # fmt: skip
        result = train(model, four, settings, tmp_path / f"b{batch}", tok.pad_token_id,
                       callbacks=(grads,), action_ids=action_token_ids(tok),
                       weighting=weighting)  # fmt: skip
        runs[batch] = (result["log"][0]["loss"], grads.grads)
    (loss4, g4), (loss2, g2) = runs[4], runs[2]
    assert loss2 == pytest.approx(loss4, rel=1e-4)  # not doubled (NOTES.md)
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(g4, g2, strict=True))


def test_action_tokens_are_single_and_in_habitat_order(setup):
    tok = setup[0]
    ids = action_token_ids(tok)
    assert tok.convert_ids_to_tokens(ids) == list(ACTION_NAMES)


def test_an_unknown_weighting_is_named(setup, tmp_path):
    tok, model, _ = setup
    with pytest.raises(ValueError, match="weighting 'soft'; allowed values: uniform, confidence"):
        _trainer(model, tok, tmp_path, weighting="soft")
