"""A short, seeded training run that writes its gradients: the same run as one process or many.

Issue 12 §6 asks that the kit's training scale out on an existing engine without code changes:
`transformers.Trainer` reads torchrun's (or `accelerate launch`'s) environment variables and
wraps the model in DDP (gloo on CPU). This module is the evidence. It builds the `tiny` VLM and
a fixed set of examples from seeds alone, trains it with the kit's own `train(...)` for a few
steps, and on rank 0 writes to `--out`:

    grads.safetensors    the accumulated gradient of every parameter before each optimizer
                         step, keyed `step{k}/{name}` (after DDP's all-reduce: the gradient
                         the optimizer actually applies)
    params.safetensors   the parameters after the last step
    log.json             Trainer's logged losses, and which examples each rank read per step

    python -m clcot_kit.training.distributed_check --out DIR --batch 2B --steps N
    torchrun --nproc_per_node 2 -m clcot_kit.training.distributed_check --out DIR --batch B ...
    accelerate launch --multi_gpu --num_processes 2 -m clcot_kit.training.distributed_check ...

(`accelerate launch --cpu --num_processes 2` starts ONE process: with --cpu, accelerate 1.16
uses its simple launcher unless an MPI hostfile is given. `--multi_gpu` goes through
torch.distributed.run, and Trainer's `use_cpu=True` then picks gloo, also without a GPU.)

Why both see the same global batch: the dataset holds exactly `global batch x steps` examples
(one epoch). Every process draws the same shuffled order (Trainer seeds it with `seed`), and
accelerate hands consecutive per-device batches to consecutive ranks, so at step k the two
ranks' batches of B together are the single process's batch of 2B. Each rank records the
examples it read (`log.json`), so tests/test_distributed.py checks this instead of trusting it.
The loss is a per-sample mean (clcot_kit.training.trainer), and DDP averages gradients over the
ranks, so the mean of two halves' gradients is the whole batch's gradient, up to float rounding.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file
from transformers import TrainerCallback

from clcot_kit.core.config import get_preset
from clcot_kit.training.chat import action_token_ids
from clcot_kit.training.examples import example
from clcot_kit.training.model import build_vlm, image_placeholder
from clcot_kit.training.run import RunSettings, train
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary

ANSWERS = (
    ("Which objects do you see?", ("I see a sofa on the left.", "no objects, only floor and walls.",
                                   "I see a bed straight ahead, about 1.2 m away.")),
    ("What should you do next?", ("I should explore another room.", "I should approach the bed.")),
    ("Which action do you take now?", ("turn_left", "move_forward", "stop", "turn_right")),
)  # fmt: skip
"""Questions and the answers drawn for them: conversations of different lengths, so the two
ranks pad their halves to other lengths than the single process pads the whole batch (right
padding under a causal mask must not change the loss)."""


def conversations(n: int, seed: int) -> list[list[dict]]:
    """n seeded conversations of 2 or 3 rounds, the first with the image, the last the action."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        rounds = [ANSWERS[0], ANSWERS[2]] if rng.random() < 0.5 else list(ANSWERS)
        turns = []
        for j, (question, answers) in enumerate(rounds):
            prompt = f"<image>\n{question}" if j == 0 else question
            answer = answers[int(rng.integers(len(answers)))]
            turns += [{"from": "human", "value": prompt}, {"from": "gpt", "value": answer}]
        out.append(turns)
    return out


class _Recorded(list):
    """The examples list, noting which indices this process reads (the torch DataLoader fetches
    `dataset[i]` one index at a time, in batch order)."""

    def __init__(self, items: list[dict]):
        super().__init__(items)
        self.read: list[int] = []

    def __getitem__(self, i):
        if isinstance(i, int):
            self.read.append(i)
        return super().__getitem__(i)


class _Gradients(TrainerCallback):
    """Copies every parameter's accumulated gradient just before each optimizer step."""

    def __init__(self) -> None:
        self.grads: dict[str, torch.Tensor] = {}

    def on_pre_optimizer_step(self, args, state, control, model=None, **kwargs):
        model = getattr(model, "module", model)  # DDP's wrapper, if the callback is given it
        for name, p in model.named_parameters():
            if p.grad is not None:
                self.grads[f"step{state.global_step + 1}/{name}"] = p.grad.detach().clone()


def run(out: Path, batch: int, steps: int, world: int, rank: int, lr: float = 1e-3) -> dict:
    """Train the tiny VLM for `steps` steps of `batch` per process; write the files on rank 0."""
    cfg = get_preset("tiny").vlm
    texts = [t for q, answers in ANSWERS for t in (q, *answers)]
    tokenizer = build_tokenizer(build_vocabulary(texts))
    model = build_vlm(cfg, tokenizer)  # seeded by cfg.seed: the same weights in every process
    n = batch * world * steps  # one epoch of exactly `steps` global batches
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 255, (n, cfg.image_size, cfg.image_size, 3), dtype=np.uint8)
    confidences = rng.uniform(0.0, 1.0, n)
    placeholder = image_placeholder(model.config)
    examples = _Recorded(
        [
            example(tokenizer, c, placeholder, frames[i], float(confidences[i]))
            for i, c in enumerate(conversations(n, seed=2))
        ]
    )
    grads = _Gradients()
    settings = RunSettings(steps, batch, lr, 0, 0.01, 0, logging_steps=1, save_steps=10_000)
    result = train(
        model, examples, settings, out / "run", tokenizer.pad_token_id, callbacks=(grads,),
        action_ids=action_token_ids(tokenizer), weighting="confidence",
    )  # fmt: skip
    read = [examples.read[k * batch : (k + 1) * batch] for k in range(steps)]
    if world > 1:  # every rank's reads, gathered so rank 0 can write them all
        gathered: list = [None] * world
        torch.distributed.all_gather_object(gathered, read)
    else:
        gathered = [read]
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        save_file(grads.grads, str(out / "grads.safetensors"))
        params = {name: p.detach().clone().contiguous() for name, p in model.named_parameters()}
        save_file(params, str(out / "params.safetensors"))
        losses = [row["loss"] for row in result["log"] if "loss" in row]
        log = {"world": world, "batch": batch, "steps": result["steps"], "loss": losses,
               "read": gathered}  # fmt: skip
        (out / "log.json").write_text(json.dumps(log, indent=1) + "\n")
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the written files")
    parser.add_argument("--batch", type=int, default=2, help="examples per process per step")
    parser.add_argument("--steps", type=int, default=2, help="optimizer steps")
    args = parser.parse_args(argv)
    # torchrun and accelerate launch both set these; a plain process has neither
    world, rank = int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("RANK", 0))
    run(args.out, args.batch, args.steps, world, rank)


if __name__ == "__main__":
    main()
