"""Issue 12, §0, the second route with the VLM: fine-tune on the reactive demonstrator's chains.

The classifiers that imitate the reactive demonstrator (`reactive_study`) learn its label offline
and still score 0 SR in closed loop. What they lack is recognition: the demonstrator finds its
target in the renderer's instance map, and a 32 px classifier cannot find it in the frame. The
VLM's chain supervises recognition itself (P1 names what is in view), so this stage asks whether
the fine-tuned VLM does better than the classifiers. The data is the demonstrator's; the pipeline
is the kit's.

`reactive_finetune(preset, out)` is the `reactive-finetune` stage (core.stage). It:

1. plays the reactive demonstrator (demos/reactive.py) from every valid training start, that
   is, from the episodes the searcher's demonstrations start from, under the task's step limit;
2. keeps the successful demonstrations only, as the paper's cleaning does;
3. annotates each kept step with the `annotate` stage's annotator: the same templates,
   answerers and confidence scores. The action in the chain is the demonstrator's;
4. trains an adapter on stage 0's base model as `finetune` does, and saves it in the same format
   (models/<variant>-reactive-<weighting>-h<k>/, read by `stages.load_finetuned`; h<k>b when
   the history line marks blocked steps, `--blocked`).

It also writes qa/ (images and samples.jsonl, for inspection) and demos.json (the demonstrator's
outcome per episode). It is not part of `reproduce`, because it trains a second model.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path

from tqdm.auto import tqdm

from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.stage import STAGES, StageRun, run_stage, spec_folder
from clcot_kit.demos.prior_study import study_episodes
from clcot_kit.demos.reactive import ReactiveConfig, ReactiveDemonstrator
from clcot_kit.demos.record import Demo
from clcot_kit.demos.rollout import DemoTask, run_demo
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.datasets import annotate_demo, make_annotator, make_sample
from clcot_kit.hcot.qa import Sample, save_samples
from clcot_kit.training import stages
from clcot_kit.training.examples import demo_history

STAGE = "reactive-finetune"
DEMONSTRATOR = "reactive"


def reactive_finetune(
    preset: Preset, out: Path, variant: str | None = None, weighting: str | None = None,
    history: int | None = None, force: bool = False, config: ReactiveConfig | None = None,
    blocked: bool | None = None,
) -> dict:  # fmt: skip
    """The `reactive-finetune` stage (see the module docstring); the options are `finetune`'s,
    defaults from the preset's finetune config."""
    overrides = {"variant": variant, "weighting": weighting, "history_actions": history,
                 "history_blocked": blocked}  # fmt: skip
    cfg = replace(preset.finetune, **{k: v for k, v in overrides.items() if v is not None})
    pr.check_variant(cfg.variant)
    if not 0 <= cfg.history_actions <= 16:
        raise ValueError(f"reactive-finetune --history {cfg.history_actions}: allowed 0..16")
    config = config or ReactiveConfig()
    preset, out = replace(preset, finetune=cfg), Path(out)
    params = {**_folder_params(cfg), "base": stages.base_fingerprint(preset, out),
              "reactive": asdict(config)}  # fmt: skip
    build = partial(_build, preset, out, config)
    return run_stage(STAGE, preset, out, build, params=params, force=force)


def adapter_folder(preset: Preset, out: Path, **overrides) -> Path:
    """The stage's output folder for the preset's finetune config, with `overrides` of its
    fields (`weighting="uniform"`, `history_actions=0`)."""
    return spec_folder(
        STAGES[STAGE], Path(out), _folder_params(replace(preset.finetune, **overrides))
    )


def _folder_params(cfg) -> dict:
    """The fields of the folder name, from a FinetuneConfig."""
    return {
        "variant": cfg.variant,
        "weighting": cfg.weighting,
        "history": stages.history_field(cfg),
    }


def _build(preset: Preset, out: Path, config: ReactiveConfig, stage: StageRun) -> dict:
    demos = play_demos(preset, study_episodes(preset, "train"), config)
    kept = [d for d in demos if d.outcome["success"]]
    if not kept:
        raise ValueError(f"{STAGE}: the reactive demonstrator succeeded in no training episode")
    outcomes = {d.demo_id: {"success": d.outcome["success"], "steps": len(d.actions)}
                for d in demos}  # fmt: skip
    write_atomic(stage.staging / "demos.json", json.dumps(outcomes, indent=1) + "\n")
    qa_root = stage.staging / "qa"
    samples = annotate_demos(preset, out, kept, qa_root)
    save_samples(qa_root / "samples.jsonl", samples)
    actions = {d.demo_id: demo_history(d, stages.blocked_step(preset)) for d in kept}
    model, tokenizer, examples, added = stages.adapter_inputs(
        preset, out, samples, qa_root, actions
    )
    result = stages.train_adapter(preset, model, tokenizer, examples, stage.staging, False)
    summary = stages.save_adapter(
        preset, out, stage.staging, model, tokenizer, added, result, len(samples)
    )
    return {**summary, "demos": len(demos), "successful demos": len(kept)}


def play_demos(
    preset: Preset, episodes: list, config: ReactiveConfig | None = None, progress: bool = True
) -> list[Demo]:
    """The reactive demonstrator from each episode's start, as demonstrations (no frames kept:
    the annotator renders each kept step itself)."""
    agent = ReactiveDemonstrator(config)
    bar = tqdm(episodes, desc="reactive demos", disable=not progress)
    return [
        run_demo(
            preset,
            DemoTask(e.episode_id, "train", e, DEMONSTRATOR),
            None,
            agent,
            preset.task.max_steps,
        )  # fmt: skip
        for e in bar
    ]


def annotate_demos(
    preset: Preset, out: Path, demos: list[Demo], qa_root: Path, progress: bool = True
) -> list[Sample]:
    """The kept steps of `demos` in the finetune variant's conversation, images under
    qa_root/images/ (the annotate stage's annotator and layout)."""
    annotator = make_annotator(preset, out)
    template = pr.load_template(preset.finetune.variant)
    samples = []
    for demo in tqdm(demos, desc="annotate reactive", disable=not progress):
        for step, notes in annotate_demo(annotator, demo, preset, qa_root / "images"):
            samples.append(make_sample(notes, demo, step, template))
    return samples
