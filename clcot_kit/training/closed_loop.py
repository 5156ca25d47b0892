"""The fine-tuned policy in closed loop: play episodes, score them, keep a few chains.

`evaluate_finetuned` loads a stage-1 folder (clcot_kit.training.stages.load_finetuned), wraps it
in the multi-turn ChainPolicy and plays the episodes with `run_batched` (environments stepped
together, one batched decode per step). SR / SPL / SoftSPL with 95% bootstrap intervals come
from clcot_kit.sim.metrics, as for every other agent of the kit.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np

from clcot_kit.core.config import Preset
from clcot_kit.sim import metrics
from clcot_kit.sim.agents import outcome_records
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.training.policy import ChainPolicy, run_batched
from clcot_kit.training.stages import blocked_step, load_finetuned


def policy_from_folder(preset: Preset, folder: str | Path, run: Path | None = None) -> ChainPolicy:
    """The ChainPolicy of a stage-1 output folder, with the variant and history it was
    trained with."""
    model, tokenizer, cfg = load_finetuned(folder, run)
    step = blocked_step(preset, cfg.get("history_blocked", False))
    return ChainPolicy(
        model, tokenizer, cfg["variant"], cfg["history_actions"], preset.policy, blocked_step=step
    )


def evaluate_policy(
    preset: Preset, policy, episodes: list, split: str = "val", batch_size: int | None = None,
    keep_chains: int = 1, progress: bool = True,
) -> dict:  # fmt: skip
    """Play `episodes`; return summary (SR, SPL, SoftSPL with intervals), per-episode records,
    trajectories, the chains of the first `keep_chains` episodes, the policy's counts and speed."""
    start = time.perf_counter()
    trajectories, chains = run_batched(
        partial(ObjectNavEnv, preset=preset, split=split), policy, episodes,
        batch_size or preset.policy.batch_size, keep_chains, progress,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    records = outcome_records(trajectories)
    steps = sum(len(t.actions) for t in trajectories)
    return {
        "summary": metrics.summarize(records, seed=preset.seed),
        "records": records,
        "trajectories": trajectories,
        "chains": chains,
        "counts": dict(getattr(policy, "counts", {})),
        "env_steps": steps,
        "env_steps_per_second": steps / seconds,
    }


def sample_chains(
    policy: ChainPolicy, samples: list, qa_root: Path, clean_files: list[Path]
) -> list:
    """The policy's own conversation on each QA sample's frame, with the demonstrator's history
    from its cleaned demonstration files (`clean_files`), written as the policy was trained to
    read it (blocked steps marked or not): what it would answer where the annotator answered.
    Decisions, in sample order."""
    from clcot_kit.training.collate import read_image
    from clcot_kit.training.examples import demo_actions, previous_actions

    actions = demo_actions(clean_files, policy.blocked_step)
    frames = np.stack([read_image(Path(qa_root) / s.image) for s in samples])
    histories = [previous_actions(s, actions) for s in samples]
    return policy.act(frames, [s.target for s in samples], histories)


def base_policy(preset: Preset, run: Path, variant: str = "hcot") -> ChainPolicy:
    """The stage-0 model answering the same rounds, before any fine-tuning."""
    from clcot_kit.training.model import load_vlm

    model, tokenizer = load_vlm(Path(run) / "models" / "base")
    return ChainPolicy(model, tokenizer, variant, preset.finetune.history_actions, preset.policy)
